# @package _global_
# One run with the command line's overrides; prints its result.
# Run: python -m pipeline +study=single deployment.rate_mps=15 initial.roll_deg=30
study:
  name: single
  sweep: {}
  accumulate: true   # every single run is kept in data/single/metrics.parquet

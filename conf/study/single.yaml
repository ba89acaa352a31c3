# @package _global_
# One run from the base configuration and the command-line overrides.
# Run: python -m pipeline +study=single deployment.rate_mps=15 initial.roll_deg=30
study:
  name: single
  sweep: {}
  accumulate: true   # every single run is kept in data/single/metrics.parquet

# @package _global_
# Fig. 5: apogee gain vs uniform deployment rate, for initial roll 0, 10 and 30 deg
# (circular case); extrema expected at 53.4/k m/s.
# Run: python -m pipeline +study=fig5
defaults:
  - override /deployment: uniform
study:
  name: fig5
  sweep:
    deployment:
      rate_mps: {start: 1.0, stop: 60.0, step: 0.25}
    initial:
      roll_deg: [0.0, 10.0, 30.0]

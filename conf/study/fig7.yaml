# @package _global_
# Fig. 7: inclination change vs uniform rate, for roll 10/20/30 deg.
# Zero initial roll rate, circular case.
# Run: python -m pipeline +study=fig7
defaults:
  - override /deployment: uniform
study:
  name: fig7
  sweep:
    deployment:
      rate_mps: {start: 2.0, stop: 50.0, step: 1.0}
    initial:
      roll_deg: [10.0, 20.0, 30.0]
outputs:
  trajectories: false

# @package _global_
# Fig. 3: pitch and roll to release; 15 m/s, roll 30 deg; 25 m/s, 60 deg.
# Uniform deployment on the circular orbit, two runs with trajectories (the report reads them).
# Run: python -m pipeline +study=fig3
defaults:
  - override /deployment: uniform
study:
  name: fig3
  cases:   # runs given case by case (not a product)
    - {deployment.rate_mps: 15.0, initial.roll_deg: 30.0}
    - {deployment.rate_mps: 25.0, initial.roll_deg: 60.0}
  sweep: {}
outputs:
  trajectories: true
  sample_dt_s: 5.0

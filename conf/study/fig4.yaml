# @package _global_
# Fig. 4: pitch drift in exponential deployment, c/n across 0.75.
# The nominal 10 m/s case (c/n = 0.95) and c/n from 0.6 to 0.95, with trajectories.
# Run: python -m pipeline +study=fig4
defaults:
  - override /deployment: exponential
deployment:
  rate_mps: null   # the sweep gives c/n instead
study:
  name: fig4
  sweep:
    deployment:
      c_over_n: [0.6, 0.65, 0.7, 0.725, 0.74, 0.76, 0.775, 0.8, 0.85, 0.95]
outputs:
  trajectories: true
  sample_dt_s: 10.0

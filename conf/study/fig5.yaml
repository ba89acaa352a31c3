# @package _global_
# Fig. 5: apogee gain vs uniform rate 1-60 m/s, roll 0/10/30 deg (711 runs).
# Circular case; the gain has extrema near 53.4/k m/s. Trajectories are written (~160 MB).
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

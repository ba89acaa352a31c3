# @package _global_
# Table 1: gains vs eccentricity, released at perigee (no integration).
# The elliptic system, released with the tether vertical and pitch rate 0.1 in units of the
# local orbital rate at perigee (the reading of the text: docs/model.md, "Table 1").
# Run: python -m pipeline +study=table1   (any e in [0, 1): 'study.sweep.orbit.eccentricity=[0,0.3]')
defaults:
  - override /system: elliptic_paper
  - override /orbit: elliptic_paper
  - override /release: prescribed
study:
  name: table1
  sweep:
    orbit:
      eccentricity: [0.0, 0.01, 0.05, 0.1, 0.5]
release:
  pitch_rate: 0.1
  rate_reference: local
outputs:
  trajectories: false

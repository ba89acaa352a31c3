# @package _global_
# Table 1: apogee gain and semimajor-axis increase vs eccentricity for the elliptic system,
# released at perigee with the tether vertical and pitch rate 0.1 (reconstruction: NOTES.md).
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

# @package _global_
# Fig. 6: apogee gain vs roll amplitude, for pitch amplitudes 0-80 deg.
# Tether at full length on the circular orbit, started at the trailing extreme of the swing
# (pitch = -alpha_a, roll = gamma_a, rates 0), released at the next upward vertical crossing.
# Run: python -m pipeline +study=fig6
defaults:
  - override /deployment: none
study:
  name: fig6
  sweep:
    initial:
      pitch_deg: [0.0, -20.0, -40.0, -60.0, -80.0]   # -alpha_a
      roll_deg: {start: 0.0, stop: 60.0, step: 5.0}  # gamma_a
outputs:
  trajectories: false

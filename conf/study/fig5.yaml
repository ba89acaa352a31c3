# @package _global_
# Fig. 5: apogee gain vs uniform rate 1-60 m/s, roll 0/10/30 deg (711 runs).
# Circular case; the gain has extrema near 53.4/k m/s. The runs at the gain's peaks and
# valleys keep their trajectories (outputs.trajectories=all keeps every run's, ~160 MB);
# any other run replays on demand: python -m pipeline replay RUN_ID.
# Run: python -m pipeline +study=fig5
defaults:
  - override /deployment: uniform
outputs:
  trajectories: extrema:apogee_gain_km
study:
  name: fig5
  sweep:
    deployment:
      rate_mps: {start: 1.0, stop: 60.0, step: 0.25}
    initial:
      roll_deg: [0.0, 10.0, 30.0]

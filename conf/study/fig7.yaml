# @package _global_
# Fig. 7: inclination change vs uniform rate, for roll 10/20/30 deg.
# Zero initial roll rate, circular case.
# The rates: the paper's grid, 2-50 m/s every 1 m/s, and every 0.25 m/s from 2 to 22 m/s,
# where the curves rise and drop each time the release moves to the next swing (near the
# rates 53.4/k m/s of the gain's extrema): on the 1 m/s grid alone those turns read as spikes.
# Run: python -m pipeline +study=fig7
defaults:
  - override /deployment: uniform
study:
  name: fig7
  sweep:
    deployment:
      rate_mps: [
        2.0, 2.25, 2.5, 2.75, 3.0, 3.25, 3.5, 3.75, 4.0, 4.25, 4.5, 4.75, 5.0, 5.25, 5.5, 5.75,
        6.0, 6.25, 6.5, 6.75, 7.0, 7.25, 7.5, 7.75, 8.0, 8.25, 8.5, 8.75, 9.0, 9.25, 9.5, 9.75,
        10.0, 10.25, 10.5, 10.75, 11.0, 11.25, 11.5, 11.75, 12.0, 12.25, 12.5, 12.75, 13.0,
        13.25, 13.5, 13.75, 14.0, 14.25, 14.5, 14.75, 15.0, 15.25, 15.5, 15.75, 16.0, 16.25,
        16.5, 16.75, 17.0, 17.25, 17.5, 17.75, 18.0, 18.25, 18.5, 18.75, 19.0, 19.25, 19.5,
        19.75, 20.0, 20.25, 20.5, 20.75, 21.0, 21.25, 21.5, 21.75, 22.0, 23.0, 24.0, 25.0,
        26.0, 27.0, 28.0, 29.0, 30.0, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0, 38.0, 39.0,
        40.0, 41.0, 42.0, 43.0, 44.0, 45.0, 46.0, 47.0, 48.0, 49.0, 50.0
      ]
    initial:
      roll_deg: [10.0, 20.0, 30.0]
outputs:
  trajectories: false

# @package _global_
# Where on an elliptic orbit to start deploying (not in the paper). Table 1 releases from a
# prescribed state at perigee; here the elliptic system is deployed (uniform, 10 m/s) from any
# point of the orbit and released at the first upward vertical crossing after deployment.
# The sweep: eccentricity x the true anomaly where deployment starts. The report gives the
# gain (from the original apogee, Eq. 12, and from the original perigee, Table 1's reading)
# and where the release happens, beside Table 1's prescribed release at perigee.
# Run: python -m pipeline +study=elliptic   (another rate: deployment.rate_mps=20; finer:
#      'study.sweep.orbit.true_anomaly_deg={start: 0, stop: 355, step: 5}')
# Guide: docs/design-studies.md
defaults:
  - override /system: elliptic_paper
  - override /orbit: elliptic_paper
  - override /deployment: uniform
deployment:
  rate_mps: 10.0
study:
  name: elliptic
  sweep:
    orbit:
      eccentricity: [0.0, 0.05, 0.1, 0.2, 0.3, 0.5]
      true_anomaly_deg: {start: 0.0, stop: 345.0, step: 15.0}
outputs:
  trajectories: false

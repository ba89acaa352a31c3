# @package _global_
# Monte Carlo (not in the paper): 2,000 runs around the 13.3 m/s peak.
# How robust is a chosen rate? N sampled runs (deployment-rate error, initial pitch/roll and
# their rates) around the circular paper system at 13.3 m/s, the k = 4 peak of the Fig. 5 gain
# curve (53.4/4 m/s); the report gives the distribution of apogee gain and inclination change
# and P(gain < valley_threshold_km) with its 95 % Wilson score interval.
# Run: python -m pipeline +study=dispersion   (smaller/other draw: study.dispersion.n=200
#      study.dispersion.seed=7; another nominal: deployment.rate_mps=15; wider roll:
#      study.dispersion.distributions.initial.roll_deg.std=5; another shape: first
#      '~study.dispersion.distributions.initial.roll_deg', then
#      '+study.dispersion.distributions.initial.roll_deg={dist: uniform, low: -3, high: 3}')
# Samples are seeded per key (pipeline/studies/dispersion.py): a larger n keeps the first n runs cached.
defaults:
  - override /deployment: uniform
deployment:
  rate_mps: 13.3
study:
  name: dispersion
  sweep: {}
  dispersion:
    n: 2000
    seed: 20240601
    valley_threshold_km: 780.0   # a "valley": gain below this (nominal ~814 km; k = 3 valley ~741 km)
    distributions:   # normal: mean (default: nominal), std | std_rel; uniform: low, high | low_rel, high_rel
      deployment:
        rate_mps: {dist: normal, std_rel: 0.02}   # 2 % (1 sigma) rate error
      initial:
        pitch_deg: {dist: normal, std: 2.0}
        roll_deg: {dist: normal, std: 2.0}
        pitch_rate: {dist: normal, std: 0.02}     # units of the mean motion n
        roll_rate: {dist: normal, std: 0.02}
outputs:
  trajectories: false

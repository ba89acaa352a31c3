# @package _global_
# Global sensitivity (not in the paper): which of eight parameters drive the gain.
# Sobol' first-order and total indices, with bootstrap intervals, of the apogee gain, the
# inclination change and the release time over uniform ranges of eight parameters around the
# circular paper system. SALib draws N (D + 2) samples
# (Saltelli's scheme on a scrambled Sobol' sequence); each is an ordinary cached run.
# Run: python -m pipeline +study=sensitivity   (quicker: study.sensitivity.n=128; another
#      range: 'study.sensitivity.parameters.deployment.rate_mps=[10, 20]'; another output:
#      'study.sensitivity.outputs=[apogee_gain_km, tension_max_N]')
# Guide: docs/design-studies.md
defaults:
  - override /deployment: uniform
study:
  name: sensitivity
  sweep: {}
  sensitivity:
    n: 1024                  # base samples (a power of 2): 1024 x (8 + 2) = 10,240 runs
    seed: 20241214
    bootstrap: 1000          # resamples for the confidence intervals
    confidence: 0.95
    outputs: [apogee_gain_km, inclination_change_deg, release_time_s]
    parameters:              # [low, high], uniform
      deployment:
        rate_mps: [5.0, 25.0]          # spans the k = 2..10 peaks and valleys of Fig. 5
      system:
        payload_mass_kg: [15000.0, 30000.0]
        tether_mass_kg: [100.0, 1000.0]
        max_length_km: [80.0, 120.0]
      initial:
        pitch_deg: [-2.0, 10.0]        # a trailing start beyond about -3 deg flips over (the guide)
        roll_deg: [0.0, 30.0]          # the gain is even in the roll: one side suffices
        pitch_rate: [-0.1, 0.1]        # units of the mean motion n
        roll_rate: [-0.1, 0.1]
outputs:
  trajectories: false

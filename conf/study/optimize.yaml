# @package _global_
# Optimal and robust deployment (not in the paper). Optuna searches each design's parameters
# for the largest apogee gain (nominal) and for the largest 10th percentile of the gain under
# the dispersion model (robust: every trial on 16 dispersed samples), with the tether taut,
# the payload released within the wait and the deployment done within 3 h. Two designs: the
# uniform rate (Eq. 16, one number) and the four-knot rate profile (deployment.scheme=profile:
# the speed at 0, 1/3, 2/3 and the end of deployment, joined smoothly), both up to 40 m/s.
# Every trial is an ordinary cached run; the Optuna studies are in data/optimize/optuna.db, so
# a killed study resumes. Outputs: data/optimize/best.json, trials.parquet, the report.
# Run: python -m pipeline +study=optimize   (quicker: study.optimize.designs.profile.trials=40
#      study.optimize.designs.profile.robust_trials=16; CMA-ES: study.optimize.sampler=cmaes;
#      another seed: study.optimize.seed=7)
# Guide: docs/design-studies.md
defaults:
  - override /deployment: uniform
study:
  name: optimize
  sweep: {}
  optimize:
    seed: 20241214
    sampler: tpe             # tpe (constrained TPE) | cmaes
    batch: 16                # trials asked together, run as one plan by the runner
    objective: apogee_gain_km
    percentile: 10           # robust objective: p10 of the gain over the dispersed samples, a
                             # sample not released, slack or refused counting as lost (-inf)
    samples: 16
    constraints:             # metric: [low, high], null: open (taut and released always apply)
      deployment_end_s: [null, 10800.0]
    dispersion:              # the dispersion model (as study.dispersion), shared by the designs
      initial:
        pitch_deg: {dist: normal, std: 2.0}
        roll_deg: {dist: normal, std: 2.0}
        pitch_rate: {dist: normal, std: 0.02}
        roll_rate: {dist: normal, std: 0.02}
    designs:
      uniform:
        deployment: {scheme: uniform}
        parameters:            # any numeric run-config keys, nested: [low, high]
          deployment:
            rate_mps: [2.0, 40.0]
        trials: 40
        robust_trials: 24
        dispersion:
          deployment:
            rate_mps: {dist: normal, std_rel: 0.02}   # 2 % rate error
      profile:
        deployment: {scheme: profile, max_rate_mps: 44.0}   # the reel's limit: commands up to
                                                             # 40 m/s leave 10 % for errors
        parameters:
          deployment:
            rate_0_mps: [2.0, 40.0]
            rate_1_mps: [2.0, 40.0]
            rate_2_mps: [2.0, 40.0]
            rate_3_mps: [2.0, 40.0]
        start:                 # the uniform optima of Fig. 5 (k = 1 region, k = 4 peak) as profiles
          - {deployment.rate_0_mps: 40.0, deployment.rate_1_mps: 40.0, deployment.rate_2_mps: 40.0, deployment.rate_3_mps: 40.0}
          - {deployment.rate_0_mps: 13.35, deployment.rate_1_mps: 13.35, deployment.rate_2_mps: 13.35, deployment.rate_3_mps: 13.35}
        trials: 160
        robust_trials: 64
        dispersion:            # 2 % error on every knot
          deployment:
            rate_0_mps: {dist: normal, std_rel: 0.02}
            rate_1_mps: {dist: normal, std_rel: 0.02}
            rate_2_mps: {dist: normal, std_rel: 0.02}
            rate_3_mps: {dist: normal, std_rel: 0.02}
outputs:
  trajectories: false        # the best laws' trajectories are written at the end
runner:
  # A run takes about a millisecond here, a batch a fraction of a second: starting a pool of
  # worker processes for every batch (about 4 s on 2 cores) costs more than it saves.
  # runner.backend=process (or runner=dask) pays off when runs are slow (integrator=reference,
  # long waits, large batches).
  backend: serial

# tetherlift: the configuration of one run. A study (`+study=NAME`, conf/study/; the list:
# python -m pipeline --help) adds a sweep over any of these keys; every key can be overridden
# on the command line, and `--cfg job` prints them all with their values, e.g.
#   python -m pipeline +study=single deployment.rate_mps=15 initial.roll_deg=30
#   python -m pipeline +study=single deployment.rate_mps=15 --cfg job
# A study's runs go to paths.data/STUDY/, its report to paths.reports (paths.data/reports);
# the committed reports/ is rebuilt only by `python -m pipeline reproduce`.
defaults:
  - system: circular_paper     # masses and tether lengths      (conf/system/)
  - orbit: circular_paper      # initial orbit of the c.m.       (conf/orbit/)
  - deployment: uniform        # scheme and nominal rate         (conf/deployment/)
  - initial: at_rest           # initial pitch, roll, rates      (conf/initial/)
  - release: simulate          # when the payload is let go      (conf/release/)
  - integrator: fast           # engine and tolerances: fast | reference (conf/integrator/)
  - runner: process            # how the runs are executed       (conf/runner/)
  - outputs: default           # trajectories (MCAP, Rerun) and sampling (conf/outputs/)
  - paths: default             # where data and reports go       (conf/paths/)
  - _self_
  # Hydra writes nothing of its own: no run directory, no log file.
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

# Limits of every study (a study file adds its name, sweep and cases to this node).
study:
  max_runs: 5000000      # a sweep larger than this is refused before it starts
  retry_failed: false    # true: compute again the runs that failed numerically last time
  accumulate: false      # true: metrics.parquet keeps every run ever journaled (+study=single)

hydra:
  output_subdir: null
  run:
    dir: .
  sweep:
    dir: ${paths.data}/.multirun
    subdir: ${hydra.job.num}
  job:
    chdir: false

# Per-run trajectory files (MCAP + Rerun) next to the metrics table.
trajectories: true   # false: only the Parquet row (large sweeps)
sample_dt_s: 20.0    # trajectory sampling: MCAP + RRD ~1 MB for the slowest (1 m/s) deployment

# Per-run trajectory files next to the metrics table.
trajectories: true       # false: only the Parquet row (large sweeps)
sinks: [mcap, rerun]     # trajectory.mcap (Foxglove, the report) and recording.rrd (Rerun)
sample_dt_s: 20.0        # trajectory sampling: MCAP + RRD ~1 MB for the slowest (1 m/s) deployment

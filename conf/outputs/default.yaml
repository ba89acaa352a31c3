# Per-run trajectory files next to the metrics table.
trajectories: true       # true|all, false|none, N (runs spread over the sweep), extrema:COLUMN
sinks: [mcap, rerun]     # trajectory.mcap (Foxglove, the report) and recording.rrd (Rerun)
sample_dt_s: 20.0        # trajectory sampling: MCAP + RRD ~1 MB for the slowest (1 m/s) deployment
max_samples: 200000      # a trajectory longer than this is refused before the sweep starts

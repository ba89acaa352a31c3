# Runs as tasks on a Dask cluster (pip install 'dask[distributed]'): select with runner=dask.
# Results return to this process, which writes the journal and Parquet under paths.data;
# trajectory files are written by the workers there too (shared file system), unless
# ship_trajectories=true or outputs.trajectories=false. See pipeline/execution/dask_backend.py.
backend: dask
workers: null              # local cluster: worker processes (null = CPU count); with address: wait for this many (null = 1)
batch_size: null           # runs per task; null = chosen from the sweep size and the worker count
max_run_s: 600.0           # wall-clock budget of one run, s; beyond it the run fails for the environment (not cached),
                           # and a worker that holds a task longer than this per run (and one more) loses it (stopped or hung)
address: null              # null = start a LocalCluster here; tcp://HOST:PORT (or a scheduler-file .json) = use that scheduler
connect_timeout_s: 60.0    # with address: wait this long for the scheduler file to hold an address, and for the scheduler to answer
dashboard: false           # local cluster: serve the dashboard on :8787 (needs bokeh)
retries: 3                 # retries of a task that raised or whose worker stalled (then its runs fail, transient); a lost worker's tasks are rescheduled by Dask
ship_trajectories: false   # true: workers send trajectory files back; no shared file system needed
security: null             # TLS for a remote scheduler: {ca_file: ..., cert_file: ..., key_file: ...} with a tls:// address

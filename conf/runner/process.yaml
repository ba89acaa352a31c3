# Runs in parallel worker processes on this machine.
backend: process   # process | serial
workers: null      # null = the CPU count
batch_size: null   # runs per task; null = chosen from the sweep size
max_run_s: 600.0   # wall-clock budget of one run, s; beyond it the run fails for the environment
                   # (not cached: the next command computes it again)

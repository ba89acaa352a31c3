# Runs in parallel worker processes on this machine.
backend: process   # process | serial
workers: null      # null = the CPU count
batch_size: null   # runs per task; null = chosen from the sweep size

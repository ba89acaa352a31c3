data: data         # run outputs: data/STUDY/metrics.parquet, data/STUDY/runs/RUN_ID/
reports: reports   # rebuilt figures and tables

data: data                       # run outputs: data/STUDY/metrics.parquet, data/STUDY/runs/RUN_ID/
reports: ${paths.data}/reports   # a study's report; the committed reports/ is rebuilt only by `python -m pipeline reproduce`

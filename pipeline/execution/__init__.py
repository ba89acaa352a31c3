"""The execution layer: the study loop (:mod:`.study`), the worker that computes one run
(:mod:`.execute`) and the executors that run them (:mod:`.runner`, :mod:`.dask_backend`)."""

"""The configuration layer: the run schema and its validation (:mod:`.schema`), the model's
fingerprint (:mod:`.fingerprint`), the lazy run table a plan is made of (:mod:`.plan`), and
Hydra composition with its override checking (:mod:`.compose`). It imports no other layer
of the pipeline but :mod:`pipeline.errors` and :mod:`pipeline.files`."""

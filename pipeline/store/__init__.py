"""The storage layer: the run journal, the metrics table and its provenance
(:mod:`.journal`), the study locks (:mod:`.locks`) and the extrema of a stored curve
(:mod:`.extrema`). It reads the configuration layer, never the layers above it (studies,
execution, report)."""

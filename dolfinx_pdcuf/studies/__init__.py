"""Studies on solved models: quantities of interest (:mod:`.measures`), rows and tables of model comparisons (:mod:`.rows`), speed/accuracy sweeps (:mod:`.sweep`)."""

"""The run layer: a run's recorded signals, its ground-truth metrics and its run folder."""

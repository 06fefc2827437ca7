"""What a run leaves on disk: the run folder, its spec, metrics, checkpoints, shards, logs."""

"""What a run leaves on disk: run folder, spec, metrics, checkpoints, shards, logs, sweeps."""

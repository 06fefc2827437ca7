"""Runs on disk and on the host: run folder, checkpoints, driver, processes, sweeps, logs."""

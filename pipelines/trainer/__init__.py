"""What every trainer shares: run options, run control (signals, checkpoints, RNG state,
progress), the metrics log and the trainer command line."""

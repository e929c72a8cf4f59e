"""Staged jobs: work units, atomic shard commits, manifest, failures, inputs, splits."""

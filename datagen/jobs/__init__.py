"""Staged jobs: work units, engines, storage, shard commits, manifest, failures, inputs."""

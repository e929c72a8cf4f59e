"""Reading supervision shards: one index, streaming batches, training-time augmentation."""

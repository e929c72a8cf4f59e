"""The Laplacian Learning Network: Point Transformer encoder, pair and mass heads, losses."""

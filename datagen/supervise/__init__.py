"""The supervise stage (mesh -> ground-truth L, M^-1 and KNN labels) and `datagen inspect`."""

"""Inference: the network's KNN-pair predictions assembled into sparse L and A = L M^-1 L."""

"""Non-human test shapes: creatures assembled from capsules and spheres (manifold3d unions)."""

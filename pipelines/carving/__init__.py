"""Delaunay carving: a learned inside/outside test for the points' own Delaunay tets, whose
kept tets give the cotangent L and lumped masses."""

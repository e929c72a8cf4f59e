"""Linear blend deformation of points by handle weights."""

from __future__ import annotations

import numpy as np

# Plane waves in the random smooth field; their wavelengths lie between one and two shape sizes.
_WAVES = 4


def deform_points(points: np.ndarray, weights: np.ndarray, handle_positions: np.ndarray,
                  targets: np.ndarray) -> np.ndarray:
    """Move points by the weighted handle translations: v_i' = v_i + sum_k w_ik (h_k' - h_k).

    Parameters
    ----------
    points : [n, 3]; weights : [n, h]; handle_positions, targets : [h, 3].
    """
    points, weights = _checked(points, weights)
    handle_positions = np.asarray(handle_positions, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    if handle_positions.shape != (weights.shape[1], 3) or targets.shape != handle_positions.shape:
        raise ValueError("handle_positions and targets must both be [h, 3] with h = weights' "
                         "column count")
    return points + weights @ (targets - handle_positions)


def deform_affine(points: np.ndarray, weights: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Linear blend of affine handle transforms: v_i' = sum_k w_ik (R_k v_i + t_k).

    Parameters
    ----------
    points : [n, 3]; weights : [n, h] (rows should sum to 1);
    transforms : [h, 3, 4] handle transforms [R_k | t_k].
    """
    points, weights = _checked(points, weights)
    transforms = np.asarray(transforms, dtype=np.float64)
    if transforms.shape != (weights.shape[1], 3, 4):
        raise ValueError(f"transforms must be [h, 3, 4] with h = {weights.shape[1]}")
    blended = np.einsum("nk,kab->nab", weights, transforms)
    return np.einsum("nab,nb->na", blended[:, :, :3], points) + blended[:, :, 3]


def random_smooth_displacements(handle_positions: np.ndarray, seed: int,
                                magnitude: float) -> np.ndarray:
    """Random handle displacements from a smooth random field, for meshes without a second pose.

    The field is a sum of a few plane waves d(p) = sum_f a_f sin(omega_f . p + phi_f) whose
    wavelengths lie between one and two bounding-box diagonals of the handles, so nearby handles
    move alike (a bend, not noise). It is scaled so the largest handle displacement is
    `magnitude` times that diagonal.

    Returns
    -------
    [h, 3] displacements (add them to the handle positions to get targets).
    """
    handle_positions = np.asarray(handle_positions, dtype=np.float64)
    if handle_positions.ndim != 2 or handle_positions.shape[1] != 3:
        raise ValueError("handle_positions must be an [h, 3] array")
    if magnitude < 0:
        raise ValueError("magnitude must be non-negative")
    diagonal = float(np.linalg.norm(np.ptp(handle_positions, axis=0)))
    if diagonal == 0 or magnitude == 0:
        return np.zeros_like(handle_positions)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(_WAVES, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    wavelengths = diagonal * rng.uniform(1.0, 2.0, size=_WAVES)
    omegas = directions * (2 * np.pi / wavelengths)[:, None]
    phases = rng.uniform(0, 2 * np.pi, size=_WAVES)
    amplitudes = rng.normal(size=(_WAVES, 3))
    field = np.sin(handle_positions @ omegas.T + phases) @ amplitudes
    peak = np.linalg.norm(field, axis=1).max()
    return field * (magnitude * diagonal / peak) if peak > 0 else field


def _checked(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points as [n, 3] and weights as [n, h] float arrays with matching n."""
    points = np.asarray(points, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be an [n, 3] array, got shape {points.shape}")
    if weights.ndim != 2 or weights.shape[0] != points.shape[0]:
        raise ValueError("weights must be [n, h] with one row per point")
    return points, weights

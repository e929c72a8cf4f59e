"""The `supervise` stage: one surface mesh -> one row of ground-truth Laplacian supervision."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from datagen.geometry.meshes import is_watertight, load_mesh, normalize
from datagen.geometry.operators import (
    check_operators,
    check_pieces,
    negative_fraction,
    tet_operators,
)
from datagen.geometry.pairs import pair_labels
from datagen.geometry.tetwild import PRESETS, TetParams, signed_volumes
from datagen.jobs.splits import item_split
from datagen.jobs.units import InputItem, Stage
from schemas.conventions import upper_triangle


def supervision_stage(
    k: int = 32,
    tet: TetParams = PRESETS["default"],
    seed: int = 0,
    split_by: str = "auto",
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1),
    shard_size: int = 8,
    cache_dir: Path = Path(".cache/tets"),
    timeout: float = 600.0,
    threads: int = 0,
) -> Stage:
    """The supervise stage with its output-changing parameters hashed and runtime settings not."""
    params = {
        "k": k,
        "tet": asdict(tet),
        "seed": seed,
        "split_by": split_by,
        "split_fractions": list(split_fractions),
    }
    runtime = {"cache_dir": str(cache_dir), "timeout": timeout, "threads": threads}
    return Stage("supervision", ("supervision",), params, supervise_item, shard_size, runtime)


def supervise_item(item: InputItem, params: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Load, normalize, tetrahedralize, build L and M, label KNN pairs: one supervision row."""
    surface = load_mesh(item.path)
    normalized, center, scale = normalize(surface)
    tet, ops = tet_operators(
        np.asarray(normalized.vertices),
        np.asarray(normalized.faces),
        TetParams(**params["tet"]),
        Path(params["cache_dir"]),
        timeout=params["timeout"],
        threads=params["threads"],
    )
    check_operators(ops, tet.vertices, tet.tets)
    check_pieces(ops.L, len(normalized.vertices), np.asarray(normalized.faces))
    labels = pair_labels(tet.vertices, ops.L, params["k"])
    rows, cols, vals = upper_triangle(ops.L)
    inv_mass = 1.0 / ops.mass
    nonzero = np.abs(labels.L[labels.W == 1])
    group, split = item_split(item, params["split_by"], params["seed"],
                              tuple(params["split_fractions"]))
    row = {
        "sample_id": hashlib.sha256(f"{item.sha256}\0{params['params_hash']}".encode())
        .hexdigest()[:32],
        "mesh_id": str(Path(item.source).with_suffix("")),
        "source": item.source,
        "source_sha256": item.sha256,
        "group": group,
        "split": split,
        "subject": item.extra.get("subject"),
        "pose": item.extra.get("pose"),
        "topology": item.extra.get("topology"),
        "pose_family": item.extra.get("pose_family"),
        "contact_gap": item.extra.get("contact_gap"),
        "n_points": len(tet.vertices),
        "k": params["k"],
        "points": tet.vertices.astype(np.float32),
        "knn": labels.knn.ravel(),
        "L_knn": labels.L.ravel().astype(np.float32),
        "W_knn": labels.W.ravel(),
        "inv_mass": inv_mass.astype(np.float32),
        "L_scale": float(nonzero.mean()) if len(nonzero) else 1.0,
        "inv_mass_scale": float(inv_mass.mean()),
        "mass": ops.mass,
        "L_rows": rows,
        "L_cols": cols,
        "L_vals": vals,
        "tets": tet.tets,
        "surface_vertices": np.asarray(normalized.vertices, dtype=np.float32),
        "surface_faces": np.asarray(normalized.faces, dtype=np.int32),
        "center": center,
        "scale": scale,
        "n_tets": len(tet.tets),
        "min_tet_volume": float(signed_volumes(tet.vertices, tet.tets).min()),
        "negative_L_fraction": negative_fraction(ops.L),
        "watertight": is_watertight(surface),
        "tet_params": json.dumps(params["tet"], sort_keys=True),
        "tet_seconds": tet.seconds,
    }
    return {"supervision": [row]}


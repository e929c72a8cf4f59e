"""Choosing the inference settings of a checkpoint on the validation split.

The hard-sparsity threshold on the predicted edge weight, the forest floor (see
`assemble_laplacian`) and the number of rotations the prediction is averaged over (see
`predict_pairs`) are settings of inference, not of training: they are chosen here by the
benchmark's own protocol on validation shapes, never on the test split, and stored in the
checkpoint so that `evaluate`, `deform` and every later user predict and assemble L the same
way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from pipelines.evaluation.methods import EnergyMethod
from pipelines.evaluation.protocol import EvalConfig, evaluate
from pipelines.evaluation.shapes import EvalShape
from pipelines.evaluation.tables import table_rows
from pipelines.inference.predict import (
    InferenceSettings,
    PairPrediction,
    load_model,
    predict_pairs,
    prediction_energy,
)

DEFAULT_THRESHOLDS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
DEFAULT_FLOORS = (0.0, 1.0)
DEFAULT_ROTATIONS = (1,)


def calibrate(shards: Path | Sequence[Path], checkpoint: Path, config: EvalConfig,
              rule: str = "union", thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
              device: str = "cpu", progress: bool = True,
              floors: tuple[float, ...] = DEFAULT_FLOORS,
              rotations: tuple[int, ...] = DEFAULT_ROTATIONS
              ) -> tuple[InferenceSettings, list[dict]]:
    """The (rotations, threshold, forest floor) with the lowest mean Weight L1 over `config`'s
    handle counts on `config.split`, among those that fail on no shape (ties go to fewer
    rotations, then the lower floor and threshold), and the table it was chosen from (one row
    per setting, thresholds varying fastest, rotations slowest).

    Raises ValueError when `config.split` is the test split or every setting fails.
    """
    if config.split == "test":
        raise ValueError("calibrate on the validation (or train) split, never on test")
    model, _ = load_model(checkpoint, torch.device(device))
    solver = config.solver
    grid = [InferenceSettings(rule, t, f, r) for r in rotations for f in floors
            for t in thresholds]

    latest: dict[int, tuple[np.ndarray, PairPrediction]] = {}

    def predicted(shape: EvalShape, turns: int) -> PairPrediction:
        """The network's prediction for the shape's points, made once per rotation count for
        every setting of the grid (the evaluator runs all methods on one shape, on the same
        points array, before the next)."""
        if turns not in latest or latest[turns][0] is not shape.points:
            latest[turns] = (shape.points, predict_pairs(model, shape.points, rotations=turns))
        return latest[turns][1]

    def method(inference: InferenceSettings) -> EnergyMethod:
        return EnergyMethod(lambda shape: prediction_energy(
            predicted(shape, inference.rotations), inference, solver.eps), solver)

    methods = {f"{s.rotations}/{s.edge_threshold:g}/{s.forest_floor:g}": method(s) for s in grid}
    result = evaluate(shards, methods, config, progress=progress)
    rows = []
    for setting, row in zip(grid, table_rows(result), strict=True):
        counts = config.handle_counts
        failures = sum(row[f"failures_{c}"] for c in counts)
        mean_l1 = sum(row[f"weight_l1_{c}"] for c in counts) / len(counts)
        rows.append({"rotations": setting.rotations, "threshold": setting.edge_threshold,
                     "forest_floor": setting.forest_floor, "rule": rule, "weight_l1": mean_l1,
                     "failures": failures, "shapes": row[f"shapes_{counts[0]}"]})
    usable = [r for r in rows if r["failures"] == 0 and not math.isnan(r["weight_l1"])]
    if not usable:
        raise ValueError(f"every setting failed on some {config.split} shape; see the table")
    best = min(usable, key=lambda r: (r["weight_l1"], r["rotations"], r["forest_floor"],
                                      r["threshold"]))
    return InferenceSettings(rule, best["threshold"], best["forest_floor"],
                             best["rotations"]), rows

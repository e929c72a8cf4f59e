"""Choosing the inference settings of a checkpoint on the validation split.

The hard-sparsity threshold on the predicted edge weight (see `assemble_laplacian`) is a
setting of inference, not of training: it is chosen here by the benchmark's own protocol on
validation shapes, never on the test split, and stored in the checkpoint so that `evaluate`,
`deform` and every later user assemble L the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import torch

from pipelines.evaluation.methods import EnergyMethod
from pipelines.evaluation.protocol import EvalConfig, evaluate
from pipelines.evaluation.tables import table_rows
from pipelines.inference.predict import (
    InferenceSettings,
    learned_energy,
    load_model,
)

DEFAULT_THRESHOLDS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7)


def calibrate(shards: Path | Sequence[Path], checkpoint: Path, config: EvalConfig,
              rule: str = "union", thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
              device: str = "cpu", progress: bool = True) -> tuple[InferenceSettings, list[dict]]:
    """The threshold with the lowest mean Weight L1 over `config`'s handle counts on
    `config.split`, among those that fail on no shape, and the table it was chosen from.

    Raises ValueError when `config.split` is the test split or every threshold fails.
    """
    if config.split == "test":
        raise ValueError("calibrate on the validation (or train) split, never on test")
    model, _ = load_model(checkpoint, torch.device(device))
    solver = config.solver

    def method(threshold: float) -> EnergyMethod:
        inference = InferenceSettings(rule, threshold)
        return EnergyMethod(lambda shape: learned_energy(model, shape.points, inference,
                                                         solver.eps), solver)

    methods = {f"{t:g}": method(t) for t in thresholds}
    result = evaluate(shards, methods, config, progress=progress)
    rows = []
    for threshold, row in zip(thresholds, table_rows(result), strict=True):
        counts = config.handle_counts
        failures = sum(row[f"failures_{c}"] for c in counts)
        mean_l1 = sum(row[f"weight_l1_{c}"] for c in counts) / len(counts)
        rows.append({"threshold": threshold, "rule": rule, "weight_l1": mean_l1,
                     "failures": failures, "shapes": row[f"shapes_{counts[0]}"]})
    usable = [r for r in rows if r["failures"] == 0 and not math.isnan(r["weight_l1"])]
    if not usable:
        raise ValueError(f"every threshold failed on some {config.split} shape; see the table")
    best = min(usable, key=lambda r: (r["weight_l1"], r["threshold"]))
    return InferenceSettings(rule, best["threshold"]), rows

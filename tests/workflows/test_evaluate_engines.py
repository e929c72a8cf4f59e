"""`popout evaluate`'s per-shape work on Ray: the same records as in-process."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipelines.evaluation.methods import BASELINES, SolverSettings
from pipelines.evaluation.protocol import EvalConfig, evaluate
from workflows.ray_engine import RayEngine

TIMES = ("seconds", "operator_seconds", "weights_seconds")


def _scores(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMES} for r in records]


def test_ray_evaluates_what_one_process_evaluates(ray_cluster: str,
                                                  supervision_dir: Path) -> None:
    config = EvalConfig(handle_counts=(8,), deformations=1, detail_shapes=1)
    methods = {"nmlap": BASELINES["nmlap"](SolverSettings(workers=1))}
    local = evaluate(supervision_dir, methods, config, progress=False)
    remote = evaluate(supervision_dir, methods, config, progress=False, engine=RayEngine())
    assert local.records and _scores(remote.records) == _scores(local.records)
    assert remote.shapes == local.shapes and remote.failures == local.failures
    (mine,), (theirs,) = local.details, remote.details
    assert mine.weights.keys() == theirs.weights.keys()
    for key, weights in mine.weights.items():
        np.testing.assert_array_equal(weights, theirs.weights[key])

"""The paper's deformation benchmark (Sec. 4.1 and supplementary S.3) on a shard folder's split.

For each evaluated shape: handles by seeded farthest point sampling for every requested count;
reference weights by bounded biharmonic weights on the ground-truth energy
A = L M^-1 L + eps I of the shape's tet mesh; target handle positions from another pose of the
same subject (or random smooth displacements where no other pose exists); then, for every
method, weights on exactly the same points and handles, the deformation they give, and its
distance to the deformation the reference weights give. A method that raises on a shape becomes
a failure record (with its error) for that shape, never a silent gap.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from datagen.geometry import check_pieces
from pipelines.data.index import index_shards, spread_shapes
from pipelines.deform.blend import deform_points, random_smooth_displacements
from pipelines.deform.handles import closest_surface_points, farthest_point_handles, transfer_points
from pipelines.errors import CommandError
from pipelines.evaluation.cache import CachedWeights, WeightCache
from pipelines.evaluation.methods import (
    MAIN,
    SolverSettings,
    WeightMethod,
    ground_truth_method,
)
from pipelines.evaluation.metrics import chamfer_distance, hausdorff_distance, weight_l1
from pipelines.evaluation.shapes import (
    EvalShape,
    RowRef,
    Surface,
    load_shape,
    other_poses,
    read_surface,
)
from schemas.conventions import TOUCH_DISTANCE, keyed_rng
from schemas.engines import Engine, LocalEngine, report_progress

METRICS = ("weight_l1", "chamfer", "hausdorff")
# The method name of the reference weights in failures and pictures.
REFERENCE = "reference"
# Other poses' surfaces, read once per process (cleared by every `evaluate`).
_surfaces = functools.lru_cache(maxsize=64)(read_surface)


class LostShapeError(CommandError):
    """A shape whose work the engine lost (a worker that died past its retries)."""


@dataclass(frozen=True)
class EvalConfig:
    """Protocol settings.

    Attributes
    ----------
    handle_counts
        Handle counts to evaluate (the paper: 16 and 32).
    deformations
        Target deformations per shape (the paper: 4). Other poses of the subject are drawn
        without replacement; a shape with fewer other poses uses each of them once, so it has
        fewer deformations (recorded per row). A shape with none gets this many random smooth
        handle displacements.
    seed
        Fixes the handles, the choice of other poses and the random displacements.
    max_shapes
        Evaluate only this many rows of the split, spread evenly over it in shard order so
        that every subject contributes (all when None).
    split
        Which split of the shards to evaluate.
    families
        Evaluate only rows of these shape families (rows split by family,
        `schemas.conventions.shape_family`); every row when empty.
    displacement
        Largest random smooth handle displacement, as a fraction of the handles' bounding-box
        diagonal.
    detail_shapes
        Shapes whose weights and deformed points are kept for pictures.
    solver
        A's ridge and the BBW tolerance of the reference weights; give the methods the same.
    """

    handle_counts: tuple[int, ...] = (16, 32)
    deformations: int = 4
    seed: int = 0
    max_shapes: int | None = None
    split: str = "test"
    families: tuple[str, ...] = ()
    displacement: float = 0.1
    detail_shapes: int = 2
    solver: SolverSettings = SolverSettings()

    def __post_init__(self) -> None:
        if not self.handle_counts or min(self.handle_counts) < 1:
            raise ValueError("handle counts must be positive integers")
        if len(set(self.handle_counts)) != len(self.handle_counts):
            raise ValueError("handle counts must be distinct")
        if self.deformations < 1:
            raise ValueError("--deformations must be at least 1")
        if self.max_shapes is not None and self.max_shapes < 1:
            raise ValueError("--max-shapes must be at least 1")


@dataclass(frozen=True)
class Deformation:
    """One target deformation: another pose (`other`) or a seeded random displacement."""

    label: str
    other: RowRef | None = None
    seed: int | None = None


@dataclass
class ShapeDetail:
    """Arrays of one shape kept for pictures: per handle count, the handle indices, and per
    method (the reference included, as "reference") the weights and the first deformation."""

    mesh_id: str
    points: np.ndarray
    handles: dict[int, np.ndarray] = field(default_factory=dict)
    targets: dict[int, np.ndarray] = field(default_factory=dict)
    weights: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)
    deformed: dict[tuple[str, int], np.ndarray] = field(default_factory=dict)


@dataclass
class EvalResult:
    """Everything a report needs: one record per (shape, method, handle count, deformation),
    one failure per (shape, method, handle count) that raised, and pictures' arrays."""

    config: EvalConfig
    methods: list[str]
    shapes: list[str]
    given: dict[str, str] = field(default_factory=dict)
    groups: dict[str, str] = field(default_factory=dict)
    records: list[dict] = field(default_factory=list)
    failures: list[dict] = field(default_factory=list)
    details: list[ShapeDetail] = field(default_factory=list)


def plan_deformations(ref: RowRef, refs: list[RowRef], count: int,
                      rng: np.random.Generator) -> list[Deformation]:
    """Up to `count` other poses of the subject (drawn without replacement), or `count` random
    smooth displacements when the shape has no other pose."""
    others = other_poses(ref, refs)
    if not others:
        return [Deformation(f"random-{i}", seed=int(rng.integers(2**31))) for i in range(count)]
    picks = rng.choice(len(others), size=min(count, len(others)), replace=False)
    return [Deformation(f"pose:{others[i].pose or others[i].mesh_id}", other=others[i])
            for i in sorted(picks)]


def correspondence_targets(source: Surface, other: Surface, handles: np.ndarray) -> np.ndarray:
    """Target positions of handle points from another pose, in the source's normalized frame.

    Each handle's closest point on the source surface (face and barycentric coordinates) is
    carried to the same face of the other pose, and the handle moves by that surface point's
    displacement. Handles on the surface land exactly on the other pose's surface; interior
    handles keep their depth instead of being pulled onto the surface.
    """
    if len(source.vertices) != len(other.vertices) or not np.array_equal(source.faces,
                                                                           other.faces):
        raise ValueError("poses of one topology must share vertex count and faces")
    face_ids, bary = closest_surface_points(source.vertices, source.faces, handles)
    before = transfer_points(face_ids, bary, source.vertices, source.faces)
    after = transfer_points(face_ids, bary, other.in_frame_of(source), source.faces)
    return handles + (after - before)


def handle_targets(shape: EvalShape, deformation: Deformation, handles: np.ndarray,
                   displacement: float, surfaces: Callable[[RowRef], Surface]) -> np.ndarray:
    """Target positions [h, 3] of the handle points under one deformation."""
    if deformation.other is None:
        return handles + random_smooth_displacements(handles, deformation.seed, displacement)
    return correspondence_targets(shape.surface, surfaces(deformation.other), handles)


def _failure(ref: RowRef, method: str, count: int, stage: str, exc: Exception,
             seconds: float) -> dict:
    return {"sample_id": ref.sample_id, "mesh_id": ref.mesh_id, "method": method,
            "handles": count, "stage": stage, "error": type(exc).__name__,
            "message": str(exc).splitlines()[0] if str(exc) else "", "seconds": seconds}


def _contact(ref: RowRef) -> str | None:
    """"touching" when the shape's limbs touch (contact gap under 1 cm), else "apart"; None
    for shapes without contact metadata."""
    if ref.contact_gap is None:
        return None
    return "touching" if ref.contact_gap < TOUCH_DISTANCE else "apart"


def _check_weights(weights: np.ndarray, n: int, h: int) -> np.ndarray:
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (n, h) or not np.all(np.isfinite(weights)):
        raise FloatingPointError(f"weights must be finite with shape {(n, h)}, "
                                 f"got {weights.shape}")
    return weights


class _ShapeRun:
    """The per-shape state shared by every method: handles, targets, reference results."""

    def __init__(self, shape: EvalShape, refs: list[RowRef], config: EvalConfig,
                 surfaces: Callable[[RowRef], Surface]) -> None:
        self.shape, self.config = shape, config
        rng = keyed_rng(config.seed, shape.ref.sample_id)  # the same draw whatever else is run
        fps_seed = int(rng.integers(2**31))
        self.plan = plan_deformations(shape.ref, refs, config.deformations, rng)
        self.handles = {c: np.asarray(farthest_point_handles(shape.points, c, fps_seed))
                        for c in config.handle_counts}
        self.targets = {
            c: [handle_targets(shape, d, shape.points[self.handles[c]], config.displacement,
                               surfaces) for d in self.plan]
            for c in config.handle_counts
        }
        self.reference: dict[int, np.ndarray] = {}
        self.reference_deformed: dict[int, list[np.ndarray]] = {}

    def deform(self, count: int, weights: np.ndarray) -> list[np.ndarray]:
        """The shape's points under every planned deformation with these weights."""
        handles = self.shape.points[self.handles[count]]
        return [deform_points(self.shape.points, weights, handles, t)
                for t in self.targets[count]]


def _compute_weights(run: _ShapeRun, name: str, method: WeightMethod,
                     result: EvalResult) -> dict[int, CachedWeights]:
    """The method's weights for every handle count (with their seconds); failures recorded."""
    ref, n = run.shape.ref, len(run.shape.points)
    shape = run.shape.points_only() if method.group == MAIN else run.shape
    start = time.perf_counter()
    try:
        solver = method.prepare(shape)
    except Exception as exc:  # any error of a method on a shape is its failure, reported
        seconds = time.perf_counter() - start
        result.failures += [_failure(ref, name, c, "operator", exc, seconds)
                            for c in run.config.handle_counts]
        return {}
    operator_seconds = time.perf_counter() - start
    computed = {}
    for count in run.config.handle_counts:
        start = time.perf_counter()
        try:
            weights = _check_weights(solver(run.handles[count]), n, count)
        except Exception as exc:  # as above: counted and reported, never dropped
            result.failures.append(_failure(ref, name, count, "weights", exc,
                                            time.perf_counter() - start))
            continue
        computed[count] = CachedWeights(weights, operator_seconds, time.perf_counter() - start)
    return computed


def _method_weights(run: _ShapeRun, name: str, method: WeightMethod, result: EvalResult,
                    cache: WeightCache | None) -> dict[int, CachedWeights]:
    """Weights from the cache when every handle count is there (as weights or as a failure),
    else computed (and cached, failures too)."""
    if cache is None or not method.cacheable:
        return _compute_weights(run, name, method, result)
    settings = (*method.cache_settings, run.config.solver.result_key)
    keys = {c: cache.key(name, settings, run.shape.points, run.handles[c])
            for c in run.config.handle_counts}
    stored = {c: cache.load(name, key) for c, key in keys.items()}
    failed = {c: cache.load_failure(name, key) for c, key in keys.items() if stored[c] is None}
    if all(stored[c] is not None or failed[c] is not None for c in keys):
        result.failures += [record for record in failed.values() if record is not None]
        return {c: entry for c, entry in stored.items() if entry is not None}
    first_new = len(result.failures)
    computed = _compute_weights(run, name, method, result)
    for count, entry in computed.items():
        cache.store(name, keys[count], entry)
    for record in result.failures[first_new:]:
        cache.store_failure(name, keys[record["handles"]], record)
    return computed


def _run_method(run: _ShapeRun, name: str, method: WeightMethod, result: EvalResult,
                detail: ShapeDetail | None, cache: WeightCache | None) -> None:
    """Weights, deformations and metrics of one method on one shape, or failure records."""
    ref = run.shape.ref
    for count, entry in _method_weights(run, name, method, result, cache).items():
        deformed = run.deform(count, entry.weights)
        l1 = weight_l1(run.reference[count], entry.weights)
        for d, (mine, theirs) in enumerate(zip(deformed, run.reference_deformed[count],
                                               strict=True)):
            result.records.append({
                "sample_id": ref.sample_id, "mesh_id": ref.mesh_id, "method": name,
                "pose_family": ref.pose_family, "contact": _contact(ref),
                "shape_family": ref.family, "handles": count, "deformation": d,
                "target": run.plan[d].label,
                "weight_l1": l1, "chamfer": chamfer_distance(theirs, mine),
                "hausdorff": hausdorff_distance(theirs, mine),
                "seconds": entry.operator_seconds + entry.weights_seconds,
                "operator_seconds": entry.operator_seconds,
                "weights_seconds": entry.weights_seconds,
            })
        if detail is not None:
            detail.weights[name, count] = entry.weights
            detail.deformed[name, count] = deformed[0]


def _reference(run: _ShapeRun, result: EvalResult, detail: ShapeDetail | None) -> bool:
    """Reference weights and deformations from the ground-truth A; False if they fail, or if
    the ground-truth tet mesh is a cut body (`check_pieces`)."""
    start = time.perf_counter()
    try:
        surface = run.shape.surface
        check_pieces(run.shape.L, len(surface.vertices), surface.faces)
        solver = ground_truth_method(run.config.solver).prepare(run.shape)
        for count in run.config.handle_counts:
            weights = _check_weights(solver(run.handles[count]), len(run.shape.points), count)
            run.reference[count] = weights
            run.reference_deformed[count] = run.deform(count, weights)
    except Exception as exc:  # a shape without reference weights cannot be scored: report it
        seconds = time.perf_counter() - start
        result.failures += [_failure(run.shape.ref, REFERENCE, c, "reference", exc, seconds)
                            for c in run.config.handle_counts]
        return False
    if detail is not None:
        for count in run.config.handle_counts:
            detail.handles[count] = run.handles[count]
            detail.targets[count] = run.targets[count][0]
            detail.weights[REFERENCE, count] = run.reference[count]
            detail.deformed[REFERENCE, count] = run.reference_deformed[count][0]
    return True


def _evaluate_shape(task: tuple[int, RowRef], refs: list[RowRef],
                    methods: dict[str, WeightMethod], config: EvalConfig,
                    cache: WeightCache | None) -> EvalResult:
    """One shape's records, failures and (for the first shapes) pictures' arrays: the task an
    engine runs, in-process or in a worker."""
    index, ref = task
    part = EvalResult(config, list(methods), [ref.mesh_id])
    run = _ShapeRun(load_shape(ref), refs, config, _surfaces)
    detail = ShapeDetail(ref.mesh_id, run.shape.points) if index < config.detail_shapes else None
    reported = _reference(run, part, detail)
    report_progress(1)
    if reported:
        for name, method in methods.items():
            _run_method(run, name, method, part, detail, cache)
            report_progress(1)
        if detail is not None:
            part.details.append(detail)
    else:
        report_progress(len(methods))
    return part


def evaluate(directory: Path | Sequence[Path], methods: dict[str, WeightMethod],
             config: EvalConfig, progress: bool = True, cache: WeightCache | None = None,
             engine: Engine | None = None) -> EvalResult:
    """Run the benchmark on `config.split` of one or more `DATA/supervision` folders.

    Parameters
    ----------
    directory
        The shard folder, or several (their rows together).
    methods
        Name -> method; every method sees the same points and handles.
    config
        Protocol settings.
    progress
        Show a progress bar over (shape, method) steps.
    cache
        Where cacheable methods (the baselines) keep their weights, to skip recomputing them
        on a rerun; None computes everything.
    engine
        Maps the shapes (each independent of the others) onto workers; default in-process.
    """
    refs = list(index_shards(directory, config.split).refs)
    where = directory if isinstance(directory, str | Path) else " + ".join(map(str, directory))
    if not refs:
        raise ValueError(f"{where} holds no {config.split!r} rows to evaluate")
    if config.families:
        present = sorted({r.family for r in refs} - {None})
        refs = [r for r in refs if r.family in config.families]
        if not refs:
            raise ValueError(f"{where} holds no {config.split!r} rows of the families "
                             f"{', '.join(config.families)} (its families: "
                             f"{', '.join(present) or 'none; supervise with --split-by family'})")
    chosen = spread_shapes(refs, config.max_shapes)
    too_small = [r.mesh_id for r in chosen if r.n_points <= max(config.handle_counts)]
    if too_small:
        raise ValueError(f"shapes with no more points than handles: {too_small[:5]}")
    result = EvalResult(config, list(methods), [r.mesh_id for r in chosen],
                        {name: m.given for name, m in methods.items()},
                        {name: m.group for name, m in methods.items()})
    _surfaces.cache_clear()
    engine = engine or LocalEngine()
    work = functools.partial(_evaluate_shape, refs=refs, methods=methods, config=config,
                             cache=cache)
    shapes: dict[int, EvalResult] = {}
    bar = tqdm(total=len(chosen) * (len(methods) + 1), disable=not progress, unit="step")
    for outcome in engine.map(work, list(enumerate(chosen)), bar.update):
        if outcome.error is not None:
            raise LostShapeError(f"shape {chosen[outcome.index].mesh_id} was lost: "
                               f"{outcome.error}; rerun (with --cache, finished baselines "
                               "are kept)")
        if not engine.live_progress:
            bar.update(len(methods) + 1)
        shapes[outcome.index] = outcome.value
        for failure in outcome.value.failures:
            tqdm.write(f"FAILED {failure['mesh_id']} {failure['method']} "
                       f"h={failure['handles']}: {failure['error']}: {failure['message']}",
                       file=sys.stderr)
    for index in sorted(shapes):
        result.records += shapes[index].records
        result.failures += shapes[index].failures
        result.details += shapes[index].details
    bar.close()
    return result


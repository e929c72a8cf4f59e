"""One editing session per uploaded image: its reconstruction and operators, prepared in the
background, and the weights of each handle set it was asked for, cached.

Sessions share nothing but the pipeline (the loaded models): each holds its own picture,
reconstruction, solvers and rig cache under an unguessable id, so two images edited at once
never see each other's handles.
"""

from __future__ import annotations

import queue
import secrets
import shutil
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipelines.deform.bbw import BBWConvergenceError
from pipelines.deform.handle_files import HandleFileError
from pipelines.evaluation.baselines import BaselineFailure
from pipelines.evaluation.methods import WeightSolver
from pipelines.image.deformation import PosedHandles, Scene, pose, prepare_pose, prepare_scene
from pipelines.image.edit.errors import RequestError
from pipelines.image.edit.poses import PoseRequest
from pipelines.image.image_io import Picture
from pipelines.image.pixel_handles import PixelHandles
from pipelines.image.weights import LEARNED, MARCHING_CUBES
from pipelines.reconstruction.reconstruct import Reconstruction

RECONSTRUCTING, READY, FAILED = "reconstructing", "ready", "failed"
PREPARING = "preparing"
# Handle sets whose weights a session keeps (least recently used go first).
RIG_CACHE = 16
# Sessions kept at once; a new upload drops the oldest beyond this.
MAX_SESSIONS = 8
# Share of the progress bar at the start of each preparation stage.
STAGE_PROGRESS = {"reconstruct": 0.0, "laplacian": 0.8, "rest pose": 0.95}


@dataclass(frozen=True)
class Pipeline:
    """What turns a picture into what its poses need: the reconstruction and, per weight
    source, the operator's solver. `popout edit` builds it from the models; tests may pass a
    known reconstruction."""

    reconstruct: Callable[[Picture], Reconstruction]
    solvers: dict[str, Callable[[Reconstruction], WeightSolver]]


@dataclass
class Session:
    """One image being edited; its state changes only under `lock`, its rig cache under
    `rig_lock` (held while a handle set is solved, so concurrent drags solve it once)."""

    id: str
    picture: Picture
    folder: Path
    status: str = RECONSTRUCTING
    stage: str = "queued"
    progress: float = 0.0
    error: str | None = None
    rest: Scene | None = None
    solvers: dict[str, WeightSolver] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    rigs: OrderedDict[tuple, PosedHandles] = field(default_factory=OrderedDict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    rig_lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the image."""
        return self.picture.mask.shape[1], self.picture.mask.shape[0]

    def describe(self) -> dict:
        """The status the API reports: status, progress in [0, 1], error, the stage running
        and each weight source's state."""
        with self.lock:
            return {"status": self.status, "progress": round(self.progress, 3),
                    "error": self.error, "stage": self.stage, "weights": dict(self.sources)}

    def rig(self, request: PoseRequest) -> PosedHandles:
        """The weights of the request's handle set on the scene (solved once, cached)."""
        rest, solve = self.ready(request.source)
        for number, pixel in enumerate(request.pixels, start=1):
            if not _on(rest.picture.mask, pixel):
                raise RequestError(422, f"handle {number} at pixel ({pixel[0]:g}, {pixel[1]:g}) "
                                   "is off the object")
        key = (request.source, request.pixels.tobytes())
        with self.rig_lock:
            if key in self.rigs:
                self.rigs.move_to_end(key)
                return self.rigs[key]
            handles = PixelHandles(Path("handles"), request.pixels,
                                   np.arange(1, len(request.pixels) + 1))
            try:
                rig = prepare_pose(rest, handles, solve)
            except (HandleFileError, BBWConvergenceError, BaselineFailure) as exc:
                raise RequestError(422, str(exc)) from exc
            self.rigs[key] = rig
            while len(self.rigs) > RIG_CACHE:
                self.rigs.popitem(last=False)
            return rig

    def pose(self, request: PoseRequest) -> np.ndarray:
        """The image with the request's handles at their targets, as deform-image's --out."""
        return pose(self.rig(request), request.targets)

    def motion(self, request: PoseRequest) -> list[np.ndarray]:
        """The frames from rest to the request's targets, as deform-image's --gif."""
        rig = self.rig(request)
        return [pose(rig, request.targets, float(fraction))
                for fraction in np.linspace(0.0, 1.0, request.frames)]

    def prepare(self, pipeline: Pipeline) -> None:
        """Reconstruct, build the learned solver and the rest pose (then the session is
        ready), then the marching-cubes solver; a failure is kept as a one-line error."""
        try:
            self._stage("reconstruct")
            recon = pipeline.reconstruct(self.picture)
            self._stage("laplacian")
            learned = pipeline.solvers[LEARNED](recon)
            self._stage("rest pose")
            rest = prepare_scene(self.picture, recon)
        except Exception as exc:  # anything the pipeline raises fails this session only
            with self.lock:
                self.status, self.error, self.stage = FAILED, _one_line(exc), "failed"
            return
        with self.lock:
            self.rest, self.solvers[LEARNED] = rest, learned
            self.sources = {LEARNED: READY, MARCHING_CUBES: PREPARING}
            self.status, self.stage, self.progress = READY, "ready", 1.0
        try:
            marching = pipeline.solvers[MARCHING_CUBES](recon)
        except Exception as exc:  # the learned weights stay usable
            with self.lock:
                self.sources[MARCHING_CUBES] = f"{FAILED}: {_one_line(exc)}"
            return
        with self.lock:
            self.solvers[MARCHING_CUBES] = marching
            self.sources[MARCHING_CUBES] = READY

    def _stage(self, name: str) -> None:
        with self.lock:
            self.stage, self.progress = name, STAGE_PROGRESS[name]

    def ready(self, source: str = LEARNED) -> tuple[Scene, WeightSolver]:
        """The rest pose and the source's solver, or a 409 saying what is not ready yet."""
        with self.lock:
            if self.status == FAILED:
                raise RequestError(409, f"the reconstruction failed: {self.error}")
            if self.rest is None:
                raise RequestError(409, f"the image is still {self.status} ({self.stage}); "
                                   "poll GET /api/images/{id} until it is ready")
            if source not in self.solvers:
                raise RequestError(409, f"the {source} weights are "
                                   f"{self.sources.get(source, PREPARING)}; use learned "
                                   "weights or try again later")
            return self.rest, self.solvers[source]


class SessionStore:
    """The sessions of one server, their files under `folder`, and the one background worker
    that prepares them in upload order (the machine has few cores). The worker is a daemon
    thread: stopping the server does not wait for a reconstruction in progress."""

    def __init__(self, pipeline: Pipeline, folder: Path, max_sessions: int = MAX_SESSIONS
                 ) -> None:
        self.pipeline, self.folder, self.max_sessions = pipeline, folder, max_sessions
        self._sessions: OrderedDict[str, Session] = OrderedDict()
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue[Session | None] = queue.SimpleQueue()
        self._closed, self._busy = threading.Event(), threading.Event()
        threading.Thread(target=self._work, name="popout-prepare", daemon=True).start()

    def create(self, store: Callable[[Path], Picture]) -> Session:
        """A new session whose picture `store` writes into the session's own folder; its
        preparation is queued."""
        token = secrets.token_urlsafe(12)
        folder = self.folder / token
        try:
            picture = store(folder)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        session = Session(token, picture, folder)
        with self._lock:
            self._sessions[token] = session
            while len(self._sessions) > self.max_sessions:
                _, old = self._sessions.popitem(last=False)
                shutil.rmtree(old.folder, ignore_errors=True)
        self._queue.put(session)
        return session

    def get(self, token: str) -> Session:
        """The session of an id, or a 404."""
        with self._lock:
            session = self._sessions.get(token)
        if session is None:
            raise RequestError(404, f"no image with id {token!r} (the server keeps "
                               f"{self.max_sessions} at most and forgets them at exit)")
        return session

    def close(self) -> None:
        """Stop preparing: sessions still queued are not prepared."""
        self._closed.set()
        self._queue.put(None)

    @property
    def busy(self) -> bool:
        """Whether a session is being prepared right now."""
        return self._busy.is_set()

    def _work(self) -> None:
        while (session := self._queue.get()) is not None and not self._closed.is_set():
            self._busy.set()
            session.prepare(self.pipeline)
            self._busy.clear()


def _on(mask: np.ndarray, pixel: np.ndarray) -> bool:
    """Whether (u, v) falls on a True pixel of `mask` (the pixel whose centre is nearest)."""
    row, column = int(np.floor(pixel[1] + 0.5)), int(np.floor(pixel[0] + 0.5))
    return 0 <= row < mask.shape[0] and 0 <= column < mask.shape[1] and bool(mask[row, column])


def _one_line(exc: BaseException) -> str:
    """An exception as one line: its message, or its type when it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__

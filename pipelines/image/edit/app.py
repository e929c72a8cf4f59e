"""The ASGI app of `popout edit`: the page (static files held in memory, so no path a client
sends reaches the file system) and the HTTP API it uses (README, "Interactive editing").

Every request the server will not serve is answered with a 4xx and {"error": "<one line>"}:
a `RequestError` raised anywhere below, a route or method that does not exist, or a body over
the upload limit. Poses and solves run in worker threads, so a drag never blocks a status poll.
"""

from __future__ import annotations

import io
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np
from PIL import Image
from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Route

from datagen.geometry.cameras import to_camera
from pipelines.image.deformation import Scene
from pipelines.image.edit.automask import grabcut_mask
from pipelines.image.edit.errors import RequestError
from pipelines.image.edit.poses import PoseRequest, pose_request
from pipelines.image.edit.sessions import Session, SessionStore
from pipelines.image.edit.uploads import decode_rgb, image_size, store_picture
from pipelines.image.image_io import gif_bytes

MEGABYTE = 1 << 20
DEFAULT_MAX_UPLOAD_MB = 20
# Content types of the static files, by suffix.
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8", ".txt": "text/plain; charset=utf-8",
         ".md": "text/plain; charset=utf-8"}
# zlib level of the PNGs a drag receives: level 1 is several times faster than the default
# and the pixels are the same.
FAST_PNG = 1


def static_files() -> dict[str, tuple[bytes, str]]:
    """Every file under the package's static/ folder, read once: URL name -> (bytes, type)."""
    root = resources.files("pipelines.image.edit") / "static"
    files: dict[str, tuple[bytes, str]] = {}

    def walk(folder: Traversable, prefix: str) -> None:
        for entry in folder.iterdir():
            if entry.is_dir():
                walk(entry, f"{prefix}{entry.name}/")
            elif Path(entry.name).suffix in TYPES:
                files[prefix + entry.name] = (entry.read_bytes(), TYPES[Path(entry.name).suffix])

    walk(root, "")
    return files


def png_bytes(image: np.ndarray, level: int = 6) -> bytes:
    """An RGB, RGBA or grey uint8 array as PNG bytes."""
    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG", compress_level=level)
    return out.getvalue()


async def read_body(request: Request, limit: int) -> bytes:
    """The request body, or a 413 as soon as it passes `limit` bytes (declared or sent)."""
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise RequestError(413, f"the request is {int(declared) / MEGABYTE:.1f} MB; the "
                           f"limit is {limit / MEGABYTE:g} MB (--max-upload-mb)")
    chunks, total = [], 0
    async for chunk in request.stream():
        total += len(chunk)
        if total > limit:
            raise RequestError(413, f"the request is over the {limit / MEGABYTE:g} MB limit "
                               "(--max-upload-mb)")
        chunks.append(chunk)
    return b"".join(chunks)


async def read_form(request: Request, limit: int, names: tuple[str, ...]) -> dict[str, bytes]:
    """The files of a multipart body by field name (only `names`; the first is required)."""
    if not request.headers.get("content-type", "").startswith("multipart/form-data"):
        raise RequestError(400, "send the image as multipart/form-data (field 'image')")
    body = await read_body(request, limit)

    async def replay() -> dict:
        return {"type": "http.request", "body": body, "more_body": False}

    try:
        form = await Request(request.scope, replay).form(max_files=len(names), max_fields=8)
    except HTTPException as exc:
        raise RequestError(400, f"malformed multipart body: {exc.detail}") from exc
    files: dict[str, bytes] = {}
    for name in names:
        part = form.get(name)
        if part is not None and not isinstance(part, UploadFile):
            raise RequestError(400, f"field {name!r} must be a file")
        if part is not None:
            files[name] = await part.read()
    await form.close()
    if names[0] not in files:
        raise RequestError(400, f"the multipart body has no file field {names[0]!r}")
    return files


class Endpoints:
    """The routes' handlers over one session store; `startup` holds the image (and mask) given
    on the command line, which the page opens first; `flags` are the deform-image flags that
    match the server's settings, which the page shows with its exports."""

    def __init__(self, store: SessionStore, max_upload_bytes: int,
                 startup: dict[str, bytes], flags: list[str]) -> None:
        self.store, self.limit = store, max_upload_bytes
        self.startup, self.flags = startup, flags
        self.files = static_files()

    async def page(self, request: Request) -> Response:
        content, media_type = self.files["index.html"]
        return Response(content, media_type=media_type)

    async def static(self, request: Request) -> Response:
        name = request.path_params["name"]
        if name not in self.files:
            raise RequestError(404, f"no static file {name!r}")
        content, media_type = self.files[name]
        return Response(content, media_type=media_type)

    async def startup_files(self, request: Request) -> Response:
        return JSONResponse({"image": "image" in self.startup, "mask": "mask" in self.startup,
                             "flags": self.flags})

    async def startup_file(self, request: Request) -> Response:
        name = request.path_params["name"]
        if name not in self.startup:
            raise RequestError(404, f"no {name} was given on the command line")
        return Response(self.startup[name], media_type="application/octet-stream")

    async def masks(self, request: Request) -> Response:
        image = (await read_form(request, self.limit, ("image",)))["image"]
        rgb = await run_in_threadpool(decode_rgb, image)
        try:
            mask = await run_in_threadpool(grabcut_mask, rgb)
        except ValueError as exc:
            raise RequestError(422, str(exc)) from exc
        return Response(png_bytes(np.where(mask, 255, 0).astype(np.uint8)),
                        media_type="image/png")

    async def create(self, request: Request) -> Response:
        parts = await read_form(request, self.limit, ("image", "mask"))
        width, height = image_size(parts["image"], "image")
        session = await run_in_threadpool(self.store.create, lambda folder: store_picture(
            folder, parts["image"], parts.get("mask")))
        return JSONResponse({"id": session.id, "width": width, "height": height},
                            status_code=201)

    async def status(self, request: Request) -> Response:
        return JSONResponse(self.store.get(request.path_params["id"]).describe())

    async def deform(self, request: Request) -> Response:
        session, pose = await self._pose(request)
        frame = await run_in_threadpool(session.pose, pose)
        return Response(await run_in_threadpool(png_bytes, frame, FAST_PNG),
                        media_type="image/png")

    async def motion(self, request: Request) -> Response:
        session, pose = await self._pose(request, motion=True)
        frames = await run_in_threadpool(session.motion, pose)
        return Response(await run_in_threadpool(gif_bytes, frames), media_type="image/gif")

    async def weights(self, request: Request) -> Response:
        session, pose = await self._pose(request, targets=False)
        rig = await run_in_threadpool(session.rig, pose)
        return JSONResponse({"indices": rig.indices.tolist(),
                             "weights": np.round(rig.weights, 4).tolist()})

    async def points(self, request: Request) -> Response:
        rest, _ = self.store.get(request.path_params["id"]).ready()
        return JSONResponse(await run_in_threadpool(_points_json, rest))

    async def _pose(self, request: Request, **options: bool) -> tuple[Session, PoseRequest]:
        session = self.store.get(request.path_params["id"])
        body = await read_body(request, self.limit)
        return session, pose_request(body, session.size, **options)


async def _request_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestError)
    return JSONResponse({"error": exc.message}, status_code=exc.status)


async def _http_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, HTTPException)
    return JSONResponse({"error": " ".join(str(exc.detail).split())},
                        status_code=exc.status_code)


async def _server_error(request: Request, exc: Exception) -> Response:
    """Still one JSON line, never a traceback (a bug, not a bad request)."""
    return JSONResponse({"error": f"internal error: {type(exc).__name__}: "
                         + " ".join(str(exc).split())}, status_code=500)


def build_app(store: SessionStore, max_upload_bytes: int = DEFAULT_MAX_UPLOAD_MB * MEGABYTE,
              startup: dict[str, bytes] | None = None,
              flags: list[str] | None = None) -> Starlette:
    """The app over a session store (see `Endpoints`); closing it closes the store."""
    api = Endpoints(store, max_upload_bytes, startup or {}, flags or [])

    @asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        yield
        store.close()

    post = ["POST"]
    routes = [
        Route("/", api.page),
        Route("/static/{name:path}", api.static),
        Route("/api/startup", api.startup_files),
        Route("/api/startup/{name}", api.startup_file),
        Route("/api/masks", api.masks, methods=post),
        Route("/api/images", api.create, methods=post),
        Route("/api/images/{id}", api.status),
        Route("/api/images/{id}/deform", api.deform, methods=post),
        Route("/api/images/{id}/motion", api.motion, methods=post),
        Route("/api/images/{id}/weights", api.weights, methods=post),
        Route("/api/images/{id}/points", api.points),
    ]
    return Starlette(routes=routes, lifespan=lifespan, exception_handlers={
        RequestError: _request_error, HTTPException: _http_error, Exception: _server_error})


def _points_json(rest: Scene) -> dict:
    """The reconstruction's points (camera frame: x right, y down, z away) and colours, for
    the page's 3D view."""
    local = to_camera(rest.recon.points, rest.recon.camera)
    return {"points": np.round(local, 4).tolist(),
            "colors": np.round(rest.recon.colors, 3).tolist()}

"""`popout edit`: load the models, serve the page and its API on a local port, print the URL
(registered in `pipelines.cli`)."""

from __future__ import annotations

import argparse
import ipaddress
import os
import signal
import socket
import sys
import tempfile
from functools import partial
from pathlib import Path

from pipelines.command_flags import (
    add_model_options,
    add_pin_option,
    add_reconstruction_options,
    add_run_options,
    add_tet_cache_option,
    pin_count,
    solver_settings,
)
from pipelines.image.edit.app import DEFAULT_MAX_UPLOAD_MB, MEGABYTE, build_app
from pipelines.image.edit.sessions import Pipeline, SessionStore
from pipelines.image.image_io import Picture
from pipelines.image.weights import LEARNED, MARCHING_CUBES, learned_solver, marching_cubes_solver
from pipelines.inference.predict import inference_settings, load_model
from pipelines.reconstruction.reconstruct import Reconstruction, load_reconstructor, reconstruct
from pipelines.shipped_models import require_model


def model_pipeline(args: argparse.Namespace, tet_cache: Path) -> Pipeline:
    """The pipeline of `popout deform-image` with the same flags: the reconstructor and the
    learned and marching-cubes solvers, fTetWild's meshes kept in `tet_cache`."""
    recon_model = load_reconstructor(require_model(args.recon, "reconstructor"))
    checkpoint = require_model(args.checkpoint, "Laplacian network")
    model, _ = load_model(checkpoint, args.device)
    settings = solver_settings(args)

    def rebuild(picture: Picture) -> Reconstruction:
        return reconstruct(picture.image, picture.reconstructor_mask, recon_model,
                           resolution=args.resolution, tet_quality=args.tet_quality,
                           tet_cache=tet_cache)

    return Pipeline(rebuild, {
        LEARNED: partial(learned_solver, model=model, inference=inference_settings(checkpoint),
                         settings=settings, pin=pin_count(args)),
        MARCHING_CUBES: partial(marching_cubes_solver, settings=settings, cache_dir=tet_cache,
                                pin=pin_count(args)),
    })


def listening_socket(host: str, port: int) -> socket.socket:
    """A listening socket on (host, port), port 0 picking a free one; a one-line error when
    the address cannot be had."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM)[0]
        sock = socket.socket(family, kind, proto)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        # Listening now, so that a client who reads the printed URL first is queued, not refused.
        sock.listen(socket.SOMAXCONN)
    except OSError as exc:
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    return sock


def is_loopback(host: str) -> bool:
    """Whether every address `host` names is on this machine only (127.x, ::1)."""
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return all(ipaddress.ip_address(info[4][0].split("%")[0]).is_loopback for info in infos)


def _startup(args: argparse.Namespace) -> dict[str, bytes]:
    """The bytes of the image (and mask) named on the command line, for the page to open."""
    files = {}
    for name, path in (("image", args.image), ("mask", args.mask)):
        if path is not None:
            if not path.is_file():
                raise FileNotFoundError(f"{name} {path} does not exist")
            files[name] = path.read_bytes()
    if "mask" in files and "image" not in files:
        raise ValueError("--mask needs an IMAGE")
    return files


def reproduce_flags(args: argparse.Namespace, parser: argparse.ArgumentParser) -> list[str]:
    """The deform-image flags of every shared setting that is not at its default."""
    flags = []
    for name in ("recon", "checkpoint", "resolution", "tet_quality", "tet_cache", "eps",
                 "bbw_tol", "pin"):
        value = getattr(args, name)
        if value != parser.get_default(name):
            flags += [f"--{name.replace('_', '-')}", str(value)]
    return flags


def _edit(args: argparse.Namespace) -> int:
    import uvicorn  # the web server is needed only here

    if args.max_upload_mb <= 0:
        raise ValueError("--max-upload-mb must be positive")
    startup = _startup(args)
    sock = listening_socket(args.host, args.port)
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    if not is_loopback(args.host):
        print(f"warning: listening on {args.host}, not only this machine: the page has no "
              "login, so anyone who can reach this address can use it", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="popout-edit-") as folder:
        pipeline = model_pipeline(args, args.tet_cache or Path(folder) / "tets")
        store = SessionStore(pipeline, Path(folder) / "uploads")
        app = build_app(store, int(args.max_upload_mb * MEGABYTE), startup,
                        reproduce_flags(args, args.parser))
        print(f"popout edit: open http://{shown}:{port}/ (uploads in {folder}, removed at "
              "exit; Ctrl-C stops)", flush=True)
        server = uvicorn.Server(uvicorn.Config(app, log_level="warning", access_log=False))
        # uvicorn stops gracefully on SIGINT and SIGTERM, then raises the signal again for the
        # handler it found: that one ignores it, so this function goes on to clean up.
        for stop in (signal.SIGINT, signal.SIGTERM):
            signal.signal(stop, signal.SIG_IGN)
        server.run(sockets=[sock])
    if store.busy:
        # A reconstruction is still running in the store's daemon thread, in native code that
        # interpreter shutdown would abort: the folder is gone, so leave without waiting.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return 0



def add_edit(commands: argparse._SubParsersAction) -> None:
    """Register `edit`."""
    parser = commands.add_parser(
        "edit", help="a local web page to deform an image interactively",
        description="Serve a page on this machine where you open an image, click handles on "
        "the object and drag them (shift-drag or the wheel: depth) while the deformed image "
        "follows; the reconstruction and weights are those of `popout deform-image` with the "
        "same flags, and the page exports the PNG, the GIF and the handles and targets files "
        "that reproduce it with deform-image. The HTTP API is in the README.")
    parser.add_argument("image", type=Path, nargs="?", default=None,
                        help="image to open first (PNG; RGBA, RGB with --mask, or RGB: the "
                        "page then proposes a mask)")
    parser.add_argument("--mask", type=Path, default=None,
                        help="the object's mask of IMAGE (white on black)")
    parser.add_argument("--port", type=int, default=8000,
                        help="port to listen on (default 8000; 0: any free port)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default 127.0.0.1, this machine only; "
                        "the page has no login, so another address warns)")
    parser.add_argument("--max-upload-mb", type=float, default=DEFAULT_MAX_UPLOAD_MB,
                        help=f"largest request body in MB (default {DEFAULT_MAX_UPLOAD_MB})")
    add_model_options(parser)
    add_reconstruction_options(parser)
    add_tet_cache_option(parser)
    add_pin_option(parser)
    add_run_options(parser, quiet=False)
    parser.set_defaults(func=_edit, parser=parser)

"""Where a run's files live: a local folder, or a URI that `pyarrow.fs` understands.

`--out` and `--meshes` take either. On the local filesystem a file is written under a
temporary name and renamed (atomic); on object storage (s3://, gs://, hdfs://...) an object
appears whole when its upload completes, so it is written in place and counts only once the
manifest records it: either way a reader never sees half a file, and a retried unit rewrites
the same names.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

import schemas


def is_uri(location: str | Path) -> bool:
    """Whether a command-line location is a URI rather than a local path."""
    return "://" in str(location)


def location(text: str) -> str | Path:
    """argparse type of --out and --meshes: a URI stays text, anything else is a Path."""
    return text if is_uri(text) else Path(text)


def absolute(where: str | Path) -> str:
    """A location as the manifest records it: a URI as given, a path made absolute."""
    return str(where) if is_uri(where) else str(Path(where).resolve())


def local_folder(out: str | Path, *parts: str) -> Path:
    """A folder for local-only intermediates (the tet cache) of output `out`: below it when it
    is local, else below ./.cache (each node keeps its own)."""
    base = Path(".cache") if is_uri(out) else Path(out)
    return base.resolve().joinpath(*parts)


class Storage:
    """A folder on a `pyarrow.fs` filesystem; paths below it are given as parts."""

    def __init__(self, where: str | Path, filesystem: pafs.FileSystem | None = None) -> None:
        if filesystem is not None:
            self.fs, root = filesystem, str(where)
        elif is_uri(where):
            try:
                self.fs, root = pafs.FileSystem.from_uri(str(where))
            except (pa.ArrowInvalid, OSError) as exc:
                raise ValueError(f"cannot open {where}: {exc}") from exc
        else:
            self.fs, root = pafs.LocalFileSystem(), str(Path(where).resolve())
        self.root = root.rstrip("/") or "/"
        self.where = str(where)

    def __str__(self) -> str:
        return self.where

    @property
    def local(self) -> Path | None:
        """The folder as a local Path, or None on any other filesystem."""
        return Path(self.root) if isinstance(self.fs, pafs.LocalFileSystem) else None

    def path(self, *parts: str) -> str:
        """A path below the folder, as the filesystem spells it."""
        return "/".join([self.root.rstrip("/"), *parts])

    def child(self, *parts: str) -> Storage:
        """The folder below this one."""
        return Storage(self.path(*parts), self.fs)

    def exists(self, *parts: str) -> bool:
        return self.fs.get_file_info(self.path(*parts)).type != pafs.FileType.NotFound

    def is_dir(self) -> bool:
        return self.fs.get_file_info(self.root).type == pafs.FileType.Directory

    def names(self, *parts: str) -> list[str]:
        """Names directly inside a folder below this one ([] when it does not exist)."""
        selector = pafs.FileSelector(self.path(*parts), allow_not_found=True)
        return sorted(info.base_name for info in self.fs.get_file_info(selector))

    def files(self) -> list[str]:
        """Every file below the folder, relative to it, sorted."""
        selector = pafs.FileSelector(self.root, recursive=True, allow_not_found=True)
        start = len(self.root.rstrip("/")) + 1
        return sorted(info.path[start:] for info in self.fs.get_file_info(selector)
                      if info.type == pafs.FileType.File)

    def size(self, *parts: str) -> int:
        return self.fs.get_file_info(self.path(*parts)).size

    def makedirs(self, *parts: str) -> None:
        self.fs.create_dir(self.path(*parts), recursive=True)

    def delete(self, *parts: str) -> None:
        self.fs.delete_file(self.path(*parts))

    def read_bytes(self, *parts: str) -> bytes:
        with self.fs.open_input_stream(self.path(*parts)) as stream:
            return stream.read()

    def open(self, *parts: str) -> Any:
        """A readable file for pyarrow readers (random access)."""
        return self.fs.open_input_file(self.path(*parts))

    def write_bytes(self, data: bytes, *parts: str) -> None:
        """Write a whole file: renamed into place locally, uploaded whole elsewhere."""
        if self.local is not None:
            schemas.atomic_write_bytes(self.path(*parts), data)
            return
        target = self.path(*parts)
        self.fs.create_dir(target.rsplit("/", 1)[0], recursive=True)
        with self.fs.open_output_stream(target) as stream:
            stream.write(data)

    def write_table(self, table: pa.Table, *parts: str, **options: Any) -> None:
        """Write a Parquet file as `write_bytes` writes bytes (`options` go to pyarrow)."""
        if self.local is not None:
            Path(self.path(*parts)).parent.mkdir(parents=True, exist_ok=True)
            with schemas.atomic_path(self.path(*parts)) as partial:
                pq.write_table(table, partial, **options)
            return
        buffer = io.BytesIO()
        pq.write_table(table, buffer, **options)
        self.write_bytes(buffer.getvalue(), *parts)

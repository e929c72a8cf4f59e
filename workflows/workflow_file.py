"""Workflow files: one TOML file that names a whole dataset, checked before anything runs.

A workflow has a top-level `seed` (every stage's seed), an optional engine (`engine`,
`workers`, `address`, and a `[ray]` table of the Ray engine's settings), exactly one mesh source
(`meshes = "DIR"` relative to the file or a URI, or a `[characters]` or `[creatures]` table), the
`[splits]` every stage shares, and a table per stage to run (`[supervise]`, `[render]`). A stage
table's keys are that stage command's flags with underscores (`shard_size`, `views`,
`quality`...), checked against the option dataclasses the command's flags are made from
(`datagen.cli.STAGES`), so a flag and its key never disagree. Every problem is one line naming
the file and the key or path.
"""

from __future__ import annotations

import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from datagen.cli import STAGES as COMMANDS
from schemas.conventions import SPLITS
from schemas.engines import ENGINES
from schemas.options import OptionFlag
from schemas.storage import Storage, is_uri

SOURCES = ("characters", "creatures")
STAGES = ("supervise", "render")
# Flags a workflow sets itself: per stage from `seed`, `[splits]`, the engine and the layout.
RESERVED = {"out", "meshes", "seed", "split_by", "split_fractions", "only_splits",
            "retry_failed", "quiet"}
RAY_KEYS = {"num_cpus": int, "cpus_per_unit": float, "max_retries": int,
            "unit_timeout": float, "in_flight": int}
TOP_KEYS = {"seed", "engine", "workers", "address", "meshes", "splits", "ray", *SOURCES,
            *STAGES}
SPLIT_KEYS = {"by": str, "fractions": list, "only": list}
TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false",
              list: "a list", dict: "a table"}


class WorkflowError(ValueError):
    """A workflow file that cannot run: the message names the file and the key or path."""


@dataclass(frozen=True)
class Workflow:
    """A checked workflow: the stage commands it runs, in order, with their values.

    `source` is the mesh source's command and values (None with a mesh directory), `stages` the
    supervise and render values by stage name, each by flag destination (`views`,
    `split_fractions`); none of them holds the `meshes` and `out` folders, which
    `workflows.execute` adds.
    """

    path: Path
    seed: int
    engine: str = "local"
    workers: int = 1
    address: str | None = None
    ray: dict[str, Any] = field(default_factory=dict)
    meshes: str | Path | None = None
    source: tuple[str, dict[str, Any]] | None = None
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)


def load_workflow(path: Path) -> Workflow:
    """Read and check a workflow file; raises WorkflowError with one line per problem kind."""
    path = Path(path)
    if not path.is_file():
        raise WorkflowError(f"workflow file {path} does not exist")
    try:
        document = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise WorkflowError(f"{path}: not valid TOML: {exc}") from exc
    return check_workflow(document, path)


def check_workflow(document: dict[str, Any], path: Path) -> Workflow:
    """A Workflow from a parsed TOML document (`path` names it in errors and anchors `meshes`)."""
    where = path.name
    _known(document, TOP_KEYS, where, "")
    if "seed" not in document:
        raise WorkflowError(f"{where}: missing key 'seed' (every random draw flows from it)")
    seed = _typed(document, "seed", int, where, "")
    if seed < 0:
        raise WorkflowError(f"{where}: seed must be non-negative, got {seed}")
    engine = _typed(document, "engine", str, where, "", "local")
    if engine not in ENGINES:
        raise WorkflowError(f"{where}: engine must be one of {', '.join(ENGINES)}, got "
                            f"{engine!r}")
    ray_options = _typed(document, "ray", dict, where, "", {})
    _known(ray_options, set(RAY_KEYS), where, "ray.")
    for key, kind in RAY_KEYS.items():
        _typed(ray_options, key, kind, where, "ray.", None)
    meshes, source = _mesh_source(document, path, seed)
    splits = _splits(_typed(document, "splits", dict, where, "", {}), where)
    stages = {}
    for stage in STAGES:
        if stage in document:
            table = _typed(document, stage, dict, where, "")
            stages[stage] = {**_values(stage, table, where), "seed": seed, **splits}
    if not stages and source is None:
        raise WorkflowError(f"{where}: nothing to run: add a [supervise] or [render] table")
    return Workflow(path, seed, engine, _typed(document, "workers", int, where, "", 1),
                    _typed(document, "address", str, where, "", None), ray_options, meshes,
                    source, stages)


def _mesh_source(document: dict[str, Any], path: Path,
                 seed: int) -> tuple[str | Path | None, tuple[str, dict[str, Any]] | None]:
    where = path.name
    given = [key for key in ("meshes", *SOURCES) if key in document]
    if len(given) != 1:
        raise WorkflowError(f"{where}: give exactly one mesh source (meshes = \"DIR\", "
                            f"[characters] or [creatures]), found {given or 'none'}")
    if given[0] == "meshes":
        given_folder = _typed(document, "meshes", str, where, "")
        folder = given_folder if is_uri(given_folder) else (path.parent / given_folder).resolve()
        try:
            found = Storage(folder).is_dir()
        except (ValueError, OSError) as exc:
            raise WorkflowError(f"{where}: meshes: cannot open {folder}: {exc}") from exc
        if not found:
            raise WorkflowError(f"{where}: meshes: no directory {folder}")
        return folder, None
    name = given[0]
    table = _typed(document, name, dict, where, "")
    return None, (name, {**_values(name, table, where), "seed": seed})


def _splits(table: dict[str, Any], where: str) -> dict[str, Any]:
    _known(table, set(SPLIT_KEYS), where, "splits.")
    values: dict[str, Any] = {}
    if "by" in table:
        values["split_by"] = _typed(table, "by", str, where, "splits.")
    if "fractions" in table:
        fractions = _typed(table, "fractions", list, where, "splits.")
        if len(fractions) != 3 or not all(_is(v, float) for v in fractions):
            raise WorkflowError(f"{where}: splits.fractions must be three numbers (train, val, "
                                f"test), got {fractions!r}")
        values["split_fractions"] = tuple(float(v) for v in fractions)
    if "only" in table:
        only = _typed(table, "only", list, where, "splits.")
        if not only or not all(split in SPLITS for split in only):
            raise WorkflowError(f"{where}: splits.only must list some of {list(SPLITS)}, got "
                                f"{only!r}")
        values["only_splits"] = tuple(only)
    return values


def _values(command: str, table: dict[str, Any], where: str) -> dict[str, Any]:
    """The values of `command`'s flags that a stage table sets, by flag destination, checked
    against the option fields the flags are made from."""
    stage = COMMANDS[command]
    flags = {flag.dest: flag for flag in stage.options() if flag.dest not in RESERVED}
    allowed = set(flags) | ({"shard_size"} if stage.shard_size is not None else set())
    _known(table, allowed, where, f"{command}.")
    values = {}
    for key, value in table.items():
        name = f"{where}: {command}.{key}"
        if key == "shard_size":
            values[key] = _checked(value, int, None, name)
        else:
            values[key] = _flag_value(flags[key], value, name)
    return values


def _flag_value(flag: OptionFlag, value: Any, name: str) -> Any:
    """A TOML value as the parsed flag holds it: a switch's bool, a tuple flag's list of
    elements, else one element."""
    if flag.switch:
        return _checked(value, bool, None, name)
    if typing.get_origin(flag.kind) is not tuple:
        return _checked(value, flag.spec.parse or flag.kind, flag.spec.choices, name)
    elements = typing.get_args(flag.kind)
    count = None if elements[-1] is Ellipsis or flag.spec.sep else len(elements)
    if not isinstance(value, list) or not value or (count and len(value) != count):
        raise WorkflowError(f"{name} must be a list of {count or 'one or more'} values, "
                            f"got {value!r}")
    return tuple(_checked(v, flag.spec.parse or elements[0], flag.spec.choices, name)
                 for v in value)


def _checked(value: Any, kind: Any, choices: Any, name: str) -> Any:
    """One TOML element checked as a flag of type `kind` reads it (a number for a float, a
    string for any other type, which then reads it)."""
    plain = kind if kind in (int, float, bool) else str
    if not _is(value, plain):
        raise WorkflowError(f"{name} must be {TYPE_NAMES[plain]}, got {value!r}")
    if choices is not None and value not in choices:
        raise WorkflowError(f"{name} must be one of {', '.join(map(str, choices))}, "
                            f"got {value!r}")
    if plain is str and kind is not str:
        return kind(value)
    return float(value) if plain is float else value


def _is(value: Any, kind: type) -> bool:
    """TOML's types as the CLI reads them: an integer is a number, a bool is neither."""
    if isinstance(value, bool):
        return kind is bool
    if kind is float:
        return isinstance(value, int | float)
    return isinstance(value, kind)


def _known(table: dict[str, Any], allowed: set[str], where: str, prefix: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        hint = (f"allowed: {', '.join(sorted(allowed))}" if len(allowed) <= 12 else
                f"the keys are `datagen {prefix.rstrip('.')} --help`'s flags with underscores")
        raise WorkflowError(f"{where}: unknown key '{prefix}{unknown[0]}' ({hint})")


def _typed(table: dict[str, Any], key: str, kind: type, where: str, prefix: str,
           default: Any = ...) -> Any:
    if key not in table:
        if default is ...:
            raise WorkflowError(f"{where}: missing key '{prefix}{key}'")
        return default
    value = table[key]
    if not _is(value, kind):
        raise WorkflowError(f"{where}: {prefix}{key} must be {TYPE_NAMES[kind]}, got {value!r}")
    return value

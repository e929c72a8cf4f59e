"""Command-line flags declared once, on the fields of config dataclasses.

A field that is a command-line option carries `field(..., metadata=option(help, ...))`, or the
command passes a `{field name: Option}` table for dataclasses it does not own.
`add_options` turns the fields into argparse flags, reading each flag's type, arity and default
from the field, and `option_values` reads a parsed namespace back into field values, so a
flag's spelling, help text and meaning are written in one place.

A field's annotation decides its flag: `bool` is a switch that sets the opposite of the
default (`--name`, or `--no-name` for a field that defaults to True); `tuple[T, T]` takes two
values (metavar LOW HIGH), `tuple[T, ...]` one or more, or one `sep`-separated argument;
`T | None` reads a T. `Option.const` makes any field a switch that sets that value. A switch
is True in the namespace when given (`args.no_kps`), as with argparse's "store_true". A field
without a default is a required flag. `option_flags` lists the flags, so that other front ends
(a workflow file's tables) check and fill the same values without an argparse parser.

Why a helper and not a dataclass CLI library (simple-parsing, jsonargparse, tyro): the commands
keep spellings that do not follow from field names (`--no-kps` sets `pair_sampling="uniform"`,
`--no-alpha` clears `use_alpha`, `--elevation` and `--light-elevation` fill two fields both
named `elevation_deg`, one `--up` serves cameras and lights), and `train`'s flags override a
preset only when given; each library needs per-field annotations at least as long as these to
do that, and brings its own help layout and a dependency. This is plain argparse, importable
by `datagen` and `pipelines` alike because it lives in `schemas`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, NamedTuple

OPTION_KEY = "option"
_SWITCH = object()


@dataclass(frozen=True)
class Option:
    """How one dataclass field appears on the command line.

    Attributes
    ----------
    help
        What the flag does; `add_options` appends the default where it has one.
    flag
        The flag's spelling (default: `--` and the field name with dashes).
    choices
        Allowed values (of each element, for tuples).
    const
        Makes the flag a switch that sets the field to this value.
    sep
        Tuple fields: one argument split on `sep` instead of one argument per element.
    metavar
        Placeholder(s) in the usage line.
    parse
        Reads one argument (or element), instead of the annotation's type.
    shown_default
        What the help shows as the default, instead of the default itself.
    """

    help: str
    flag: str | None = None
    choices: Sequence[Any] | None = None
    const: Any = _SWITCH
    sep: str | None = None
    metavar: str | tuple[str, ...] | None = None
    parse: Callable[[str], Any] | None = None
    shown_default: str | None = None


def option(help: str, **settings: Any) -> dict[str, Option]:
    """Field metadata that makes the field a command-line option; see `Option`."""
    return {OPTION_KEY: Option(help, **settings)}


def add_options(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls: type, *,
                specs: Mapping[str, Option] | None = None, override: bool = False) -> None:
    """Add a flag for every option field of the dataclass `cls`, in field order.

    Parameters
    ----------
    parser
        Parser or argument group to add to.
    cls
        The dataclass; its fields give types and defaults.
    specs
        Options by field name, for a dataclass without option metadata (only these fields
        become flags).
    override
        Flags that are not given leave nothing in the namespace (and the help shows no
        defaults), so `option_values` returns only what the command line sets: for values that
        override a preset.
    """
    for flag in option_flags(cls, specs):
        settings: dict[str, Any] = {"dest": flag.dest}
        if flag.spec.choices is not None:
            settings["choices"] = flag.spec.choices
        if flag.spec.metavar is not None:
            settings["metavar"] = flag.spec.metavar
        if flag.switch:
            settings.update(action="store_true", default=False)
        else:
            settings.update(_arity(flag.kind, flag.spec), default=flag.default)
        if flag.required:
            settings.update(required=True)
            settings.pop("default")
        if override:
            settings["default"] = argparse.SUPPRESS
        parser.add_argument(flag.flag, help=_help(flag, override), **settings)


def option_values(args: argparse.Namespace, cls: type, *,
                  specs: Mapping[str, Option] | None = None) -> dict[str, Any]:
    """Field values of `cls` that a namespace parsed by `add_options` holds (lists as tuples;
    a switch given gives its value, one not given the field's default)."""
    values = {}
    for flag in option_flags(cls, specs):
        if not hasattr(args, flag.dest):
            continue
        value = getattr(args, flag.dest)
        if flag.switch:
            value = flag.const if value else flag.default
        values[flag.name] = tuple(value) if isinstance(value, list) else value
    return values


class OptionFlag(NamedTuple):
    """One option field as a flag: `switch` flags take no value and set `const`; `kind` is the
    field's type without `| None`; `required` fields have no default."""

    name: str
    spec: Option
    kind: Any
    default: Any
    flag: str
    dest: str
    switch: bool
    const: Any
    required: bool

    @property
    def unset(self) -> Any:
        """What a parsed namespace holds for the flag when it is not given."""
        return False if self.switch else self.default


def option_flags(cls: type, specs: Mapping[str, Option] | None = None) -> list[OptionFlag]:
    """The option fields of `cls` in field order; names in `specs` that are not fields are an
    error."""
    fields = dataclasses.fields(cls)
    if specs is None:
        chosen = [(f, f.metadata[OPTION_KEY]) for f in fields if OPTION_KEY in f.metadata]
    else:
        unknown = set(specs) - {f.name for f in fields}
        if unknown:
            raise TypeError(f"{cls.__name__} has no fields {sorted(unknown)}")
        chosen = [(f, specs[f.name]) for f in fields if f.name in specs]
    hints = typing.get_type_hints(cls)
    out = []
    for field, spec in chosen:
        kind = _unwrap_optional(hints[field.name])
        default = _default(field)
        switch = spec.const is not _SWITCH or kind is bool
        negated = kind is bool and spec.const is _SWITCH and default is True
        flag = spec.flag or f"--{'no-' if negated else ''}{field.name.replace('_', '-')}"
        const = (not default) if spec.const is _SWITCH else spec.const
        required = (field.default is dataclasses.MISSING
                    and field.default_factory is dataclasses.MISSING)
        out.append(OptionFlag(field.name, spec, kind, default, flag,
                              flag.lstrip("-").replace("-", "_"), switch, const, required))
    return out


def _default(field: dataclasses.Field) -> Any:
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None if field.default is dataclasses.MISSING else field.default


def _unwrap_optional(kind: Any) -> Any:
    """T for `T | None`, else the annotation itself."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        members = [a for a in typing.get_args(kind) if a is not type(None)]
        if len(members) == 1:
            return members[0]
    return kind


def _arity(kind: Any, spec: Option) -> dict[str, Any]:
    """argparse `type`, `nargs` and default metavar of a valued flag."""
    if typing.get_origin(kind) is not tuple:
        return {"type": spec.parse or kind}
    elements = typing.get_args(kind)
    element = spec.parse or elements[0]
    if spec.sep is not None:
        return {"type": _separated(element, spec.sep)}
    if len(elements) == 2 and elements[1] is Ellipsis:
        return {"type": element, "nargs": "+"}
    settings: dict[str, Any] = {"type": element, "nargs": len(elements)}
    if len(elements) == 2 and spec.metavar is None:
        settings["metavar"] = ("LOW", "HIGH")
    return settings


def _separated(element: Callable[[str], Any], sep: str) -> Callable[[str], tuple[Any, ...]]:
    """A parser of one `sep`-separated argument into a tuple of elements."""
    name = getattr(element, "__name__", "value")

    def parse(text: str) -> tuple[Any, ...]:
        try:
            return tuple(element(part) for part in text.split(sep))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(
                f"expected {name} values separated by {sep!r}, got {text!r}") from exc

    return parse


def _help(flag: OptionFlag, override: bool) -> str:
    """The help text, with the default appended where there is one to show."""
    if override or flag.switch:
        return flag.spec.help
    shown = flag.spec.shown_default
    if shown is None:
        if flag.default is None:
            return flag.spec.help
        default = flag.default
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else str(default)
    return f"{flag.spec.help} (default: {shown.replace('%', '%%')})"


class JsonConfig:
    """A config dataclass's JSON round trip (checkpoints store configs as JSON)."""

    def to_json(self) -> str:
        """The config as a JSON string."""
        return json.dumps(asdict(self), sort_keys=True)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Any:
        """Rebuild from field values (lists back to tuples); unknown fields are an error."""
        known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

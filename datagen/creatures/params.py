"""Family parameters: frozen dataclasses whose fields carry the range they are drawn from.

A field declared ``leg_length: float = span(0.3, 0.6)`` is drawn uniformly in [0.3, 0.6]; an
integer range (``span(2, 4)``) is drawn from {2, 3, 4}. `draw_params` draws every field in
declaration order from one generator, so an instance's parameters depend only on that generator;
`asdict` of the result is what the metadata records. A family whose parameters are lists (one
entry per limb) gives its class a `draw(rng)` classmethod instead.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")


def span(low: float, high: float) -> Any:
    """A dataclass field drawn uniformly in [low, high] (integers when both are ints)."""
    return dataclasses.field(metadata={"range": (low, high)})


def draw_params(cls: type[T], rng: np.random.Generator) -> T:
    """An instance of the parameter dataclass `cls` with every field drawn from its span, or
    from `cls.draw(rng)` where the class draws itself (parameters that are lists)."""
    if hasattr(cls, "draw"):
        return cls.draw(rng)  # type: ignore[attr-defined]
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        low, high = f.metadata["range"]
        if isinstance(low, int) and isinstance(high, int):
            values[f.name] = int(rng.integers(low, high + 1))
        else:
            values[f.name] = float(rng.uniform(low, high))
    return cls(**values)


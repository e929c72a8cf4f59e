"""The anny body model: loading it offline, drawing phenotypes, labelling body parts.

Units and frame
    Vertices are anny's: metres, Z up, the character faces -Y, +X is the character's left
    (the ``.L`` bones), the origin is near the pelvis. Nothing is rescaled.

Cache
    anny builds its model data once (about 60 s and 790 MB for a topology, then under a second).
    The cache goes to ``$ANNY_CACHE_DIR`` when that is set, else ``.cache/anny`` under the current
    working directory; warp's kernel cache likewise to ``$WARP_CACHE_PATH`` or ``.cache/warp``.

Phenotypes (every label of ``model.phenotype_labels``, uniform in the range)

    ===========  ==========  ====================================================
    label        range       meaning of the ends
    ===========  ==========  ====================================================
    gender       0 .. 1      male .. female
    age          0.5 .. 1    adolescent .. old (0 is a baby, not a character here)
    muscle       0 .. 1      minimum .. maximum muscle
    weight       0 .. 1      minimum .. maximum weight
    height       0 .. 1      minimum .. maximum height
    proportions  0 .. 1      ideal .. uncommon proportions
    ===========  ==========  ====================================================

Parts
    A vertex's part is named by its strongest skinning bone: an arm bone (``arm.L``, ``arm.R``),
    a leg bone (``leg.L``, ``leg.R``), a torso bone (spine, pelvis, clavicle, shoulder:
    ``torso``), else ``other``.
"""

from __future__ import annotations

import os
from functools import cache
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_TOPOLOGY = "anny-noeyes-notongue"
SUPPORTED_TOPOLOGIES = ("anny-noeyes-notongue", "anny-noeyes", "anny-notongue", "anny")

PHENOTYPE_RANGES: dict[str, tuple[float, float]] = {
    "gender": (0.0, 1.0),
    "age": (0.5, 1.0),
    "muscle": (0.0, 1.0),
    "weight": (0.0, 1.0),
    "height": (0.0, 1.0),
    "proportions": (0.0, 1.0),
}

_ARM_PREFIXES = ("upperarm", "lowerarm", "wrist", "finger", "metacarpal")
_LEG_PREFIXES = ("upperleg", "lowerleg", "foot", "toe")
_TORSO_PREFIXES = ("spine", "pelvis", "root", "clavicle", "shoulder")


def _configure_caches() -> None:
    """Point anny's and warp's caches at project folders; must run before anny is imported."""
    base = Path.cwd() / ".cache"
    os.environ.setdefault("ANNY_CACHE_DIR", str(base / "anny"))
    os.environ.setdefault("WARP_CACHE_PATH", str(base / "warp"))


@cache
def load_model(topology: str = DEFAULT_TOPOLOGY) -> Any:
    """The anny model of `topology`, built once per process (the first build ever takes ~60 s)."""
    if topology not in SUPPORTED_TOPOLOGIES:
        raise ValueError(
            f"unsupported topology {topology!r}: use one of {', '.join(SUPPORTED_TOPOLOGIES)}"
        )
    _configure_caches()
    import warp

    warp.config.log_level = warp.LOG_WARNING  # its start-up banner would garble the progress bar
    import anny
    import anny.paths

    anny.paths.set_anny_cache_path(os.environ["ANNY_CACHE_DIR"])
    model = anny.Anny(topology=topology)
    unknown = set(model.phenotype_labels) - set(PHENOTYPE_RANGES)
    if unknown:
        raise ValueError(
            f"anny {version('anny')} has phenotype labels {sorted(unknown)} without a range in "
            "datagen.characters.model.PHENOTYPE_RANGES; add them there"
        )
    return model


def draw_phenotype(model: Any, seed: int, subject: int) -> dict[str, float]:
    """Subject `subject`'s phenotype: every label uniform in its PHENOTYPE_RANGES range, drawn
    from ``default_rng([seed, subject])`` so a subject does not depend on the run's size."""
    rng = np.random.default_rng([seed, subject])
    return {
        label: float(rng.uniform(*PHENOTYPE_RANGES[label])) for label in model.phenotype_labels
    }


@cache
def part_labels(topology: str = DEFAULT_TOPOLOGY) -> np.ndarray:
    """Per-vertex part name (``arm.L``, ``leg.R``, ``torso``, ``other``) from the strongest
    skinning bone."""
    model = load_model(topology)
    weights = model.vertex_bone_weights.numpy()
    bones = model.vertex_bone_indices.numpy()[np.arange(len(weights)), weights.argmax(axis=1)]
    names = np.asarray(model.bone_labels, dtype=object)[bones]

    def part(name: str) -> str:
        if name.startswith(_ARM_PREFIXES):
            return f"arm.{name[-1]}"
        if name.startswith(_LEG_PREFIXES):
            return f"leg.{name[-1]}"
        return "torso" if name.startswith(_TORSO_PREFIXES) else "other"

    return np.array([part(name) for name in names])

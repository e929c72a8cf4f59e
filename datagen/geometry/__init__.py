"""The producer's one public API: what `pipelines` may use of `datagen`.

Mesh loading and checks, the normalized frame, fTetWild in an isolated child process with a
timeout and a content-hash cache, libigl's volume operators and their checks, KNN pairs with
their labels, and uniform directions on the sphere. Everything else in `datagen` (jobs, stages,
renderers) is internal to the producer.
"""

from datagen.geometry.cpus import usable_cpus
from datagen.geometry.errors import InputError
from datagen.geometry.meshes import (
    MESH_EXTENSIONS,
    check_surface,
    is_watertight,
    load_mesh,
    normalize,
)
from datagen.geometry.operators import (
    Operators,
    check_operators,
    check_pieces,
    negative_fraction,
    piece_labels,
    tet_operators,
    volume_operators,
)
from datagen.geometry.pairs import PairLabels, knn_pairs, knn_values, pair_labels
from datagen.geometry.sphere import fibonacci_sphere
from datagen.geometry.tetwild import PRESETS, TetMesh, TetParams, signed_volumes, tetrahedralize

__all__ = [
    "MESH_EXTENSIONS",
    "PRESETS",
    "InputError",
    "Operators",
    "PairLabels",
    "TetMesh",
    "TetParams",
    "check_operators",
    "check_pieces",
    "check_surface",
    "fibonacci_sphere",
    "is_watertight",
    "knn_pairs",
    "knn_values",
    "load_mesh",
    "negative_fraction",
    "normalize",
    "pair_labels",
    "piece_labels",
    "signed_volumes",
    "tet_operators",
    "tetrahedralize",
    "usable_cpus",
    "volume_operators",
]

"""Child-process entry point: surface.npz in the working directory -> tets.npz.

Run as `python -m datagen.geometry.tetwild_worker PARAMS_JSON THREADS` from a scratch
directory; it is a separate process so that a crash or hang in fTetWild cannot take the job down.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytetwild


def main() -> None:
    params = json.loads(sys.argv[1])
    threads = int(sys.argv[2])
    with np.load("surface.npz") as data:
        vertices, faces = data["vertices"], data["faces"].astype(np.int32)
    tet_vertices, tets = pytetwild.tetrahedralize(
        vertices, faces, num_threads=threads, quiet=True, **params
    )
    np.savez("tets.npz", vertices=tet_vertices, tets=tets)


if __name__ == "__main__":
    main()

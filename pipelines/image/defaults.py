"""The shipped checkpoints that image commands use by default, and the error when one is
missing (saying how to make it)."""

from __future__ import annotations

from pathlib import Path

from pipelines.reconstruction.cli import DEFAULT_RECON

# The reconstructor (`train recon`, its default shared with `popout reconstruct`) and the
# Laplacian network (`train`), see models/README.md.
DEFAULT_LAPLACIAN = DEFAULT_RECON.parent / "laplacian.pt"
__all__ = ["DEFAULT_LAPLACIAN", "DEFAULT_RECON", "require_model"]
_HOW = {
    "reconstructor": "train one with `train recon --shards DATA/render --out RUN` "
                     "(models/README.md) and pass --recon RUN/best.pt",
    "Laplacian network": "train one with `train --shards DATA/supervision --out RUN` "
                         "(models/README.md) and pass --checkpoint RUN/best.pt",
}


def require_model(path: Path, what: str) -> Path:
    """`path` if it is a file, else FileNotFoundError naming it and how to make one; `what` is
    "reconstructor" or "Laplacian network"."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"{what} checkpoint {path} does not exist; {_HOW[what]}")
    return Path(path)

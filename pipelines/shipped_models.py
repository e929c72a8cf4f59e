"""The small trained checkpoints that ship under `models/` and are the defaults of the image
commands (`popout reconstruct`, `recon-eval`, `deform-image`), and the error when one is
missing, which says how to make it (models/README.md)."""

from __future__ import annotations

from pathlib import Path

MODELS = Path(__file__).resolve().parents[1] / "models"
# The reconstructor (`train recon`), the Laplacian network (`train`) and the Delaunay carving
# classifier (`train carving`).
DEFAULT_RECON = MODELS / "reconstructor.pt"
DEFAULT_LAPLACIAN = MODELS / "laplacian.pt"
DEFAULT_CARVING = MODELS / "carving.pt"
# The fTetWild preset of the shipped Laplacian network's training shapes (`datagen supervise
# --quality default`): reconstructed surfaces are filled with it, so that the network sees the
# point distribution it was trained on (`fast` leaves almost every point on the boundary).
SHIPPED_TET_QUALITY = "default"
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

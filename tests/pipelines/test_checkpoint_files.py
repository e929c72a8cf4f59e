"""Every checkpoint kind names itself, so one network's file read as another's is a one-line
error naming what it is."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from pipelines.checkpoint_files import CheckpointKind
from pipelines.laplacian.checkpoints import load_checkpoint, save_checkpoint
from pipelines.reconstruction.checkpoints import load_recon_checkpoint
from pipelines.shipped_models import DEFAULT_LAPLACIAN, DEFAULT_RECON


def test_the_shipped_reconstructor_is_not_a_laplacian_checkpoint() -> None:
    with pytest.raises(ValueError) as error:
        load_checkpoint(DEFAULT_RECON)
    message = str(error.value)
    assert "is not a Laplacian-network checkpoint (it is a reconstructor checkpoint)" in message
    assert "\n" not in message


def test_the_shipped_laplacian_is_not_a_reconstructor_checkpoint() -> None:
    with pytest.raises(ValueError, match="is not a reconstructor checkpoint") as error:
        load_recon_checkpoint(DEFAULT_LAPLACIAN)
    assert "\n" not in str(error.value)


def test_a_laplacian_checkpoint_names_its_kind_and_unnamed_old_files_still_load(
        tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "new.pt", {"model": {}})
    assert load_checkpoint(tmp_path / "new.pt")["kind"] == "laplacian"
    torch.save({"format": 1, "model": {}}, tmp_path / "old.pt")  # before kinds had names
    assert "kind" not in load_checkpoint(tmp_path / "old.pt")
    torch.save({"format": 2, "kind": "laplacian"}, tmp_path / "future.pt")
    with pytest.raises(ValueError, match=r"\(format 2 instead of 1\)"):
        load_checkpoint(tmp_path / "future.pt")


def test_a_kind_must_name_itself() -> None:
    with pytest.raises(TypeError, match="must name itself"):
        CheckpointKind("nameless", "`nothing`", {"format": 1})

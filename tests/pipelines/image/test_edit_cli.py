"""`popout edit` as a command: its one-line errors, who it calls local, and that it serves the
page it prints (on 127.0.0.1, a free port) and the image given on the command line."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import httpx2
import numpy as np
import pytest
from PIL import Image

from pipelines.cli import main as popout
from pipelines.image.edit.cli import is_loopback
from tests.conftest import REPO


def test_user_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mask.png").write_bytes(b"")
    cases = [
        (["edit", str(tmp_path / "none.png")], "does not exist"),
        (["edit", "--mask", str(tmp_path / "mask.png")], "--mask needs an IMAGE"),
        (["edit", "--max-upload-mb", "0"], "--max-upload-mb must be positive"),
        (["edit", "--recon", str(tmp_path / "none.pt"), "--port", "0"],
         "does not exist; train one with `train recon"),
    ]
    for args, message in cases:
        assert popout(args) == 2
        error = capsys.readouterr().err
        assert error.startswith("error: ") and message in error and error.count("\n") == 1, error


def test_only_loopback_addresses_count_as_local() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")


def test_serves_the_page_and_the_given_image(tmp_path: Path) -> None:
    image = tmp_path / "given.png"
    Image.fromarray(np.full((16, 16, 3), 200, np.uint8)).save(image)
    process = subprocess.Popen([sys.executable, "-m", "pipelines.cli", "edit", str(image),
                                "--port", "0", "--resolution", "32", "--pin", "2"], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = process.stdout.readline()
        found = re.search(r"open (http://127\.0\.0\.1:\d+/) \(uploads in (\S+),", line)
        assert found, line
        with httpx2.Client(base_url=found[1], timeout=30) as client:
            assert "popout edit" in client.get("/").text
            assert client.get("/api/startup").json() == {"image": True, "mask": False,
                                                         "flags": ["--resolution", "32",
                                                                   "--pin", "2"]}
            assert client.get("/api/startup/image").content == image.read_bytes()
            assert client.get("/api/startup/mask").status_code == 404
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 0
        assert not Path(found[2]).exists()
    finally:
        if process.poll() is None:
            process.kill()


def test_another_address_warns_that_the_page_has_no_login(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The missing checkpoint stops the command before it serves (nothing is accepted)."""
    assert popout(["edit", "--host", "0.0.0.0", "--port", "0",
                   "--recon", str(tmp_path / "none.pt")]) == 2
    error = capsys.readouterr().err
    assert "warning: listening on 0.0.0.0, not only this machine: the page has no login" in error

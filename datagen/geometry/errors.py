"""Errors a stage raises for one bad input; the runner turns them into failure rows."""

from __future__ import annotations


class InputError(Exception):
    """One input cannot become a sample. `step` names where it failed (load, tetrahedralize...)."""

    def __init__(self, step: str, message: str) -> None:
        super().__init__(f"{step}: {message}")
        self.step = step
        self.message = message

"""The split group of an input (`schemas.conventions.assign_split` maps a group to a split)."""

from __future__ import annotations

from pathlib import Path

from datagen.jobs.runner import InputItem


def group_key(item: InputItem, split_by: str) -> str:
    """The split group: the subject for characters, else the file stem (or the full source)."""
    if split_by == "auto":
        split_by = "subject" if item.extra.get("subject") else "stem"
    if split_by == "subject":
        if not item.extra.get("subject"):
            raise ValueError(f"--split-by subject but {item.source} has no subject metadata")
        return str(item.extra["subject"])
    if split_by == "stem":
        return Path(item.source).stem
    return item.source

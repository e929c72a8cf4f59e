"""The split group of an input and its split (`schemas.conventions` maps groups to splits)."""

from __future__ import annotations

from pathlib import Path

from datagen.jobs.units import InputItem
from schemas.conventions import assign_family_split, assign_split


def _mode(item: InputItem, split_by: str) -> str:
    """`split_by` with auto resolved: the family for creatures, the subject for characters,
    else the file stem."""
    if split_by != "auto":
        return split_by
    if item.extra.get("family"):
        return "family"
    return "subject" if item.extra.get("subject") else "stem"


def group_key(item: InputItem, split_by: str) -> str:
    """The split group: family/subject for creatures, the subject for characters, else the
    file stem (or the full source)."""
    split_by = _mode(item, split_by)
    if split_by in ("family", "subject") and not item.extra.get("subject"):
        raise ValueError(f"--split-by {split_by} but {item.source} has no subject metadata")
    if split_by == "family":
        if not item.extra.get("family"):
            raise ValueError(f"--split-by family but {item.source} has no family metadata")
        return f"{item.extra['family']}/{item.extra['subject']}"
    if split_by == "subject":
        return str(item.extra["subject"])
    if split_by == "stem":
        return Path(item.source).stem
    return item.source


def item_split(item: InputItem, split_by: str, seed: int,
               fractions: tuple[float, float, float]) -> tuple[str, str]:
    """The group and split of an input: by family (`assign_family_split`: held-out families
    whole in test) or by the group's hash (`assign_split`)."""
    group = group_key(item, split_by)
    if _mode(item, split_by) == "family":
        return group, assign_family_split(item.extra["family"], item.extra["subject"], seed,
                                          fractions)
    return group, assign_split(group, seed, fractions)

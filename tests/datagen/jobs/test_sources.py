"""The contact-gap columns the mesh sources read are the ones the characters writer fills."""

from __future__ import annotations

from datagen.characters.contacts import CONTACT_PAIRS
from datagen.jobs.sources import GAP_COLUMNS


def test_the_schema_names_every_contact_gap_the_writer_records() -> None:
    assert GAP_COLUMNS and set(GAP_COLUMNS) == set(CONTACT_PAIRS)

"""The manual's reference pages are generated from the code they describe."""

from __future__ import annotations

from pathlib import Path

from csc.tables import tables_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_docs_tables_is_generated_from_the_schemas() -> None:
    """docs/tables.md is `python -m csc.tables` (regenerate it after changing a schema)."""
    assert (ROOT / "docs" / "tables.md").read_text(encoding="utf-8") == tables_markdown()

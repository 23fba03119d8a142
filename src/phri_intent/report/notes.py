"""Hand-written notes that survive a regeneration of a results page.

A page generated from a record ends with :data:`NOTES_MARK`; whatever follows it in the
existing file is kept when the page is written again.
"""

from __future__ import annotations

from pathlib import Path

NOTES_MARK = "<!-- notes -->"


def preserved_notes(page: Path) -> str:
    """The text after :data:`NOTES_MARK` in ``page`` ("" without the page or the mark)."""
    old = page.read_text() if page.is_file() else ""
    return old.split(NOTES_MARK, 1)[1] if NOTES_MARK in old else ""

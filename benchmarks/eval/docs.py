"""Reports that keep their own section of a document up to date."""

from __future__ import annotations

from pathlib import Path

from mapping import ConfigError, atomic_write_bytes


def write_into_docs(path: Path, text: str, begin: str, end: str) -> None:
    """Replace what lies between the markers ``begin`` and ``end`` in ``path`` with ``text``."""
    doc = path.read_text(encoding="utf-8")
    if begin not in doc or end not in doc:
        raise ConfigError(f"{path}: no {begin} ... {end} section to write the report into")
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    atomic_write_bytes(path, f"{head}{begin}\n{text}{end}{tail}".encode())

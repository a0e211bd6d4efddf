"""Shared fixtures: the real maps in ``../shared/real_maps`` (tests skip cleanly without them)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_MAPS = Path(os.environ.get("GRIDMERGE_REAL_MAPS", REPO.parent / "shared" / "real_maps"))


def real_map_yamls() -> list[Path]:
    """Every map YAML under the real-map folder (empty when it is absent)."""
    return sorted(REAL_MAPS.glob("*/*.yaml")) if REAL_MAPS.is_dir() else []


@pytest.fixture
def real_maps_dir() -> Path:
    if not REAL_MAPS.is_dir():
        pytest.skip(f"real maps not available at {REAL_MAPS}")
    return REAL_MAPS


def load_real(path: Path):
    """Load a real map, ignoring the expected relocated-image warnings of published YAMLs."""
    from mapping import MapWarning, read_map

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return read_map(path)


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """Run ``gridmerge ARGV`` in this process: its exit code, stdout and stderr."""
    from benchmarks.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err

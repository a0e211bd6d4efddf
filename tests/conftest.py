"""Shared fixtures: the real maps in ``../shared/real_maps`` (tests skip cleanly without them)."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Under -n there are as many workers as cores: a torch or OpenCV thread pool inside each one
    # would only fight the others for the cores (the benchmark's trials run so too).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    cv2.setNumThreads(1)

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


def room(shape=(60, 80), res=0.05):
    """A test map: free space inside outer walls, with an L of inner walls and two boxes (no symmetry)."""
    import numpy as np

    from mapping import OccupancyGrid

    d = np.zeros(shape, int)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[20, 10:45] = 100
    d[20:50, 45] = 100
    d[35:40, 15:22] = 100
    d[8:12, 60:70] = 100
    return OccupancyGrid.from_trinary(d, res)


def moved(g, p):
    """``g`` as seen from a frame at ``p``: resampled onto a canvas that holds it all."""
    from mapping import resample_onto, union_canvas

    return resample_onto(g, union_canvas([g.spec], [p]), p)

"""The real SLAM maps kept beside the repository (``../shared/real_maps``; ``$GRIDMERGE_REAL_MAPS``).

The evaluation reports score them and the realism table compares simulated maps
with them; nothing is copied into the repository. A missing folder means no
real maps, not an error.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from mapping import MapWarning, OccupancyGrid, read_image_map, read_map

REAL_MAPS = Path(
    os.environ.get("GRIDMERGE_REAL_MAPS", Path(__file__).resolve().parents[2].parent / "shared" / "real_maps")
)
#: Maps in the real-map folder without a YAML, with the resolution their source gives.
BARE_IMAGES_M = {"willow_garage/willow-full.pgm": 0.1}


def real_map_paths() -> list[tuple[str, Path]]:
    """``(name, path)`` of every real map: each ``*/*.yaml``, then the bare images."""
    root = REAL_MAPS
    if not root.is_dir():
        return []
    out = [(str(p.relative_to(root)), p) for p in sorted(root.glob("*/*.yaml"))]
    out += [(name, root / name) for name in BARE_IMAGES_M if (root / name).is_file()]
    return out


def load_real(name: str, path: Path) -> OccupancyGrid:
    """One real map (relocated images and remapped greys are expected here, so not warned about)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        if name in BARE_IMAGES_M:
            return read_image_map(path, BARE_IMAGES_M[name])
        return read_map(path)

"""The seed's preprocessing: unknown-shade normalisation and cropping of the unknown border.

Published maps do not all use map_saver's greys. Some use another grey for
unknown (128, 127, or a light display grey that map_server would read as
free); some are rendered for display, with grey walls that map_server would
read as unknown, so the map seems to have no walls. :func:`normalize_shades`
detects both from the grey-level histogram and rewrites the image into
map_saver's shades (0 / 205 / 254) before the usual thresholds apply.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.grid import FREE_THRESH, OCCUPIED_THRESH, OccupancyGrid, Pose2

#: Shades within this many grey levels of the detected unknown grey are unknown too.
SHADE_TOLERANCE = 2
#: Below this share of observed pixels, dark (occupied) pixels count as absent.
MIN_WALL_SHARE = 0.002


@dataclass(frozen=True)
class ShadeReport:
    """What :func:`normalize_shades` found and changed."""

    unknown_shade: int | None
    unknown_remapped: bool
    display_walls: bool
    wall_shades: tuple[int, int] | None = None

    @property
    def changed(self) -> bool:
        return self.unknown_remapped or self.display_walls

    def describe(self) -> str:
        parts = []
        if self.unknown_remapped:
            parts.append(f"grey {self.unknown_shade} read as unknown")
        if self.display_walls and self.wall_shades:
            lo, hi = self.wall_shades
            parts.append(f"display-rendered map: greys {lo}..{hi} read as walls")
        return "; ".join(parts) or "no change"


def _border_mode(grey: np.ndarray) -> int:
    """The most frequent grey in the outer frame of the image (where unknown usually is)."""
    h, w = grey.shape
    k = max(1, min(h, w) // 50)
    frame = np.concatenate([grey[:k].ravel(), grey[-k:].ravel(), grey[:, :k].ravel(), grey[:, -k:].ravel()])
    return int(np.bincount(frame, minlength=256).argmax())


def normalize_shades(
    grey: np.ndarray,
    *,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> tuple[np.ndarray, np.ndarray, ShadeReport]:
    """Find a map's unknown grey and display-rendered walls (grey after negation, 0 = occupied).

    1. The unknown grey is the grey covering most of the image's outer frame,
       unless that is the brightest grey in use (free space reaching the
       border). If map_server would read it as free at these thresholds, its
       pixels are returned in ``unknown_mask``.
    2. If almost no pixel is dark enough to be occupied but greys darker than
       the unknown one are present, the map is display-rendered: those greys
       become walls (0) in the returned image.

    Returns ``(grey, unknown_mask, report)``. map_saver output comes back unchanged.

    >>> img = np.full((40, 40), 230.0); img[10:30, 10:30] = 255; img[10, 10:30] = 120
    >>> fixed, unknown, report = normalize_shades(img)
    >>> report.unknown_shade, report.display_walls, int(unknown.sum())
    (230, True, 1200)
    >>> sorted(np.unique(fixed[~unknown]).tolist())
    [0.0, 255.0]
    """
    g = np.clip(np.rint(grey), 0, 255).astype(np.int64)
    out = np.asarray(grey, np.float64).copy()
    hist = np.bincount(g.ravel(), minlength=256)
    unknown = _border_mode(g)
    in_use = np.flatnonzero(hist >= max(1, g.size // 1000))
    if in_use.size and unknown >= in_use.max():
        return out, np.zeros(g.shape, bool), ShadeReport(None, False, False)
    occ_max_pixel = 255.0 * (1.0 - occupied_thresh)  # darker than this reads occupied
    near_unknown = np.abs(g - unknown) <= SHADE_TOLERANCE
    occ_u = (255.0 - unknown) / 255.0
    remapped = bool(occ_u < free_thresh)
    observed = ~near_unknown
    n_obs = int(observed.sum())
    dark = int((g < occ_max_pixel).sum())
    grey_walls = observed & (g < unknown - SHADE_TOLERANCE) & (g >= occ_max_pixel)
    display = bool(n_obs > 0 and dark < MIN_WALL_SHARE * n_obs and grey_walls.sum() >= MIN_WALL_SHARE * n_obs)
    shades = None
    if display:
        shades = (int(g[grey_walls].min()), int(g[grey_walls].max()))
        out[grey_walls] = 0.0
    mask = near_unknown if remapped else np.zeros(g.shape, bool)
    return out, mask, ShadeReport(unknown, remapped, display, shades)


def crop_unknown(grid: OccupancyGrid, margin_cells: int = 4) -> OccupancyGrid:
    """Crop the all-unknown border, keeping ``margin_cells`` around the known area.

    The origin moves with the crop so that every cell keeps its world position.
    A map with no known cell is returned unchanged.

    >>> g = OccupancyGrid.from_trinary(np.pad([[0, 100]], 10, constant_values=-1), 0.1)
    >>> c = crop_unknown(g, margin_cells=1)
    >>> c.shape, [round(v, 6) for v in c.origin]
    ((3, 4), [0.9, 0.9, 0.0])
    """
    if margin_cells < 0:
        raise ValueError(f"margin_cells must be >= 0, got {margin_cells=}")
    known = grid.known
    if not known.any():
        return grid
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    r0, r1 = max(rows[0] - margin_cells, 0), min(rows[-1] + margin_cells + 1, grid.shape[0])
    c0, c1 = max(cols[0] - margin_cells, 0), min(cols[-1] + margin_cells + 1, grid.shape[1])
    x, y = grid.cell_to_world(np.array([r0, c0], dtype=np.float64))
    return OccupancyGrid(
        grid.logodds[r0:r1, c0:c1], grid.resolution_m, Pose2(float(x), float(y), grid.origin.yaw)
    )

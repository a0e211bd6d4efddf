"""No-reference map quality: the overall score, the region map, and the heatmap picture.

:func:`score` is the seed's method: the map is brought to the model's
resolution (0.05 m: 32 cells = 1.6 m whatever the source resolution, see
:func:`quality.fragments.to_model_resolution`), every qualifying fragment on
the stride-8 lattice gets P(good) from one dense pass of QualityNet, the
overall score is their mean, and a cell's region quality is the mean P(good)
of the fragments covering it, returned on the map's own cells. Beyond the
seed, this is done for the map's 4 quarter-turn orientations and pooled (see :func:`score`),
which makes the score invariant to rotations by 90 degrees. A map with no
qualifying fragment has score ``None``: there is nothing to judge, which is
not the same as a bad map.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mapping import OccupancyGrid, OutputError, atomic_write_bytes
from quality.fragments import (
    EVAL_STEP,
    FRAGMENT_CELLS,
    lattice_positions,
    mean_or_nan,
    qualifying_windows,
    region_on_grid,
    region_sums,
    to_model_resolution,
)
from quality.model import QualityModel, load_model
from quality.net import TILE_OUTPUTS, dense_good_prob


@dataclass(frozen=True, eq=False)
class QualityReport:
    """What :func:`score` found.

    ``score``: mean P(good) over the qualifying fragments, ``None`` when none
    qualifies. ``fragments``: how many qualified. ``region``: float32
    ``(H, W)`` on the scored grid's own cells, the mean P(good) of the
    fragments covering each cell, NaN where none does. ``fragment_good``,
    ``positions``: each fragment's P(good) and first cell (row, col) on the
    model-resolution grid of ``resolution_m``.
    """

    score: float | None
    fragments: int
    region: np.ndarray
    resolution_m: float
    fragment_good: np.ndarray
    positions: np.ndarray

    def as_dict(self) -> dict:
        """The JSON fields of ``gridmerge score`` (no arrays)."""
        covered = np.isfinite(self.region)
        out = {
            "score": self.score,
            "fragments": self.fragments,
            "scored_resolution_m": self.resolution_m,
            "covered_cells": int(covered.sum()),
            "poor_fragments": int((self.fragment_good < 0.5).sum()),
        }
        if self.score is None:
            out["message"] = (
                f"no fragment qualifies: none of the {FRAGMENT_CELLS}x{FRAGMENT_CELLS}-cell windows has "
                "enough known and occupied cells (>= 40 % known, >= 2.5 % occupied)"
            )
        return out


def _as_model(model: QualityModel | str | Path | None) -> QualityModel:
    return model if isinstance(model, QualityModel) else load_model(model)


def quarter_turns(a: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """``a`` turned by 0, 1, 2 and 3 quarter turns, each with its ``k``."""
    return [(np.rot90(a, k), k) for k in range(4)]


def score(
    grid: OccupancyGrid,
    *,
    model: QualityModel | str | Path | None = None,
    tile_outputs: int = TILE_OUTPUTS,
) -> QualityReport:
    """Judge ``grid`` without a reference: overall score and region quality.

    ``model`` is a loaded :class:`~quality.model.QualityModel`, a checkpoint
    path, or ``None`` for the shipped default model.

    Beyond the seed, the map is judged in its 4 orientations by quarter turns,
    each with its own stride-8 lattice, and the score and region map average
    over the fragments of all of them. The set of views of a map turned by 90
    degrees is the same set, so its score is the same (to float rounding), and
    the 4 lattices sample the map more evenly than one. ``fragments`` counts
    the qualifying fragments of the map as given (one lattice, the seed's
    count); ``fragment_good`` and ``positions`` are those fragments'.

    >>> empty = OccupancyGrid.from_trinary(np.full((40, 40), -1), 0.05)
    >>> r = score(empty)
    >>> r.score, r.fragments, bool(np.isnan(r.region).all())
    (None, 0, True)
    """
    m = _as_model(model)
    g = to_model_resolution(grid, m.resolution_m)
    total, count = np.zeros(g.shape), np.zeros(g.shape)
    all_good: list[np.ndarray] = []
    for logodds, k in quarter_turns(g.logodds):
        view = g.with_logodds(logodds)
        pos = lattice_positions(qualifying_windows(view), EVAL_STEP)
        good = np.zeros(0, np.float32)
        if len(pos):
            dense = dense_good_prob(m.net, view.prob, tile_outputs=tile_outputs)
            good = dense[pos[:, 0] // EVAL_STEP, pos[:, 1] // EVAL_STEP].astype(np.float32)
        t, c = region_sums(good, pos, view.shape)
        total += np.rot90(t, -k)
        count += np.rot90(c, -k)
        all_good.append(good)
        if k == 0:
            own_pos, own_good = pos, good
    region = region_on_grid(mean_or_nan(total, count), g.spec, grid.spec)
    pooled = np.concatenate(all_good)
    overall = float(pooled.astype(np.float64).mean()) if len(pooled) else None
    return QualityReport(overall, int(len(own_pos)), region, m.resolution_m, own_good, own_pos)


#: Heatmap colours (RGB): the seed's Figures 1 and 6 use green for good, red for poor.
GOOD_RGB = np.array([40, 200, 60], np.float64)
POOR_RGB = np.array([220, 40, 40], np.float64)
UNKNOWN_GREY = 150


def heatmap_rgb(grid: OccupancyGrid, region: np.ndarray) -> np.ndarray:
    """The map with its region quality overlaid: ``(H, W, 3)`` uint8 RGB, top row first.

    Known cells are tinted from red (quality 0) to green (1), darker where
    occupied so that walls stay visible; known cells no fragment covers stay
    black/white; unknown cells are grey.
    """
    if region.shape != grid.shape:
        raise ValueError(f"region {region.shape} does not match the map {grid.shape}")
    shade = np.where(grid.occupied, 0.35, 1.0)[..., None]  # walls darker, free full colour
    base = np.where(grid.occupied, 0.0, 255.0)[..., None].repeat(3, axis=2)
    q = np.clip(np.nan_to_num(region, nan=0.0), 0.0, 1.0)[..., None]
    tint = (q * GOOD_RGB + (1.0 - q) * POOR_RGB) * shade
    covered = np.isfinite(region)[..., None]
    rgb = np.where(covered, tint, base)
    rgb = np.where(grid.known[..., None], rgb, float(UNKNOWN_GREY))
    return np.ascontiguousarray(np.rint(rgb).astype(np.uint8)[::-1])


def write_heatmap(path: str | Path, grid: OccupancyGrid, report: QualityReport) -> Path:
    """Write the heatmap of ``report`` over ``grid`` as a PNG, atomically."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise OutputError("heatmap output must end in .png", path=path)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(heatmap_rgb(grid, report.region), cv2.COLOR_RGB2BGR))
    if not ok:
        raise OutputError("could not encode the heatmap PNG", path=path)
    atomic_write_bytes(path, buf.tobytes())
    return path

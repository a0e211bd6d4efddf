"""No-reference map quality: the overall score, the region map, and the heatmap picture.

:func:`score` is the seed's method: the map is brought to the model's
resolution (0.05 m: 32 cells = 1.6 m whatever the source resolution, see
:func:`quality.fragments.to_model_resolution`), every qualifying fragment on
the stride-8 lattice gets P(good) from one dense pass of QualityNet, the
overall score is their mean, and a cell's region quality is the mean P(good)
of the fragments covering it, returned on the map's own cells. Beyond the
seed, this is done for 16 turned views of the map and pooled (see
:func:`score`), so that the score hardly changes when the map is turned. A map with no
qualifying fragment has score ``None``: there is nothing to judge, which is
not the same as a bad map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mapping import (
    GridSpec,
    OccupancyGrid,
    OutputError,
    Pose2,
    atomic_write_bytes,
    turn_about_centre,
    warp_values,
)
from mapping.geometry import CLASS_LOGODDS, OCCUPIED_CLASS, UNKNOWN_CLASS, supersampled_classes
from quality.fragments import (
    EVAL_STEP,
    FRAGMENT_CELLS,
    MODEL_RESOLUTION_M,
    TILE_OUTPUTS,
    mean_or_nan,
    qualifying_masks,
    region_on_grid,
    region_sums,
    to_model_resolution,
)
from quality.model import QualityModel, load_model

#: Turns (degrees) of the views a map is judged through, each also in its 4
#: quarter turns: 16 orientations 22.5 degrees apart, none the map's own.
VIEW_TURNS_DEG = (11.25, 33.75, 56.25, 78.75)


@dataclass(frozen=True, eq=False)
class QualityReport:
    """What :func:`score` found.

    ``score``: mean P(good) over the qualifying fragments of the 16 turned
    views, ``None`` when none qualifies. ``fragments``: how many of the map's
    own stride-8 fragments qualify. ``region``: float32 ``(H, W)`` on the
    scored grid's own cells, the mean P(good) of the fragments covering each
    cell, NaN where none does. ``fragment_good``, ``positions``: each own
    fragment's P(good) and first cell (row, col) on the model-resolution grid
    of ``resolution_m``; their mean is the seed's score (:attr:`lattice_score`).
    """

    score: float | None
    fragments: int
    region: np.ndarray
    resolution_m: float
    fragment_good: np.ndarray
    positions: np.ndarray

    @property
    def lattice_score(self) -> float | None:
        """The seed's score: mean P(good) over the map's own lattice only (not stable under turns)."""
        return float(self.fragment_good.astype(np.float64).mean()) if len(self.fragment_good) else None

    def as_dict(self) -> dict:
        """The JSON fields of ``gridmerge score`` (no arrays)."""
        covered = np.isfinite(self.region)
        out = {
            "score": self.score,
            "lattice_score": self.lattice_score,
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


def turned_view(
    grid: OccupancyGrid, yaw_rad: float, resolution_m: float = MODEL_RESOLUTION_M
) -> tuple[np.ndarray, GridSpec, Pose2]:
    """``grid`` turned by ``yaw_rad`` about its centre, at ``resolution_m``, as the scorer views it.

    The view's canvas is centred on the map's centre, its sides a multiple of
    :data:`EVAL_STEP` (so the views of a quarter-turned map are the same
    views, turned, and their lattices line up). It samples the map at half
    the map's own spacing, at least 2 x 2 points per view cell, combined
    class-aware (:func:`~mapping.geometry.supersampled_classes`): the turn
    then breaks a wall into fine steps, not into the coarse staircase one
    nearest sample per cell makes. Returns the view's cell classes, its
    canvas, and the pose of the map's frame in the view's.
    """
    canvas, pose = turn_about_centre(grid.spec, yaw_rad, resolution_m=resolution_m, cells_multiple=EVAL_STEP)
    supersample = max(2, round(2.0 * resolution_m / grid.resolution_m))
    return supersampled_classes(grid, canvas, pose, supersample), canvas, pose


#: P(occupied) of each class of a view, as ``OccupancyGrid.prob`` gives it for that class's log-odds.
_CLASS_PROB = OccupancyGrid(CLASS_LOGODDS[None, :], 1.0).prob[0]


def lattice_good(
    model: QualityModel, grid: OccupancyGrid, *, tile_outputs: int = TILE_OUTPUTS
) -> tuple[np.ndarray, np.ndarray]:
    """The qualifying stride-8 fragments of ``grid`` (first cells) and their P(good), from one dense pass."""
    needed = qualifying_masks(grid.known, grid.occupied, step=EVAL_STEP)
    return _lattice_good(model, grid.prob, needed, tile_outputs)


def _lattice_good(
    model: QualityModel, prob: np.ndarray, needed: np.ndarray, tile_outputs: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lattice_good` from a map's probabilities and which of its stride-8 windows qualify.

    Taking both as arrays lets the quarter turns of a view reuse them turned:
    on a view whose sides are multiples of 8, ``np.rot90`` of the qualifying
    lattice is exactly the turned view's. Only the tiles that hold a
    qualifying fragment are computed.
    """
    rows, cols = np.nonzero(needed)
    pos = np.stack([rows, cols], axis=1).astype(np.int64) * EVAL_STEP
    if not len(pos):
        return pos, np.zeros(0, np.float32)
    from quality.net import dense_good_prob  # torch: only once a map is judged

    dense = dense_good_prob(model.net, prob, tile_outputs=tile_outputs, needed=needed)
    return pos, dense[rows, cols].astype(np.float32)


def score(
    grid: OccupancyGrid,
    *,
    model: QualityModel | str | Path | None = None,
    tile_outputs: int = TILE_OUTPUTS,
) -> QualityReport:
    """Judge ``grid`` without a reference: overall score and region quality.

    ``model`` is a loaded :class:`~quality.model.QualityModel`, a checkpoint
    path, or ``None`` for the shipped default model.

    Beyond the seed, the score and the region map pool the fragments of 16
    views of the map: turned about its centre by each of
    :data:`VIEW_TURNS_DEG`, then by each quarter turn, each view with its own
    stride-8 lattice. A view samples the map at half its cell spacing and
    combines the samples class-aware (``supersampled_classes``),
    so walls break into fine steps. None of the views is the map as given, so
    a map and a turned copy of it are judged through equally resampled views:
    QualityNet judges staircases harsher than straight walls, and while the
    map's own view was pooled, turning a real map by 17 to 120 degrees lowered
    its score by up to 0.12 (0.2 for a 0.1 m map). A quarter turn of the map
    permutes the views, so its score is the same and its region map turns with
    it. With a network invariant to quarter turns (``quality-v1``, see
    :class:`~quality.net.QualityNetP4`) the four quarter turns of a view are
    judged alike, so each view is judged once: 4 passes instead of 16, the
    same score. ``fragments``, ``fragment_good`` and ``positions`` are the seed's: the
    qualifying fragments of the map as given, with the network's P(good) for
    each (what fragment accuracy is measured on).

    >>> empty = OccupancyGrid.from_trinary(np.full((40, 40), -1), 0.05)
    >>> r = score(empty)
    >>> r.score, r.fragments, bool(np.isnan(r.region).all())
    (None, 0, True)
    """
    m = _as_model(model)
    g = to_model_resolution(grid, m.resolution_m)
    total, count = np.zeros(g.shape, np.float32), np.zeros(g.shape, np.float32)
    pooled: list[np.ndarray] = []
    for deg in VIEW_TURNS_DEG:
        classes, canvas, pose = turned_view(grid, math.radians(deg), m.resolution_m)
        # Region sums per 8 x 8 block of the view (its sides are multiples of 8, so the blocks
        # of its quarter turns line up): 64 times less memory than per cell.
        blocks = GridSpec(
            (canvas.shape[0] // EVAL_STEP, canvas.shape[1] // EVAL_STEP),
            canvas.resolution_m * EVAL_STEP,
            canvas.origin,
        )
        view_total, view_count = np.zeros(blocks.shape), np.zeros(blocks.shape)
        prob = _CLASS_PROB[classes]
        needed = qualifying_masks(classes != UNKNOWN_CLASS, classes == OCCUPIED_CLASS, step=EVAL_STEP)
        # The view's quarter turns. A network invariant to them (quality-v1) judges each the same,
        # so one pass stands for all four: the score and the region map are the same means.
        for k in range(1 if m.net.quarter_turn_invariant else 4):
            turned_prob = np.rot90(prob, k)
            pos, good = _lattice_good(m, turned_prob, np.rot90(needed, k), tile_outputs)
            turned_blocks = (turned_prob.shape[0] // EVAL_STEP, turned_prob.shape[1] // EVAL_STEP)
            t, c = region_sums(good, pos, turned_blocks, step=EVAL_STEP)
            view_total += np.rot90(t, -k)
            view_count += np.rot90(c, -k)
            pooled.append(good)
        back = pose.inverse()  # the view's frame in the map's
        total += warp_values(view_total.astype(np.float32), blocks, g.spec, back)
        count += warp_values(view_count.astype(np.float32), blocks, g.spec, back)
    own_pos, own_good = lattice_good(m, g, tile_outputs=tile_outputs)
    region = region_on_grid(mean_or_nan(total, count), g.spec, grid.spec)
    all_good = np.concatenate(pooled)
    overall = float(all_good.astype(np.float64).mean()) if len(all_good) else None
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

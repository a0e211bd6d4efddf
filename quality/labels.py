"""Auto-labels from the truth: a local picture distance per fragment, and a good/poor label.

The seed labelled fragments by hand; here the label comes from the true map,
as the seed's future work proposes. For a fragment window w of a map m and its
world-aligned truth t, the local quality figure is ψ restricted to the window
(DESIGN.md's ψ, four directed class terms), minimised over small shifts δ of
the truth:

    ψ_loc(w) = min_δ Σ_c [ mean_{p ∈ w, m_c(p)} D(t_c)(p + δ)
                         + mean_{p ∈ w, t_c(p + δ), near_m(p)} D(m_c)(p) ]

* ``c`` runs over {occupied, free}; ``D(x)`` is the L1 distance (cells) to
  the nearest cell of ``x`` anywhere in the map (not only in the window, so a
  wall just outside the window is found), capped at the fragment size so that
  one wild cell cannot dominate; a term with no cells is 0.
* ``near_m(p)``: the truth is only asked about cells within
  :data:`TRUTH_REACH_CELLS` of a cell the map knows. A hole in an observed wall
  is penalised, unexplored space beyond the map's frontier is not: a fragment
  cannot show what was never seen, and coverage is not local quality.
* ``δ`` ranges over ``[-S, S]^2`` with ``S =`` :data:`MAX_SHIFT_CELLS`. Global
  drift moves a locally perfect fragment a few cells off its truth; without the
  search such a fragment would be "poor" although it looks exactly like a good
  one. The search makes labels measure local consistency (noise, doubled or
  blurred walls, holes, speckle) instead. ``max_shift_cells=0`` turns it off.

A fragment is *good* when ``ψ_loc <=`` :data:`GOOD_PSI_CELLS`. The window w is the
central 26 x 26 of the 32 x 32 fragment, the cells QualityNet sees (its
receptive field; see :mod:`quality.net`): a label must judge what the network
can see. The threshold is
calibrated on noise-free simulated maps (at least 95 % of their fragments must
be good); ``docs/quality.md`` gives the calibration and the share of good
labels per noise level. Every window's ψ_loc comes from box sums of
distance-transform products, so labelling costs O((2S+1)^2 H W), with no
per-fragment loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping import GridMismatchError, OccupancyGrid
from quality.fragments import (
    EVAL_STEP,
    FRAGMENT_CELLS,
    MODEL_RESOLUTION_M,
    RECEPTIVE_CELLS,
    VIEW_OFFSET,
    FragmentFilter,
    box_sums,
    extract,
    lattice_positions,
    qualifying_windows,
    region_mean,
    region_on_grid,
    to_model_resolution,
)
from quality.metrics import CLASSES, l1_distance_to

#: Largest shift (cells, each axis) of the truth searched when labelling.
MAX_SHIFT_CELLS = 2
#: Truth cells farther than this (L1, cells) from every known map cell are not asked about.
TRUTH_REACH_CELLS = 2
#: A fragment is good when its local ψ (cells) is at most this (calibration: docs/quality.md).
GOOD_PSI_CELLS = 1.5


@dataclass(frozen=True)
class LabelConfig:
    """How fragments are labelled; the defaults are the project's documented choice."""

    max_shift_cells: int = MAX_SHIFT_CELLS
    truth_reach_cells: int = TRUTH_REACH_CELLS
    good_psi_cells: float = GOOD_PSI_CELLS
    size: int = FRAGMENT_CELLS
    view_cells: int = RECEPTIVE_CELLS
    view_offset: int = VIEW_OFFSET


@dataclass(frozen=True)
class LabelledFragments:
    """Fragments of one map with their truth, local ψ and label.

    ``map`` and ``truth`` are ``(N, size, size)`` float32 occupancy
    probabilities (0.5 unknown), row 0 at the bottom as in the grids;
    ``psi_local`` is ``(N,)`` float32 in cells; ``good`` ``(N,)`` bool;
    ``positions`` ``(N, 2)`` the first (row, col) of each window.
    """

    map: np.ndarray
    truth: np.ndarray
    psi_local: np.ndarray
    good: np.ndarray
    positions: np.ndarray

    def __len__(self) -> int:
        return int(self.good.shape[0])


def _shifted(a: np.ndarray, dr: int, dc: int, fill) -> np.ndarray:
    """``out[p] = a[p + (dr, dc)]``, with ``fill`` where that falls outside ``a``."""
    h, w = a.shape
    k = max(abs(dr), abs(dc))
    if k == 0:
        return a
    padded = np.pad(a, k, constant_values=fill)
    return padded[k + dr : k + dr + h, k + dc : k + dc + w]


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0.5)


def local_psi(
    grid: OccupancyGrid, grid_true: OccupancyGrid, config: LabelConfig = LabelConfig()
) -> np.ndarray:
    """ψ_loc (cells) of every ``view x view`` window, as ``(H - view + 1, W - view + 1)`` float32.

    Index ``[r, c]`` is the window whose first cell is (r, c); a fragment at
    (r, c) is judged by the window at (r + view_offset, c + view_offset).

    See the module docstring for the definition. Both grids must share one grid.

    >>> t = OccupancyGrid.from_trinary(np.where(np.arange(40)[None, :] % 10 == 0, 100, 0).repeat(40, 0), 0.05)
    >>> float(local_psi(t, t).max())
    0.0
    """
    if grid.shape != grid_true.shape or not np.isclose(grid.resolution_m, grid_true.resolution_m):
        raise GridMismatchError(
            f"map {grid.shape} at {grid.resolution_m} m and truth {grid_true.shape} at "
            f"{grid_true.resolution_m} m must share one grid (resample the map onto the truth's grid)"
        )
    size, cap = config.view_cells, float(config.size)
    near = l1_distance_to(grid.known) <= config.truth_reach_cells
    map_masks = {c: getattr(grid, c) for c in CLASSES}
    true_masks = {c: getattr(grid_true, c) for c in CLASSES}
    # Distances are computed once and shifted: D(t_c)(p + δ) is a shifted D(t_c).
    d_true = {c: np.minimum(l1_distance_to(true_masks[c]), cap) for c in CLASSES}
    d_map = {c: np.minimum(l1_distance_to(map_masks[c]), cap) for c in CLASSES}
    n_map = {c: box_sums(map_masks[c], size) for c in CLASSES}
    best = None
    s = config.max_shift_cells
    for dr in range(-s, s + 1):
        for dc in range(-s, s + 1):
            psi = 0.0
            for c in CLASSES:
                m_to_t = box_sums(map_masks[c] * _shifted(d_true[c], dr, dc, cap), size)
                t_c = _shifted(true_masks[c], dr, dc, False) & near
                t_to_m = box_sums(t_c * d_map[c], size)
                psi = psi + _ratio(m_to_t, n_map[c]) + _ratio(t_to_m, box_sums(t_c, size))
            best = psi if best is None else np.minimum(best, psi)
    return best.astype(np.float32)


def label_fragments(
    grid: OccupancyGrid,
    grid_true: OccupancyGrid,
    positions: np.ndarray,
    config: LabelConfig = LabelConfig(),
) -> LabelledFragments:
    """Label the fragments of ``grid`` at ``positions`` against its world-aligned truth.

    A pure function: no randomness, no I/O. ``positions`` are window first
    cells, e.g. from :func:`quality.fragments.random_positions` (training) or
    :func:`quality.fragments.lattice_positions` (evaluation).

    >>> t = OccupancyGrid.from_trinary(np.where(np.arange(40)[None, :] % 10 == 0, 100, 0).repeat(40, 0), 0.05)
    >>> lab = label_fragments(t, t, np.array([[0, 0], [8, 8]]))
    >>> len(lab), lab.good.tolist(), lab.map.shape
    (2, [True, True], (2, 32, 32))
    """
    pos = np.asarray(positions, np.int64).reshape(-1, 2)
    psi_all = local_psi(grid, grid_true, config)
    o = config.view_offset
    psi = psi_all[pos[:, 0] + o, pos[:, 1] + o] if len(pos) else np.zeros(0, np.float32)
    return LabelledFragments(
        map=extract(grid.prob, pos, config.size),
        truth=extract(grid_true.prob, pos, config.size),
        psi_local=psi,
        good=psi <= config.good_psi_cells,
        positions=pos,
    )


def true_region_quality(
    grid: OccupancyGrid,
    grid_true: OccupancyGrid,
    *,
    config: LabelConfig = LabelConfig(),
    resolution_m: float = MODEL_RESOLUTION_M,
) -> np.ndarray:
    """Region quality from the truth: per cell of ``grid``, the share of covering fragments labelled good.

    The truth-based counterpart of :attr:`quality.score.QualityReport.region`:
    the same qualifying stride-8 fragments at the model resolution, but each
    weighted by its auto-label (1 good, 0 poor) instead of the network's
    P(good). Returns float32 ``(H, W)`` on ``grid``'s own cells, NaN where no
    qualifying fragment covers a cell. ``grid`` must lie on ``grid_true``'s grid.
    """
    g, t = to_model_resolution(grid, resolution_m), to_model_resolution(grid_true, resolution_m)
    pos = lattice_positions(qualifying_windows(g, FragmentFilter(size=config.size)), EVAL_STEP)
    labels = label_fragments(g, t, pos, config)
    region = region_mean(labels.good.astype(np.float64), pos, g.shape, config.size)
    return region_on_grid(region, g.spec, grid.spec)

"""Auto-labels from the truth: a local picture distance per fragment, and a good/poor label.

The seed labelled fragments by hand; here the label comes from the true map,
as the seed's future work proposes. For a fragment window w of a map m, its
world-aligned truth t and a small rigid motion T of the window (a shift δ,
then a turn θ about the window's centre c), the local quality figure is ψ
restricted to the window (DESIGN.md's ψ, four directed class terms),
minimised over the motions:

    ψ_loc(w) = min_{θ, δ} Σ_c [ mean_{p ∈ w, m_c(p)} D(t_c)(T p)
                              + mean_{p ∈ w, t_c(T p), near_m(p)} D(m_c)(p) ]
    T p = c + R_θ (p + δ - c),   sampled at the nearest cell

* ``c`` runs over {occupied, free}; ``D(x)`` is the L1 distance (cells) to
  the nearest cell of ``x`` anywhere in its map (not only in the window, so a
  wall just outside the window is found), capped at the fragment size so that
  one wild cell cannot dominate; a term with no cells is 0. Outside the truth,
  ``t_c`` is empty and ``D`` is the cap.
* ``near_m(p)``: the truth is only asked about cells within
  :data:`TRUTH_REACH_CELLS` of a cell the map knows. A hole in an observed wall
  is penalised, unexplored space beyond the map's frontier is not: a fragment
  cannot show what was never seen, and coverage is not local quality.
* ``δ`` ranges over ``[-S, S]^2`` with ``S =`` :data:`MAX_SHIFT_CELLS`, ``θ``
  over ``-Θ..Θ`` in steps of :data:`TURN_STEP_DEG` with ``Θ =``
  :data:`MAX_TURN_DEG`. Drift, or a SLAM map's misplaced piece, moves and
  turns a locally perfect fragment off its truth; without the search such a
  fragment would be "poor" although it looks exactly like a good one. A
  misplacement is for alignment and cross-map consistency to judge, not a
  26 x 26 view, so the search makes labels measure local consistency (noise,
  doubled or blurred walls, holes, speckle) instead.
  ``max_shift_cells=0, max_turn_deg=0`` turns it off.

A fragment is *good* when ``ψ_loc <=`` :data:`GOOD_PSI_CELLS`. The window w is
the central 26 x 26 of the 32 x 32 fragment, the cells QualityNet sees (its
receptive field; see :mod:`quality.net`): a label must judge what the network
can see. The threshold is calibrated on noise-free simulated maps (at least
95 % of their fragments must be good); ``docs/quality.md`` gives the
calibration, the search's effect and the share of good labels per noise level.

All fragments are labelled at once: for each turn, one gather samples the truth
under every fragment's turned window, and FFT correlations with the map's
windows give every shift's sums together (``O(N · turns · P² log P)`` for N
fragments and ``P = view + 2S``), with no per-fragment loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mapping import ConfigError, GridMismatchError, OccupancyGrid
from quality.fragments import (
    EVAL_STEP,
    FRAGMENT_CELLS,
    MODEL_RESOLUTION_M,
    RECEPTIVE_CELLS,
    VIEW_OFFSET,
    FragmentFilter,
    extract,
    lattice_positions,
    qualifying_windows,
    region_mean,
    region_on_grid,
    to_model_resolution,
)
from quality.metrics import CLASSES, l1_distance_to

#: Largest shift (cells, each axis) of a window searched when labelling: 0.6 m at the model's
#: 0.05 m, so that a crisp piece a SLAM map misplaced as a whole is judged by its local consistency.
MAX_SHIFT_CELLS = 12
#: Largest turn (degrees, either way) of a window about its centre searched when labelling.
MAX_TURN_DEG = 15.0
#: Step of the turn search (degrees): a window's corners move about one cell per step.
TURN_STEP_DEG = 3.0
#: Truth cells farther than this (L1, cells) from every known map cell are not asked about.
TRUTH_REACH_CELLS = 2
#: A fragment is good when its local ψ (cells) is at most this (calibration: docs/quality.md).
GOOD_PSI_CELLS = 1.5
#: Fragments labelled together (bounds memory: about 0.3 MB per fragment with the default search).
_CHUNK = 256


@dataclass(frozen=True)
class LabelConfig:
    """How fragments are labelled; the defaults are the project's documented choice."""

    max_shift_cells: int = MAX_SHIFT_CELLS
    max_turn_deg: float = MAX_TURN_DEG
    turn_step_deg: float = TURN_STEP_DEG
    truth_reach_cells: int = TRUTH_REACH_CELLS
    good_psi_cells: float = GOOD_PSI_CELLS
    size: int = FRAGMENT_CELLS
    view_cells: int = RECEPTIVE_CELLS
    view_offset: int = VIEW_OFFSET

    def __post_init__(self) -> None:
        if not (0 <= self.view_offset and self.view_offset + self.view_cells <= self.size):
            raise ConfigError(
                f"the view (offset {self.view_offset!r}, {self.view_cells!r} cells) must lie inside "
                f"the {self.size!r}-cell fragment"
            )
        if not 0 <= self.max_shift_cells <= self.size:
            raise ConfigError(
                f"max_shift_cells must be in 0..{self.size}, got max_shift_cells={self.max_shift_cells!r}"
            )
        if not (0 <= self.max_turn_deg <= 45 and self.turn_step_deg > 0):
            raise ConfigError(
                f"max_turn_deg must be in [0, 45] and turn_step_deg > 0, got "
                f"max_turn_deg={self.max_turn_deg!r}, turn_step_deg={self.turn_step_deg!r}"
            )

    def turns_rad(self) -> np.ndarray:
        """The turns searched, symmetric about 0 (0 always included)."""
        k = math.floor(self.max_turn_deg / self.turn_step_deg + 1e-9)
        return np.deg2rad(np.arange(-k, k + 1) * self.turn_step_deg)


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


def _turned_offsets(theta_rad: float, view: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets from a window's first cell of the cells under its search patch turned by θ.

    Patch cell (y, x) is window cell (y - shift, x - shift); turned about the
    window's centre and rounded to the nearest cell. The centre's fractional
    part is the same for every window, so one pattern serves all of them.
    At θ = 0 the pattern is the patch itself.
    """
    half = (view - 1) / 2.0
    d = np.arange(view + 2 * shift, dtype=np.float64) - shift - half
    dr, dc = np.meshgrid(d, d, indexing="ij")
    cos, sin = math.cos(theta_rad), math.sin(theta_rad)
    rows = np.floor(half + cos * dr - sin * dc + 0.5).astype(np.int64)
    cols = np.floor(half + sin * dr + cos * dc + 0.5).astype(np.int64)
    return rows, cols


class _Correlator:
    """``out[n, i, j] = Σ_yx template[n, y, x] · patch[n, y + i, x + j]`` for every shift, by FFT.

    Templates are transformed once and correlated with many patches of side
    ``side``; the circular correlation has no wrap-around on the ``side -
    view + 1`` shifts kept.
    """

    def __init__(self, side: int, shifts: int) -> None:
        from scipy import fft as sfft  # 0.1-0.2 s to import: only once labels are made

        self.side, self.shifts, self._fft = side, shifts, sfft

    def spectrum(self, a: np.ndarray) -> np.ndarray:
        return self._fft.rfft2(a, s=(self.side, self.side), axes=(-2, -1))

    def __call__(self, patch_spectrum: np.ndarray, template_spectrum: np.ndarray) -> np.ndarray:
        full = self._fft.irfft2(
            patch_spectrum * template_spectrum.conj(), s=(self.side, self.side), axes=(-2, -1)
        )
        return full[:, : self.shifts, : self.shifts]


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0.5)


def local_psi(
    grid: OccupancyGrid,
    grid_true: OccupancyGrid,
    positions: np.ndarray,
    config: LabelConfig = LabelConfig(),
) -> np.ndarray:
    """ψ_loc (cells) of the fragments whose first cells are ``positions``, as ``(N,)`` float32.

    A fragment at (r, c) is judged by its view window, first cell
    (r + view_offset, c + view_offset). See the module docstring for the
    definition. Both grids must share one grid; fragments must lie inside it.

    >>> t = OccupancyGrid.from_trinary(np.where(np.arange(40)[None, :] % 10 == 0, 100, 0).repeat(40, 0), 0.05)
    >>> float(local_psi(t, t, np.array([[0, 0], [8, 8]])).max())
    0.0
    """
    if grid.shape != grid_true.shape or not np.isclose(grid.resolution_m, grid_true.resolution_m):
        raise GridMismatchError(
            f"map {grid.shape} at {grid.resolution_m} m and truth {grid_true.shape} at "
            f"{grid_true.resolution_m} m must share one grid (resample the map onto the truth's grid)"
        )
    pos = np.asarray(positions, np.int64).reshape(-1, 2)
    h, w = grid.shape
    if len(pos) and (pos.min() < 0 or (pos + config.size > (h, w)).any()):
        raise ValueError(f"fragment positions must lie inside the {h} x {w} grid")
    view, shift, cap = config.view_cells, config.max_shift_cells, float(config.size)
    first = pos + config.view_offset
    near = l1_distance_to(grid.known) <= config.truth_reach_cells
    # Map-side windows do not move: the templates of the correlations.
    templates = []
    for c in CLASSES:
        mask = getattr(grid, c)
        d_map = np.minimum(l1_distance_to(mask), cap)
        templates += [mask.astype(np.float64), near * d_map]
    templates.append(near.astype(np.float64))
    # Truth side, padded so that every turned patch stays inside: classes, then capped distances
    # (float32 to halve the memory of big maps; exact, as distances are integers).
    pad = 2 * (view + 2 * shift)
    truth = np.stack(
        [np.pad(getattr(grid_true, c).astype(np.float32), pad) for c in CLASSES]
        + [
            np.pad(
                np.minimum(l1_distance_to(getattr(grid_true, c)), cap).astype(np.float32),
                pad,
                constant_values=cap,
            )
            for c in CLASSES
        ]
    )
    patterns = [_turned_offsets(t, view, shift) for t in config.turns_rad()]
    corr = _Correlator(view + 2 * shift, 2 * shift + 1)
    out = np.empty(len(pos), np.float32)
    for s in range(0, len(pos), _CHUNK):
        f = first[s : s + _CHUNK]
        win = [extract(a, f, view).astype(np.float64) for a in templates]
        counts = [win[i].sum((1, 2))[:, None, None] for i in (0, 2)]
        m_occ, near_d_occ, m_free, near_d_free, near_win = (corr.spectrum(a) for a in win)
        best = np.full(len(f), np.inf)
        for rows, cols in patterns:
            patch = truth[:, f[:, 0, None, None] + rows + pad, f[:, 1, None, None] + cols + pad]
            q = corr.spectrum(patch.astype(np.float64))
            psi = 0.0
            for k, (m_k, near_d_k) in enumerate(((m_occ, near_d_occ), (m_free, near_d_free))):
                psi = psi + _ratio(corr(q[2 + k], m_k), counts[k])
                psi = psi + _ratio(corr(q[k], near_d_k), corr(q[k], near_win))
            best = np.minimum(best, psi.min(axis=(1, 2)))
        # FFT sums are exact to ~1e-12; rounding makes an exact match read exactly 0 (ψ >= 0).
        out[s : s + _CHUNK] = np.abs(np.round(best, 6))
    return out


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
    psi = local_psi(grid, grid_true, pos, config)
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
    the map's own qualifying stride-8 fragments at the model resolution (the
    seed's lattice; ``score`` pools turned views instead), each weighted by
    its auto-label (1 good, 0 poor) instead of the network's P(good).
    Returns float32 ``(H, W)`` on ``grid``'s own cells, NaN where no
    qualifying fragment covers a cell. ``grid`` must lie on ``grid_true``'s grid.
    """
    g, t = to_model_resolution(grid, resolution_m), to_model_resolution(grid_true, resolution_m)
    pos = lattice_positions(qualifying_windows(g, FragmentFilter(size=config.size)), EVAL_STEP)
    labels = label_fragments(g, t, pos, config)
    region = region_mean(labels.good.astype(np.float64), pos, g.shape, config.size)
    return region_on_grid(region, g.spec, grid.spec)

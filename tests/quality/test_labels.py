"""Auto-labels: local ψ against a per-window reference, the shift search, and the region map."""

import cv2
import numpy as np
import pytest

from mapping import OccupancyGrid
from quality.labels import GOOD_PSI_CELLS, LabelConfig, label_fragments, local_psi, true_region_quality
from quality.metrics import CLASSES, l1_distance_to


def cv2_turn(prob, angle_deg):
    """``prob`` turned about its centre by nearest cell (unknown outside)."""
    h, w = prob.shape
    m = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle_deg, 1.0)
    return cv2.warpAffine(prob, m, (w, h), flags=cv2.INTER_NEAREST, borderValue=0.5)


def rooms(shape=(64, 72), pitch=12):
    r, c = np.indices(shape)
    data = np.where((r % pitch == 0) | (c % pitch == 0), 100, 0)
    data[:, :2] = -1
    return OccupancyGrid.from_trinary(data, 0.05)


def every_window(grid, cfg=None):
    """The first cells of every fragment of ``grid``, in row-major order, and the window grid's shape."""
    cfg = cfg or LabelConfig()
    rows, cols = grid.shape[0] - cfg.size + 1, grid.shape[1] - cfg.size + 1
    return np.indices((rows, cols)).reshape(2, -1).T, (rows, cols)


def local_psi_reference(grid, truth, cfg, positions):
    """The documented definition, one window, one turn and one shift at a time."""
    v, s, cap, o = cfg.view_cells, cfg.max_shift_cells, float(cfg.size), cfg.view_offset
    h, w = grid.shape
    near = l1_distance_to(grid.known) <= cfg.truth_reach_cells
    d_true = {c: np.minimum(l1_distance_to(getattr(truth, c)), cap) for c in CLASSES}
    d_map = {c: np.minimum(l1_distance_to(getattr(grid, c)), cap) for c in CLASSES}
    out = []
    for r0, c0 in positions + o:
        p_r, p_c = np.mgrid[r0 : r0 + v, c0 : c0 + v].astype(float)
        centre = (r0 + (v - 1) / 2, c0 + (v - 1) / 2)
        best = np.inf
        for theta in cfg.turns_rad():
            for dr in range(-s, s + 1):
                for dc in range(-s, s + 1):
                    # T p = c + R (p + δ - c), at the nearest cell; outside the truth: no cells, the cap.
                    y, x = p_r + dr - centre[0], p_c + dc - centre[1]
                    tr = np.floor(centre[0] + np.cos(theta) * y - np.sin(theta) * x + 0.5).astype(int)
                    tc = np.floor(centre[1] + np.sin(theta) * y + np.cos(theta) * x + 0.5).astype(int)
                    inside = (tr >= 0) & (tr < h) & (tc >= 0) & (tc < w)
                    tr, tc = np.clip(tr, 0, h - 1), np.clip(tc, 0, w - 1)
                    psi = 0.0
                    for k in CLASSES:
                        m = getattr(grid, k)[r0 : r0 + v, c0 : c0 + v]
                        dt = np.where(inside, d_true[k][tr, tc], cap)
                        t = inside & getattr(truth, k)[tr, tc] & near[r0 : r0 + v, c0 : c0 + v]
                        if m.any():
                            psi += dt[m].mean()
                        if t.any():
                            psi += d_map[k][r0 : r0 + v, c0 : c0 + v][t].mean()
                    best = min(best, psi)
        out.append(best)
    return np.array(out)


@pytest.mark.parametrize("max_turn_deg", [0.0, 20.0])
def test_local_psi_matches_reference(max_turn_deg):
    rng = np.random.default_rng(0)
    truth = rooms((40, 42), pitch=9)
    data = truth.trinary().astype(int)
    flip = rng.random(data.shape) < 0.05
    data[flip & (data == 0)] = 100
    data[:, 34:] = -1  # unexplored strip: the truth there must not be asked about
    grid = OccupancyGrid.from_trinary(np.roll(data, 1, axis=0), 0.05)
    cfg = LabelConfig(
        max_shift_cells=2, max_turn_deg=max_turn_deg, turn_step_deg=10.0, view_cells=8, size=10, view_offset=1
    )
    pos, _ = every_window(grid, cfg)
    got = local_psi(grid, truth, pos, cfg)
    want = local_psi_reference(grid, truth, cfg, pos)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_turn_search_forgives_a_turned_window():
    t = rooms((96, 96), pitch=24)
    turned = OccupancyGrid.from_prob(cv2_turn(t.prob, 9.0), 0.05)
    pos = np.array([[32, 32], [40, 24]])
    plain = local_psi(turned, t, pos, LabelConfig(max_shift_cells=2, max_turn_deg=0.0))
    searched = local_psi(turned, t, pos, LabelConfig(max_shift_cells=2, max_turn_deg=12.0))
    assert (searched < GOOD_PSI_CELLS).all() and (plain > searched).all()


def test_identical_maps_are_perfect_and_good():
    t = rooms()
    assert float(local_psi(t, t, every_window(t)[0]).max()) == 0.0
    lab = label_fragments(t, t, np.array([[0, 0], [8, 16], [24, 24]]))
    assert lab.good.all() and (lab.psi_local == 0).all()
    assert lab.map.shape == lab.truth.shape == (3, 32, 32)


def test_shift_search_forgives_drift_but_not_noise():
    t = rooms()
    drifted = OccupancyGrid(np.roll(t.logodds, (2, -1), axis=(0, 1)), 0.05)
    pos, shape = every_window(t)
    interior = (slice(4, -4), slice(4, -4))
    assert float(local_psi(drifted, t, pos).reshape(shape)[interior].max()) == 0.0
    no_search = local_psi(drifted, t, pos, LabelConfig(max_shift_cells=0, max_turn_deg=0.0)).reshape(shape)
    assert float(no_search[interior].min()) > GOOD_PSI_CELLS
    rng = np.random.default_rng(1)
    t = rooms(pitch=20)
    noisy = t.trinary().astype(int)
    noisy[(rng.random(noisy.shape) < 0.1) & (noisy == 0)] = 100  # speckle no shift can explain
    psi_noisy = local_psi(OccupancyGrid.from_trinary(noisy, 0.05), t, every_window(t)[0])
    assert float(np.median(psi_noisy)) > GOOD_PSI_CELLS


def test_unexplored_truth_is_not_penalised():
    t = rooms()
    data = t.trinary().astype(int)
    data[:, 40:] = -1  # the robot never went there
    partial = OccupancyGrid.from_trinary(data, 0.05)
    pos, shape = every_window(t)
    psi = local_psi(partial, t, pos).reshape(shape)
    # Views (3 cells into each fragment) straddling the frontier judge only what was seen (and its rim).
    assert float(psi[:, 17:27].max()) < GOOD_PSI_CELLS


def test_mismatched_grids_are_refused():
    from mapping import GridMismatchError

    with pytest.raises(GridMismatchError):
        local_psi(rooms((64, 64)), rooms((64, 72)), np.zeros((1, 2), int))


def test_true_region_quality_on_own_cells():
    t = rooms()
    region = true_region_quality(t, t)
    assert region.shape == t.shape and region.dtype == np.float32
    assert np.nanmin(region) == 1.0
    coarse = OccupancyGrid.from_trinary(rooms((32, 36), pitch=6).trinary(), 0.1)
    r2 = true_region_quality(coarse, coarse)
    assert r2.shape == coarse.shape
    empty = OccupancyGrid.from_trinary(np.full((40, 40), -1), 0.05)
    assert np.isnan(true_region_quality(empty, empty)).all()

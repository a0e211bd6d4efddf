"""Auto-labels: local ψ against a per-window reference, the shift search, and the region map."""

import numpy as np
import pytest

from mapping import OccupancyGrid
from quality.labels import GOOD_PSI_CELLS, LabelConfig, label_fragments, local_psi, true_region_quality
from quality.metrics import CLASSES, l1_distance_to


def rooms(shape=(64, 72), pitch=12):
    r, c = np.indices(shape)
    data = np.where((r % pitch == 0) | (c % pitch == 0), 100, 0)
    data[:, :2] = -1
    return OccupancyGrid.from_trinary(data, 0.05)


def local_psi_reference(grid, truth, cfg):
    """The documented definition, one window and one shift at a time."""
    v, s, cap = cfg.view_cells, cfg.max_shift_cells, float(cfg.size)
    h, w = grid.shape
    near = l1_distance_to(grid.known) <= cfg.truth_reach_cells
    d_true = {c: np.minimum(l1_distance_to(getattr(truth, c)), cap) for c in CLASSES}
    d_map = {c: np.minimum(l1_distance_to(getattr(grid, c)), cap) for c in CLASSES}
    out = np.full((h - v + 1, w - v + 1), np.inf)
    for r in range(h - v + 1):
        for c in range(w - v + 1):
            for dr in range(-s, s + 1):
                for dc in range(-s, s + 1):
                    psi = 0.0
                    for k in CLASSES:
                        m = getattr(grid, k)[r : r + v, c : c + v]
                        # The truth shifted by (dr, dc); outside the map it has no cells and distance cap.
                        rr, cc = np.arange(r, r + v) + dr, np.arange(c, c + v) + dc
                        inside = ((rr >= 0) & (rr < h))[:, None] & ((cc >= 0) & (cc < w))[None, :]
                        rr_c, cc_c = np.clip(rr, 0, h - 1), np.clip(cc, 0, w - 1)
                        dt = np.where(inside, d_true[k][np.ix_(rr_c, cc_c)], cap)
                        t = inside & getattr(truth, k)[np.ix_(rr_c, cc_c)] & near[r : r + v, c : c + v]
                        if m.any():
                            psi += dt[m].mean()
                        if t.any():
                            psi += d_map[k][r : r + v, c : c + v][t].mean()
                    out[r, c] = min(out[r, c], psi)
    return out


def test_local_psi_matches_reference():
    rng = np.random.default_rng(0)
    truth = rooms((36, 38), pitch=9)
    data = truth.trinary().astype(int)
    flip = rng.random(data.shape) < 0.05
    data[flip & (data == 0)] = 100
    data[:, 30:] = -1  # unexplored strip: the truth there must not be asked about
    grid = OccupancyGrid.from_trinary(np.roll(data, 1, axis=0), 0.05)
    cfg = LabelConfig(max_shift_cells=1, view_cells=8, size=10)
    got = local_psi(grid, truth, cfg)
    want = local_psi_reference(grid, truth, cfg)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_identical_maps_are_perfect_and_good():
    t = rooms()
    assert float(local_psi(t, t).max()) == 0.0
    lab = label_fragments(t, t, np.array([[0, 0], [8, 16], [24, 24]]))
    assert lab.good.all() and (lab.psi_local == 0).all()
    assert lab.map.shape == lab.truth.shape == (3, 32, 32)


def test_shift_search_forgives_drift_but_not_noise():
    t = rooms()
    drifted = OccupancyGrid(np.roll(t.logodds, (2, -1), axis=(0, 1)), 0.05)
    interior = (slice(4, -4), slice(4, -4))
    assert float(local_psi(drifted, t)[interior].max()) == 0.0
    no_search = local_psi(drifted, t, LabelConfig(max_shift_cells=0))
    assert float(no_search[interior].min()) > GOOD_PSI_CELLS
    rng = np.random.default_rng(1)
    t = rooms(pitch=20)
    noisy = t.trinary().astype(int)
    noisy[(rng.random(noisy.shape) < 0.1) & (noisy == 0)] = 100  # speckle no shift can explain
    psi_noisy = local_psi(OccupancyGrid.from_trinary(noisy, 0.05), t)
    assert float(np.median(psi_noisy)) > GOOD_PSI_CELLS


def test_unexplored_truth_is_not_penalised():
    t = rooms()
    data = t.trinary().astype(int)
    data[:, 40:] = -1  # the robot never went there
    partial = OccupancyGrid.from_trinary(data, 0.05)
    psi = local_psi(partial, t)
    # Windows straddling the frontier judge only what was seen (and its 2-cell rim).
    assert float(psi[:, 20:30].max()) < GOOD_PSI_CELLS


def test_mismatched_grids_are_refused():
    from mapping import GridMismatchError

    with pytest.raises(GridMismatchError):
        local_psi(rooms((64, 64)), rooms((64, 72)))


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

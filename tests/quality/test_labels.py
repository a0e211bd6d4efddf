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


def speckled(truth, share, seed):
    """``truth`` with a random ``share`` of its free cells turned occupied (speckle no shift explains)."""
    rng = np.random.default_rng(seed)
    data = truth.trinary().astype(int)
    data[(rng.random(data.shape) < share) & (data == 0)] = 100
    return OccupancyGrid.from_trinary(data, truth.resolution_m)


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


def test_label_defaults_are_the_documented_ones():
    """docs/quality.md: good when ψ_loc <= 1.5 cells (calibrated there: 97.9 % of noise-free fragments
    good, >= 95 % asked for); shifts up to 12 cells and turns up to 15 degrees in 3 degree steps, truth
    asked within 2 cells of a known map cell; the window is the central 26 x 26 of the 32 x 32 fragment."""
    from quality.labels import MAX_SHIFT_CELLS, MAX_TURN_DEG, TRUTH_REACH_CELLS, TURN_STEP_DEG

    assert GOOD_PSI_CELLS == 1.5
    assert (MAX_SHIFT_CELLS, MAX_TURN_DEG, TURN_STEP_DEG, TRUTH_REACH_CELLS) == (12, 15.0, 3.0, 2)
    cfg = LabelConfig()
    assert (cfg.good_psi_cells, cfg.max_shift_cells, cfg.max_turn_deg, cfg.turn_step_deg) == (
        1.5,
        12,
        15.0,
        3.0,
    )
    assert (cfg.truth_reach_cells, cfg.size, cfg.view_cells, cfg.view_offset) == (2, 32, 26, 3)


def test_turns_are_symmetric_steps_including_zero():
    assert LabelConfig(max_turn_deg=0.0).turns_rad().tolist() == [0.0]
    np.testing.assert_allclose(np.rad2deg(LabelConfig().turns_rad()), np.arange(-15, 16, 3))
    np.testing.assert_allclose(
        np.rad2deg(LabelConfig(max_turn_deg=7.0, turn_step_deg=3.0).turns_rad()), [-6, -3, 0, 3, 6]
    )
    # A bound that is a whole number of steps is included despite float error (0.3 / 0.1 < 3).
    np.testing.assert_allclose(
        np.rad2deg(LabelConfig(max_turn_deg=0.3, turn_step_deg=0.1).turns_rad()),
        [-0.3, -0.2, -0.1, 0, 0.1, 0.2, 0.3],
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(view_offset=-1), "must lie inside"),
        (dict(view_offset=7), "must lie inside"),
        (dict(view_cells=33, view_offset=0), "must lie inside"),
        (dict(max_shift_cells=-1), "max_shift_cells"),
        (dict(max_shift_cells=33), "max_shift_cells"),
        (dict(max_turn_deg=-1.0), "max_turn_deg"),
        (dict(max_turn_deg=45.5), "max_turn_deg"),
        (dict(turn_step_deg=0.0), "turn_step_deg"),
    ],
)
def test_bad_label_configs_are_refused(kwargs, match):
    from mapping import ConfigError

    with pytest.raises(ConfigError, match=match):
        LabelConfig(**kwargs)


def test_boundary_label_configs_are_accepted():
    LabelConfig(view_offset=6)  # 6 + 26 = 32: the view touches the far edge
    LabelConfig(max_shift_cells=32, max_turn_deg=45.0)
    LabelConfig(max_shift_cells=0, view_cells=32, view_offset=0)


def test_positions_outside_the_grid_are_refused():
    t = rooms((40, 40))
    for bad in ([[-1, 0]], [[0, 9]], [[9, 0]]):
        with pytest.raises(ValueError, match="inside the 40 x 40 grid"):
            local_psi(t, t, np.array(bad))
    assert local_psi(t, t, np.array([[8, 8]])).tolist() == [0.0]  # 8 + 32 = 40 fits
    assert local_psi(t, t, np.zeros((0, 2), int)).shape == (0,)
    with pytest.raises(Exception, match="share one grid"):
        local_psi(t, OccupancyGrid.from_trinary(t.trinary(), 0.1), np.zeros((1, 2), int))


def test_the_label_threshold_is_inclusive_and_moves_the_labels():
    """A speckled map: each fragment is good exactly when its ψ_loc is at most the threshold."""
    t = rooms(pitch=20)
    g = speckled(t, 0.03, seed=4)
    pos = np.array([[0, 0], [8, 16], [24, 24], [32, 40], [16, 8]])
    psi = local_psi(g, t, pos)
    assert len(set(psi.tolist())) == len(pos)  # distinct figures, so every cut below sorts them
    for cut in np.sort(psi):
        lab = label_fragments(g, t, pos, LabelConfig(good_psi_cells=float(cut)))
        assert lab.good.tolist() == (psi <= cut).tolist()
    np.testing.assert_array_equal(label_fragments(g, t, pos).good, psi <= GOOD_PSI_CELLS)
    lab = label_fragments(g, t, pos)
    assert len(lab) == 5 and lab.positions.tolist() == pos.tolist() and lab.psi_local.dtype == np.float32
    np.testing.assert_array_equal(lab.map[1], g.prob[8:40, 16:48])
    np.testing.assert_array_equal(lab.truth[3], t.prob[32:64, 40:72])


def test_noisier_maps_have_higher_local_psi():
    t = rooms(pitch=20)
    pos = every_window(t)[0][::37]
    means = [float(local_psi(speckled(t, p, seed=5), t, pos).mean()) for p in (0.0, 0.02, 0.08)]
    assert means[0] == 0.0 < means[1] < means[2]


def test_truth_reach_limits_what_the_truth_is_asked():
    """A wall the map never saw, 4 cells beyond what it knows, counts only when the reach covers it."""
    truth_data = np.zeros((40, 40), int)
    truth_data[:, 20] = 100
    truth_data[:, 0] = 100
    map_data = truth_data.copy()
    map_data[:, 16:] = -1  # the map knows columns 0-15 only
    t, g = OccupancyGrid.from_trinary(truth_data, 0.05), OccupancyGrid.from_trinary(map_data, 0.05)
    pos = np.array([[4, 4]])  # view: columns 7-32
    short = local_psi(g, t, pos, LabelConfig(max_shift_cells=0, truth_reach_cells=2))
    long = local_psi(g, t, pos, LabelConfig(max_shift_cells=0, truth_reach_cells=6))
    assert short[0] < long[0]


def test_true_region_quality_follows_the_labels_and_the_config():
    t = rooms((96, 96), pitch=16)
    g = speckled(t, 0.04, seed=6)
    region = true_region_quality(g, t)
    assert np.nanmean(region) < np.nanmean(true_region_quality(t, t)) == 1.0
    assert np.nanmin(region) < 1.0 and np.nanmax(region) <= 1.0
    # A laxer threshold calls every fragment good; a stricter one fewer than the default.
    lax = true_region_quality(g, t, config=LabelConfig(good_psi_cells=1000.0))
    strict = true_region_quality(g, t, config=LabelConfig(good_psi_cells=0.0))
    assert np.nanmin(lax) == 1.0 and np.nanmean(strict) < np.nanmean(region)
    np.testing.assert_array_equal(np.isnan(lax), np.isnan(region))


def test_true_region_quality_at_another_model_resolution():
    """At 0.1 m a 0.05 m map is judged on half as many cells: 32-cell fragments cover twice the span."""
    t = rooms((128, 128), pitch=20)
    g = speckled(t, 0.03, seed=7)
    fine, coarse = true_region_quality(g, t), true_region_quality(g, t, resolution_m=0.1)
    assert fine.shape == coarse.shape == g.shape
    assert not np.array_equal(np.isnan(fine), np.isnan(coarse)) or not np.allclose(
        np.nan_to_num(fine), np.nan_to_num(coarse)
    )


def test_true_region_quality_uses_the_configured_fragment_size():
    """An 18 x 18 known patch: no 32-cell fragment is 40 % known, 24-cell fragments (view 20) are."""
    data = np.full((64, 64), -1)
    data[10:28, 10:28] = rooms((18, 18), pitch=6).trinary()
    g = OccupancyGrid.from_trinary(data, 0.05)
    assert np.isnan(true_region_quality(g, g)).all()
    small = LabelConfig(size=24, view_cells=20, view_offset=2)
    region = true_region_quality(g, g, config=small)
    assert np.nanmin(region) == 1.0
    rows, cols = np.nonzero(np.isfinite(region))
    assert rows.min() >= 0 and rows.max() < 8 + 24 and cols.max() < 8 + 24  # from the 8-cell lattice


def test_label_fragments_uses_its_config_for_psi_and_fragment_size():
    t = rooms()
    drifted = OccupancyGrid(np.roll(t.logodds, (2, -1), axis=(0, 1)), 0.05)
    pos = np.array([[8, 8], [16, 24]])
    searched = label_fragments(drifted, t, pos)
    assert searched.good.all() and (searched.psi_local == 0).all()  # the default search forgives drift
    rigid = label_fragments(drifted, t, pos, LabelConfig(max_shift_cells=0))
    assert not rigid.good.any() and (rigid.psi_local > GOOD_PSI_CELLS).all()
    small = label_fragments(t, t, pos, LabelConfig(size=24, view_cells=20, view_offset=2))
    assert small.map.shape == small.truth.shape == (2, 24, 24)
    np.testing.assert_array_equal(small.truth[1], t.prob[16:40, 24:48])

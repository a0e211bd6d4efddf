"""Fragment filters and region averaging against brute-force references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping import GridSpec, OccupancyGrid, Pose2
from quality.fragments import (
    FragmentFilter,
    box_sums,
    extract,
    lattice_positions,
    qualifying_windows,
    random_positions,
    region_mean,
    region_on_grid,
    to_model_resolution,
)


def random_grid(rng, shape, p_unknown=0.4, p_occ=0.05, res=0.05):
    """Random trinary cells; ``p_unknown`` may vary by column (broadcast)."""
    u = rng.random(shape)
    data = np.where(u < p_unknown, -1, np.where(u < p_unknown + p_occ, 100, 0))
    return OccupancyGrid.from_trinary(data, res)


@settings(max_examples=30, deadline=None)
@given(h=st.integers(1, 40), w=st.integers(1, 40), size=st.integers(1, 12), seed=st.integers(0, 10**6))
def test_box_sums_match_brute_force(h, w, size, seed):
    v = np.random.default_rng(seed).random((h, w))
    got = box_sums(v, size)
    want = np.array(
        [[v[r : r + size, c : c + size].sum() for c in range(w - size + 1)] for r in range(h - size + 1)]
    ).reshape(max(h - size + 1, 0), max(w - size + 1, 0))
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-9)
    mask = v < 0.3  # boolean masks are counted exactly, in int32
    counts = box_sums(mask, size)
    assert counts.dtype == np.int32
    np.testing.assert_array_equal(counts, box_sums(mask.astype(np.float64), size))
    for step in (2, 3, 8):  # the windows on a lattice only, shape included
        np.testing.assert_array_equal(box_sums(mask, size, step=step), counts[::step, ::step])
        np.testing.assert_allclose(box_sums(v, size, step=step), want[::step, ::step], atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_qualifying_windows_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    # Unknown share rising across the map and occupied share varying by seed: some windows pass, some not.
    g = random_grid(rng, (70, 55), p_unknown=np.linspace(0.2, 0.9, 55)[None, :], p_occ=0.024 + 0.005 * seed)
    filt = FragmentFilter()
    got = qualifying_windows(g, filt)
    s = filt.size
    want = np.zeros_like(got)
    for r in range(got.shape[0]):
        for c in range(got.shape[1]):
            kn = g.known[r : r + s, c : c + s].mean()
            oc = g.occupied[r : r + s, c : c + s].mean()
            want[r, c] = kn >= filt.min_known_rate and oc >= filt.min_occupied_rate
    assert np.array_equal(got, want)
    assert 0 < want.sum() < want.size  # the case is not trivial


def test_threshold_exactly_met_qualifies():
    # 410 known of 1024 is < 0.4; 410 -> 0.40039 qualifies, 409 -> 0.3994 does not.
    for known, expect in ((410, True), (409, False)):
        data = np.full(32 * 32, -1)
        data[:known] = 0
        data[:26] = 100  # 26 / 1024 = 0.0254 occupied
        g = OccupancyGrid.from_trinary(data.reshape(32, 32), 0.05)
        assert bool(qualifying_windows(g)[0, 0]) is expect


def test_lattice_and_random_positions():
    q = np.zeros((20, 30), bool)
    q[0, 0] = q[8, 16] = q[3, 5] = True
    assert lattice_positions(q, 8).tolist() == [[0, 0], [8, 16]]
    a = random_positions(q, 2, np.random.default_rng(7))
    b = random_positions(q, 2, np.random.default_rng(7))
    assert np.array_equal(a, b) and len(a) == 2 and all(q[r, c] for r, c in a)
    assert len(random_positions(q, 10, np.random.default_rng(0))) == 3


def test_extract_windows():
    a = np.arange(100.0).reshape(10, 10)
    w = extract(a, np.array([[0, 0], [2, 3]]), size=4)
    assert np.array_equal(w[1], a[2:6, 3:7])
    assert extract(a, np.zeros((0, 2), int), size=32).shape == (0, 32, 32)


def test_region_mean_matches_brute_force():
    rng = np.random.default_rng(3)
    shape, size = (30, 37), 6
    pos = np.stack([rng.integers(0, 25, 40), rng.integers(0, 32, 40)], axis=1)
    vals = rng.random(40)
    got = region_mean(vals, pos, shape, size)
    total, count = np.zeros(shape), np.zeros(shape)
    for (r, c), v in zip(pos, vals, strict=True):
        total[r : r + size, c : c + size] += v
        count[r : r + size, c : c + size] += 1
    want = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.array_equal(np.isnan(got), count == 0)


@pytest.mark.parametrize("res", [0.025, 0.07])
def test_region_on_grid_follows_world_positions(res):
    g = OccupancyGrid(np.zeros((40, 60), np.float32), res, Pose2(1.0, -2.0, 0.3))
    m = to_model_resolution(g)
    region = np.arange(m.shape[0] * m.shape[1], dtype=np.float32).reshape(m.shape)
    out = region_on_grid(region, m.spec, g.spec)
    assert out.shape == g.shape
    # Each cell takes the value of the model-resolution cell under its centre.
    for r, c in [(0, 0), (17, 33), (39, 59)]:
        xy = g.spec.cell_to_world(np.array([r + 0.5, c + 0.5]))
        rr, cc = np.floor(m.spec.world_to_cell(xy)).astype(int)
        assert out[r, c] == region[rr, cc]


def test_region_on_grid_outside_is_nan():
    spec = GridSpec((10, 10), 0.05)
    out = region_on_grid(np.ones((5, 5), np.float32), GridSpec((5, 5), 0.05), spec)
    assert np.isnan(out[5:, :]).all() and (out[:5, :5] == 1).all()

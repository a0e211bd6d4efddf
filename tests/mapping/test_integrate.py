"""Vectorised scan integration against the per-ray Bresenham reference."""

import numpy as np
import pytest

from mapping import GridSpec, InverseSensorModel, OccupancyGrid, Pose2, integrate_scan
from mapping.integrate import beam_endpoints, trace_cells, trace_cells_reference


def _random_case(rng):
    spec = GridSpec(
        (int(rng.integers(5, 120)), int(rng.integers(5, 120))),
        float(rng.uniform(0.02, 0.2)),
        Pose2(*rng.uniform(-3, 3, 2), float(rng.uniform(-np.pi, np.pi))),
    )
    # Sensor anywhere, sometimes outside the grid; beams of any length, some past range_max.
    rc = rng.uniform(-5, np.array(spec.shape) + 5)
    pose = Pose2(*spec.cell_to_world(rc), float(rng.uniform(-np.pi, np.pi)))
    n = int(rng.integers(1, 400))
    ranges = rng.uniform(0.0, 7.0, n)
    ranges[rng.random(n) < 0.05] = np.nan
    return spec, pose, ranges, rng.uniform(-np.pi, np.pi, n)


@pytest.mark.parametrize("seed", range(40))
def test_same_cells_as_per_ray_bresenham(seed):
    rng = np.random.default_rng(seed)
    spec, pose, ranges, angles = _random_case(rng)
    ends, hit = beam_endpoints(ranges, angles, pose, 0.05, 6.0, free_limit_m=5.0)
    fast = trace_cells(spec, (pose.x, pose.y), ends, hit)
    ref = trace_cells_reference(spec, (pose.x, pose.y), ends, hit)
    assert np.array_equal(fast[0], ref[0])
    assert np.array_equal(fast[1], ref[1])


def test_free_along_occupied_at_hit_and_max_range_only_clears():
    g = OccupancyGrid.unknown(GridSpec((3, 12), 1.0))
    pose = Pose2(0.5, 1.5, 0.0)
    hit = integrate_scan(g, np.array([4.0]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=8.0)
    assert (hit.logodds[1] > 0).nonzero()[0].tolist() == [4]
    assert (hit.logodds[1] < 0).nonzero()[0].tolist() == [0, 1, 2, 3]
    miss = integrate_scan(
        g, np.array([np.inf]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=8.0, free_limit_m=6.0
    )
    assert (miss.logodds[1] > 0).sum() == 0
    assert (miss.logodds[1] < 0).nonzero()[0].tolist() == [0, 1, 2, 3, 4, 5, 6]


def test_short_beams_are_ignored_and_logodds_clamp():
    g = OccupancyGrid.unknown(GridSpec((3, 12), 1.0))
    pose = Pose2(0.5, 1.5, 0.0)
    assert integrate_scan(g, np.array([0.05]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=8.0) == g
    model = InverseSensorModel(logodds_occ=0.9, logodds_free=-0.4, logodds_min=-2.0, logodds_max=2.0)
    for _ in range(10):
        g = integrate_scan(
            g, np.array([4.0]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=8.0, model=model
        )
    assert g.logodds.max() == pytest.approx(2.0) and g.logodds.min() == pytest.approx(-2.0)


def test_cell_updated_once_per_scan_and_occupied_wins():
    g = OccupancyGrid.unknown(GridSpec((5, 5), 1.0))
    pose = Pose2(0.5, 2.5, 0.0)
    # Two beams share the first cells; the second ends where the first only passes.
    out = integrate_scan(
        g, np.array([3.0, 1.0]), np.array([0.0, 0.0]), pose, range_min_m=0.1, range_max_m=8.0
    )
    model = InverseSensorModel()
    assert out.logodds[2, 0] == pytest.approx(model.logodds_free)
    assert out.logodds[2, 1] == pytest.approx(model.logodds_occ)
    twice = integrate_scan(
        g, np.array([3.0, 3.0]), np.array([0.0, 0.01]), pose, range_min_m=0.1, range_max_m=8.0
    )
    assert twice.logodds[2, 3] == pytest.approx(model.logodds_occ)


@pytest.mark.parametrize("seed", range(10))
def test_integration_applies_the_reference_cells(seed):
    """Each observed cell changes by exactly one increment per scan, then clamps."""
    rng = np.random.default_rng(100 + seed)
    spec, pose, ranges, angles = _random_case(rng)
    model = InverseSensorModel(logodds_occ=0.85, logodds_free=-0.4, logodds_min=-1.0, logodds_max=1.0)
    start = rng.uniform(-1.2, 1.2, spec.shape).astype(np.float32).clip(-1, 1)
    got = integrate_scan(
        OccupancyGrid(start, spec.resolution_m, spec.origin),
        ranges,
        angles,
        pose,
        range_min_m=0.05,
        range_max_m=6.0,
        model=model,
    ).logodds
    ends, hit = beam_endpoints(ranges, angles, pose, 0.05, 6.0)
    free, occ = trace_cells_reference(spec, (pose.x, pose.y), ends, hit)
    want = start.copy().reshape(-1)
    want[free] = np.maximum(want[free] - 0.4, -1.0)
    want[occ] = np.minimum(want[occ] + 0.85, 1.0)
    assert np.allclose(got.reshape(-1), want, atol=1e-6)


def test_sensor_model_defaults_and_checks():
    """Defaults: Probabilistic Robotics-style increments (0.85 / -0.4), clamped at the grid's limit."""
    from mapping.grid import LOGODDS_LIMIT

    m = InverseSensorModel()
    assert (m.logodds_occ, m.logodds_free, m.logodds_min, m.logodds_max) == (
        0.85,
        -0.4,
        -LOGODDS_LIMIT,
        LOGODDS_LIMIT,
    )
    for bad in (dict(logodds_occ=0.0), dict(logodds_free=0.0), dict(logodds_occ=-0.5, logodds_free=0.5)):
        with pytest.raises(ValueError, match="logodds_occ > 0 > logodds_free"):
            InverseSensorModel(**bad)
    for bad in (dict(logodds_min=0.0), dict(logodds_max=0.0), dict(logodds_min=1.0, logodds_max=-1.0)):
        with pytest.raises(ValueError, match="logodds_min < 0 < logodds_max"):
            InverseSensorModel(**bad)


def test_beam_endpoints_hits_limits_and_bad_input():
    pose = Pose2(1.0, 2.0, np.pi / 2)
    ranges = np.array([0.02, 1.0, 4.0, 9.0, np.inf, np.nan])
    xy, hit = beam_endpoints(ranges, np.zeros(6), pose, 0.05, 4.0, free_limit_m=3.0)
    # The 0.02 m beam is dropped; at or past range_max (4.0, 9.0), inf and NaN are misses ending at 3 m.
    assert hit.tolist() == [True, False, False, False, False]
    np.testing.assert_allclose(xy, [[1.0, 3.0], [1.0, 5.0], [1.0, 5.0], [1.0, 5.0], [1.0, 5.0]], atol=1e-12)
    # A free limit beyond range_max is cut to range_max; no limit means range_max.
    far, _ = beam_endpoints(np.array([np.inf]), np.array([0.0]), pose, 0.05, 4.0, free_limit_m=10.0)
    none, _ = beam_endpoints(np.array([np.inf]), np.array([0.0]), pose, 0.05, 4.0)
    np.testing.assert_allclose(far, [[1.0, 6.0]], atol=1e-12)
    np.testing.assert_allclose(none, far, atol=1e-12)
    # A beam exactly at range_min is kept.
    assert beam_endpoints(np.array([0.05]), np.array([0.0]), pose, 0.05, 4.0)[1].tolist() == [True]
    with pytest.raises(ValueError, match="equal 1-D arrays"):
        beam_endpoints(np.ones(3), np.ones(2), pose, 0.05, 4.0)
    with pytest.raises(ValueError, match="equal 1-D arrays"):
        beam_endpoints(np.ones((2, 2)), np.ones((2, 2)), pose, 0.05, 4.0)
    for lo, hi in ((-0.1, 4.0), (4.0, 4.0), (5.0, 4.0)):
        with pytest.raises(ValueError, match="range_min_m < range_max_m"):
            beam_endpoints(np.ones(1), np.ones(1), pose, lo, hi)
    beam_endpoints(np.ones(1), np.ones(1), pose, 0.0, 4.0)  # range_min 0 is allowed


def test_a_scan_that_misses_the_grid_or_has_no_beam_changes_nothing():
    g = OccupancyGrid.unknown(GridSpec((6, 6), 1.0))
    away = Pose2(20.0, 20.0, 0.0)
    assert integrate_scan(g, np.array([2.0]), np.array([0.0]), away, range_min_m=0.1, range_max_m=8.0) == g
    pose = Pose2(3.0, 3.0, 0.0)
    assert integrate_scan(g, np.array([0.01]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=8.0) == g
    free, occ = trace_cells(g.spec, (20.0, 20.0), np.array([[21.0, 20.0]]), np.array([True]))
    assert free.size == 0 and occ.size == 0 and free.dtype == occ.dtype == np.int64


def test_sensor_outside_the_grid_still_marks_the_cells_inside():
    """From left of the grid, a beam crosses into it: the cells it crosses are free, the hit occupied."""
    g = OccupancyGrid.unknown(GridSpec((3, 6), 1.0))
    pose = Pose2(-3.5, 1.5, 0.0)
    out = integrate_scan(g, np.array([7.0]), np.array([0.0]), pose, range_min_m=0.1, range_max_m=9.0)
    assert (out.logodds[1] < 0).nonzero()[0].tolist() == [0, 1, 2]
    assert (out.logodds[1] > 0).nonzero()[0].tolist() == [3]
    assert not out.logodds[[0, 2]].any()


def test_three_beams_odd_count_all_traced():
    """Beams are rasterised in pairs; an odd last beam is paired with itself and still drawn."""
    g = OccupancyGrid.unknown(GridSpec((9, 9), 1.0))
    pose = Pose2(4.5, 4.5, 0.0)
    angles = np.array([0.0, np.pi / 2, np.pi])
    out = integrate_scan(g, np.full(3, 3.0), angles, pose, range_min_m=0.1, range_max_m=8.0)
    occ = {tuple(rc) for rc in np.argwhere(out.logodds > 0)}
    assert occ == {(4, 7), (7, 4), (4, 1)}
    assert (out.logodds[4, 2:7] < 0).all() and (out.logodds[5:7, 4] < 0).all()


def test_integrate_into_checks_the_array_and_works_in_place():
    from mapping.integrate import integrate_scan_into

    spec = GridSpec((3, 6), 1.0)
    kw = dict(range_min_m=0.1, range_max_m=8.0)
    args = (np.array([3.0]), np.array([0.0]), Pose2(0.5, 1.5, 0.0))
    for bad in (np.zeros((3, 6), np.float64), np.zeros((3, 5), np.float32)):
        with pytest.raises(ValueError, match="float32 logodds"):
            integrate_scan_into(bad, spec, *args, **kw)
    lo = np.zeros((3, 6), np.float32)
    integrate_scan_into(lo, spec, *args, **kw)
    assert lo[1].tolist() == pytest.approx([-0.4, -0.4, -0.4, 0.85, 0.0, 0.0])
    g = OccupancyGrid(lo.copy(), 1.0)
    assert integrate_scan(g, *args, **kw).logodds[1].tolist() == pytest.approx([-0.8, -0.8, -0.8, 1.7, 0, 0])
    assert g.logodds[1, 0] == pytest.approx(-0.4)  # integrate_scan leaves its input alone


def test_reference_cells_are_int64_even_when_none():
    spec = GridSpec((4, 4), 1.0)
    free, occ = trace_cells_reference(spec, (0.5, 0.5), np.array([[0.6, 0.6]]), np.array([True]))
    assert free.dtype == occ.dtype == np.int64 and free.size == 0 and occ.tolist() == [0]
    free, occ = trace_cells_reference(spec, (0.5, 0.5), np.array([[2.5, 0.5]]), np.array([False]))
    assert free.tolist() == [0, 1, 2] and occ.size == 0 and occ.dtype == np.int64


@pytest.mark.parametrize(
    "pose, angle",
    [
        (Pose2(3.5, 8.5, 0.0), np.pi / 2),  # far above, in the grid's columns
        (Pose2(3.5, 6.5, 0.0), np.pi / 2),  # in the row just above the grid, looking away
        (Pose2(6.5, 3.5, 0.0), 0.0),  # in the column just right of the grid, looking away
    ],
)
def test_a_scan_beside_the_grid_changes_nothing(pose, angle):
    g = OccupancyGrid.unknown(GridSpec((6, 6), 1.0))
    out = integrate_scan(g, np.array([2.0]), np.array([angle]), pose, range_min_m=0.1, range_max_m=8.0)
    assert out == g
    free, occ = trace_cells(
        g.spec, (pose.x, pose.y), *beam_endpoints(np.array([2.0]), np.array([angle]), pose, 0.1, 8.0)
    )
    assert free.size == 0 and occ.size == 0

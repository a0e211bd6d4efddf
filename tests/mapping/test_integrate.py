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

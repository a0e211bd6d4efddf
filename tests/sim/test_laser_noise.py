"""The fast raster laser against the pymunk reference, and the noise presets and models."""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest

from benchmarks.perf.raycast import range_errors_cells
from mapping import ConfigError, Pose2
from sim import (
    PRESET_LEVELS,
    PRESETS,
    LaserConfig,
    NoiseProfile,
    RasterCaster,
    build_space,
    cast_reference,
    make_world,
    sample_starts,
)
from sim.laser import cast_discs
from sim.noise import Odometry, ScanNoise
from sim.run import CAST_RESOLUTION_M


@pytest.mark.parametrize("wid", ["office-v0", "warehouse-v0", "cave-v0", "maze-v0"])
def test_fast_cast_matches_reference(wid):
    world = make_world(wid, 1)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    spec = world.grid_spec(CAST_RESOLUTION_M)
    caster = RasterCaster(world.rasterize(spec, grow_cells=0.0), spec, laser)
    space = build_space(world)
    poses = sample_starts(world, 10, np.random.default_rng(2), robot_radius_m=0.15, min_separation_m=0.5)
    angles = laser.angles()
    errs = np.concatenate(
        [
            range_errors_cells(caster.cast(p, angles), cast_reference(space, p, angles, laser), 0.05)
            for p in poses
        ]
    )
    assert np.median(errs) <= 1.0
    assert (errs <= 2).mean() >= 0.97


def _caster(world, laser):
    spec = world.grid_spec(CAST_RESOLUTION_M)
    return RasterCaster(world.rasterize(spec, grow_cells=0.0), spec, laser)


@pytest.mark.parametrize("wid", ["office-v0", "cave-v0"])
def test_clear_disc_skip_changes_no_range(wid):
    # Skipping the samples inside the sensor's clear disc is exact: the same ranges as marching them all.
    world = make_world(wid, 3)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    fast, full = _caster(world, laser), _caster(world, laser)
    full._clearance[:] = 0.0
    x0, y0, x1, y1 = world.bounds
    rng = np.random.default_rng(0)
    poses = [Pose2(*rng.uniform((x0, y0, -math.pi), (x1, y1, math.pi))) for _ in range(60)]
    assert max(fast._first_sample(*_pixel(fast, p)) for p in poses) > 10  # the skip does skip
    angles = laser.angles() + rng.normal(0.0, 0.01, laser.beams)
    for p in poses:
        assert np.array_equal(fast.cast(p, angles), full.cast(p, angles)), p


def _pixel(caster, pose):
    spec = caster.spec
    return (
        (pose.x - spec.origin.x) / spec.resolution_m - 0.5,
        (pose.y - spec.origin.y) / spec.resolution_m - 0.5,
    )


def test_fast_cast_sees_other_robots():
    # Discs (other robots) against pymunk circles in the reference space.
    world = make_world("office-v0", 1)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    caster, space = _caster(world, laser), build_space(world)
    poses = sample_starts(world, 8, np.random.default_rng(4), robot_radius_m=0.15, min_separation_m=0.4)
    for k, p in enumerate(poses):
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (p.x, p.y)
        shape = pymunk.Circle(body, 0.15)
        shape.filter = pymunk.ShapeFilter(group=k + 1)
        space.add(body, shape)
    discs = np.array([(p.x, p.y, 0.15) for p in poses])
    angles = laser.angles()
    errs, on_robots = [], 0
    for k, p in enumerate(poses):
        others = np.delete(discs, k, axis=0)
        fast = caster.cast(p, angles, others)
        ref = cast_reference(space, p, angles, laser, pymunk.ShapeFilter(group=k + 1))
        errs.append(range_errors_cells(fast, ref, 0.05))
        robot_beams = fast < caster.cast(p, angles) - 1e-9
        on_robots += robot_beams.sum()
        assert np.allclose(fast[robot_beams], ref[robot_beams], rtol=0, atol=1e-6)  # exact on robots
    errs = np.concatenate(errs)
    assert on_robots > 20
    assert np.median(errs) <= 1.0 and (errs <= 2).mean() >= 0.97


def test_cast_discs_reach_and_scan_pairing():
    # The circles out of reach are skipped before the beams are intersected: one whose near edge
    # lies just inside the range is still seen, one just beyond is not, and each hit lands on the
    # scan that saw it (scan 0's circle is out of reach, scan 1's and scan 2's are not).
    laser = LaserConfig(range_min_m=0.1, range_max_m=8.0)
    origins = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 5.0]])
    theta = np.array([[0.0, math.pi / 2], [0.0, math.pi / 2], [0.0, math.pi]])
    discs = np.array(
        [
            [[8.2, 0.0, 0.15], [0.0, 30.0, 0.5]],
            [[8.1, 0.0, 0.15], [0.0, 30.0, 0.5]],
            [[40.0, 5.0, 0.15], [3.0, 5.0, 0.5]],
        ]
    )
    out = cast_discs(origins, theta, discs, laser)
    assert out[0].tolist() == [math.inf, math.inf]
    assert out[1, 0] == pytest.approx(7.95, abs=1e-12) and out[1, 1] == math.inf
    assert out[2, 0] == math.inf and out[2, 1] == pytest.approx(1.5, abs=1e-12)


def test_laser_angles_and_validation():
    full = LaserConfig(beams=4).angles()
    assert np.allclose(full, [-math.pi, -math.pi / 2, 0, math.pi / 2])
    part = LaserConfig(beams=3, fov_rad=math.pi).angles()
    assert np.allclose(part, [-math.pi / 2, 0, math.pi / 2])
    with pytest.raises(ConfigError):
        LaserConfig(range_min_m=5, range_max_m=1)
    with pytest.raises(ConfigError):
        LaserConfig(beams=0)


def test_presets_rise_with_the_level():
    for name, vals in PRESETS.items():
        assert vals[0] == 0.0, name
        assert all(b >= a for a, b in zip(vals, vals[1:], strict=False)), name
    assert NoiseProfile.from_level(0).is_zero
    assert NoiseProfile.from_level(0.25).odom_alpha1 == PRESETS["odom_alpha1"][1]
    mid = NoiseProfile.from_level(0.375).range_sigma_m
    assert PRESETS["range_sigma_m"][1] <= mid <= PRESETS["range_sigma_m"][2]
    assert len(PRESET_LEVELS) == 5


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "x"])
def test_level_out_of_range(bad):
    with pytest.raises(ConfigError):
        NoiseProfile.from_level(bad)


def test_zero_noise_odometry_is_exact():
    start = Pose2(1.0, 2.0, 0.3)
    odo = Odometry(NoiseProfile(), np.random.default_rng(0), start)
    true = start
    for k in range(50):
        true = true.compose(Pose2(0.04, 0.0, 0.05 * math.sin(k)))
        odo.update(true)
    expected = start.inverse().compose(true)
    assert np.allclose(odo.est, expected, atol=1e-9)


def test_odometry_drift_grows_with_the_level():
    def drift(level, seed):
        start = Pose2(0.0, 0.0, 0.0)
        odo = Odometry(NoiseProfile.from_level(level), np.random.default_rng(seed), start)
        true = start
        for _ in range(300):
            true = true.compose(Pose2(0.04, 0.0, 0.02))
            odo.update(true)
        return math.dist(odo.est[:2], true[:2])

    d = [np.mean([drift(lv, s) for s in range(8)]) for lv in (0.0, 0.5, 1.0)]
    assert d[0] < 1e-9 < d[1] < d[2]


def test_scan_noise_components():
    rng = np.random.default_rng(0)
    true = np.full(20000, 4.0)
    clean = ScanNoise(NoiseProfile(), rng, 0.1, 8.0).corrupt(true)
    assert np.array_equal(clean, true)
    p = NoiseProfile(range_sigma_m=0.05, dropout_prob=0.1, spurious_prob=0.05)
    r = ScanNoise(p, rng, 0.1, 8.0).corrupt(true)
    assert 0.08 < np.isinf(r).mean() < 0.12
    short = np.isfinite(r) & (r < 3.5)
    assert 0.03 < short.mean() < 0.07
    near = np.isfinite(r) & (np.abs(r - 4.0) < 0.3)
    assert 0.03 < np.std(r[near]) < 0.07


def test_cast_many_is_cast_scan_by_scan():
    world = make_world("warehouse-v0", 2)
    laser = LaserConfig(beams=180, range_max_m=6.0)
    caster = _caster(world, laser)
    poses = sample_starts(world, 5, np.random.default_rng(1), robot_radius_m=0.15, min_separation_m=0.4)
    rng = np.random.default_rng(3)
    angles = laser.angles() + rng.normal(0.0, 0.01, (len(poses), laser.beams))
    circles = np.array([(p.x, p.y, 0.15) for p in poses])
    others = np.array([np.delete(circles, k, axis=0) for k in range(len(poses))])
    many = caster.cast_many(poses, angles, others)
    one = np.array([caster.cast(p, a, o) for p, a, o in zip(poses, angles, others, strict=True)])
    assert np.array_equal(many, one)
    assert np.isfinite(many).mean() > 0.5


def test_perfect_localisation_keeps_scan_noise_and_makes_odometry_exact():
    noisy = NoiseProfile.from_level(1.0)
    perfect = noisy.with_perfect_localisation()
    assert not perfect.is_zero and perfect.level == 1.0
    assert perfect.range_sigma_m == noisy.range_sigma_m and perfect.dropout_prob == noisy.dropout_prob
    start = Pose2(1.0, 2.0, 0.3)
    odo = Odometry(perfect, np.random.default_rng(0), start)
    true = start
    for k in range(300):
        true = true.compose(Pose2(0.04, 0.0, 0.05 * math.sin(k)))
        odo.update(true)
        assert not odo.maybe_jump(0.1)
    assert np.allclose(odo.est, start.inverse().compose(true), atol=1e-9)

"""The fast raster laser against the pymunk reference, and the noise presets and models."""

from __future__ import annotations

import math

import numpy as np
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

"""The noise model in detail: the presets table, levels between presets, each scan and pose component."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from mapping import ConfigError, Pose2, wrap_angle
from sim.noise import (
    DARK_DROP_PROB,
    ODOM_PERIOD_S,
    POSE_COMPONENTS,
    PRESET_LEVELS,
    PRESETS,
    SCAN_COMPONENTS,
    NoiseProfile,
    Odometry,
    ScanNoise,
    SurfaceField,
    check_level,
)

DOCS_SIM = Path(__file__).resolve().parents[2] / "docs" / "sim.md"


def test_presets_are_the_table_in_docs_sim():
    """docs/sim.md documents the presets as a table; the code and the table must agree."""
    rows = {}
    for line in DOCS_SIM.read_text().splitlines():
        m = re.match(r"\| `(\w+)` \([^|]*\) \|(.*)\|\s*$", line)
        if m and m[1] in PRESETS:
            rows[m[1]] = tuple(float(v) for v in m[2].split("|"))
    assert rows == PRESETS
    assert set(PRESETS) == set(SCAN_COMPONENTS) | set(POSE_COMPONENTS)
    assert not set(SCAN_COMPONENTS) & set(POSE_COMPONENTS)
    assert PRESET_LEVELS == (0.0, 0.25, 0.5, 0.75, 1.0)


def test_documented_constants():
    """docs/sim.md: one odometry step every 0.1 s; dark patches of 0.5 m swallow 85 % of beams."""
    assert ODOM_PERIOD_S == 0.1
    assert DARK_DROP_PROB == 0.85
    assert SurfaceField.PATCH_M == 0.5


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_level_between_presets_lies_strictly_between_them(name):
    lo, hi = PRESETS[name][1], PRESETS[name][2]  # levels 0.25 and 0.5
    v = getattr(NoiseProfile.from_level(0.4), name)
    if lo == hi:
        assert v == lo
    else:
        assert min(lo, hi) < v < max(lo, hi)
        assert v == pytest.approx(lo + (hi - lo) * 0.6)  # linear: 0.4 is 60 % of the way


def test_from_level_hits_every_preset_and_records_the_level():
    for k, lv in enumerate(PRESET_LEVELS):
        p = NoiseProfile.from_level(lv)
        assert p.level == lv
        assert all(getattr(p, name) == vals[k] for name, vals in PRESETS.items())
    assert NoiseProfile.from_level("0.5").level == 0.5 and NoiseProfile.from_level(1).dropout_prob == 0.03


def test_check_level_bounds_are_inclusive():
    assert check_level(0) == 0.0 and check_level(1) == 1.0 and isinstance(check_level(1), float)
    for bad in (-1e-9, 1.000001, float("inf"), None, "x"):
        with pytest.raises(ConfigError, match="noise level"):
            check_level(bad)


@pytest.mark.parametrize("name", ["range_sigma_m", "odom_alpha3", "jump_rate_hz"])
def test_components_must_be_finite_and_non_negative(name):
    for bad in (-0.01, float("inf"), float("nan"), "0.1"):
        with pytest.raises(ConfigError, match=name):
            NoiseProfile(**{name: bad})
    NoiseProfile(**{name: 0})  # ints are numbers too
    NoiseProfile(**{name: 5.0})  # no upper bound on sigmas and rates


@pytest.mark.parametrize("name", ["dropout_prob", "spurious_prob", "dark_fraction"])
def test_probabilities_are_at_most_one(name):
    NoiseProfile(**{name: 1.0})
    with pytest.raises(ConfigError, match=f"{name} must be <= 1"):
        NoiseProfile(**{name: 1.01})


def test_is_zero_ignores_the_level_only():
    assert NoiseProfile(level=0.7).is_zero
    for name in PRESETS:
        assert not NoiseProfile(**{name: 1e-6}).is_zero, name
    d = NoiseProfile.from_level(0.5).as_dict()
    assert d["level"] == 0.5 and d["range_sigma_m"] == 0.02 and set(d) == {*PRESETS, "level"}


def test_surface_field_is_constant_per_patch_and_clamped():
    field = SurfaceField((0.0, 0.0, 4.0, 3.0), np.random.default_rng(0))
    # Patches start 1 m before the bounds and cover 1 m beyond them.
    assert field.values.shape == (int(math.ceil(5.0 / 0.5)) + 1, int(math.ceil(6.0 / 0.5)) + 1)
    x = np.array([0.01, 0.49, 0.51, -50.0, 50.0])
    y = np.array([0.01, 0.49, 0.01, -50.0, 50.0])
    v = field.at(x, y)
    assert v[0] == v[1] == field.values[2, 2] and v[2] == field.values[2, 3]
    assert v[3] == field.values[0, 0] and v[4] == field.values[-1, -1]


def test_angle_jitter_has_the_profiles_sigma():
    angles = np.zeros(20000)
    same = ScanNoise(NoiseProfile(), np.random.default_rng(0), 0.1, 8.0).jitter(angles)
    assert same is angles
    j = ScanNoise(NoiseProfile(angle_sigma_rad=0.01), np.random.default_rng(0), 0.1, 8.0).jitter(angles)
    assert 0.0095 < np.std(j) < 0.0105 and abs(np.mean(j)) < 5e-4


def test_relative_range_noise_grows_with_range():
    rng = np.random.default_rng(1)
    noise = ScanNoise(NoiseProfile(range_sigma_m=0.01, range_sigma_rel=0.02), rng, 0.1, 20.0)
    for r0 in (2.0, 10.0):
        r = noise.corrupt(np.full(20000, r0))
        want = 0.01 + 0.02 * r0
        assert 0.95 * want < np.std(r) < 1.05 * want and abs(np.mean(r) - r0) < 0.01


def test_no_return_stays_no_return_and_ranges_never_drop_below_the_minimum():
    rng = np.random.default_rng(2)
    p = NoiseProfile(range_sigma_m=0.5)
    r = ScanNoise(p, rng, 0.3, 8.0).corrupt(np.array([np.inf] * 50 + [0.3] * 2000))
    assert np.isinf(r[:50]).all()
    assert r[50:].min() == 0.3 and (r[50:] > 0.3).mean() > 0.4


def test_spurious_returns_are_uniform_before_the_wall():
    rng = np.random.default_rng(3)
    r = ScanNoise(NoiseProfile(spurious_prob=1.0), rng, 0.5, 8.0).corrupt(np.full(20000, 4.5))
    assert r.min() >= 0.5 and r.max() < 4.5
    assert abs(np.mean(r) - 2.5) < 0.05  # uniform on [0.5, 4.5]
    near = ScanNoise(NoiseProfile(spurious_prob=1.0), rng, 0.5, 8.0).corrupt(np.full(20000, 0.9))
    assert near.min() >= 0.5 and near.max() < 0.9  # a wall closer than 1 m: still before it
    beyond = ScanNoise(NoiseProfile(spurious_prob=1.0), rng, 0.5, 8.0).corrupt(np.full(20000, np.inf))
    assert beyond.max() < 8.0 and abs(np.mean(beyond) - 4.25) < 0.1  # no wall: up to max range


def test_dropouts_return_max_range():
    rng = np.random.default_rng(4)
    r = ScanNoise(NoiseProfile(dropout_prob=0.3), rng, 0.1, 8.0).corrupt(np.full(20000, 2.0))
    assert 0.28 < np.isinf(r).mean() < 0.32 and set(np.unique(r[np.isfinite(r)])) == {2.0}


def test_dark_patches_swallow_most_beams_that_end_on_them():
    field = SurfaceField((0.0, 0.0, 10.0, 10.0), np.random.default_rng(5))
    field.values[:] = 0.5
    field.values[:, : field.values.shape[1] // 2] = 0.0  # the west half is dark
    n = 20000
    angles = np.where(np.arange(n) % 2 == 0, math.pi, 0.0)  # half the beams west, half east
    pose = Pose2(5.0, 5.0, 0.0)
    noise = ScanNoise(NoiseProfile(dark_fraction=0.3), np.random.default_rng(6), 0.1, 8.0, field)
    r = noise.corrupt(np.full(n, 2.0), pose, angles)
    west, east = np.isnan(r[0::2]).mean(), np.isnan(r[1::2]).mean()
    assert abs(west - DARK_DROP_PROB) < 0.02 and east == 0.0
    # Without the pose, the angles or a surface the patches cannot be found: nothing is swallowed.
    assert not np.isnan(noise.corrupt(np.full(n, 2.0))).any()
    bare = ScanNoise(NoiseProfile(dark_fraction=0.3), np.random.default_rng(6), 0.1, 8.0)
    assert not np.isnan(bare.corrupt(np.full(n, 2.0), pose, angles)).any()
    # A fraction below the patch values darkens nothing.
    light = ScanNoise(NoiseProfile(dark_fraction=0.3), np.random.default_rng(6), 0.1, 8.0, field)
    field.values[:] = 0.5
    assert not np.isnan(light.corrupt(np.full(n, 2.0), pose, angles)).any()


def drive(profile, seed, steps=200, step=None):
    step = Pose2(0.05, 0.0, 0.01) if step is None else step
    start = Pose2(0.0, 0.0, 0.0)
    odo, true = Odometry(profile, np.random.default_rng(seed), start), start
    for _ in range(steps):
        true = true.compose(step)
        odo.update(true)
    return odo, true


def test_each_odometry_alpha_adds_drift():
    for name in ("odom_alpha1", "odom_alpha2", "odom_alpha3", "odom_alpha4"):
        odo, true = drive(NoiseProfile(**{name: 0.01}), 0)
        err = math.dist(odo.est[:2], true[:2]) + abs(odo.est.yaw - true.yaw)
        assert err > 1e-4, name


def test_rotation_noise_scales_with_alpha1_and_translation_noise_with_alpha3():
    def yaw_err(**kw):
        return np.mean(
            [abs(drive(NoiseProfile(**kw), s)[0].est.yaw - drive(NoiseProfile(), s)[1].yaw) for s in range(6)]
        )

    assert yaw_err(odom_alpha1=0.04) > 1.5 * yaw_err(odom_alpha1=0.01)
    straight = Pose2(0.05, 0.0, 0.0)

    def trans_err(**kw):
        errs = []
        for s in range(6):
            odo, true = drive(NoiseProfile(**kw), s, step=straight)
            errs.append(abs(odo.est.x - true.x))
        return np.mean(errs)

    assert trans_err(odom_alpha3=0.04) > 1.5 * trans_err(odom_alpha3=0.01)


def test_heading_bias_turns_the_estimate_by_rate_times_distance():
    bias = 0.01
    yaws = []
    for seed in range(8):
        odo, true = drive(
            NoiseProfile(heading_bias_rad_per_m=bias), seed, steps=100, step=Pose2(0.05, 0.0, 0.0)
        )
        yaws.append(odo.est.yaw - true.yaw)
    # 100 steps of 0.05 m: 5 m driven, a turn of +-0.05 rad with the sign drawn per robot.
    assert np.allclose(np.abs(yaws), 0.05, atol=1e-9)
    assert min(yaws) < 0 < max(yaws)


def test_backing_up_is_a_reversed_translation():
    """Driving backwards with a perfect profile is exact, and noise keeps the heading error small."""
    back = Pose2(-0.05, 0.0, 0.0)
    odo, true = drive(NoiseProfile(), 0, steps=50, step=back)
    assert np.allclose(odo.est, true, atol=1e-9)
    noisy, true = drive(NoiseProfile(odom_alpha1=0.01, odom_alpha2=0.0), 1, steps=50, step=back)
    assert abs(noisy.est.yaw - true.yaw) < 1e-9  # rot1 stays 0: alpha1 has nothing to scale
    assert noisy.est.x < -2.0


def test_peek_moves_the_last_estimate_by_the_true_motion():
    odo, true = drive(NoiseProfile(odom_alpha3=0.05), 2, steps=20)
    later = true.compose(Pose2(0.3, 0.1, 0.2))
    want = odo.est.compose(true.inverse().compose(later))
    assert np.allclose(odo.peek(later), want, atol=1e-12)
    assert odo.peek(true) == pytest.approx(odo.est)


def test_pose_jumps_come_at_the_rate_and_move_by_the_sigmas():
    p = NoiseProfile(jump_rate_hz=0.5, jump_sigma_m=0.2, jump_sigma_rad=0.1)
    odo = Odometry(p, np.random.default_rng(7), Pose2(0.0, 0.0, 0.0))
    moves, turns = [], []
    for _ in range(20000):
        before = odo.est
        if odo.maybe_jump(0.1):
            moves += [odo.est.x - before.x, odo.est.y - before.y]
            turns.append(wrap_angle(odo.est.yaw - before.yaw))
    assert odo.jumps == len(turns) and 0.045 < len(turns) / 20000 < 0.055  # rate * dt = 0.05
    assert 0.18 < np.std(moves) < 0.22 and 0.09 < np.std(turns) < 0.11
    # Zero-mean, and x, y and yaw are drawn independently.
    dx, dy = np.array(moves[0::2]), np.array(moves[1::2])
    assert abs(np.mean(moves)) < 0.03 and abs(np.mean(turns)) < 0.015
    corr = np.corrcoef([dx, dy, np.array(turns)])
    assert np.abs(corr[np.triu_indices(3, 1)]).max() < 0.15
    none = Odometry(NoiseProfile(jump_sigma_m=1.0), np.random.default_rng(7), Pose2(0.0, 0.0, 0.0))
    assert not any(none.maybe_jump(10.0) for _ in range(100)) and none.jumps == 0


def test_dark_patches_are_found_where_the_beams_end_in_the_world():
    """The robot faces north (yaw pi/2); beams at 0 and pi go north and south. Only the north-west
    quadrant is dark, the rest sits exactly at the dark fraction (not below it: not dark)."""
    field = SurfaceField((0.0, 0.0, 10.0, 10.0), np.random.default_rng(5))
    h, w = field.values.shape
    field.values[:] = 0.3
    north_west = (slice(h // 2, None), slice(None, w // 2))
    field.values[north_west] = 0.0
    n = 20000
    angles = np.where(np.arange(n) % 2 == 0, 0.0, math.pi)
    pose = Pose2(3.0, 5.0, math.pi / 2)  # west of the middle: the north beams end at (3, 7)
    p = NoiseProfile(dark_fraction=0.3, range_sigma_m=0.05)
    r = ScanNoise(p, np.random.default_rng(6), 0.1, 8.0, field).corrupt(np.full(n, 2.0), pose, angles)
    north, south = r[0::2], r[1::2]
    assert abs(np.isnan(north).mean() - DARK_DROP_PROB) < 0.02 and not np.isnan(south).any()
    # Beams that were not swallowed still get their range noise.
    kept = north[~np.isnan(north)]
    assert 0.045 < np.std(south) < 0.055 and 0.04 < np.std(kept) < 0.06


def one_step_noise(profile, true_step, seeds=3000):
    """(rot1, trans, rot2) the odometry reports for one true step from the origin, for many seeds."""
    out = []
    for seed in range(seeds):
        odo = Odometry(profile, np.random.default_rng(seed), Pose2(0.0, 0.0, 0.0))
        e = odo.update(true_step)
        rot1 = math.atan2(e.y, e.x)
        out.append((rot1, math.hypot(e.x, e.y), wrap_angle(e.yaw - rot1)))
    return np.array(out)


def test_one_odometry_step_has_the_motion_models_noise():
    """Probabilistic Robotics, Table 5.6: each part of (rot1, trans, rot2) gets its own zero-mean normal
    with variance a1 rot^2 + a2 trans^2 (rotations) or a3 trans^2 + a4 (rot1^2 + rot2^2) (translation)."""
    a1, a2, a3, a4 = 0.02, 0.01, 0.03, 0.005
    step = Pose2(0.4, 0.1, 0.5)
    rot1, trans = math.atan2(0.1, 0.4), math.hypot(0.4, 0.1)
    rot2 = 0.5 - rot1
    got = one_step_noise(NoiseProfile(odom_alpha1=a1, odom_alpha2=a2, odom_alpha3=a3, odom_alpha4=a4), step)
    want_mean = np.array([rot1, trans, rot2])
    want_std = np.sqrt(
        [a1 * rot1**2 + a2 * trans**2, a3 * trans**2 + a4 * (rot1**2 + rot2**2), a1 * rot2**2 + a2 * trans**2]
    )
    err = got - want_mean
    assert (np.abs(err.mean(axis=0)) < 4 * want_std / math.sqrt(len(got))).all()
    np.testing.assert_allclose(err.std(axis=0), want_std, rtol=0.06)
    corr = np.corrcoef(err.T)
    assert np.abs(corr[np.triu_indices(3, 1)]).max() < 0.08  # three independent draws


def test_turning_in_place_is_rotation_noise_only_whatever_the_heading():
    """No translation: rot1 is 0, so the noise is a1 (turn)^2 on rot2 alone, at any heading."""

    def yaw_err(start_yaw):
        errs = []
        for seed in range(400):
            start = Pose2(1.0, 2.0, start_yaw)
            odo = Odometry(NoiseProfile(odom_alpha1=0.01), np.random.default_rng(seed), start)
            odo.update(Pose2(1.0, 2.0, start_yaw + 0.2))
            errs.append(wrap_angle(odo.est.yaw - 0.2))
            assert math.hypot(odo.est.x, odo.est.y) < 1e-12
        return np.std(errs)

    for yaw in (0.0, 1.2, -2.5):
        assert yaw_err(yaw) == pytest.approx(math.sqrt(0.01) * 0.2, rel=0.12), yaw


def test_sideways_motion_under_ninety_degrees_is_not_backing_up():
    """A step 70 degrees off the heading keeps rot1 = 70 degrees (backing up only beyond 90): the rotation
    noise is a1 (rot1^2 + rot2^2) with rot2 = -rot1."""
    ang = math.radians(70.0)
    got = one_step_noise(NoiseProfile(odom_alpha1=0.01), Pose2(0.3 * math.cos(ang), 0.3 * math.sin(ang), 0.0))
    yaw_err = np.array([wrap_angle(r1 + r2) for r1, _, r2 in got])
    assert np.std(yaw_err) == pytest.approx(math.sqrt(0.01 * 2 * ang**2), rel=0.06)
    assert np.allclose(got[:, 1], 0.3, atol=1e-12)  # translation untouched (a3 = a4 = 0)


def test_beams_without_a_return_stay_without_one_among_dark_patches():
    """Dark patches are looked up for hits only; a no-return beam (inf) gets neither range noise nor NaN."""
    field = SurfaceField((0.0, 0.0, 10.0, 10.0), np.random.default_rng(8))
    field.values[:] = 0.0  # everything dark
    n = 3000
    ranges = np.where(np.arange(n) % 3 == 0, np.inf, 2.0)
    p = NoiseProfile(dark_fraction=0.3, range_sigma_m=0.05, range_sigma_rel=0.01)
    r = ScanNoise(p, np.random.default_rng(9), 0.1, 8.0, field).corrupt(
        ranges, Pose2(5.0, 5.0, 0.3), np.zeros(n)
    )
    assert np.isinf(r[0::3]).all()
    hits = np.delete(r, np.s_[0::3])
    assert abs(np.isnan(hits).mean() - DARK_DROP_PROB) < 0.03 and np.isfinite(hits[~np.isnan(hits)]).all()

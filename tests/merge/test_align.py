"""Alignment on real maps: rigid copies, the cycle over three SLAM systems' maps, and refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REAL_MAPS, load_real

from mapping import OccupancyGrid, Pose2, crop_unknown, resample_onto, union_canvas, wrap_angle
from merge import (
    DEFAULT_MIN_CONFIDENCE,
    AlignmentRefused,
    check_confidence,
    estimate,
    min_confidence_for,
    verify,
)
from merge.pipeline import estimate_poses

LFZ = ("cartographer", "gmapping", "karto")
RIGID = [
    "lfz_robot_navigation/karto",
    "lfz_robot_navigation/gmapping",
    "lfz_robot_navigation/cartographer",
    "whill_nus_lab/gmapping",
]


def real(name: str) -> OccupancyGrid:
    path = REAL_MAPS / f"{name}.yaml"
    if not path.exists():
        pytest.skip(f"real maps not available at {REAL_MAPS}")
    return load_real(path)


def moved_copy(g: OccupancyGrid, p: Pose2) -> OccupancyGrid:
    """The map's contents moved by ``p`` within its frame (a new grid, nearest-cell resampled)."""
    return resample_onto(g, union_canvas([g.spec], [p]), p)


def centre_error_cells(g: OccupancyGrid, est: Pose2, true: Pose2) -> float:
    """How far apart the two poses put the centroid of ``g``'s known cells, in cells."""
    c = g.cell_to_world(np.argwhere(g.known).mean(axis=0) + 0.5)
    pe, pt = est.matrix() @ [*c, 1.0], true.matrix() @ [*c, 1.0]
    return float(np.hypot(*(pe[:2] - pt[:2]))) / g.resolution_m


@pytest.mark.parametrize("name", RIGID)
@pytest.mark.parametrize("estimator", ["sweep-v3", "sweep-v2", "sweep-v1", "sweep-v0", "orb-v0"])
def test_rigid_copy_of_a_real_map(name, estimator):
    a = crop_unknown(real(name))
    rng = np.random.default_rng(sum(map(ord, name)))
    p = Pose2(float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)), float(rng.uniform(-math.pi, math.pi)))
    b = moved_copy(a, p)
    al = estimate(a, b, estimator)
    true = p.inverse()  # b's frame in a's frame
    accurate = abs(wrap_angle(al.pose.yaw - true.yaw)) < 1e-2 and centre_error_cells(b, al.pose, true) < 2.0
    if estimator.startswith("sweep"):
        assert accurate and al.confidence > 0.9
    else:  # the baseline may miss, but then it must not be trusted
        assert accurate or al.confidence < min_confidence_for(estimator)


@pytest.mark.parametrize("estimator", ["sweep-v3", "sweep-v2", "sweep-v1", "sweep-v0", "orb-v0"])
def test_a_point_symmetric_world_is_found_but_flagged(estimator):
    """turtlebot3_world looks the same turned by 180 degrees: the pose is right or untrusted."""
    a = crop_unknown(real("turtlebot3_world/turtlebot3_world"))
    p = Pose2(-1.2, 2.1, 1.67)
    al = estimate(a, moved_copy(a, p), estimator)
    accurate = abs(wrap_angle(al.pose.yaw - p.inverse().yaw)) < 1e-2
    assert accurate or al.confidence < min_confidence_for(estimator)
    if estimator == "sweep-v0":
        assert accurate and al.details["ambiguity"] > 0.75  # the 180-degree twin explains most walls too


@pytest.mark.slow
def test_rigid_copy_of_the_large_willow_map():
    a = real("willow_garage/willow_garage")
    p = Pose2(4.0, -7.0, 2.4)
    al = estimate(a, moved_copy(a, p))
    assert abs(wrap_angle(al.pose.yaw - p.inverse().yaw)) < 1e-2
    assert centre_error_cells(a, al.pose, p.inverse()) < 2.0


def test_cycle_over_three_slam_systems():
    a, b, c = (real(f"lfz_robot_navigation/{n}") for n in LFZ)
    ab, bc, ac = estimate(a, b), estimate(b, c), estimate(a, c)
    err = ac.pose.inverse().compose(ab.pose.compose(bc.pose))
    assert math.degrees(abs(err.yaw)) < 1.5
    assert math.hypot(err.x, err.y) < 0.25
    assert min(ab.confidence, bc.confidence, ac.confidence) >= DEFAULT_MIN_CONFIDENCE


def halves(g: OccupancyGrid, overlap_cells: int) -> tuple[OccupancyGrid, OccupancyGrid]:
    """A map cut into a left and a right part sharing ``overlap_cells`` columns."""
    m = g.shape[1] // 2
    left, right = g.logodds.copy(), g.logodds.copy()
    left[:, m + overlap_cells // 2 :] = 0
    right[:, : m - overlap_cells // 2] = 0
    return crop_unknown(g.with_logodds(left)), crop_unknown(g.with_logodds(right))


@pytest.mark.parametrize(
    "name", ["lfz_robot_navigation/karto", pytest.param("whill_nus_lab/cartographer", marks=pytest.mark.slow)]
)
def test_partial_overlap_is_found_and_no_overlap_is_refused(name):
    g = crop_unknown(real(name))
    a, b = halves(g, 60)
    al = estimate(a, b)
    assert centre_error_cells(b, al.pose, Pose2(0.0, 0.0, 0.0)) < 2.0
    check_confidence(al)
    a, b = halves(g, 0)
    with pytest.raises(AlignmentRefused) as exc:
        estimate_poses([a, b])
    assert exc.value.exit_code == 3


def test_maps_of_different_places_are_refused():
    al = estimate(real("lfz_robot_navigation/karto"), real("whill_nus_lab/gmapping"))
    with pytest.raises(AlignmentRefused, match="refused"):
        check_confidence(al)


def test_verify_is_low_for_a_wrong_pose_and_handles_resolution():
    g = crop_unknown(real("lfz_robot_navigation/karto"))
    assert verify(g, g, Pose2(0.0, 0.0, 0.0))["confidence"] > 0.99
    assert verify(g, g, Pose2(0.7, -0.4, 0.5))["confidence"] < 0.5
    from mapping import resample

    assert verify(g, resample(g, 0.1), Pose2(0.0, 0.0, 0.0))["confidence"] > 0.8


def test_estimation_is_deterministic():
    """Two runs give the same pose to the last bit, and that pose is the right one."""
    g = crop_unknown(real("turtlebot3_world/map"))
    p = Pose2(1.0, 0.5, 0.3)
    b = moved_copy(g, p)
    first, second = estimate(g, b), estimate(g, b)
    assert first.pose == second.pose and first.confidence == second.confidence
    assert abs(wrap_angle(first.pose.yaw - p.inverse().yaw)) < 1e-2
    assert centre_error_cells(b, first.pose, p.inverse()) < 2.0

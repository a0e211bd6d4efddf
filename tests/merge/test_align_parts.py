"""Alignment's parts on small synthetic maps: the confidence formula, its factors, agreement counts,
refusals, the estimators' contracts and the output canvas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import (
    ConfigError,
    GridSpec,
    MapValueError,
    OccupancyGrid,
    Pose2,
    crop_unknown,
    union_canvas,
    wrap_angle,
)
from merge import align
from merge.align import (
    AMBIGUITY_MARGIN,
    DEFAULT_MIN_CONFIDENCE,
    INLIER_FLOOR,
    INLIER_FULL,
    INLIER_RADIUS_CELLS,
    MIN_OVERLAP_SHARE,
    MIN_WALL_CELLS,
    Alignment,
    AlignmentRefused,
    canvas_for,
    check_confidence,
    estimate,
    estimate_features,
    overlap_agreement,
    verify,
)
from tests.conftest import moved, room


def test_documented_thresholds():
    """Module constants, as documented: refusal below 0.7; the inlier ramp from the chance agreement
    of unrelated real maps (about 0.85, floor 0.75) to correct alignments (0.95 and more)."""
    assert DEFAULT_MIN_CONFIDENCE == 0.7
    assert (INLIER_FLOOR, INLIER_FULL) == (0.75, 0.95)
    assert MIN_OVERLAP_SHARE == 0.08 and AMBIGUITY_MARGIN == 0.15
    assert INLIER_RADIUS_CELLS == 2.0 and MIN_WALL_CELLS == 20
    assert align.DEFAULT_ESTIMATOR == "sweep-v0" and set(align.ESTIMATORS) == {
        "sweep-v0",
        "orb-v0",
        "sift-v0",
    }


def test_verify_of_the_right_pose_is_full_and_of_a_wrong_one_low():
    g = room()
    v = verify(g, g, Pose2(0.0, 0.0, 0.0))
    assert v["confidence"] == 1.0 and v["inlier_ratio"] == 1.0 and v["conflicts"] == 0
    assert v["overlap_share"] == 1.0 and v["ambiguity"] == 0.0
    assert v["inliers"] == v["overlap_occupied"] == v["occupied_total"] > 0
    assert verify(g, g, Pose2(0.5, 0.3, 0.4))["confidence"] < 0.3


@pytest.mark.parametrize(
    "ambiguity, factor", [(0.0, 1.0), (0.85, 1.0), (0.9, 2 / 3), (0.97, 0.2), (1.0, 0.0)]
)
def test_confidence_falls_with_ambiguity_inside_the_margin(ambiguity, factor):
    g = room()
    v = verify(g, g, Pose2(0.0, 0.0, 0.0), ambiguity=ambiguity)
    assert v["confidence"] == pytest.approx(factor, abs=1e-6) and v["ambiguity"] == ambiguity


def expected_confidence(v: dict) -> float:
    ramp = min(1.0, max(0.0, (v["inlier_ratio"] - INLIER_FLOOR) / (INLIER_FULL - INLIER_FLOOR)))
    return (
        ramp
        * min(1.0, v["overlap_share"] / MIN_OVERLAP_SHARE)
        * min(1.0, (1 - v["ambiguity"]) / AMBIGUITY_MARGIN)
    )


def test_a_small_overlap_share_scales_confidence_down():
    """Left and right parts of a long corridor sharing 11 columns: all they share agrees, but it holds
    a small share of their walls, so the confidence is the overlap factor share / MIN_OVERLAP_SHARE."""
    d = np.zeros((40, 400), int)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[10:30, 20:380:40] = 100  # cross walls all along
    g = OccupancyGrid.from_trinary(d, 0.05)
    left, right = g.logodds.copy(), g.logodds.copy()
    left[:, 206:] = 0.0
    right[:, :195] = 0.0
    a, b = g.with_logodds(left), g.with_logodds(right)
    v = verify(a, b, Pose2(0.0, 0.0, 0.0))
    assert v["inlier_ratio"] == 1.0  # everything in the overlap agrees ...
    assert 0.0 < v["overlap_share"] < 0.6 * MIN_OVERLAP_SHARE  # ... but the overlap holds few walls
    assert v["confidence"] == pytest.approx(v["overlap_share"] / MIN_OVERLAP_SHARE, abs=1e-6)
    assert v["confidence"] < DEFAULT_MIN_CONFIDENCE
    # The whole map against its right part: the overlap is all of B and half of A, above the bar.
    assert verify(g, b, Pose2(0.0, 0.0, 0.0))["confidence"] == 1.0


def test_confidence_is_the_documented_product_of_its_factors():
    g = room()
    for pose in (Pose2(0.0, 0.0, 0.0), Pose2(0.05, 0.0, 0.0), Pose2(0.1, -0.05, 0.02), Pose2(0.2, 0.1, 0.1)):
        for amb in (0.0, 0.9):
            v = verify(g, g, pose, ambiguity=amb)
            assert v["confidence"] == pytest.approx(expected_confidence(v), abs=1e-6), (pose, amb)
    ratios = [verify(g, g, Pose2(dx, 0.0, 0.0))["inlier_ratio"] for dx in (0.0, 0.05, 0.2, 0.4)]
    assert ratios[0] == 1.0 and ratios[0] > ratios[1] > ratios[2] > ratios[3]


def test_verify_without_any_overlap_is_zero():
    g = room()
    v = verify(g, g, Pose2(50.0, 50.0, 0.0))
    assert v["confidence"] == 0.0 and v["inlier_ratio"] == 0.0 and v["overlap_share"] == 0.0


def test_overlap_agreement_counts_inliers_conflicts_and_leaves_specks_out():
    """A: one wall at column 10 of a free room; B: walls at columns 11 (within 2 cells) and 20 (on free)."""
    base = np.zeros((30, 30), int)
    a_d, b_d = base.copy(), base.copy()
    a_d[5:25, 10] = 100
    b_d[5:25, 11] = 100
    b_d[5:25, 20] = 100
    b_d[2, 2] = 100  # an isolated speck: not a wall
    a, b = OccupancyGrid.from_trinary(a_d, 0.05), OccupancyGrid.from_trinary(b_d, 0.05)
    agr = overlap_agreement(a, b, Pose2(0.0, 0.0, 0.0))
    assert agr["occupied_total"] == 20 + 40
    assert agr["overlap_occupied"] == 60  # everything lies in the other map's known area
    assert agr["inliers"] == 20 + 20  # A's wall near B's at 11, B's at 11 near A's
    assert agr["conflicts"] == 20  # B's wall at 20 lies on A's free space, far from its walls
    assert align._score(agr) == 20.0


def test_structure_needs_an_occupied_neighbour():
    occ = np.zeros((5, 5), bool)
    occ[0, 0] = True
    occ[2, 2] = occ[3, 3] = True  # diagonal neighbours count
    kept = align._structure(occ)
    assert not kept[0, 0] and kept[2, 2] and kept[3, 3]


def test_distance_to_nothing_is_infinite():
    d = align._distance_to(np.zeros((3, 4), bool))
    assert d.shape == (3, 4) and np.isinf(d).all()
    m = np.zeros((3, 4), bool)
    m[0, 0] = True
    assert align._distance_to(m)[0, 3] == pytest.approx(3.0, abs=0.05)


def test_check_confidence_refuses_below_the_threshold_only():
    details = {"inlier_ratio": 0.9, "overlap_share": 0.5, "ambiguity": 0.1}
    check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), DEFAULT_MIN_CONFIDENCE, "sweep-v0", details))
    with pytest.raises(
        AlignmentRefused, match=r"alignment of A and B refused: confidence 0\.690 < 0\.7"
    ) as exc:
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.69, "sweep-v0", details), what="A and B")
    assert exc.value.exit_code == 3 and "inlier ratio 0.90" in str(exc.value)
    with pytest.raises(AlignmentRefused) as exc:
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.95, "orb-v0"), 0.96)
    assert str(exc.value) == (
        "alignment refused: confidence 0.950 < 0.96 (orb-v0: inlier ratio 0.00, overlap share 0.00, "
        "ambiguity 0.00); the maps may not overlap: give --transform instead"
    )
    with pytest.raises(AlignmentRefused, match=r"overlap share 0\.50, ambiguity 0\.10\); the maps may not"):
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.1, "sweep-v0", details))
    check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.5, "orb-v0"), 0.5)


def test_maps_with_too_little_wall_are_refused():
    empty = OccupancyGrid.from_trinary(np.zeros((30, 30), int), 0.05)
    with pytest.raises(MapValueError, match="map A has no occupied cell"):
        estimate(empty, room())
    d = np.zeros((30, 30), int)
    d[5, 5 : 5 + MIN_WALL_CELLS - 1] = 100
    few = OccupancyGrid.from_trinary(d, 0.05)
    with pytest.raises(AlignmentRefused, match=f"map B has only {MIN_WALL_CELLS - 1} occupied cells"):
        estimate_features(room(), few)
    d[5, 5 : 5 + MIN_WALL_CELLS] = 100
    estimate_features(room(), OccupancyGrid.from_trinary(d, 0.05))  # exactly enough: no refusal


def test_unknown_estimator_and_detector_are_errors():
    g = room()
    with pytest.raises(ConfigError, match="unknown estimator 'fft'.* valid: sweep-v0, orb-v0, sift-v0"):
        estimate(g, g, "fft")
    with pytest.raises(MapValueError, match="detector must be 'orb' or 'sift'"):
        estimate_features(g, g, detector="surf")


def cluttered(seed=0) -> OccupancyGrid:
    """A 160 x 200 room with 14 random three-sided boxes: corners enough for ORB's 31-pixel patches."""
    rng = np.random.default_rng(seed)
    d = np.zeros((160, 200), int)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    for _ in range(14):
        r, c = rng.integers(5, 140), rng.integers(5, 180)
        h, w = rng.integers(3, 20), rng.integers(3, 20)
        d[r : r + h, c] = d[r, c : c + w] = d[r : r + h, c + w] = 100
    return OccupancyGrid.from_trinary(d, 0.05)


@pytest.mark.parametrize("estimator, yaw", [("orb-v0", 0.0), ("orb-v0", 0.4), ("sift-v0", 0.0)])
def test_feature_estimators_find_a_rigid_copy(estimator, yaw):
    g = cluttered()
    p = Pose2(0.3, -0.2, yaw)
    al = estimate(g, moved(g, p), estimator)
    true = p.inverse()
    assert al.estimator == estimator and al.confidence > 0.9
    assert math.hypot(al.pose.x - true.x, al.pose.y - true.y) < 0.03
    assert abs(wrap_angle(al.pose.yaw - true.yaw)) < 0.01
    d = al.details
    assert len(d["keypoints"]) == 2 and min(d["keypoints"]) >= 2
    assert 3 <= d["ransac_inliers"] <= d["matches"]
    # OpenCV stitching's figure, the one multirobot_map_merge thresholds.
    assert d["feature_confidence"] == pytest.approx(d["ransac_inliers"] / (8 + 0.3 * d["matches"]))
    assert d["confidence"] == al.confidence and d["inlier_ratio"] > 0.95


def test_a_feature_miss_is_flagged():
    """SIFT loses this map turned by 0.4 rad (measured: confidence 0); a miss must not be trusted."""
    g = cluttered()
    p = Pose2(0.3, -0.2, 0.4)
    al = estimate(g, moved(g, p), "sift-v0")
    accurate = abs(wrap_angle(al.pose.yaw - p.inverse().yaw)) < 0.01
    assert accurate or al.confidence < DEFAULT_MIN_CONFIDENCE


def test_feature_estimators_keep_the_frames_of_the_origins():
    """B is A's map with its origin 1.5 m east, 0.5 m south: B's frame lies at (-1.5, 0.5) in A's."""
    g = cluttered()
    b = OccupancyGrid(g.logodds, g.resolution_m, Pose2(1.5, -0.5, 0.0))
    for est in ("orb-v0", "sift-v0"):
        al = estimate(g, b, est)
        assert al.pose.x == pytest.approx(-1.5, abs=0.02) and al.pose.y == pytest.approx(0.5, abs=0.02), est


def test_featureless_maps_give_zero_confidence_at_identity():
    d = np.zeros((60, 60), int)
    d[30, 5:55] = 100  # one straight wall: no corner for a keypoint (measured: 0 keypoints)
    g = OccupancyGrid.from_trinary(d, 0.05)
    al = estimate_features(g, g)
    assert al.details["keypoints"] == [0, 0] and al.details["matches"] == 0
    # No pose found: identity, flagged with confidence 0 although the maps agree there.
    assert al.pose == Pose2(0.0, 0.0, 0.0) and al.estimator == "orb-v0"
    assert al.confidence == 0.0 and al.details["confidence"] == 0.0 and al.details["inlier_ratio"] == 1.0


def test_sweep_recovers_a_turned_and_shifted_copy():
    g = room((70, 90))
    p = Pose2(0.4, -0.3, 0.5)
    al = estimate(g, moved(g, p))
    true = p.inverse()
    assert al.estimator == "sweep-v0" and al.confidence > 0.9
    assert abs(wrap_angle(al.pose.yaw - true.yaw)) < 0.02
    assert math.hypot(al.pose.x - true.x, al.pose.y - true.y) < 0.06
    assert al.details["candidates"] >= align.SWEEP_CANDIDATES and al.details["levels_m"][-1] == g.resolution_m


def test_distinct_poses():
    c = np.array([1.0, 1.0])
    p = Pose2(0.0, 0.0, 0.0)
    assert not align._distinct(p, Pose2(0.05, 0.0, 0.0), c, 0.1)
    assert align._distinct(p, Pose2(0.2, 0.0, 0.0), c, 0.1)
    assert align._distinct(p, Pose2(0.0, 0.0, math.radians(4.0)), np.zeros(2), 0.1)  # turned about c
    assert not align._distinct(p, Pose2(0.0, 0.0, math.radians(2.0)), np.zeros(2), 0.1)


def test_occupied_points_are_cell_centres_and_capped():
    g = room()
    pts = align._occupied_points(g)
    assert len(pts) == int(g.occupied.sum())
    rc = np.argwhere(g.occupied)[0] + 0.5
    np.testing.assert_allclose(pts[0], g.cell_to_world(rc))
    few = align._occupied_points(g, limit=10)
    assert len(few) == 10
    np.testing.assert_allclose(few[[0, -1]], pts[[0, -1]])  # evenly strided, both ends kept


def test_map_image_is_dark_walls_on_light_free():
    g = OccupancyGrid.from_trinary(np.array([[100, 0, -1]]), 0.05)
    assert align._map_image(g).tolist() == [[0, 255, 127]]


def test_canvas_is_the_common_grid_or_the_union_at_the_finest_resolution():
    a = GridSpec((10, 20), 0.1)
    g = OccupancyGrid.unknown(a)
    ident = Pose2(0.0, 0.0, 0.0)
    assert canvas_for([g, g], [ident, ident]) == a
    moved_pose = Pose2(1.0, 0.0, 0.0)
    c = canvas_for([g, g], [ident, moved_pose])
    assert c == union_canvas([a, a], [ident, moved_pose], resolution_m=0.1) and c.shape[1] > 20
    fine = OccupancyGrid.unknown(GridSpec((20, 40), 0.05))
    c2 = canvas_for([g, fine], [ident, ident])
    assert c2.resolution_m == 0.05
    # A common grid is kept as it is, even a turned one that a union would make axis-aligned.
    turned = GridSpec((10, 20), 0.1, Pose2(0.33, -0.21, 0.3))
    t = OccupancyGrid.unknown(turned)
    assert canvas_for([t, t], [ident, ident]) == turned
    assert canvas_for([t], [ident]) == turned  # a single map is its own canvas
    assert canvas_for([t, t], [ident, Pose2(0.0, 0.0, 0.1)]).origin.yaw == 0.0


def test_sweep_lands_on_the_true_rotation_step_and_cell():
    g = room((70, 90))
    p = Pose2(0.35, -0.25, math.radians(30.0))
    b = moved(g, p)
    candidates = align._sweep(g, b, g.resolution_m)
    true = p.inverse()
    assert len(candidates) == align.SWEEP_CANDIDATES
    score, best = candidates[0]
    assert score == max(s for s, _ in candidates)
    # The sweep's lattice holds the true turn exactly (30 steps of 1 degree) and its translation to a cell.
    assert abs(wrap_angle(best.yaw - true.yaw)) < 1e-9
    assert math.hypot(best.x - true.x, best.y - true.y) <= 1.5 * g.resolution_m
    # Rotation peaks are at least 5 steps apart.
    steps = [round(math.degrees(q.yaw)) % 360 for _, q in candidates]
    assert all(min(abs(i - j), 360 - abs(i - j)) >= 5 for i in steps for j in steps if i != j)


@pytest.mark.parametrize(
    "offset", [Pose2(0.1, -0.08, math.radians(2.0)), Pose2(-0.06, 0.1, math.radians(-1.5))]
)
def test_refine_converges_from_a_nearby_pose(offset):
    g = room((70, 90))
    p = Pose2(0.4, -0.3, 0.5)
    b = moved(g, p)
    true = p.inverse()
    got = align._refine(g, b, true.compose(offset))
    assert abs(wrap_angle(got.yaw - true.yaw)) < math.radians(0.2)
    assert math.hypot(got.x - true.x, got.y - true.y) < 0.3 * g.resolution_m


def test_sweep_estimate_runs_a_pyramid_on_a_large_pair():
    d = np.zeros((240, 300), int)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[80, 30:150] = d[170, 180:290] = 100
    d[80:200, 150] = 100
    d[140:160, 50:80] = d[30:45, 200:240] = 100
    g = OccupancyGrid.from_trinary(d, 0.05)
    p = Pose2(0.6, -0.4, 0.7)
    b = moved(g, p)
    al = estimate(g, b)
    side = max(*crop_unknown(g, 2).shape, *crop_unknown(b, 2).shape)
    # The coarse level brings the larger side to COARSE_MAX_SIDE cells, halved while above 1.5 cells.
    assert al.details["levels_m"] == [pytest.approx(0.05 * side / align.COARSE_MAX_SIDE), 0.05]
    true = p.inverse()
    assert abs(wrap_angle(al.pose.yaw - true.yaw)) < math.radians(0.2)
    assert math.hypot(al.pose.x - true.x, al.pose.y - true.y) < 0.05

"""Alignment's parts on small synthetic maps: the confidence formula, its factors, agreement counts,
refusals, the estimators' contracts and the output canvas."""

from __future__ import annotations

import dataclasses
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
    CONFIDENCE_FEATURES,
    CONFIDENCE_MODEL,
    CONFIDENCE_MODELS,
    CONFIDENCE_SIGNS,
    DEFAULT_MIN_CONFIDENCE,
    ESTIMATOR_CONFIDENCE,
    INLIER_RADIUS_CELLS,
    MIN_WALL_CELLS,
    Alignment,
    AlignmentRefused,
    ConfidenceModel,
    canvas_for,
    check_confidence,
    confidence_features,
    estimate,
    estimate_features,
    min_confidence_for,
    overlap_agreement,
    verify,
)
from tests.conftest import moved, room


def test_documented_constants():
    """The inlier radius and the wall minimum, as documented; the confidence model is fitted
    (``gridmerge eval align``), with every weight of the sign it must have."""
    assert INLIER_RADIUS_CELLS == 2.0 and MIN_WALL_CELLS == 20
    assert 0.0 < DEFAULT_MIN_CONFIDENCE < 1.0
    assert len(CONFIDENCE_MODEL.weights) == len(CONFIDENCE_FEATURES) == len(CONFIDENCE_SIGNS)
    for w, sign in zip(CONFIDENCE_MODEL.weights, CONFIDENCE_SIGNS, strict=True):
        assert w * sign >= 0
    assert set(align.ESTIMATORS) == {"sweep-v0", "sweep-v1", "sweep-v2", "sweep-v3", "orb-v0", "sift-v0"}


def test_verify_of_the_right_pose_is_confident_and_of_a_wrong_one_not():
    g = room()
    v = verify(g, g, Pose2(0.0, 0.0, 0.0))
    assert v["confidence"] >= DEFAULT_MIN_CONFIDENCE and v["inlier_ratio"] == 1.0 and v["conflicts"] == 0
    assert v["overlap_share"] == 1.0 and v["ambiguity"] == 0.0
    assert v["inliers"] == v["overlap_occupied"] == v["occupied_total"] > 0
    assert verify(g, g, Pose2(0.5, 0.3, 0.4))["confidence"] < DEFAULT_MIN_CONFIDENCE


def test_confidence_is_the_model_of_the_verification_figures():
    g = room()
    for pose in (Pose2(0.0, 0.0, 0.0), Pose2(0.05, 0.0, 0.0), Pose2(0.1, -0.05, 0.02), Pose2(0.2, 0.1, 0.1)):
        for amb in (0.0, 0.9):
            v = verify(g, g, pose, ambiguity=amb)
            expected = float(CONFIDENCE_MODEL(CONFIDENCE_MODEL.features(v)))
            assert v["confidence"] == pytest.approx(expected, abs=1e-6), (pose, amb)
    ratios = [verify(g, g, Pose2(dx, 0.0, 0.0))["inlier_ratio"] for dx in (0.0, 0.05, 0.2, 0.4)]
    assert ratios[0] == 1.0 and ratios[0] > ratios[1] > ratios[2] > ratios[3]


def test_confidence_features_are_the_documented_transforms():
    f = confidence_features(
        {"inliers": 90, "overlap_occupied": 100, "occupied_total": 400, "ambiguity": 0.3, "constraint": 20.0}
    )
    assert f.tolist() == pytest.approx([math.log(9.0), math.log(0.25), 0.3, math.log(101), math.log(21)])
    empty = confidence_features({"inliers": 0, "overlap_occupied": 0, "occupied_total": 0})
    assert np.isfinite(empty).all()  # clipped, not infinite: a model of it is still a number
    # A prior of k agreeing and k disagreeing walls: all of few walls agreeing is weaker evidence.
    figures = {"inliers": 90, "overlap_occupied": 100, "occupied_total": 400}
    assert confidence_features(figures, 5.0)[0] == pytest.approx(math.log(95 / 15))
    few, many = ({"inliers": n, "overlap_occupied": n, "occupied_total": 4 * n} for n in (40, 4000))
    assert confidence_features(few, 5.0)[0] < confidence_features(many, 5.0)[0]
    assert confidence_features(few)[0] == confidence_features(many)[0]  # without it, both are perfect
    m = ConfidenceModel(0.0, (1.0, 0.0, 0.0, 0.0, 0.0), threshold=0.5)
    assert float(m(np.array([0.0] * 5))) == 0.5 and float(m(np.array([1e9, 0, 0, 0, 0]))) == pytest.approx(
        1.0
    )
    with pytest.raises(ValueError, match="5 weights"):
        ConfidenceModel(0.0, (1.0,), threshold=0.5)
    # The log form: -log(1 - a), finite at a = 1.
    assert confidence_features(figures | {"ambiguity": 0.75}, log_ambiguity=True)[2] == pytest.approx(
        math.log(4.0)
    )
    assert np.isfinite(confidence_features(figures | {"ambiguity": 1.0}, log_ambiguity=True)).all()


def test_in_the_log_form_a_rival_as_good_as_the_answer_vetoes_a_long_overlap():
    """Two maps matched along one long aisle: 98 % of 3000 walls agree, but the answer slid
    along the aisle explains them as well (ambiguity 0.97). confidence-v1's linear ambiguity cannot
    outweigh so long an overlap; confidence-v2's log form refuses it, and still accepts the answer
    without a rival."""
    aisle = {"inliers": 2950, "overlap_occupied": 3000, "occupied_total": 4000, "constraint": 1500.0}
    linear, log = CONFIDENCE_MODELS["confidence-v1"], CONFIDENCE_MODELS["confidence-v2"]
    assert log.log_ambiguity and not linear.log_ambiguity
    rival = aisle | {"ambiguity": 0.97}
    assert float(linear(linear.features(rival))) >= linear.threshold
    assert float(log(log.features(rival))) < log.threshold
    assert float(log(log.features(aisle | {"ambiguity": 0.0}))) >= log.threshold


def test_the_confidence_falls_with_ambiguity_and_rises_with_agreement():
    g = room()
    confs = [verify(g, g, Pose2(0.0, 0.0, 0.0), ambiguity=a)["confidence"] for a in (0.0, 0.5, 1.0)]
    assert confs[0] >= confs[1] >= confs[2]
    shifted = [verify(g, g, Pose2(dx, 0.0, 0.0))["confidence"] for dx in (0.0, 0.1, 0.2)]
    assert shifted[0] > shifted[1] > shifted[2]


def test_walls_that_all_run_one_way_constrain_nothing_across():
    """The constraint counts walls across the weakest direction: a corridor's two walls pin
    nothing along it, a room's four pin both directions."""
    d = np.full((40, 200), 0)
    d[5, :] = d[35, :] = 100
    corridor = OccupancyGrid.from_trinary(d, 0.05)
    assert verify(corridor, corridor, Pose2(0.0, 0.0, 0.0))["constraint"] < 5
    g = room()
    v = verify(g, g, Pose2(0.0, 0.0, 0.0))
    assert v["constraint"] > 0.25 * v["inliers"]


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
    walls = align._Walls(a)
    assert align._score(walls, b, Pose2(0.0, 0.0, 0.0)) == 20.0  # the ranking: agreeing minus conflicting
    assert align._score(walls, b, Pose2(0.0, 0.0, 0.0), conflict_weight=5.0) == 40 - 5 * 20


def test_a_model_may_widen_the_inlier_radius():
    """Walls 3 cells apart agree at a radius of 3 (confidence-v2's: a SLAM map bent by a degree is
    that far off 10 m from where it is pinned), not at the sweeps' 2."""
    d = np.zeros((30, 30), int)
    d[5:25, 10] = 100
    a = OccupancyGrid.from_trinary(d, 0.05)
    b = OccupancyGrid.from_trinary(np.roll(d, 3, axis=1), 0.05)  # the wall at column 13
    identity = Pose2(0.0, 0.0, 0.0)
    assert overlap_agreement(a, b, identity)["inliers"] == 0
    assert overlap_agreement(a, b, identity, inlier_radius_cells=3.0)["inliers"] == 40
    assert CONFIDENCE_MODELS["confidence-v2"].inlier_radius_cells == 3.0
    assert CONFIDENCE_MODELS["confidence-v1"].inlier_radius_cells == align.INLIER_RADIUS_CELLS == 2.0
    wide = verify(a, b, identity, model=CONFIDENCE_MODELS["confidence-v2"])
    narrow = verify(a, b, identity, model=CONFIDENCE_MODELS["confidence-v1"])
    assert wide["inlier_ratio"] == 1.0 and narrow["inlier_ratio"] == 0.0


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
    default = align.DEFAULT_ESTIMATOR
    check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), DEFAULT_MIN_CONFIDENCE, default, details))
    below = DEFAULT_MIN_CONFIDENCE - 0.01
    with pytest.raises(
        AlignmentRefused,
        match=rf"alignment of A and B refused: confidence {below:.3f} < {DEFAULT_MIN_CONFIDENCE:g}",
    ) as exc:
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), below, default, details), what="A and B")
    assert exc.value.exit_code == 3 and "inlier ratio 0.90" in str(exc.value)
    with pytest.raises(AlignmentRefused) as exc:
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.95, "orb-v0"), 0.96)
    assert str(exc.value) == (
        "alignment refused: confidence 0.950 < 0.96 (orb-v0: inlier ratio 0.00, overlap share 0.00, "
        "ambiguity 0.00); the maps may not overlap: give --transform instead"
    )
    with pytest.raises(AlignmentRefused, match=r"overlap share 0\.50, ambiguity 0\.10\); the maps may not"):
        check_confidence(Alignment(Pose2(0.0, 0.0, 0.0), 0.1, "sweep-v1", details))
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
    with pytest.raises(
        ConfigError,
        match="unknown estimator 'fft'.* valid: sweep-v0, sweep-v1, sweep-v2, sweep-v3, orb-v0, sift-v0",
    ):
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
    assert al.estimator == align.DEFAULT_ESTIMATOR and al.confidence > 0.9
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


@pytest.mark.parametrize("version", ["sweep-v0", "sweep-v1"])
def test_sweep_lands_on_the_true_rotation_step_and_cell(version):
    cfg = align.SWEEPS[version]
    g = room((70, 90))
    p = Pose2(0.35, -0.25, math.radians(30.0))
    b = moved(g, p)
    candidates = align._sweep(g, b, g.resolution_m, cfg)
    true = p.inverse()
    assert len(candidates) == align.SWEEP_CANDIDATES
    score, best = candidates[0]
    assert score == max(s for s, _ in candidates)
    # The sweep's lattice holds the true turn exactly (30 degrees, a multiple of both steps) and
    # its translation to a cell.
    assert abs(wrap_angle(best.yaw - true.yaw)) < 1e-9
    assert math.hypot(best.x - true.x, best.y - true.y) <= 1.5 * g.resolution_m
    # Rotation peaks are at least 5 degrees apart.
    steps = [round(math.degrees(q.yaw)) % 360 for _, q in candidates]
    assert all(min(abs(i - j), 360 - abs(i - j)) >= 5 for i in steps for j in steps if i != j)


def test_rotation_preselection_keeps_the_true_turn_and_its_right_angles():
    """A room of right angles turned by 30 degrees: the wall orientations meet at 30 (and 120, 210,
    300); only rotations near those are swept. A map of walls in every direction gets all."""
    g = room((70, 90))
    b = moved(g, Pose2(0.35, -0.25, math.radians(30.0)))
    step = math.radians(2.0)
    chosen = align._rotation_candidates(g, b, step)
    assert chosen is not None and len(chosen) < 0.25 * (2 * math.pi / step)
    turn = Pose2(0.35, -0.25, math.radians(30.0)).inverse().yaw
    assert min(abs(wrap_angle(c - turn)) for c in chosen) < 1e-9
    yy, xx = np.mgrid[:120, :120]
    rings = np.where(np.isin(np.hypot(yy - 60, xx - 60).astype(int), [20, 40]), 100, 0)
    disc = OccupancyGrid.from_trinary(np.where(np.hypot(yy - 60, xx - 60) > 50, -1, rings), 0.05)
    assert align._rotation_candidates(disc, disc, step) is None  # no clear orientation: sweep all


@pytest.mark.parametrize("version", ["sweep-v0", "sweep-v1", "sweep-v2", "sweep-v3"])
def test_every_sweep_finds_a_turned_copy(version):
    g = crop_unknown(room((70, 90)))
    p = Pose2(0.4, -0.3, 0.5)
    al = estimate(g, moved(g, p), version)
    assert al.estimator == version
    assert abs(wrap_angle(al.pose.yaw - p.inverse().yaw)) < 1e-2
    assert al.confidence >= min_confidence_for(version)


def test_each_estimator_pins_its_confidence_model():
    """An estimator's confidence is its own model of the figures, and refusal is at that model's
    threshold: fitting a model for a new estimator leaves the earlier ones' answers as they were."""
    assert set(ESTIMATOR_CONFIDENCE) == set(align.ESTIMATORS)
    assert set(ESTIMATOR_CONFIDENCE.values()) <= set(CONFIDENCE_MODELS)
    g = crop_unknown(room((70, 90)))
    b = moved(g, Pose2(0.4, -0.3, 0.5))
    for name in ("sweep-v1", "sweep-v2", "sweep-v3"):
        al = estimate(g, b, name)
        model = CONFIDENCE_MODELS[ESTIMATOR_CONFIDENCE[name]]
        assert al.confidence == pytest.approx(float(model(model.features(al.details))), abs=1e-6)
        assert min_confidence_for(name) == model.threshold
        below = dataclasses.replace(al, confidence=model.threshold - 1e-3)
        with pytest.raises(AlignmentRefused, match=f"< {model.threshold:g}"):
            check_confidence(below)  # no threshold given: the estimator's own
        check_confidence(dataclasses.replace(al, confidence=model.threshold))
    assert min_confidence_for("orb-v0") == CONFIDENCE_MODELS["confidence-v0"].threshold
    assert min_confidence_for("my.module:estimator") == DEFAULT_MIN_CONFIDENCE  # a plug-in: the default's
    assert CONFIDENCE_MODEL == CONFIDENCE_MODELS[ESTIMATOR_CONFIDENCE[align.DEFAULT_ESTIMATOR]]


@pytest.mark.parametrize("origin_yaw", [0.0, 0.7])
def test_the_weakest_direction_runs_along_a_corridors_walls(origin_yaw):
    """Two long parallel walls pin nothing along them: the weakest direction is the walls' own, in A's
    frame whatever the grid's turn in it; a room's walls of both directions pin both."""
    d = np.full((40, 200), -1)
    d[10:30, :] = 0
    d[10, :] = d[29, :] = 100
    corridor = OccupancyGrid.from_trinary(d, 0.05, Pose2(1.0, -2.0, origin_yaw))
    v = align._weakest_direction(align._Walls(corridor), corridor, Pose2(0.0, 0.0, 0.0))
    along = np.array([math.cos(origin_yaw), math.sin(origin_yaw)])
    assert np.linalg.norm(v) == pytest.approx(1.0) and abs(v @ along) == pytest.approx(1.0, abs=1e-3)


def test_a_piece_of_a_corridor_is_ambiguous_and_refused_a_room_copy_is_not():
    """Slid along a corridor, a piece of it fits as well: sweep-v2 says so and refuses it."""
    d = np.full((40, 300), -1)
    d[10:30, :] = 0
    d[10, :] = d[29, :] = d[10:30, 0] = 100
    corridor = OccupancyGrid.from_trinary(d, 0.05)
    piece = OccupancyGrid.from_trinary(d[:, 150:230].copy(), 0.05)
    al = estimate(corridor, piece, "sweep-v2")
    assert al.details["ambiguity"] > 0.9 and al.confidence < min_confidence_for("sweep-v2")
    g = crop_unknown(room((70, 90)))
    copy = estimate(g, moved(g, Pose2(0.4, -0.3, 0.5)), "sweep-v2")
    assert copy.details["ambiguity"] < 0.5 and copy.confidence >= min_confidence_for("sweep-v2")


@pytest.mark.parametrize("slide", [True, False])
def test_the_slide_alone_makes_a_corridor_piece_ambiguous(monkeypatch, slide):
    """With the true pose as the only candidate, nothing but the slide can find that the piece fits
    as well further along the corridor: the ambiguity is high with it and 0 without it."""
    d = np.full((40, 300), -1)
    d[10:30, :] = 0
    d[10, :] = d[29, :] = 100
    corridor = OccupancyGrid.from_trinary(d, 0.05)
    piece = OccupancyGrid.from_trinary(d[:, 150:230].copy(), 0.05)
    truth = Pose2(150 * 0.05, 0.0, 0.0)
    monkeypatch.setattr(align, "_sweep", lambda a, b, res_m, cfg: [(1.0, truth)])
    monkeypatch.setattr(align, "_feature_pose", lambda a, b, detector: (None, {}))
    cfg = dataclasses.replace(align.SWEEPS["sweep-v2"], slide=slide)
    al = align.estimate_sweep(corridor, piece, cfg)
    assert abs(al.pose.y) < 0.05 and abs(al.pose.yaw) < 1e-3  # along x nothing pins it
    if slide:
        assert al.details["ambiguity"] > 0.9 and al.confidence < min_confidence_for("sweep-v2")
        assert all(abs(q["y"] - al.pose.y) < 1e-6 for q in al.details["alternatives"])  # slid along x
    else:
        assert al.details["ambiguity"] == 0.0 and al.details["alternatives"] == []


def test_translation_peaks_are_the_best_separated_local_maxima():
    corr = np.zeros((40, 50), np.float32)
    corr[10, 10], corr[10, 12], corr[30, 40], corr[20, 25], corr[5, 45] = 9.0, 8.0, 7.0, 3.0, 9.0
    # The global maximum first (the first in row-major order on a tie); (10, 12) lies within the
    # separation of (10, 10) and is no peak of its own; (20, 25) is below half the best.
    assert align._translation_peaks(corr, 1) == [(9.0, (5, 45))]
    assert align._translation_peaks(corr, 3) == [(9.0, (5, 45)), (9.0, (10, 10)), (7.0, (30, 40))]
    assert align._translation_peaks(corr, 2) == [(9.0, (5, 45)), (9.0, (10, 10))]
    assert align._translation_peaks(-np.ones((4, 4), np.float32), 3) == [(-1.0, (0, 0))]


def test_sweep_v2_keeps_several_shifts_of_each_rotation_and_v1_one():
    g = room((70, 90))
    b = moved(g, Pose2(0.35, -0.25, math.radians(30.0)))
    one = align._sweep(g, b, g.resolution_m, align.SWEEPS["sweep-v1"])
    several = align._sweep(g, b, g.resolution_m, align.SWEEPS["sweep-v2"])
    assert len(one) == align.SWEEP_CANDIDATES
    assert align.SWEEP_CANDIDATES < len(several) <= 3 * align.SWEEP_CANDIDATES
    assert several[0] == one[0]  # the best pose of the best rotation leads either way


@pytest.mark.parametrize(
    "offset", [Pose2(0.1, -0.08, math.radians(2.0)), Pose2(-0.06, 0.1, math.radians(-1.5))]
)
def test_refine_converges_from_a_nearby_pose(offset):
    g = room((70, 90))
    p = Pose2(0.4, -0.3, 0.5)
    b = moved(g, p)
    true = p.inverse()
    exact = align._refiner(g, b)(true.compose(offset))
    fused = align._refiner(g, b, fused=True)(true.compose(offset))
    for got in (exact, fused):
        assert abs(wrap_angle(got.yaw - true.yaw)) < math.radians(0.2)
        assert math.hypot(got.x - true.x, got.y - true.y) < 0.3 * g.resolution_m
    # The fused cost is the same function in float32: the same minimum, to far below a cell.
    assert math.hypot(fused.x - exact.x, fused.y - exact.y) < 0.02 * g.resolution_m
    assert abs(wrap_angle(fused.yaw - exact.yaw)) < math.radians(0.02)


def test_the_fused_refinement_is_the_exact_cost_in_float32():
    """sweep-v3's refinement minimises what sweep-v2's does: the same answer, overlap and ambiguity on a
    copy (its confidence is another model's, so its inlier counts are at another radius)."""
    g = crop_unknown(room((70, 90)))
    b = moved(g, Pose2(0.4, -0.3, 0.5))
    v2, v3 = estimate(g, b, "sweep-v2"), estimate(g, b, "sweep-v3")
    assert math.hypot(v3.pose.x - v2.pose.x, v3.pose.y - v2.pose.y) < 0.05 * g.resolution_m
    assert abs(wrap_angle(v3.pose.yaw - v2.pose.yaw)) < math.radians(0.05)
    assert v3.details["overlap_occupied"] == pytest.approx(v2.details["overlap_occupied"], rel=0.01)
    assert v3.details["ambiguity"] == pytest.approx(v2.details["ambiguity"], abs=0.01)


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
    # The coarse level brings the larger side to the version's coarse side, halved while above 1.5 cells.
    coarse = 0.05 * side / align.SWEEPS[align.DEFAULT_ESTIMATOR].coarse_side
    levels = [coarse]
    while levels[-1] / 2 > 0.05 * 1.5:
        levels.append(levels[-1] / 2)
    assert len(levels) >= 2 and al.details["levels_m"] == [*map(pytest.approx, levels), 0.05]
    true = p.inverse()
    assert abs(wrap_angle(al.pose.yaw - true.yaw)) < math.radians(0.2)
    assert math.hypot(al.pose.x - true.x, al.pose.y - true.y) < 0.05

"""The SLAM: correlative search against its brute-force reference, recovery of known offsets of real
(pymunk-cast) scans, the pose graph, the front end's input checks, and CARMEN logs."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from mapping import (
    ConfigError,
    GridSpec,
    MapFormatError,
    MapValueError,
    OccupancyGrid,
    Pose2,
    integrate_scan,
    integrate_scan_into,
)
from mapping.carmen import read_carmen, read_relations, relation_errors
from mapping.pose_graph import Edge, optimise, relative
from mapping.scan_match import (
    LikelihoodField,
    branch_and_bound_search,
    correlative_search,
    exhaustive_search,
    refine,
    search_reference,
)
from mapping.slam import _OCCUPIED_LOGODDS, Slam, SlamConfig
from sim import LaserConfig, build_space, cast_reference, make_world, sample_starts
from tests.conftest import REPO

REAL_LOGS = REPO.parent / "shared" / "real_logs"


def _random_field(rng: np.random.Generator, n: int = 160) -> LikelihoodField:
    occ = np.zeros((n, n), bool)
    for _ in range(12):  # random wall segments
        r, c = rng.integers(10, n - 10, 2)
        if rng.random() < 0.5:
            occ[r, c : c + rng.integers(10, 60)] = True
        else:
            occ[r : r + rng.integers(10, 60), c] = True
    return LikelihoodField.from_occupied(occ, GridSpec((n, n), 0.05), 0.08)


@pytest.mark.parametrize("seed", range(6))
def test_branch_and_bound_finds_the_reference_best_pose(seed):
    rng = np.random.default_rng(seed)
    field = _random_field(rng)
    points = rng.uniform(-3.0, 3.0, (80, 2))
    prior = Pose2(4.0 + rng.uniform(-0.5, 0.5), 4.0 + rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi))
    if seed % 2:  # points on a 0.1 m lattice: many poses tie, and ties must go the reference's way
        points = np.round(points, 1)
    for xy_m in (0.0, 0.1, 0.4, 1.3):  # 1, 5, 17 and 53 shifts a side: zero to four levels of blocks
        for cost in (0.0, 0.05):
            kw = dict(
                xy_window_m=xy_m,
                turn_window_rad=math.radians(6),
                turn_step_rad=math.radians(1),
                motion_cost=cost,
            )
            ref = search_reference(field, points, prior, **kw)
            whole = exhaustive_search(field, points, prior, **kw)
            assert whole.pose == ref.pose and whole.score == ref.score
            fast = branch_and_bound_search(field, points, prior, **kw)
            assert fast.pose == ref.pose and fast.score == ref.score
            chosen = correlative_search(field, points, prior, **kw)
            assert chosen.pose == ref.pose and chosen.score == ref.score


@pytest.mark.parametrize("search", [exhaustive_search, branch_and_bound_search, search_reference])
def test_a_search_near_the_fields_edge_matches_the_same_search_with_room_around(search):
    """Scans that a shift could take off the field are searched on zero-padded counts, the others on
    the counts as they are: the field embedded in a wide margin of zeros gives the same matches."""
    rng = np.random.default_rng(7)
    n = 120
    occ = np.zeros((n, n), bool)
    occ[[2, n - 3], :] = occ[:, [2, n - 3]] = True  # walls along every edge
    occ[40, 20:100] = occ[20:90, 70] = True
    field = LikelihoodField.from_occupied(occ, GridSpec((n, n), 0.05), 0.08)
    margin = 200
    wide_spec = GridSpec((n + 2 * margin,) * 2, 0.05, Pose2(-margin * 0.05, -margin * 0.05, 0.0))
    wide = LikelihoodField(np.pad(field.values, margin), wide_spec)
    kw = dict(
        xy_window_m=0.6, turn_window_rad=math.radians(4), turn_step_rad=math.radians(1), motion_cost=0.02
    )
    for radius_m in (1.0, 2.9, 4.0):  # inside, within a shift of the edge, partly off the field
        angle = rng.uniform(-math.pi, math.pi, 60)
        r = radius_m * np.sqrt(rng.uniform(0.2, 1.0, 60))
        points = np.stack([r * np.cos(angle), r * np.sin(angle)], -1)
        prior = Pose2(3.0, 3.0, float(rng.uniform(-math.pi, math.pi)))
        tight, roomy = search(field, points, prior, **kw), search(wide, points, prior, **kw)
        assert tight.pose == roomy.pose and tight.score == roomy.score
        assert tight.score > 0


def _corridor(n_cols: int = 400) -> tuple[LikelihoodField, np.ndarray]:
    """Two long walls 2 m apart (y = 1 and 3 m, x from 0 to 20 m) and a scan of them from (10, 2)."""
    occ = np.zeros((80, n_cols), bool)
    occ[[20, 60], :] = True
    field = LikelihoodField.from_occupied(occ, GridSpec(occ.shape, 0.05), 0.08)
    x = np.linspace(-3.0, 3.0, 61)
    points = np.concatenate(
        [np.stack([x, np.full_like(x, -0.975)], -1), np.stack([x, np.full_like(x, 1.025)], -1)]
    )
    return field, points


def test_a_motion_cost_keeps_a_corridor_scan_at_the_prior_instead_of_a_window_edge():
    field, points = _corridor()
    prior = Pose2(10.0, 2.05, 0.0)  # 5 cm off across the corridor; along it, nothing says where
    kw = dict(xy_window_m=0.2, turn_window_rad=math.radians(4), turn_step_rad=math.radians(0.5))
    free = correlative_search(field, points, prior, **kw)
    held = correlative_search(field, points, prior, motion_cost=0.05, **kw)
    assert free.pose.x == pytest.approx(prior.x - 0.2)  # every shift along the walls ties: the first wins
    assert (
        held.pose.x == pytest.approx(prior.x) and held.pose.y == pytest.approx(2.0) and held.pose.yaw == 0.0
    )
    assert held.score == pytest.approx(free.score)  # the reported score is the fit, without the cost
    moved = Pose2(held.pose.x + 0.03, held.pose.y + 0.02, 0.01)  # refined from a nearby pose
    loose = refine(field, points, moved, iterations=10, prior_weight=1.0).pose
    assert abs(loose.x - moved.x) < 0.005  # along the corridor nothing moves it
    assert abs(loose.y - 2.0) < 0.01 and abs(loose.yaw) < math.radians(0.2)  # across, the walls place it
    stiff = refine(field, points, moved, iterations=10, prior_weight=1e4).pose
    assert abs(stiff.y - moved.y) < 0.005  # a strong prior holds it where it started


def test_points_off_the_field_score_zero_not_garbage():
    field = _random_field(np.random.default_rng(1), 60)
    far = np.array([[100.0, 100.0], [-50.0, 3.0]])
    match = correlative_search(
        field, far, Pose2(1.0, 1.0, 0.0), xy_window_m=0.2, turn_window_rad=0.05, turn_step_rad=0.01
    )
    assert match.score == 0.0


@pytest.fixture(scope="module")
def office_scans():
    """The office world, and noise-free scans cast with pymunk's reference ray cast from a start pose."""
    world = make_world("office-v0", 0)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    start = sample_starts(world, 1, np.random.default_rng(3), robot_radius_m=0.15, resolution_m=0.05)[0]
    space = build_space(world)
    angles = laser.angles()
    ranges = cast_reference(space, start, angles, laser)
    return start, angles, ranges, laser


@pytest.mark.parametrize(
    "offset", [(0.3, 0.0, 0.0), (0.0, -0.25, 0.0), (0.0, 0.0, 10.0), (-0.2, 0.2, -7.0), (0.3, -0.3, 10.0)]
)
def test_the_matcher_recovers_known_offsets_of_real_scans(office_scans, offset):
    start, angles, ranges, laser = office_scans
    spec = GridSpec((400, 400), 0.05, Pose2(start.x - 10.0, start.y - 10.0, 0.0))
    grid = integrate_scan(
        OccupancyGrid.unknown(spec), ranges, angles, start, range_min_m=0.1, range_max_m=laser.range_max_m
    )
    field = LikelihoodField.from_occupied(grid.occupied, spec, 0.08)
    hit = np.isfinite(ranges)
    points = np.stack([ranges[hit] * np.cos(angles[hit]), ranges[hit] * np.sin(angles[hit])], -1)
    dx, dy, dyaw = offset
    prior = Pose2(start.x + dx, start.y + dy, start.yaw + math.radians(dyaw))
    coarse = correlative_search(
        field,
        points,
        prior,
        xy_window_m=0.35,
        turn_window_rad=math.radians(11),
        turn_step_rad=math.radians(0.5),
    )
    found = refine(field, points, coarse.pose, iterations=10).pose
    assert math.hypot(found.x - start.x, found.y - start.y) <= 0.02
    assert abs(math.remainder(found.yaw - start.yaw, 2 * math.pi)) <= math.radians(0.3)


def _loop(n: int, rng: np.random.Generator, noise: tuple[float, float, float]):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    true = np.stack(
        [5 * np.cos(t), 5 * np.sin(t), np.remainder(t + np.pi / 2 + np.pi, 2 * np.pi) - np.pi], -1
    )
    edges, est = [], [true[0]]
    for k in range(1, n):
        rel = relative(true[k - 1], true[k]) + rng.normal(0, noise)
        edges.append(Edge(k - 1, k, Pose2(*rel), 0.01, 0.005))
        p = est[-1]
        c, s = math.cos(p[2]), math.sin(p[2])
        est.append(np.array([p[0] + c * rel[0] - s * rel[1], p[1] + s * rel[0] + c * rel[1], p[2] + rel[2]]))
    return true, np.array(est), edges


def test_a_loop_closure_pulls_the_chain_back_and_a_wrong_one_is_outweighed():
    true, est, edges = _loop(300, np.random.default_rng(0), (0.01, 0.01, 0.004))
    close = Edge(299, 0, Pose2(*relative(true[299], true[0])), 0.02, 0.01, robust=True)
    err = lambda p: float(np.hypot(*(p[:, :2] - true[:, :2]).T).max())  # noqa: E731
    closed = optimise(est, [*edges, close])
    assert err(closed) < 0.5 * err(est)
    assert np.array_equal(closed[0], est[0])  # the first pose holds the frame
    wrong = Edge(299, 100, Pose2(3.0, 1.0, 0.5), 0.02, 0.01, robust=True)
    both = optimise(est, [*edges, close, wrong])
    assert err(both) == pytest.approx(err(closed), abs=0.05)
    # Without the robust loss the same wrong closure wrecks the graph.
    plain = optimise(est, [*edges, close, Edge(299, 100, Pose2(3.0, 1.0, 0.5), 0.02, 0.01)])
    assert err(plain) > 2 * err(both)


def test_the_front_end_takes_rep117_ranges_and_refuses_bad_input():
    slam = Slam(SlamConfig(range_max_m=8.0))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 5)
    ranges = np.array([2.0, np.nan, np.inf, -np.inf, 9.0])  # a hit, no reading, no return, too close, beyond
    assert slam.add_scan(0.0, ranges, angles, Pose2(1.0, 2.0, 0.3)) == Pose2(0.0, 0.0, 0.0)
    assert slam.grid().occupied.sum() == 1
    for bad, match in [
        ((np.array([]), np.array([])), "at least one beam"),
        ((np.ones(3), np.ones(4)), "one length"),
        ((np.ones((2, 2)), np.ones((2, 2))), "1-D"),
    ]:
        with pytest.raises(MapValueError, match=match):
            slam.add_scan(1.0, *bad, Pose2(0.0, 0.0, 0.0))
    with pytest.raises(MapValueError, match="odometry pose must be finite"):
        slam.add_scan(1.0, ranges, angles, Pose2(0.0, float("nan"), 0.0))
    with pytest.raises(MapValueError, match="angles must be finite"):
        slam.add_scan(1.0, ranges, np.array([0, 1, np.inf, 2, 3.0]), Pose2(0.0, 0.0, 0.0))


def _render_from_scratch(slam: Slam, keyframes: list, poses: list | None = None) -> np.ndarray:
    """A map of ``keyframes`` integrated one by one at their current poses (or ``poses``), traced anew."""
    c = slam.config
    m = np.zeros(slam.spec.shape, np.float32)
    for kf, pose in zip(keyframes, poses or [kf.pose for kf in keyframes], strict=True):
        integrate_scan_into(
            m,
            slam.spec,
            *kf.beams_to_insert(c.range_max_m),
            pose,
            range_min_m=c.range_min_m,
            range_max_m=c.range_max_m,
            free_limit_m=c.free_limit_m,
        )
    return m


def _turn_on_the_spot(slam: Slam, start: Pose2, scans: int = 11):
    """Feed ``slam`` noise-free scans turning on the spot, 30 degrees a scan (every scan a keyframe),
    yielding each scan's index once it is in."""
    laser = LaserConfig(beams=120, fov_rad=math.radians(120), range_max_m=8.0)
    space, angles = build_space(make_world("office-v0", 0)), laser.angles()
    for k in range(scans):
        pose = Pose2(start.x, start.y, start.yaw + math.radians(30 * k))
        ranges = cast_reference(space, pose, angles, laser)
        slam.add_scan(float(k), ranges, angles, start.inverse().compose(pose))
        yield k


def test_a_local_map_holds_the_last_finished_submap_and_the_current_one(office_scans):
    """With ``local_map`` the front end matches against Cartographer's local map, not the whole map."""
    slam = Slam(SlamConfig(range_max_m=8.0, local_map=True, submap_keyframes=3, loop_closure=False))
    for k in _turn_on_the_spot(slam, office_scans[0]):
        n = len(slam.keyframes)
        assert n == k + 1
        expected = _render_from_scratch(slam, slam.keyframes[max(0, (n // 3 - 1) * 3) :])
        assert np.array_equal(slam._maps["local"], expected), n
    # Late in the turn the first scans' walls have left the local map, though not the whole map.
    local_known, all_known = slam._maps["local"] != 0, slam._maps["all"] != 0
    assert np.all(all_known[local_known]) and all_known.sum() > 1.3 * local_known.sum()


def test_after_the_graph_moves_every_map_is_its_keyframes_traced_anew(monkeypatch):
    """A keyframe keeps its traced footprint for the next map that takes it at the same pose: after
    each re-render, the whole, old and local maps must equal renders that trace every scan afresh."""
    from sim import SimConfig, run_simulation

    checked = []
    render = Slam._render

    def checked_render(slam: Slam) -> None:
        render(slam)
        n, size = len(slam.keyframes), slam.config.submap_keyframes
        for which, kfs in [
            ("all", slam.keyframes),
            ("old", slam.keyframes[: slam._old_upto]),
            ("local", slam.keyframes[max(0, (n // size - 1) * size) :]),
        ]:
            assert np.array_equal(slam._maps[which], _render_from_scratch(slam, kfs)), (which, n)
        checked.append(n)

    monkeypatch.setattr(Slam, "_render", checked_render)
    cfg = SimConfig(world="office-v0", robot_count=1, noise_levels=0.3, seed=1, duration_s=90.0)
    run = run_simulation(dataclasses.replace(cfg, mapper="graph-v2"))
    assert run.robots[0].mapping["loop_closures"] > 0
    assert len(checked) >= 3  # measured 2026-12-17: 8 re-renders on this run


def _walls(logodds: np.ndarray) -> np.ndarray:
    return logodds > _OCCUPIED_LOGODDS


def _walls_near(walls: np.ndarray, other: np.ndarray) -> float:
    """The share of ``walls`` cells within one cell of an ``other`` wall cell."""
    near = cv2.dilate(other.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return float(walls[near].sum()) / max(1, int(walls.sum()))


def test_a_submap_render_carries_each_submap_by_its_keyframes_motion(office_scans):
    """With ``submap_render`` (graph-v3) a re-render places each finished submap by the rigid motion of
    its keyframes, instead of tracing them anew: moved as a whole by a known motion, the finished
    submaps' walls land on the walls of a render from scratch, and the local map is still exact."""
    cfg = SlamConfig(range_max_m=8.0, local_map=True, submap_keyframes=3, loop_closure=False)
    slam = Slam(dataclasses.replace(cfg, submap_render=True))
    for _ in _turn_on_the_spot(slam, office_scans[0]):
        pass
    assert len(slam.keyframes) == 11 and len(slam._submaps) == 4  # three finished, one growing
    traced = [kf.pose for kf in slam.keyframes]
    motion = Pose2(0.4, -0.3, math.radians(12.0))
    for kf in slam.keyframes:
        kf.pose = motion.compose(kf.pose)
    slam._render()
    for s in range(3):
        assert np.allclose(tuple(slam._submap_motion(s)), tuple(motion), atol=1e-9), s
    local = slam.keyframes[6:]
    assert np.array_equal(slam._maps["local"], _render_from_scratch(slam, local))
    want, got = _walls(_render_from_scratch(slam, slam.keyframes)), _walls(slam._maps["all"])
    assert _walls_near(got, want) > 0.97 and _walls_near(want, got) > 0.97
    # The motion is not lost in the resampling: the walls are far from where they were.
    assert _walls_near(got, _walls(_render_from_scratch(slam, slam.keyframes, traced))) < 0.5


def test_a_submap_holds_its_scans_as_traced_while_it_and_the_map_grow():
    """A finished submap's grid, wherever it and the map grew, is its keyframes' scans traced in
    order at the poses they were traced at, to the bit, on a run whose graph moved them since."""
    from sim import SimConfig
    from sim.run import Simulation

    sim = Simulation(
        SimConfig(world="warehouse-v0", noise_levels=0.3, seed=2, duration_s=90.0, mapper="graph-v3")
    )
    sim.reset()
    while not sim.step():
        pass
    assert sim.result().robots[0].mapping["loop_closures"] > 0
    s = sim.mappers[0].slam
    size, res = s.config.submap_keyframes, s.spec.resolution_m
    finished = s._submaps[: len(s.keyframes) // size]
    assert len(finished) >= 5
    assert max(max(map(abs, s._submap_motion(k))) for k in range(len(finished))) > 0.01  # moved
    for k, sub in enumerate(finished):
        want = _render_from_scratch(s, s.keyframes[k * size : (k + 1) * size], sub.poses)
        got = np.zeros_like(want)
        r0 = round((sub.origin_xy[1] - s.spec.origin.y) / res)
        c0 = round((sub.origin_xy[0] - s.spec.origin.x) / res)
        got[r0 : r0 + sub.logodds.shape[0], c0 : c0 + sub.logodds.shape[1]] = sub.logodds
        assert np.array_equal(got, want), k


def test_config_is_checked():
    with pytest.raises(ConfigError, match="search_xy_m must be >= 0"):
        SlamConfig(search_xy_m=-1.0)
    with pytest.raises(ConfigError, match="loop_min_score must lie in"):
        SlamConfig(loop_min_score=1.5)


def test_malformed_log_lines_name_their_line(tmp_path):
    good = "FLASER 3 1.0 2.0 81.83 0 0 0 0 0 0 1.5 host 1.5\n"
    path = tmp_path / "a.clf"
    path.write_text("# a comment\nPARAM robot_x 0\n" + good + "ODOM 0 0 0 0 0 0 1.6 host 1.6\n")
    log = read_carmen(path)
    assert len(log) == 1 and np.isinf(log.ranges[0, 2]) and log.angles[0] == -math.pi / 2
    for line, match in [
        ("FLASER 3 1.0 2.0 0 0 0 0 0 0 1.5 host 1.5\n", "line 2: FLASER with 3 ranges needs 14 fields"),
        ("FLASER 3 1.0 x 3 0 0 0 0 0 0 1.5 host 1.5\n", "line 2: FLASER holds a value that is not a number"),
        ("FLASER three 1 2 3\n", "line 2: FLASER lacks a whole number"),
        ("ODOM 0 0 nan 0 0 0 1.6 host 1.6\n", "line 2: ODOM holds a value that is not finite"),
    ]:
        path.write_text(good + line)
        with pytest.raises(MapFormatError, match=match):
            read_carmen(path)
    path.write_text("PARAM only\n")
    with pytest.raises(MapFormatError, match="no FLASER or ROBOTLASER1"):
        read_carmen(path)


def test_relation_errors_are_zero_for_the_truth_and_name_missing_times():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [1.0, 1.0, 1.0]])
    t = np.array([10.0, 11.0, 12.0])
    from mapping.carmen import Relations

    rel = Relations(np.array([10.0, 11.0]), np.array([11.0, 12.0]), relative(poses[:2], poses[1:]))
    trans, rot = relation_errors(t, poses, rel)
    assert np.allclose(trans, 0) and np.allclose(rot, 0)
    shifted = poses + [0.0, 0.1, 0.0]  # a common shift changes no relative pose
    assert np.allclose(relation_errors(t, shifted, rel)[0], 0)
    with pytest.raises(MapFormatError, match="match no scan"):
        relation_errors(t, poses, Relations(np.array([10.5]), np.array([11.0]), rel.delta[:1]))


@pytest.fixture(scope="module")
def intel():
    path = REAL_LOGS / "intel.clf.bz2"
    if not path.is_file():
        pytest.skip(f"real logs not available at {REAL_LOGS}")
    return read_carmen(path), read_relations(REAL_LOGS / "intel.relations")


def test_the_intel_log_reads_as_its_readme_says(intel):
    log, rel = intel
    assert len(log) == 13_631 and log.ranges.shape == (13_631, 180)
    assert len(rel.t1) == 2_984 and np.all(np.isin(rel.t1, log.t_s)) and np.all(np.isin(rel.t2, log.t_s))
    # Odometry alone: the benchmark's published 7.4 m and 39 degrees.
    trans, rot = relation_errors(log.t_s, log.odometry, rel)
    assert trans.mean() == pytest.approx(7.4, abs=0.05) and np.degrees(rot).mean() == pytest.approx(
        39.2, abs=0.1
    )


def test_slam_on_the_start_of_intel_beats_odometry(intel):
    log, rel = intel
    n = 1500
    slam = Slam(SlamConfig(range_max_m=30.0))
    for k in range(n):
        slam.add_scan(log.t_s[k], log.ranges[k], log.angles, Pose2(*log.odometry[k]))
    slam.finish()
    t = np.array([s for s, _ in slam.scan_poses()])
    poses = np.array([tuple(p) for _, p in slam.scan_poses()])
    inside = (rel.t1 <= t[-1]) & (rel.t2 <= t[-1])
    from mapping.carmen import Relations

    sub = Relations(rel.t1[inside], rel.t2[inside], rel.delta[inside])
    trans, rot = relation_errors(t, poses, sub)
    odom_trans, odom_rot = relation_errors(log.t_s[:n], log.odometry[:n], sub)
    assert inside.sum() > 100
    # Measured (2026-12-16): 0.025 m and 0.63 degrees on these 166 relations, against odometry's
    # 0.017 m and 1.33 degrees: this early, before the drift adds up, odometry's translation is good.
    assert trans.mean() < 0.04
    assert rot.mean() < 0.6 * odom_rot.mean()


def test_settings_from_text_are_parsed_by_type_and_refused_with_the_value():
    from mapping.slam import SlamConfig, parse_settings, with_settings

    c = with_settings(SlamConfig(), {"motion_cost": "0.1", "max_points": "60", "loop_closure": "false"})
    assert (c.motion_cost, c.max_points, c.loop_closure) == (0.1, 60, False)
    assert parse_settings({"free_limit_m": "none"}) == {"free_limit_m": None}
    for bad, says in [
        ({"motion_costs": "1"}, "did you mean 'motion_cost'"),
        ({"max_points": "6.5"}, "max_points takes int, got '6.5'"),
        ({"loop_closure": "yes"}, "takes true or false"),
        ({"motion_cost": "-0.5"}, "motion_cost must be >= 0"),
    ]:
        with pytest.raises(ConfigError, match=says):
            with_settings(SlamConfig(), bad)


def test_the_matcher_degrades_gracefully_as_range_noise_grows():
    """benchmarks.eval.matcher's measurement, fewer draws: errors grow with sigma but stay small."""
    from benchmarks.eval.matcher import measure

    rows = measure(seeds=2)
    assert [r["range_sigma_m"] for r in rows] == [0.0, 0.01, 0.02, 0.04, 0.08]
    for r in rows:
        bound_m = 0.02 if r["range_sigma_m"] <= 0.02 else 0.03  # the noise-free test's 0.02 m, then looser
        assert r["position_m"]["max"] <= bound_m and r["heading_deg"]["max"] <= 0.3, r

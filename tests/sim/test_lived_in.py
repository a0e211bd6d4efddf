"""The lived-in worlds: furniture, glass and people; the -v0 worlds unchanged; their YAML keys."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from sim import SimConfig, World, WorldError, ground_truth, make_world, run_simulation, world_from_yaml
from sim.laser import cast_segments
from sim.people import PERSON_RADIUS_M
from sim.run import ROBOT_RADIUS_M, Simulation
from sim.worlds import GLASS_RADIUS_M
from tests.conftest import run_cli

LIVED_IN = ("office-v1", "warehouse-v1", "cave-v1")


def _world_digest(world_id: str, seeds=range(4)) -> str:
    h = hashlib.sha256()
    for seed in seeds:
        w = make_world(world_id, seed)
        for a in (w.segments, w.radii, *w.polygons, w.glass):
            h.update(a.tobytes())
        h.update(ground_truth(w, 0.05).logodds.tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize(
    ("world_id", "digest"),
    [
        # Measured on the commit before the lived-in worlds were added: the -v0 ids stay byte for byte.
        ("office-v0", "6f9e57d7e8fd5637"),
        ("warehouse-v0", "adb9ca7c8bfc2be2"),
        ("cave-v0", "7df7ab242a88b53a"),
        ("maze-v0", "00e9afede01fc23f"),
    ],
)
def test_v0_worlds_are_unchanged(world_id, digest):
    assert _world_digest(world_id) == digest


@pytest.mark.parametrize("world_id", LIVED_IN)
def test_lived_in_worlds_are_seeded_and_cluttered(world_id):
    assert _world_digest(world_id, [5]) == _world_digest(world_id, [5])
    assert _world_digest(world_id, [5]) != _world_digest(world_id, [6])
    w = make_world(world_id, 5)
    assert w.people >= 1 and w.people_speed_mps > 0
    # Clutter: many small pieces (legs, posts, stones) a laser sees as specks.
    small = [p for p in w.polygons if np.ptp(p, axis=0).max() <= 0.2]
    assert len(small) >= 10
    if world_id != "cave-v1":
        assert len(w.glass) >= 1


def test_glass_is_in_the_truth_but_not_in_the_lasers_raster():
    w = make_world("office-v1", 0)
    spec = w.grid_spec(0.05)
    with_glass, without = w.rasterize(spec), w.rasterize(spec, glass=False)
    assert (without <= with_glass).all()
    only_glass = np.argwhere(with_glass & ~without)
    assert len(only_glass) >= 20
    # Every such cell lies on a pane: within its half-thickness plus the truth's reach of one.
    xy = spec.cell_to_world(only_glass + 0.5)
    a, d = w.glass[:, :2], w.glass[:, 2:] - w.glass[:, :2]
    t = np.clip(((xy[:, None] - a) * d).sum(-1) / (d * d).sum(-1), 0, 1)
    dist = np.linalg.norm(xy[:, None] - (a + t[..., None] * d), axis=-1).min(axis=1)
    assert dist.max() <= GLASS_RADIUS_M + 0.71 * 0.05 + 1e-9
    # The panes close the building: the truth's free space never reaches the grid's border.
    t = ground_truth(w, 0.05)
    assert not (t.free[0].any() or t.free[-1].any() or t.free[:, 0].any() or t.free[:, -1].any())


def _glass_room(tmp_path, rate: float) -> World:
    path = tmp_path / f"glass_{rate}.yaml"
    path.write_text(
        "segments: [[0,0,6,0],[6,0,6,4],[6,4,0,4],[0,4,0,0]]\n"
        f"glass: {{segments: [[3,0,3,4]], return_rate: {rate}}}\n"
    )
    return world_from_yaml(path)


class _Scans:
    def __init__(self):
        self.rows = []

    def start(self, *a):
        pass

    def scan(self, t_s, k, true_pose, est_pose, odom_pose, ranges, angles):
        self.rows.append((true_pose, ranges.copy(), angles.copy()))

    def map(self, *a):
        pass

    def finish(self, result):
        pass


@pytest.mark.parametrize("rate", [0.0, 0.3, 1.0])
def test_glass_returns_its_share_of_the_beams(tmp_path, rate):
    world = _glass_room(tmp_path, rate)
    scans = _Scans()
    cfg = SimConfig(world=world, robot_count=1, duration_s=20.0, seed=2, stop_coverage=None)
    run_simulation(cfg, observer=scans)
    returned = met = 0
    for pose, ranges, angles in scans.rows:
        glass = cast_segments(np.array([[pose.x, pose.y]]), angles[None] + pose.yaw, world.glass, cfg.laser)[
            0
        ]
        hits = np.isfinite(glass)
        met += int(hits.sum())
        returned += int(np.sum(np.abs(ranges[hits] - glass[hits]) < 1e-9))
    assert met > 2000
    # Binomial: the standard error of the share is below 0.01 here; the bound is four of them.
    assert returned / met == pytest.approx(rate, abs=0.04)
    # Glass is solid to robots and to the truth.
    t = ground_truth(world, 0.05)
    assert t.occupied[:, int((3.0 - t.spec.origin.x) / 0.05)].sum() >= 70


def test_people_walk_where_the_truth_is_free_and_never_through_robots():
    cfg = SimConfig(
        world="office-v1", world_seed=3, robot_count=2, duration_s=60.0, seed=4, stop_coverage=None
    )
    sim = Simulation(cfg)
    sim.reset()
    truth = sim.truth
    assert (
        truth.logodds.tobytes()
        == ground_truth(sim.world, 0.05, starts_xy=[(p.x, p.y) for p in sim.starts]).logodds.tobytes()
    )
    start_xy = sim.crowd.circles()[:, :2].copy()
    closest = math.inf
    while not sim.step():
        people = sim.crowd.circles()
        rc = np.floor(truth.spec.world_to_cell(people[:, :2])).astype(int)
        assert truth.free[rc[:, 0], rc[:, 1]].all(), "a person left the free space"
        robots = np.array([(p.x, p.y) for p in sim._true_poses])
        d = np.linalg.norm(people[:, None, :2] - robots[None], axis=-1)
        closest = min(closest, float(d.min()))
    assert closest >= PERSON_RADIUS_M + ROBOT_RADIUS_M - 0.03
    walked = np.linalg.norm(sim.crowd.circles()[:, :2] - start_xy, axis=1)
    assert (walked > 1.0).sum() >= 1
    # The truth holds no trace of them, and the result's truth is the one of the world alone.
    res = sim.result()
    assert res.truth.logodds.tobytes() == truth.logodds.tobytes()


def test_lasers_see_the_people():
    cfg = SimConfig(
        world="office-v1", world_seed=3, robot_count=1, duration_s=30.0, seed=4, stop_coverage=None
    )
    scans = _Scans()
    sim = Simulation(cfg, scans)
    sim.reset()
    hits = 0
    while not sim.step():
        if scans.rows and sim.crowd is not None:
            pose, ranges, angles = scans.rows[-1]
            people = sim.crowd.circles()
            end = np.stack(
                [pose.x + ranges * np.cos(angles + pose.yaw), pose.y + ranges * np.sin(angles + pose.yaw)], 1
            )
            ok = np.isfinite(ranges)
            d = np.linalg.norm(end[ok, None] - people[None, :, :2], axis=-1)
            hits += int((np.abs(d - PERSON_RADIUS_M) < 0.06).any(axis=1).sum())
            scans.rows.clear()
    assert hits > 50


def test_runs_with_people_and_glass_are_byte_identical():
    cfg = SimConfig(
        world="office-v1", world_seed=1, robot_count=2, duration_s=20.0, seed=9, mapper="odometry-v0"
    )
    a, b = run_simulation(cfg), run_simulation(cfg)
    for ra, rb in zip(a.robots, b.robots, strict=True):
        assert ra.map.logodds.tobytes() == rb.map.logodds.tobytes()
        assert ra.trajectory.to_csv() == rb.trajectory.to_csv()
    c = run_simulation(
        SimConfig(
            world="office-v1", world_seed=1, robot_count=2, duration_s=20.0, seed=10, mapper="odometry-v0"
        )
    )
    assert c.robots[0].map.logodds.tobytes() != a.robots[0].map.logodds.tobytes()


def test_yaml_world_with_glass_people_and_furniture(tmp_path):
    path = tmp_path / "lab.yaml"
    path.write_text(
        "segments: [[0,0,10,0],[10,0,10,6],[10,6,0,6],[0,6,0,0],[5,0,5,4.5]]\n"
        "glass: {segments: [[5,4.5,5,6]], return_rate: 0.4}\n"
        "people: {count: 2, speed_mps: 0.9}\n"
        "furniture: [{kind: table, center: [7.5, 4], size: [1.6, 0.9]},\n"
        "            {kind: chair, center: [7.5, 3.0]}, {kind: rack, center: [2, 3], size: [0.8, 3]},\n"
        "            {kind: sofa, center: [8, 1], size: [1.8, 0.8]}]\n"
    )
    w = world_from_yaml(path)
    assert w.people == 2 and w.people_speed_mps == 0.9 and w.glass_return_rate == 0.4
    assert w.glass.tolist() == [[5.0, 4.5, 5.0, 6.0]]
    # 4 table legs, 4 chair legs, the rack's posts (2 sides x 3) and the sofa.
    assert len(w.polygons) == 4 + 4 + 6 + 1
    assert GLASS_RADIUS_M < 0.05


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("people: {count: -1}", "people must be an integer in 0..50, got -1"),
        ("glass: {segments: [[1, 1, 1, 1]]}", "glass.segments[0] [1, 1, 1, 1] has zero length"),
        ("people: {count: 2, sped: 1}", "unknown key in people 'sped'; did you mean 'speed_mps'"),
        ("glass: {segments: [], return: 0.2}", "unknown key in glass 'return'; did you mean 'return_rate'"),
        ("furniture: [{kind: tabel, center: [1, 1]}]", "did you mean 'table'"),
        ("furniture: [{kind: table, centre: [1, 1]}]", "did you mean 'center'"),
        ("glass: {segments: [[1, 0, 1, 2]], return_rate: 1.5}", "return_rate must be in [0, 1], got 1.5"),
        ("people: {count: 1, speed_mps: 0}", "speed_mps must be in (0, 3], got 0"),
        ("people: 3", "people must be a mapping"),
    ],
)
def test_bad_world_yaml_is_one_line_and_exit_2(tmp_path, capsys, body, message):
    path = tmp_path / "bad.yaml"
    path.write_text(f"segments: [[0,0,4,0],[4,0,4,2],[4,2,0,2],[0,2,0,0]]\n{body}\n")
    with pytest.raises(WorldError, match=message.replace("[", r"\[").replace("(", r"\(")):
        world_from_yaml(path)
    code, out, err = run_cli(["simulate", "--world", str(path), "--out", str(tmp_path / "out")], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err and message in err
    assert not (tmp_path / "out").exists()


def test_datasets_of_lived_in_worlds_are_byte_identical(tmp_path):
    from benchmarks.data.fragments import FragmentsConfig, generate, plan_jobs

    cfg = FragmentsConfig(maps=3, per_map=20, duration_s=8.0, worlds=("office-v1",))
    assert {j.world for j in plan_jobs(cfg)} == {"office-v1"}
    # The default is the lived-in worlds, mapped with SLAM.
    default = plan_jobs(FragmentsConfig(maps=8))
    assert {j.world for j in default} == {"cave-v1", "office-v1", "warehouse-v1"}
    assert {j.mapper for j in default} == {"graph-v1"}
    generate(cfg, tmp_path / "a")
    generate(cfg, tmp_path / "b")
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()
    for name in ("train-000.npz", "val-000.npz", "test-000.npz"):
        a, b = np.load(tmp_path / "a" / name), np.load(tmp_path / "b" / name)
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)

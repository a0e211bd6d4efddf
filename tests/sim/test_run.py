"""Whole runs: shapes and frames of the outputs, no wall crossings, determinism, noise moving ψ."""

from __future__ import annotations

import json
import math

import numpy as np
import pymunk
import pytest

from mapping import ConfigError, read_map
from quality.metrics import picture_distance
from sim import SimConfig, build_space, make_world, run_simulation, write_run

SHORT = dict(world="office-v0", duration_s=12.0, resolution_m=0.1)


@pytest.fixture(scope="module")
def noisy_run():
    return run_simulation(SimConfig(**SHORT, robot_count=2, noise_levels=(0.2, 0.8), seed=3))


def test_outputs_and_frames(noisy_run):
    res = noisy_run
    assert [r.name for r in res.robots] == ["robot_0", "robot_1"]
    assert [r.noise_level for r in res.robots] == [0.2, 0.8]
    for r in res.robots:
        assert r.map_world.spec == res.truth.spec  # exactly on the truth's grid
        assert r.trajectory.true.shape == r.trajectory.est.shape == (len(r.trajectory.t_s), 3)
        assert np.allclose(r.trajectory.est[0], 0.0)  # the map frame starts at the start pose
        assert np.allclose(r.trajectory.true[0], r.map_to_world)  # ... which is the true start
        assert r.map.known.any()
    a, b = (r.map_to_world for r in res.robots)
    assert math.dist(a[:2], b[:2]) > 1.0


def test_robots_never_cross_walls(noisy_run):
    space = build_space(noisy_run.world)
    free = noisy_run.truth.free
    for r in noisy_run.robots:
        xy = r.trajectory.true[:, :2]
        for p, q in zip(xy[:-1], xy[1:], strict=True):
            assert space.segment_query_first(tuple(p), tuple(q), 0.0, pymunk.ShapeFilter()) is None
        rc = np.floor(noisy_run.truth.world_to_cell(xy)).astype(int)
        assert free[rc[:, 0], rc[:, 1]].all()


def test_robots_pushing_into_a_wall_stay_out(tmp_path):
    # A random walker in a small maze for a while: every pose stays inside the walls.
    res = run_simulation(
        SimConfig(
            world="maze-v0", robot_count=3, duration_s=15.0, resolution_m=0.1, controller="random", seed=5
        )
    )
    space = build_space(res.world)
    for r in res.robots:
        xy = r.trajectory.true[:, :2]
        hits = [
            space.segment_query_first(tuple(p), tuple(q), 0.0, pymunk.ShapeFilter())
            for p, q in zip(xy[:-1], xy[1:], strict=True)
        ]
        assert all(h is None for h in hits)


def test_level_zero_map_is_close_to_the_truth():
    res = run_simulation(SimConfig(**SHORT, robot_count=1, noise_levels=0.0, seed=1))
    mw = res.robots[0].map_world
    psi = picture_distance(res.truth, mw, mask=mw.known)
    assert psi.psi_cells < 1.5
    # Where the map says occupied, the truth has a wall within a cell or so.
    assert psi.terms["occupied_test_to_true"] < 0.5


def test_noise_raises_psi():
    def psi(level):
        vals = []
        for seed in range(2):
            res = run_simulation(
                SimConfig(
                    world="office-v0",
                    duration_s=20.0,
                    resolution_m=0.1,
                    robot_count=1,
                    noise_levels=level,
                    seed=seed,
                    world_seed=seed,
                )
            )
            mw = res.robots[0].map_world
            vals.append(picture_distance(res.truth, mw, mask=mw.known).psi_cells)
        return np.mean(vals)

    assert psi(0.0) < psi(0.5) < psi(1.0)


def test_same_seed_same_bytes(tmp_path):
    cfg = SimConfig(**SHORT, robot_count=2, noise_levels=(0.3, 0.7), seed=11)
    for name in ("a", "b"):
        write_run(run_simulation(cfg), tmp_path / name)
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert "run.json" in files and "robot_1.world.pgm" in files and "robot_0.trajectory.csv" in files
    for f in files:
        a, b = (tmp_path / "a" / f).read_bytes(), (tmp_path / "b" / f).read_bytes()
        if f == "run.json":
            a, b = (json.loads(x) for x in (a, b))
            a.pop("timing"), b.pop("timing")
        assert a == b, f
    other = run_simulation(SimConfig(**SHORT, robot_count=2, noise_levels=(0.3, 0.7), seed=12))
    write_run(other, tmp_path / "c")
    assert (tmp_path / "c" / "robot_0.pgm").read_bytes() != (tmp_path / "a" / "robot_0.pgm").read_bytes()


def test_world_seed_and_seed_are_independent():
    a = run_simulation(SimConfig(**{**SHORT, "duration_s": 1.0}, robot_count=1, seed=1, world_seed=0))
    b = run_simulation(SimConfig(**{**SHORT, "duration_s": 1.0}, robot_count=1, seed=2, world_seed=0))
    c = run_simulation(SimConfig(**{**SHORT, "duration_s": 1.0}, robot_count=1, seed=1, world_seed=1))
    assert a.truth == b.truth and a.truth != c.truth
    assert a.robots[0].map_to_world != b.robots[0].map_to_world


def test_written_files_read_back(tmp_path, noisy_run):
    write_run(noisy_run, tmp_path)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["seed"] == 3 and run["world"]["id"] == "office-v0" and run["noise_levels"] == [0.2, 0.8]
    assert {"wall_s", "real_time_factor"} <= set(run["timing"])
    for r in run["robots"]:
        own = read_map(tmp_path / r["map"])
        world = read_map(tmp_path / r["map_world"])
        assert world.spec == read_map(tmp_path / "ground_truth.yaml").spec
        assert "start_pose_world" not in r  # it always equalled map_to_world
        assert own.known.any()
        traj = np.loadtxt(tmp_path / r["trajectory"], delimiter=",", skiprows=1)
        assert traj.shape[1] == 10  # time, true, the mapper's estimate, odometry
        assert r["mapper"] == "odometry-v0" and np.array_equal(traj[:, 4:7], traj[:, 7:10])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(robot_count=2, noise_levels=(0.1, 0.2, 0.3)), "3 noise levels for 2 robots"),
        (dict(noise_levels=1.2), r"\[0, 1\]"),
        (dict(robot_count=0), "robot_count must be"),
        (dict(resolution_m=2.0), "resolution_m"),
        (dict(controller="wander"), "unknown controller"),
        (dict(seed=-1), "seed"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        SimConfig(**kwargs)


def test_domain_randomisation_knobs():
    from sim import LaserConfig

    res = run_simulation(
        SimConfig(
            world="cave-v0",
            robot_count=1,
            duration_s=2.0,
            resolution_m=0.025,
            laser=LaserConfig(beams=90, range_max_m=4.0, rate_hz=5.0),
        )
    )
    assert res.truth.resolution_m == 0.025 and res.robots[0].map.resolution_m == 0.025
    assert len(res.robots[0].trajectory.t_s) == 10
    # The world seed is a knob too: another seed is another cave (the run used world seed 0).
    assert not np.array_equal(make_world("cave-v0", 7).segments, res.world.segments)

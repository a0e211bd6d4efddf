"""The mappers: ids, per-robot choice, same seed same bytes, the steppable simulation, what SLAM buys."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from mapping import ConfigError, Pose2
from sim import SimConfig, run_simulation
from sim.mappers import MAPPERS, SLAM_MAPPER, SlamWeakness
from sim.run import Simulation

SHORT = dict(world="office-v0", duration_s=12.0, resolution_m=0.1, noise_levels=0.3, seed=2)


def test_mapper_ids_are_checked_and_given_per_robot():
    front_ends = {f"{m}-v{v}" for m in ("scan-match", "graph") for v in range(3)}
    assert set(MAPPERS) == {"odometry-v0", "graph-v3"} | front_ends  # v3 changes only the back end
    with pytest.raises(ConfigError, match="unknown mapper 'graph-v9'; did you mean 'graph-v"):
        SimConfig(mapper="graph-v9")
    with pytest.raises(ConfigError, match="3 mappers for 2 robots"):
        SimConfig(robot_count=2, mapper=("graph-v0",) * 3)
    cfg = SimConfig(robot_count=2, mapper=("graph-v0", "odometry-v0"))
    assert (
        cfg.mapper == ("graph-v0", "odometry-v0") and SimConfig(robot_count=3).mapper == ("odometry-v0",) * 3
    )


@pytest.mark.parametrize("version", [0, 1, 2, 3])
def test_weakness_grows_with_the_level(version):
    lo, mid, hi = (SlamWeakness.from_level(v, version) for v in (0.0, 0.5, 1.0))
    assert lo.search_xy_m > mid.search_xy_m > hi.search_xy_m
    assert lo.search_turn_deg > mid.search_turn_deg > hi.search_turn_deg
    assert lo.refine_iterations > mid.refine_iterations > hi.refine_iterations
    assert lo.loop_min_score > mid.loop_min_score > hi.loop_min_score
    assert lo.max_points >= mid.max_points >= hi.max_points
    # Level 0 is what real logs get: the algorithm as configured, the same windows for every version.
    assert (lo.search_xy_m, lo.search_turn_deg, lo.max_points) == (0.2, 6.0, (120, 80, 80, 80)[version])


@pytest.mark.parametrize("mapper", sorted(MAPPERS))
def test_same_seed_same_bytes_for_every_mapper(mapper):
    a, b = (run_simulation(SimConfig(**SHORT, mapper=mapper)) for _ in range(2))
    for ra, rb in zip(a.robots, b.robots, strict=True):
        assert ra.map == rb.map and ra.trajectory.to_csv() == rb.trajectory.to_csv()
        assert ra.mapping == rb.mapping and ra.mapper == mapper


def test_a_mixed_team_maps_each_its_own_way():
    res = run_simulation(SimConfig(**{**SHORT, "seed": 4}, mapper=("graph-v0", "odometry-v0")))
    slam, odom = res.robots
    assert (slam.mapper, odom.mapper) == ("graph-v0", "odometry-v0")
    assert slam.mapping["keyframes"] > 10 and "keyframes" not in odom.mapping
    assert np.array_equal(odom.trajectory.est, odom.trajectory.odom)
    assert not np.array_equal(slam.trajectory.est, slam.trajectory.odom)


def test_the_simulation_steps_as_run_simulation_runs():
    cfg = SimConfig(**SHORT, mapper="scan-match-v0")
    sim = Simulation(cfg)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step()
    sim.reset()
    steps = 0
    while not sim.step():
        steps += 1
    assert sim.step_count == steps + 1 and sim.t_s == pytest.approx(sim.step_count * 0.05)
    stepped, ran = sim.result(), run_simulation(cfg)
    assert [r.map for r in stepped.robots] == [r.map for r in ran.robots]
    sim.reset()  # a reset starts over from the config's seeds
    while not sim.step():
        pass
    assert [r.map for r in sim.result().robots] == [r.map for r in ran.robots]


@functools.cache  # odometry-v0's runs serve both versions' cases
def _final_errors(
    mapper: str, seed: int, world: str = "office-v0", duration_s: float = 120.0
) -> tuple[float, float]:
    """Final position (m) and heading (rad) error of a robot at level 0.3 after a run that revisits places."""
    cfg = SimConfig(
        world=world, robot_count=1, noise_levels=0.3, seed=seed, duration_s=duration_s, mapper=mapper
    )
    r = run_simulation(cfg).robots[0]
    est = r.map_to_world.compose(Pose2(*r.trajectory.est[-1]))
    true = r.trajectory.true[-1]
    return math.hypot(est.x - true[0], est.y - true[1]), abs(math.remainder(est.yaw - true[2], 2 * math.pi))


def _wins(errs: dict, a: str, b: str, i: int) -> int:
    """On how many runs ``a`` ends nearer the truth than ``b``: in position (``i=0``) or heading (1)."""
    return sum(x[i] < y[i] for x, y in zip(errs[a], errs[b], strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("version, bound_m, bound_deg", [("v0", 0.1, 1.0), ("v1", 0.2, 2.0)])
def test_scan_matching_earns_its_keep_and_closures_do_not_break_the_map(version, bound_m, bound_deg):
    scan_match, graph = f"scan-match-{version}", f"graph-{version}"
    seeds = range(5)
    errs = {m: [_final_errors(m, s) for s in seeds] for m in ("odometry-v0", scan_match, graph)}
    # Scan matching beats odometry on most seeds, in position and in heading.
    assert _wins(errs, scan_match, "odometry-v0", 0) >= 4 and _wins(errs, scan_match, "odometry-v0", 1) >= 4
    # Closures are not asked to beat scan matching here (test_loop_closure_earns_its_keep asks
    # it of version 2): measured 2026-12-17 (AMD EPYC, AVX2), graph-v1 against scan-match-v1 is
    # better in position on 3 seeds of 5 and in heading on 2 (seeds 0-11: 4 and 5 better, 4 and
    # 3 worse, 4 tied where no closure moved the end); on 2026-12-16, on another machine, 4 and 3
    # (scan matching's figures are the same there and here, the graph's are not: the pose graph's
    # solve goes through OpenBLAS, whose kernels depend on the CPU; docs/sim.md, "Across
    # machines"). Scan-to-map matching against the whole map already pulls a revisit back when its
    # drift is within the search window. What every version must do is not break the map.
    assert all(pos < bound_m and yaw < math.radians(bound_deg) for pos, yaw in errs[graph])


@pytest.mark.slow
def test_loop_closure_earns_its_keep():
    """The default SLAM's front end matches against its local map only, so a revisit is the
    closures' to mend.

    Measured 2026-12-17 on warehouse-v1 (aisles, clutter, people), 240 s, level 0.3, seeds 0-4:
    scan-match-v2 ends 0.069-0.390 m and 0.63-1.96 deg off; graph-v2 0.004-0.079 m and 0.03-1.07
    deg, nearer on all 5 seeds in both (on seeds 0-11, on 9 in position and 10 in heading); the
    default, graph-v3, 0.045-0.194 m and 0.14-1.98 deg, nearer on 4 in both (its closures match
    against submaps placed whole). Graph bytes differ between machines, so "most" is asked (3 of
    5), not what this machine gave. graph-v1 against scan-match-v1, whose front end matches
    against the whole map, fails it: nearer on 1 seed of 5, farther on 3, tied on 1, in both.
    """
    seeds = range(5)
    run = ("warehouse-v1", 240.0)
    graph = SLAM_MAPPER
    errs = {m: [_final_errors(m, s, *run) for s in seeds] for m in ("odometry-v0", "scan-match-v2", graph)}
    assert _wins(errs, graph, "scan-match-v2", 0) >= 3 and _wins(errs, graph, "scan-match-v2", 1) >= 3
    assert (
        _wins(errs, "scan-match-v2", "odometry-v0", 0) >= 4
        and _wins(errs, "scan-match-v2", "odometry-v0", 1) >= 4
    )

"""The frontier planner: its plan depends on what the map knows, not on the unknown canvas around it."""

from __future__ import annotations

import numpy as np
import pytest

from mapping import GridSpec, Pose2
from sim import FrontierExplorer, SimConfig, explore, run_simulation
from sim.explore import PLAN_CELL_M, _planning_window


@pytest.fixture(scope="module")
def explored():
    """A robot's own map after a short exploration, and its last estimated pose."""
    res = run_simulation(
        SimConfig(world="office-v0", robot_count=1, duration_s=15.0, noise_levels=0.3, seed=4)
    )
    r = res.robots[0]
    return r.map, Pose2(*r.trajectory.est[-1])


@pytest.mark.parametrize("pad_blocks", [(0, 0, 0, 0), (3, 0, 7, 1), (20, 25, 2, 30)])
def test_plan_ignores_unknown_padding(explored, pad_blocks):
    grid, est = explored
    f = round(PLAN_CELL_M / grid.resolution_m)
    top, bottom, left, right = (f * b for b in pad_blocks)
    # The map's own blocks stay blocks: pad by whole blocks, and keep the trailing partial ones.
    padded = np.pad(grid.logodds, ((top, bottom), (left, right)))
    o = grid.origin
    spec = GridSpec(
        padded.shape,
        grid.resolution_m,
        Pose2(o.x - left * grid.resolution_m, o.y - top * grid.resolution_m, 0.0),
    )
    plain = FrontierExplorer(np.random.default_rng(1), 0.15).plan(est, grid.logodds, grid.spec)
    pad = FrontierExplorer(np.random.default_rng(1), 0.15).plan(est, padded, spec)
    assert len(plain) > 1
    np.testing.assert_allclose(np.array(pad), np.array(plain), atol=1e-9)


def test_plan_reaches_a_frontier(explored):
    grid, est = explored
    path = FrontierExplorer(np.random.default_rng(0), 0.15).plan(est, grid.logodds, grid.spec)
    goal = np.floor(grid.world_to_cell(np.array(path[-1]))).astype(int)
    f = round(PLAN_CELL_M / grid.resolution_m)
    r, c = goal // f * f
    near = grid.logodds[max(r - f, 0) : r + 2 * f, max(c - f, 0) : c + 2 * f]
    assert (near == 0).any() and (near < 0).any()  # the goal block borders unknown and is free


def test_planning_window_holds_the_known_blocks_and_a_margin(explored):
    grid, est = explored
    f = round(PLAN_CELL_M / grid.resolution_m)
    lo = np.pad(grid.logodds, 3 * f)  # room for the margin on every side
    cell = (1, lo.shape[1] // f // 2)  # in the padding, above the known blocks
    (ra, rb), (ca, cb) = _planning_window(lo, f, cell, reach=2)
    rows, cols = np.nonzero(lo)
    assert ra < rows.min() // f and rb - 1 > rows.max() // f  # at least one unknown block beyond
    assert ca < cols.min() // f and cb - 1 > cols.max() // f
    assert ra == 0 and ca <= cell[1] - 2 < cell[1] + 2 < cb  # and the robot's reach
    assert cb - ca < lo.shape[1] // f - 2  # and no more: it crops


def test_the_wavefront_stops_early_only_where_the_plan_stays_the_same(monkeypatch):
    """The planner stops its wavefront once no frontier further out can win: its plans and random
    draws equal those with the full wavefront, on three robots' own maps at three poses each."""
    res = run_simulation(
        SimConfig(world="office-v0", robot_count=3, duration_s=30.0, noise_levels=(0.1, 0.4, 0.7), seed=9)
    )
    cases = [(r.map, Pose2(*r.trajectory.est[k])) for r in res.robots for k in (0, 150, -1)]
    early_stops = [0]
    full = explore.wavefront

    def counting(start, passable, *, settled=None, check_every=4):
        out = full(start, passable, settled=settled, check_every=check_every)
        early_stops[0] += bool(((out < 0) & explore._reachable(start, passable)).any())
        return out

    def plans(wavefront):
        monkeypatch.setattr(explore, "wavefront", wavefront)
        out = []
        for grid, est in cases:
            ex = FrontierExplorer(np.random.default_rng(2), 0.15)
            out.append((ex.plan(est, grid.logodds, grid.spec), ex.done, ex.rng.random()))
        return out

    stopping = plans(counting)
    assert early_stops[0] >= 3  # the stop does stop (cells it could reach are left out)
    assert stopping == plans(lambda start, passable, **_: full(start, passable))

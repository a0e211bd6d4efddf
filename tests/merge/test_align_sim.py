"""Alignment of simulated robot pairs from their own-frame maps, against the true transform.

Measured on noise-free 120 s pairs (tests/merge, see docs/merge.md): where
the two maps overlap and the structure is unique (cave seed 1, warehouse
seed 1) the estimate is within millimetres, though the calibrated confidence
accepts only the warehouse pair (cave's, 0.57, lies below the threshold);
where the warehouse's repeated aisles make it ambiguous, or the maps barely
overlap, the confidence falls below the threshold and the merge is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import wrap_angle
from merge import DEFAULT_MIN_CONFIDENCE, estimate
from sim import SimConfig, run_simulation

CASES = [("cave-v0", 1), ("warehouse-v0", 1), ("warehouse-v0", 2), ("cave-v0", 3)]


def _errors(al_pose, true_pose, grid) -> tuple[float, float]:
    """Yaw error (deg) and position error (m) at the centre of map B."""
    c = grid.cell_to_world(np.array(grid.shape, np.float64) / 2)
    est = (al_pose.matrix() @ [*c, 1.0])[:2]
    ref = (true_pose.matrix() @ [*c, 1.0])[:2]
    return math.degrees(abs(wrap_angle(al_pose.yaw - true_pose.yaw))), float(np.linalg.norm(est - ref))


@pytest.mark.slow
def test_simulated_pairs_are_aligned_or_refused():
    accurate = 0
    for world, seed in CASES:
        r = run_simulation(
            SimConfig(
                world=world, world_seed=seed, robot_count=2, noise_levels=0.0, seed=seed, duration_s=120.0
            )
        )
        a, b = r.robots
        true = a.map_to_world.inverse().compose(b.map_to_world)  # B's frame in A's frame
        al = estimate(a.map, b.map)
        yaw_deg, pos_m = _errors(al.pose, true, b.map)
        ok = yaw_deg <= 2.0 and pos_m <= 0.15
        # Never silently wrong: a confident estimate must be accurate.
        assert ok or al.confidence < DEFAULT_MIN_CONFIDENCE, (world, seed, yaw_deg, pos_m, al.confidence)
        accurate += ok and al.confidence >= DEFAULT_MIN_CONFIDENCE
    assert accurate >= 1

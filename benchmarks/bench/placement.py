"""Where a robot's map truly lies: the truth that alignment estimates are judged against.

A SLAM map drifts and bends a little, so neither its start pose nor one rigid
pose places all of it exactly; these give the rigid pose that fits it best,
overall or where it overlaps another map, and the error of an estimate at
the map's walls.
"""

from __future__ import annotations

import math

import numpy as np

from mapping import OccupancyGrid, Pose2, wrap_angle


def map_placement(true_xy: np.ndarray, est_xy: np.ndarray) -> Pose2:
    """The rigid pose of a SLAM map's frame in the world that best fits its trajectory (Kabsch).

    A SLAM map drifts away from its start pose, so the start pose is not where
    its walls best lie: the pose that maps the SLAM positions of its scans
    onto their true positions, in least squares, is.
    """
    ce, ct = est_xy.mean(axis=0), true_xy.mean(axis=0)
    h = (est_xy - ce).T @ (true_xy - ct)
    yaw = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(yaw), math.sin(yaw)
    t = ct - np.array([[c, -s], [s, c]]) @ ce
    return Pose2(float(t[0]), float(t[1]), yaw)


#: A robot's placement is fitted on its scans inside the shared area when it has at least this many.
MIN_LOCAL_SCANS = 10


def local_placement(robot, shared_world: np.ndarray, truth: OccupancyGrid) -> Pose2:
    """Where a robot's SLAM map best lies in the world where it overlaps another's.

    A SLAM map bends a little, so the rigid pose that fits it best differs from
    region to region by a degree or so; the shared area is where an alignment
    is made, so the pose is fitted on the scans taken inside it
    (:func:`map_placement`), or on all of them when too few were.
    """
    traj = robot.trajectory
    rc = np.floor(truth.world_to_cell(traj.true[:, :2])).astype(np.int64)
    h, w = shared_world.shape
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
    inside = np.zeros(len(rc), bool)
    inside[ok] = shared_world[rc[ok, 0], rc[ok, 1]]
    use = inside if inside.sum() >= MIN_LOCAL_SCANS else np.ones(len(rc), bool)
    return map_placement(traj.true[use, :2], traj.est[use, :2])


def alignment_errors(b: OccupancyGrid, estimate_: Pose2, truth: Pose2) -> tuple[float, float]:
    """Position error (m) at the centroid of B's walls, and turn error (rad), of ``estimate_``."""
    rc = np.argwhere(b.occupied).astype(np.float64) + 0.5
    c = b.cell_to_world(
        rc.mean(axis=0, keepdims=True) if len(rc) else np.array(b.shape, np.float64)[None] / 2
    )
    est = (estimate_.matrix() @ [*c[0], 1.0])[:2]
    ref = (truth.matrix() @ [*c[0], 1.0])[:2]
    return float(np.linalg.norm(est - ref)), abs(wrap_angle(estimate_.yaw - truth.yaw))

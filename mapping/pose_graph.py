"""A 2D pose graph: relative-pose constraints between poses, solved by sparse Gauss-Newton with a robust loss.

Each edge says where pose ``j`` lies in pose ``i``'s frame, with standard
deviations for position and heading. The error of an edge is the measured
relative pose against the one the current poses imply, in the measurement's
frame (the usual SE(2) between-factor, as in GTSAM's ``BetweenFactor<Pose2>``).
Loop-closure edges can be marked robust: their weights follow the Cauchy
loss by iteratively reweighted least squares, so one wrong closure bends the
graph far less than a squared loss lets it. The first pose is held fixed (the
map frame). scipy's sparse LU solves each step; no extra dependency is needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapping.grid import Pose2

#: Cauchy loss scale of robust edges, in standard deviations: an edge this far off keeps half its weight.
CAUCHY_SCALE = 2.0


@dataclass(frozen=True)
class Edge:
    """Pose ``j`` measured in pose ``i``'s frame, with its standard deviations."""

    i: int
    j: int
    measured: Pose2
    sigma_xy_m: float
    sigma_yaw_rad: float
    robust: bool = False

    def __post_init__(self) -> None:
        if not (self.sigma_xy_m > 0 and self.sigma_yaw_rad > 0):
            raise ValueError(f"edge sigmas must be > 0, got {self.sigma_xy_m=}, {self.sigma_yaw_rad=}")
        if self.i == self.j:
            raise ValueError(f"an edge joins two different poses, got i = j = {self.i}")


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Poses ``b`` in the frames of poses ``a`` (both ``(..., 3)``): ``a⁻¹ ∘ b``."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack(
        [c * dx + s * dy, -s * dx + c * dy, np.remainder(b[..., 2] - a[..., 2] + np.pi, 2 * np.pi) - np.pi],
        -1,
    )


def edge_errors(poses: np.ndarray, edges: Sequence[Edge]) -> np.ndarray:
    """``(E, 3)`` errors (x, y in metres, yaw in radians) of each edge at ``poses``: measured⁻¹ ∘ implied."""
    i = np.array([e.i for e in edges])
    j = np.array([e.j for e in edges])
    z = np.array([tuple(e.measured) for e in edges], np.float64).reshape(-1, 3)
    return relative(z, relative(poses[i], poses[j]))


def optimise(
    poses: np.ndarray, edges: Sequence[Edge], *, iterations: int = 15, tol: float = 1e-6
) -> np.ndarray:
    """The poses ``(N, 3)`` that best fit the edges, starting from ``poses``; pose 0 stays where it is."""
    import scipy.sparse  # 0.15 s to import: only once a graph is optimised
    import scipy.sparse.linalg

    x = np.array(poses, np.float64, copy=True)
    n = len(x)
    if not edges or n < 2:
        return x
    for e in edges:
        if not (0 <= e.i < n and 0 <= e.j < n):
            raise ValueError(f"edge ({e.i}, {e.j}) names a pose outside 0..{n - 1}")
    i = np.array([e.i for e in edges])
    j = np.array([e.j for e in edges])
    z = np.array([tuple(e.measured) for e in edges], np.float64)
    info = np.array([(1 / e.sigma_xy_m, 1 / e.sigma_xy_m, 1 / e.sigma_yaw_rad) for e in edges])  # (E, 3)
    robust = np.array([e.robust for e in edges])
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    m = len(edges)
    for _ in range(iterations):
        err = edge_errors(x, edges)  # (E, 3)
        white = err * info
        weight = np.ones(m)
        norm2 = (white**2).sum(axis=1)
        weight[robust] = 1.0 / (1.0 + norm2[robust] / CAUCHY_SCALE**2)
        w = np.sqrt(weight)[:, None] * info  # (E, 3) row scales
        ci, si = np.cos(x[i, 2]), np.sin(x[i, 2])
        d = x[j, :2] - x[i, :2]
        # a = R_i^T d; e_xy = R_z^T (a - t_z); e_yaw = yaw_j - yaw_i - yaw_z.
        da_dyaw = np.stack([-si * d[:, 0] + ci * d[:, 1], -ci * d[:, 0] - si * d[:, 1]], -1)  # (E, 2)
        rz_t = np.stack([np.stack([cz, sz], -1), np.stack([-sz, cz], -1)], -2)  # (E, 2, 2) = R_z^T
        ri_t = np.stack([np.stack([ci, si], -1), np.stack([-si, ci], -1)], -2)  # (E, 2, 2) = R_i^T
        a_t = rz_t @ ri_t  # d e_xy / d t_j, and minus d e_xy / d t_i
        de_dyaw_i = (rz_t @ da_dyaw[:, :, None])[:, :, 0]  # (E, 2)
        rows, cols, vals = [], [], []
        base = 3 * np.arange(m)
        for r in range(2):  # the position rows
            for cidx in range(2):
                rows += [base + r, base + r]
                cols += [3 * i + cidx, 3 * j + cidx]
                vals += [-a_t[:, r, cidx] * w[:, r], a_t[:, r, cidx] * w[:, r]]
            rows.append(base + r)
            cols.append(3 * i + 2)
            vals.append(de_dyaw_i[:, r] * w[:, r])
        rows += [base + 2, base + 2]
        cols += [3 * i + 2, 3 * j + 2]
        vals += [-w[:, 2], w[:, 2]]
        jac = scipy.sparse.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * m, 3 * n)
        )
        res = (err * w).ravel()
        # Hold pose 0: drop its columns (its step is zero).
        jac = jac[:, 3:]
        h = (jac.T @ jac).tocsc() + scipy.sparse.identity(3 * (n - 1), format="csc") * 1e-9
        step = scipy.sparse.linalg.spsolve(h, -(jac.T @ res))
        x[1:] += step.reshape(-1, 3)
        x[:, 2] = np.remainder(x[:, 2] + np.pi, 2 * np.pi) - np.pi
        if np.abs(step).max() < tol:
            break
    return x

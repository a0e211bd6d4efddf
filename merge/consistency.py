"""N maps in one frame: every pair estimated, pairs that break a cycle dropped, the rest optimised jointly.

Aligning each map against the ones placed before it (:func:`merge.pipeline.estimate_poses`)
lets one wrong estimate carry every later map with it. Here every pair of maps
is estimated; a pair accepted at ``min_confidence`` is an edge of a graph whose
nodes are the maps. Around every triangle of edges the transforms must compose
to the third (within ``cycle_tol_m`` and ``cycle_tol_rad``): the edge in the most
broken triangles (then the least confident) is dropped until none is broken.
The maps joined to map 0 are then placed by optimising all their edges
together, with the same robust pose graph as the SLAM back end
(:func:`mapping.pose_graph.optimise`); a map joined to none is left out.

The result does not depend on the order of maps 1, 2, …: they are handled in
the order of their contents' digests, so a permutation gives the same bytes.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from mapping import OccupancyGrid, Pose2
from mapping.pose_graph import Edge, optimise
from merge.align import DEFAULT_ESTIMATOR, Alignment, AlignmentRefused, estimate, min_confidence_for

#: Around a triangle of pairs, the transforms must compose within these (the lfz trio: 0.04 deg, 7 mm).
CYCLE_TOL_M = 0.25
CYCLE_TOL_RAD = math.radians(1.5)
#: A pair's constraint in the joint optimisation: two cells of the coarser map, one degree.
EDGE_SIGMA_CELLS = 2.0
EDGE_SIGMA_RAD = math.radians(1.0)

#: Pairwise estimates by canonical positions (a < b): the pose of b's frame in a's.
Pairs = dict[tuple[int, int], Alignment]


@dataclass(frozen=True)
class Pair:
    """The estimate of map ``j``'s frame in map ``i``'s (input indices), and what became of it."""

    i: int
    j: int
    alignment: Alignment
    status: str  # "used", "refused" (below min_confidence) or "broke a cycle"


@dataclass(frozen=True)
class Placement:
    """Where each map lies in map 0's frame (None: left out), the pairs, and per map how it was placed.

    ``order`` is the canonical order of the maps (input indices: map 0, then the others by
    their contents' digest), in which a merge fuses them so that its bytes do not depend on
    the input order.
    """

    poses: list[Pose2 | None]
    pairs: list[Pair]
    how: list[str]
    order: list[int]

    @property
    def placed(self) -> list[int]:
        return [k for k, p in enumerate(self.poses) if p is not None]

    @property
    def left_out(self) -> list[int]:
        return [k for k, p in enumerate(self.poses) if p is None]

    def best_pair(self, k: int) -> Pair | None:
        """The most confident used pair that places map ``k`` (None for map 0 and left-out maps)."""
        used = [p for p in self.pairs if p.status == "used" and k in (p.i, p.j) and k != 0]
        return max(used, key=lambda p: p.alignment.confidence) if used else None


def _digest(g: OccupancyGrid) -> str:
    h = hashlib.sha256(np.ascontiguousarray(g.logodds).tobytes())
    h.update(repr((g.shape, g.resolution_m, tuple(g.origin))).encode())
    return h.hexdigest()


def _cycle_error(ab: Pose2, bc: Pose2, ac: Pose2) -> tuple[float, float]:
    """How far ``ab ∘ bc`` lands from ``ac``: metres, radians."""
    d = ac.inverse().compose(ab.compose(bc))
    return math.hypot(d.x, d.y), abs(math.remainder(d.yaw, 2 * math.pi))


def place_consistently(
    grids: Sequence[OccupancyGrid],
    *,
    estimator: str = DEFAULT_ESTIMATOR,
    min_confidence: float | None = None,
    names: Sequence[str] | None = None,
    cycle_tol_m: float = CYCLE_TOL_M,
    cycle_tol_rad: float = CYCLE_TOL_RAD,
) -> Placement:
    """Every map's frame in map 0's, from all pairwise estimates made consistent (see the module).

    ``min_confidence``: None is the estimator's threshold (:func:`merge.align.min_confidence_for`).
    """
    if min_confidence is None:
        min_confidence = min_confidence_for(estimator)
    n = len(grids)
    names = list(names) if names is not None else [f"map {k}" for k in range(n)]
    # Canonical order: map 0, then the others by digest, so that a permutation of them changes nothing.
    order = [0, *sorted(range(1, n), key=lambda k: (_digest(grids[k]), k))]
    estimates: Pairs = {}
    for a, b in combinations(range(n), 2):
        try:
            estimates[a, b] = estimate(grids[order[a]], grids[order[b]], estimator)
        except AlignmentRefused as exc:  # a map with too little wall to align: no pair of it can be used
            estimates[a, b] = Alignment(Pose2(0.0, 0.0, 0.0), 0.0, estimator, {"refusal": exc.message})
    edges = {e for e, al in estimates.items() if al.confidence >= min_confidence}
    dropped = _drop_broken_cycles(edges, estimates, n, cycle_tol_m, cycle_tol_rad)
    placed = _spanning_tree_poses(edges, estimates)
    nodes = sorted(placed)
    index = {p: k for k, p in enumerate(nodes)}
    res_m = max(g.resolution_m for g in grids)
    graph = [
        Edge(index[a], index[b], estimates[a, b].pose, EDGE_SIGMA_CELLS * res_m, EDGE_SIGMA_RAD, robust=True)
        for a, b in sorted(edges)
        if a in placed and b in placed
    ]
    solved = optimise(np.array([tuple(placed[p]) for p in nodes], np.float64), graph)
    poses: list[Pose2 | None] = [None] * n
    how = [""] * n
    for p in nodes:
        poses[order[p]] = Pose2(*map(float, solved[index[p]]))
    for p in range(n):
        used = sorted(order[q] for e in edges if p in e for q in e if q != p and q in placed)
        if p == 0:
            how[order[p]] = "reference frame"
        elif p in placed:
            how[order[p]] = f"placed with {len(used)} pair(s): " + ", ".join(names[q] for q in used)
        else:
            how[order[p]] = "left out: no pair to the placed maps is confident and consistent"
    pairs = [
        Pair(
            order[a],
            order[b],
            al,
            "used" if (a, b) in edges else "broke a cycle" if (a, b) in dropped else "refused",
        )
        for (a, b), al in sorted(estimates.items())
    ]
    return Placement(poses, pairs, how, order)


def _drop_broken_cycles(
    edges: set[tuple[int, int]], estimates: Pairs, n: int, tol_m: float, tol_rad: float
) -> set[tuple[int, int]]:
    """Drop (in place) the edge in most broken triangles, then the least confident, till none is broken."""
    dropped: set[tuple[int, int]] = set()
    while True:
        broken: dict[tuple[int, int], int] = {}
        for a, b, c in combinations(range(n), 3):
            tri = ((a, b), (b, c), (a, c))
            if all(e in edges for e in tri):
                dist_m, turn = _cycle_error(*(estimates[e].pose for e in tri))
                if dist_m > tol_m or turn > tol_rad:
                    for e in tri:
                        broken[e] = broken.get(e, 0) + 1
        if not broken:
            return dropped
        worst = max(broken, key=lambda e: (broken[e], -estimates[e].confidence, e))
        edges.discard(worst)
        dropped.add(worst)


def _spanning_tree_poses(edges: set[tuple[int, int]], estimates: Pairs) -> dict[int, Pose2]:
    """The nodes the edges join to node 0, posed along the most confident spanning tree (Prim's)."""
    placed = {0: Pose2(0.0, 0.0, 0.0)}
    while True:
        frontier = [e for e in sorted(edges) if (e[0] in placed) != (e[1] in placed)]
        if not frontier:
            return placed
        a, b = max(frontier, key=lambda e: (estimates[e].confidence, -e[0], -e[1]))
        if a in placed:
            placed[b] = placed[a].compose(estimates[a, b].pose)
        else:
            placed[a] = placed[b].compose(estimates[a, b].pose.inverse())

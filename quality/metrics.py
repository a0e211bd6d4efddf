"""Ground-truth map metrics: the Varsadan/Birk-Carpin picture distance ψ and the acceptance index ω.

ψ is the project's yardstick (DESIGN.md): for the classes occupied and free,
the mean Manhattan distance from each cell of a class in one map to the
nearest cell of that class in the other, summed over both directions and both
classes. Distances come from ``cv2.distanceTransform`` with ``DIST_L1``
(exact for L1 with a 3x3 mask), so ψ is linear in the number of cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mapping import GridMismatchError, OccupancyGrid, Pose2

CLASSES = ("occupied", "free")


@dataclass(frozen=True)
class PictureDistance:
    """ψ between a true and a test map, with its four directional terms (in cells)."""

    psi_cells: float
    psi_m: float
    terms: dict[str, float]

    def as_dict(self) -> dict[str, float]:
        return {"psi_cells": self.psi_cells, "psi_m": self.psi_m, **self.terms}


def l1_distance_to(mask: np.ndarray) -> np.ndarray:
    """L1 distance (cells) from every cell to the nearest True cell of ``mask``."""
    # distanceTransform measures the distance to the nearest zero pixel.
    src = np.where(mask, 0, 1).astype(np.uint8)
    return cv2.distanceTransform(src, cv2.DIST_L1, 3)


def mean_class_distance(from_mask: np.ndarray, to_mask: np.ndarray) -> float:
    """d(m1, m2, c): mean over ``from_mask`` cells of the L1 distance to ``to_mask``.

    Convention for an absent class: if both masks are empty the term is 0; if
    exactly one is empty the term is ``H + W`` (beyond any in-grid distance).
    """
    h, w = from_mask.shape
    n_from, n_to = int(from_mask.sum()), int(to_mask.sum())
    if n_from == 0 and n_to == 0:
        return 0.0
    if n_from == 0 or n_to == 0:
        return float(h + w)
    return float(l1_distance_to(to_mask)[from_mask].astype(np.float64).mean())


def _check_same_grid(a: OccupancyGrid, b: OccupancyGrid) -> None:
    same_origin = np.allclose(tuple(a.origin), tuple(b.origin), atol=1e-9)
    if a.shape != b.shape or not np.isclose(a.resolution_m, b.resolution_m) or not same_origin:
        raise GridMismatchError(
            f"maps must share one grid: {a.shape} at {a.resolution_m} m, origin {tuple(a.origin)} vs "
            f"{b.shape} at {b.resolution_m} m, origin {tuple(b.origin)} (resample first)"
        )


def picture_distance(
    grid_true: OccupancyGrid, grid_test: OccupancyGrid, *, mask: np.ndarray | None = None
) -> PictureDistance:
    """ψ(true, test) in cells and metres.

    ``mask`` restricts the true map to the given cells (the rest of it counts
    as unknown), so that a merge is judged over the area its inputs observed.

    >>> t = OccupancyGrid.from_trinary(np.array([[100, 0, 0]]), 0.1)
    >>> picture_distance(t, t).psi_cells
    0.0
    """
    _check_same_grid(grid_true, grid_test)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != grid_true.shape:
            raise GridMismatchError(f"mask shape {mask.shape} differs from the map's {grid_true.shape}")
    terms: dict[str, float] = {}
    for name in CLASSES:
        t = getattr(grid_true, name)
        if mask is not None:
            t = t & mask
        m = getattr(grid_test, name)
        terms[f"{name}_true_to_test"] = mean_class_distance(t, m)
        terms[f"{name}_test_to_true"] = mean_class_distance(m, t)
    psi = float(sum(terms.values()))
    return PictureDistance(psi, psi * grid_true.resolution_m, terms)


def acceptance_index(grid_a: OccupancyGrid, grid_b: OccupancyGrid) -> float:
    """Birk & Carpin's ω = agr / (agr + dis) over cells both maps know.

    ``agr`` counts cells of the same class (both free or both occupied),
    ``dis`` cells of opposite classes. With no commonly known cell ω is 0.

    >>> a = OccupancyGrid.from_trinary(np.array([[100, 0, 0, -1]]), 0.1)
    >>> b = OccupancyGrid.from_trinary(np.array([[100, 100, 0, 0]]), 0.1)
    >>> round(acceptance_index(a, b), 4)
    0.6667
    """
    _check_same_grid(grid_a, grid_b)
    agr = int((grid_a.occupied & grid_b.occupied).sum() + (grid_a.free & grid_b.free).sum())
    dis = int((grid_a.occupied & grid_b.free).sum() + (grid_a.free & grid_b.occupied).sum())
    return agr / (agr + dis) if agr + dis else 0.0


def balanced_accuracy(confusion) -> float:
    """The mean of the classes' recalls, from a confusion matrix (rows true, columns predicted).

    The classes are not even (most fragments of good maps are good), so plain
    accuracy rewards predicting the majority; a class without fragments counts 0.

    >>> balanced_accuracy([[8, 2], [0, 90]])
    0.9
    """
    c = np.asarray(confusion, np.float64)
    return float((np.diag(c) / np.maximum(c.sum(axis=1), 1)).mean())


def rigid_fit_inlier_share(
    grid_true: OccupancyGrid,
    grid_test: OccupancyGrid,
    pose: Pose2,
    *,
    xy_window_m: float = 1.5,
    turn_window_deg: float = 10.0,
    tolerance_cells: float = 2.0,
) -> float:
    """The share of ``grid_test``'s occupied cells within ``tolerance_cells`` of a true wall after the best
    rigid fit of the whole map to the truth.

    ``pose`` is the test map's frame in the truth's frame (the true transform);
    the fit is searched within ``xy_window_m`` and ``turn_window_deg`` of it
    (correlative search, then refinement, as the SLAM's matcher does). A map that
    is bent, or made of pieces turned against each other, has no rigid fit
    for all of its walls, which is what this measures and ψ does not.
    """
    from mapping.scan_match import LikelihoodField, correlative_search, refine

    if grid_true.origin.yaw != 0.0:
        raise GridMismatchError(
            f"the true map's grid must be axis-aligned, got origin {tuple(grid_true.origin)}"
        )
    occ = np.argwhere(grid_test.occupied)
    if not len(occ) or not grid_true.occupied.any():
        return 0.0
    points = grid_test.cell_to_world(occ + 0.5)  # (N, 2) in the test map's frame
    res = grid_true.resolution_m
    field = LikelihoodField.from_occupied(grid_true.occupied, grid_true.spec, tolerance_cells * res)
    sample = points[:: max(1, len(points) // 800)]
    best = correlative_search(
        field,
        sample,
        pose,
        xy_window_m=xy_window_m,
        turn_window_rad=np.radians(turn_window_deg),
        turn_step_rad=np.radians(0.5),
    )
    fit = refine(field, sample, best.pose, iterations=10).pose
    d = pose.inverse().compose(fit)
    if np.hypot(d.x, d.y) > xy_window_m * np.sqrt(2) + res or abs(d.yaw) > np.radians(turn_window_deg) + 0.01:
        fit = best.pose  # the refinement walked out of the window: keep the best pose inside it
    c, s = np.cos(fit.yaw), np.sin(fit.yaw)
    placed = np.stack(
        [fit.x + c * points[:, 0] - s * points[:, 1], fit.y + s * points[:, 0] + c * points[:, 1]], -1
    )
    dist_cells = cv2.distanceTransform(
        (~grid_true.occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    rc = np.floor(grid_true.world_to_cell(placed)).astype(np.int64)
    h, w = grid_true.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 1] >= 0) & (rc[:, 0] < h) & (rc[:, 1] < w)
    near = np.zeros(len(points), bool)
    near[inside] = dist_cells[rc[inside, 0], rc[inside, 1]] <= tolerance_cells
    return float(near.mean())

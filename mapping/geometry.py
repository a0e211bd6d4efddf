"""Rigid warps, resampling and union canvases of grids.

All of them are one operation: for every target cell, find the source cell
under it. The affine that does this is composed from the two grids'
:meth:`~mapping.grid.GridSpec.cell_affine` and the pose between their frames,
so the project's world<->cell convention is used, never re-derived.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from mapping.grid import LOGODDS_LIMIT, GridSpec, OccupancyGrid, Pose2

_IDENTITY = Pose2(0.0, 0.0, 0.0)


def _homog(a2x3: np.ndarray) -> np.ndarray:
    return np.vstack([a2x3, [0.0, 0.0, 1.0]])


def target_to_source_affine(src: GridSpec, target: GridSpec, src_to_target: Pose2) -> np.ndarray:
    """3x3 map from target (col, row) cell coordinates to source (col, row) coordinates."""
    return (
        np.linalg.inv(_homog(src.cell_affine()))
        @ np.linalg.inv(Pose2(*src_to_target).matrix())
        @ _homog(target.cell_affine())
    )


def downsample(grid: OccupancyGrid, resolution_m: float) -> OccupancyGrid:
    """Coarsen a grid, class-aware: a coarse cell is occupied if any fine part is.

    Otherwise it is free where free covers at least half of it, else unknown.
    Averaging log-odds instead would erase one-cell walls. The result is trinary
    (saturated log-odds).
    """
    factor = resolution_m / grid.resolution_m
    if factor < 1.0:
        raise ValueError(f"downsample needs a coarser resolution, got {resolution_m=} < {grid.resolution_m}")
    h, w = grid.shape
    shape = (max(1, math.ceil(h / factor - 1e-9)), max(1, math.ceil(w / factor - 1e-9)))
    # Pad so the coarse grid covers the fine one exactly, then area-average each class mask.
    ph, pw = round(shape[0] * factor), round(shape[1] * factor)
    occ = np.zeros((ph, pw), np.float32)
    free = np.zeros((ph, pw), np.float32)
    occ[:h, :w] = grid.occupied
    free[:h, :w] = grid.free
    occ_frac = cv2.resize(occ, shape[::-1], interpolation=cv2.INTER_AREA)
    free_frac = cv2.resize(free, shape[::-1], interpolation=cv2.INTER_AREA)
    lo = np.zeros(shape, np.float32)
    lo[free_frac >= 0.5] = -LOGODDS_LIMIT
    lo[occ_frac > 1e-6] = LOGODDS_LIMIT
    return OccupancyGrid(lo, resolution_m, grid.origin)


def warp_values(
    values: np.ndarray,
    src: GridSpec,
    target: GridSpec,
    src_to_target: Pose2 = _IDENTITY,
    *,
    interpolation: str = "nearest",
    fill: float = 0.0,
) -> np.ndarray:
    """Per-cell ``values`` on grid ``src``, read under every cell of ``target`` (``fill`` outside).

    The one warp behind :func:`resample_onto`, for arrays that are not
    occupancy (region quality, counts). ``src_to_target`` is the pose of
    src's frame in target's frame. No class-aware downsampling here.
    """
    flags = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}.get(interpolation)
    if flags is None:
        raise ValueError(f"interpolation must be 'nearest' or 'linear', got {interpolation!r}")
    if values.shape != src.shape:
        raise ValueError(f"values {values.shape} do not match the source grid {src.shape}")
    m = target_to_source_affine(src, target, src_to_target)
    # cv2 puts pixel centres at integers, our cell coordinates at +0.5.
    shift = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    m_cv = np.linalg.inv(shift) @ m @ shift
    return cv2.warpAffine(
        np.ascontiguousarray(values),
        m_cv[:2],
        (target.shape[1], target.shape[0]),
        flags=flags | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float(fill),
    )


def resample_onto(
    src: OccupancyGrid,
    target: GridSpec,
    src_to_target: Pose2 = _IDENTITY,
    *,
    interpolation: str = "nearest",
    supersample: int = 1,
) -> OccupancyGrid:
    """Warp ``src`` onto the ``target`` grid, given the pose of src's frame in target's frame.

    Cells outside ``src`` come out unknown. A coarser target is first
    downsampled class-aware (see :func:`downsample`), so thin walls survive.
    With ``supersample`` = s > 1 (nearest only), every target cell instead reads
    s x s points spread evenly over it and combines them class-aware, as
    :func:`downsample` does (see :func:`supersampled_classes`): a turn made so
    breaks walls into fewer, finer steps than one nearest sample per cell.

    >>> g = OccupancyGrid.from_trinary(np.array([[100, 0], [0, 0]]), 1.0)
    >>> moved = resample_onto(g, GridSpec((2, 3), 1.0), Pose2(1.0, 0.0, 0.0))
    >>> moved.trinary().tolist()
    [[-1, 100, 0], [-1, 0, 0]]
    """
    if supersample < 1 or (supersample > 1 and interpolation != "nearest"):
        raise ValueError(
            f"supersample must be >= 1, and 1 unless nearest, got {supersample=}, {interpolation=}"
        )
    if supersample == 1:
        if target.resolution_m > src.resolution_m * (1 + 1e-9):
            src = downsample(src, target.resolution_m)
        out = warp_values(src.logodds, src.spec, target, src_to_target, interpolation=interpolation)
        return OccupancyGrid(out, target.resolution_m, target.origin)
    classes = supersampled_classes(src, target, src_to_target, supersample)
    return OccupancyGrid(CLASS_LOGODDS[classes], target.resolution_m, target.origin)


#: Cell classes of :func:`supersampled_classes`, and the log-odds of each (unknown, free, occupied).
UNKNOWN_CLASS, FREE_CLASS, OCCUPIED_CLASS = 0, 1, 2
CLASS_LOGODDS = np.array([0.0, -LOGODDS_LIMIT, LOGODDS_LIMIT], np.float32)


def supersampled_classes(
    src: OccupancyGrid, target: GridSpec, src_to_target: Pose2, supersample: int
) -> np.ndarray:
    """``src`` on ``target`` from ``supersample`` x ``supersample`` nearest samples per cell, as classes.

    A uint8 ``target.shape`` array of :data:`UNKNOWN_CLASS`, :data:`FREE_CLASS`
    and :data:`OCCUPIED_CLASS`: occupied if any sample is, free if at least
    half are, else unknown (also outside ``src``). Nearest sampling copies
    cells, so class weights are warped instead of the log-odds.
    """
    n = supersample * supersample
    if n > 255:
        raise ValueError(f"supersample must be <= 15, got {supersample}")
    # Each sample adds 1 if free and n + 1 if occupied, so one uint16 sum holds both counts:
    # one warp and one addition per sample.
    weight = src.free.view(np.uint8).astype(np.uint16) + src.occupied.view(np.uint8) * np.uint16(n + 1)
    total = np.zeros(target.shape, np.uint16)
    res, (ox, oy, yaw) = target.resolution_m, target.origin
    c, s = math.cos(yaw), math.sin(yaw)
    for i in range(supersample):
        for j in range(supersample):
            du, dv = ((j + 0.5) / supersample - 0.5) * res, ((i + 0.5) / supersample - 0.5) * res
            shifted = GridSpec(target.shape, res, Pose2(ox + c * du - s * dv, oy + s * du + c * dv, yaw))
            total += warp_values(weight, src.spec, shifted, src_to_target)
    out = np.zeros(target.shape, np.uint8)
    out[total >= (n + 1) // 2] = FREE_CLASS  # at least half the samples free (none occupied, yet)
    out[total > n] = OCCUPIED_CLASS  # any sample occupied
    return out


def turn_about_centre(
    spec: GridSpec, yaw_rad: float, *, resolution_m: float | None = None, cells_multiple: int = 1
) -> tuple[GridSpec, Pose2]:
    """The axis-aligned grid that holds ``spec`` turned by ``yaw_rad`` about its centre, and the turn.

    Returns ``(canvas, pose)``: ``pose`` is the pose of ``spec``'s frame in the
    canvas's frame (a turn that keeps the map's centre in place), and the
    canvas (at ``resolution_m``, by default ``spec``'s) is centred on that
    centre and just covers the turned map, its sides rounded up to a multiple
    of ``cells_multiple`` cells. Because both centres coincide,
    turning a map that was first turned by a quarter turn samples the same
    points, turned: the views of ``np.rot90`` copies agree cell for cell.
    """
    h, w = spec.shape
    centre = spec.cell_to_world(np.array([h / 2.0, w / 2.0]))
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    turn = np.array([[c, -s], [s, c]])
    pose = Pose2(*(centre - turn @ centre), float(yaw_rad))
    corners = spec.cell_to_world(np.array([[0, 0], [0, w], [h, 0], [h, w]], np.float64)) - centre
    half_x, half_y = np.abs(corners @ turn.T).max(axis=0)
    res = resolution_m or spec.resolution_m
    cols, rows = (
        cells_multiple * max(1, math.ceil(2.0 * v / res / cells_multiple - 1e-6)) for v in (half_x, half_y)
    )
    origin = Pose2(float(centre[0] - cols * res / 2.0), float(centre[1] - rows * res / 2.0), 0.0)
    return GridSpec((rows, cols), res, origin), pose


def turned(grid: OccupancyGrid, yaw_rad: float) -> OccupancyGrid:
    """``grid`` turned by ``yaw_rad`` about its centre onto a new axis-aligned grid (nearest cell).

    See :func:`turn_about_centre` for the new grid and the turn between the
    two frames, which carries per-cell results back with :func:`warp_values`.

    >>> g = OccupancyGrid.from_trinary(np.array([[100, 0, 0]]), 1.0)
    >>> turned(g, math.pi / 2).trinary().tolist()  # row 0 is the bottom: -x turns to -y
    [[100], [0], [0]]
    """
    canvas, pose = turn_about_centre(grid.spec, yaw_rad)
    return resample_onto(grid, canvas, pose)


def resample(grid: OccupancyGrid, resolution_m: float) -> OccupancyGrid:
    """The same area at another resolution (same origin)."""
    h, w = grid.shape
    f = grid.resolution_m / resolution_m
    spec = GridSpec(
        (max(1, math.ceil(h * f - 1e-9)), max(1, math.ceil(w * f - 1e-9))), resolution_m, grid.origin
    )
    return resample_onto(grid, spec)


def union_canvas(
    specs: list[GridSpec], poses: list[Pose2] | None = None, *, resolution_m: float | None = None
) -> GridSpec:
    """The axis-aligned grid, in the common frame, that covers every grid.

    ``poses[i]`` is the pose of grid i's frame in the common frame (identity by
    default). The resolution defaults to the finest input's.
    """
    if not specs:
        raise ValueError("union_canvas needs at least one grid")
    poses = poses or [_IDENTITY] * len(specs)
    if len(poses) != len(specs):
        raise ValueError(f"got {len(specs)} grids but {len(poses)} poses")
    res = resolution_m or min(s.resolution_m for s in specs)
    corners = []
    for spec, pose in zip(specs, poses, strict=True):
        h, w = spec.shape
        rc = np.array([[0, 0], [0, w], [h, 0], [h, w]], np.float64)
        xy = spec.cell_to_world(rc)
        corners.append((Pose2(*pose).matrix() @ np.c_[xy, np.ones(4)].T)[:2].T)
    pts = np.concatenate(corners)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    w = max(1, math.ceil((hi[0] - lo[0]) / res - 1e-6))
    h = max(1, math.ceil((hi[1] - lo[1]) / res - 1e-6))
    return GridSpec((h, w), res, Pose2(float(lo[0]), float(lo[1]), 0.0))

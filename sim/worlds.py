"""Static worlds: procedural generators behind versioned ids, map images, and YAML descriptions.

A :class:`World` is plain geometry in world metres: wall segments (capsules of a
given radius) and filled polygons (furniture, shelves, rock). It builds the
static pymunk bodies and rasterises itself onto any grid, which gives the true
map (:func:`sim.truth.ground_truth`) and the raster the fast laser casts
against. Generators take a ``seed`` and nothing else, so a world id and a world
seed name one layout, independently of the robots' seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from mapping import (
    ConfigError,
    GridSpec,
    MapFormatError,
    MapValueError,
    OccupancyGrid,
    Pose2,
    load_map,
    unknown_name,
)
from mapping.regions import largest_region

#: Default half-thickness of a wall (metres).
WALL_RADIUS_M = 0.05
#: Worlds larger than this on a side are refused (a 0.05 m truth would be 100 M cells beyond it).
MAX_EXTENT_M = 500.0
#: Resolution assumed for a bare image (PNG/PGM) given as a world without a YAML.
DEFAULT_IMAGE_RESOLUTION_M = 0.05


class WorldError(ConfigError):
    """An unknown world id, or a world file or image that cannot become a world."""


@dataclass(frozen=True, eq=False)
class World:
    """Static 2D geometry in world metres.

    Contract: ``segments`` is float64 ``(S, 4)`` rows ``x0, y0, x1, y1`` with a
    radius per row in ``radii`` (a wall is the capsule around the segment);
    ``polygons`` are filled, each a float64 ``(K, 2)`` ring (convex ones become
    pymunk polygons, others a chain of segments); ``bounds`` is
    ``(xmin, ymin, xmax, ymax)`` around all of it. ``interior_xy`` is a point
    of the space robots live in; without it that is the largest enclosed region.
    """

    id: str
    seed: int | None
    segments: np.ndarray
    radii: np.ndarray
    polygons: tuple[np.ndarray, ...] = ()
    bounds: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0))
    source: str = "procedural"
    interior_xy: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        seg = np.asarray(self.segments, np.float64).reshape(-1, 4)
        rad = np.broadcast_to(np.asarray(self.radii, np.float64), (len(seg),)).copy()
        polys = tuple(np.asarray(p, np.float64).reshape(-1, 2) for p in self.polygons)
        for p in polys:
            if len(p) < 3:
                raise WorldError(f"world {self.id!r}: a polygon needs at least 3 vertices, got {len(p)}")
        if len(seg) == 0 and not polys:
            raise WorldError(f"world {self.id!r} has no walls")
        pts = [seg[:, :2], seg[:, 2:], *polys]
        allpts = np.concatenate(pts) if pts else np.zeros((1, 2))
        if not (np.isfinite(allpts).all() and np.isfinite(rad).all()):
            raise WorldError(f"world {self.id!r} has non-finite coordinates")
        pad = float(rad.max()) if len(rad) else 0.0
        lo, hi = allpts.min(axis=0) - pad, allpts.max(axis=0) + pad
        if (hi - lo).max() > MAX_EXTENT_M:
            raise WorldError(
                f"world {self.id!r} spans {(hi - lo).max():,.0f} m, more than {MAX_EXTENT_M:,.0f} m: "
                "are the coordinates in metres?"
            )
        for a in (seg, rad):
            a.setflags(write=False)
        object.__setattr__(self, "segments", seg)
        object.__setattr__(self, "radii", rad)
        object.__setattr__(self, "polygons", polys)
        object.__setattr__(self, "bounds", (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))

    # -- grids ------------------------------------------------------------------------
    def grid_spec(self, resolution_m: float, margin_m: float = 0.5) -> GridSpec:
        """The axis-aligned grid that covers the world plus ``margin_m`` (the truth's grid)."""
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise MapValueError(f"resolution_m must be > 0, got {resolution_m=}")
        x0, y0, x1, y1 = self.bounds
        w = math.ceil((x1 - x0 + 2 * margin_m) / resolution_m - 1e-9)
        h = math.ceil((y1 - y0 + 2 * margin_m) / resolution_m - 1e-9)
        return GridSpec((max(1, h), max(1, w)), resolution_m, Pose2(x0 - margin_m, y0 - margin_m, 0.0))

    def rasterize(self, spec: GridSpec, *, grow_cells: float = 0.5) -> np.ndarray:
        """Boolean ``(H, W)`` mask of the cells the geometry touches (ROS layout, row 0 at the bottom).

        A cell is occupied when its centre lies within ``radius + grow_cells *
        resolution`` of a segment (at least ``0.71 * resolution``, so that a wall
        at any angle is 4-connected and nothing leaks through it diagonally), or
        inside a polygon. The truth uses half a cell (every cell the wall
        overlaps); the laser's raster uses none, so grazing beams do not stop early.
        """
        h, w = spec.shape
        res = spec.resolution_m
        occ = np.zeros((h, w), bool)
        for (x0, y0, x1, y1), r in zip(self.segments, self.radii, strict=True):
            reach = max(r + grow_cells * res, 0.71 * res)
            _stamp_capsule(occ, spec, (x0, y0), (x1, y1), reach)
        for poly in self.polygons:
            _stamp_polygon(occ, spec, poly)
            if grow_cells > 0:
                ring = np.concatenate([poly, poly[:1]])
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    _stamp_capsule(occ, spec, a, b, max(grow_cells, 0.71) * res)
        return occ


def _stamp_capsule(occ: np.ndarray, spec: GridSpec, a, b, reach: float) -> None:
    """Mark cells whose centres are within ``reach`` of segment ``a``-``b`` (axis-aligned grid)."""
    res = spec.resolution_m
    ox, oy = spec.origin.x, spec.origin.y
    h, w = occ.shape
    ax, ay = float(a[0]), float(a[1])
    bx, by = float(b[0]), float(b[1])
    c0 = max(int(math.floor((min(ax, bx) - reach - ox) / res)), 0)
    c1 = min(int(math.floor((max(ax, bx) + reach - ox) / res)) + 1, w)
    r0 = max(int(math.floor((min(ay, by) - reach - oy) / res)), 0)
    r1 = min(int(math.floor((max(ay, by) + reach - oy) / res)) + 1, h)
    if c0 >= c1 or r0 >= r1:
        return
    xs = ox + (np.arange(c0, c1) + 0.5) * res
    ys = oy + (np.arange(r0, r1) + 0.5) * res
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    px = xs[None, :] - ax
    py = ys[:, None] - ay
    t = np.clip((px * dx + py * dy) / L2, 0.0, 1.0) if L2 > 0 else np.zeros((len(ys), len(xs)))
    d2 = (px - t * dx) ** 2 + (py - t * dy) ** 2
    occ[r0:r1, c0:c1] |= d2 <= reach * reach


def _stamp_polygon(occ: np.ndarray, spec: GridSpec, poly: np.ndarray) -> None:
    """Mark cells whose centres lie inside ``poly`` (exactly, unlike cv2.fillPoly's boundary pixels)."""
    res = spec.resolution_m
    ox, oy = spec.origin.x, spec.origin.y
    h, w = occ.shape
    c0 = max(int(math.floor((poly[:, 0].min() - ox) / res)), 0)
    c1 = min(int(math.floor((poly[:, 0].max() - ox) / res)) + 1, w)
    r0 = max(int(math.floor((poly[:, 1].min() - oy) / res)), 0)
    r1 = min(int(math.floor((poly[:, 1].max() - oy) / res)) + 1, h)
    if c0 >= c1 or r0 >= r1:
        return
    px = (ox + (np.arange(c0, c1) + 0.5) * res)[None, :]
    py = (oy + (np.arange(r0, r1) + 0.5) * res)[:, None]
    inside = np.zeros((r1 - r0, c1 - c0), bool)
    # Even-odd rule: count the edges that cross the horizontal ray to the right of each centre.
    for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if ya == yb:
            continue
        spans = (ya > py) != (yb > py)
        x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= spans & (px < x_cross)
    occ[r0:r1, c0:c1] |= inside


# -- building blocks ------------------------------------------------------------------
class _Builder:
    """Collects walls (with door gaps) and boxes while a generator runs."""

    def __init__(self, wall_radius_m: float = WALL_RADIUS_M) -> None:
        self.segments: list[tuple[float, float, float, float]] = []
        self.radii: list[float] = []
        self.polygons: list[np.ndarray] = []
        self.wall_radius_m = wall_radius_m

    def wall(self, x0, y0, x1, y1, gaps=(), radius=None) -> None:
        """A straight wall from (x0, y0) to (x1, y1) with openings ``gaps`` = [(t_from, t_to)] in metres."""
        length = math.hypot(x1 - x0, y1 - y0)
        if length <= 0:
            return
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        t = 0.0
        for g0, g1 in sorted(gaps):
            g0, g1 = max(0.0, g0), min(length, g1)
            if g0 > t:
                self._seg(x0 + ux * t, y0 + uy * t, x0 + ux * g0, y0 + uy * g0, radius)
            t = max(t, g1)
        if t < length:
            self._seg(x0 + ux * t, y0 + uy * t, x1, y1, radius)

    def _seg(self, x0, y0, x1, y1, radius) -> None:
        self.segments.append((float(x0), float(y0), float(x1), float(y1)))
        self.radii.append(self.wall_radius_m if radius is None else float(radius))

    def box(self, cx, cy, w, h, yaw=0.0) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        rot = np.array([[c, -s], [s, c]])
        self.polygons.append(corners @ rot.T + [cx, cy])

    def polygon(self, pts) -> None:
        self.polygons.append(np.asarray(pts, np.float64))

    def rect_walls(self, x0, y0, x1, y1) -> None:
        self.wall(x0, y0, x1, y0)
        self.wall(x1, y0, x1, y1)
        self.wall(x1, y1, x0, y1)
        self.wall(x0, y1, x0, y0)

    def build(self, world_id: str, seed: int | None, source: str = "procedural") -> World:
        return World(
            world_id,
            seed,
            np.array(self.segments).reshape(-1, 4),
            np.array(self.radii),
            tuple(self.polygons),
            source=source,
        )


def _door(rng: np.random.Generator, length: float, width=(0.9, 1.2)) -> tuple[float, float]:
    """A door opening somewhere along a wall of ``length`` metres, away from its ends."""
    dw = float(rng.uniform(*width))
    dw = min(dw, max(length - 0.4, 0.5))
    t0 = float(rng.uniform(0.2, max(0.2, length - dw - 0.2)))
    return t0, t0 + dw


def _split(rng: np.random.Generator, total: float, lo: float, hi: float) -> list[float]:
    """Cut ``total`` metres into pieces of roughly ``lo``..``hi`` metres (the last one absorbs the rest)."""
    cuts, t = [0.0], 0.0
    while total - t > hi:
        t += float(rng.uniform(lo, hi))
        if total - t < lo:
            break
        cuts.append(t)
    cuts.append(total)
    return cuts


def _furnish(b: _Builder, rng: np.random.Generator, x0, y0, x1, y1, n_max=2, clearance=0.75) -> None:
    """Put up to ``n_max`` tables or cabinets in a room, ``clearance`` metres from its walls."""
    for _ in range(int(rng.integers(0, n_max + 1))):
        w, h = float(rng.uniform(0.5, 1.4)), float(rng.uniform(0.4, 0.9))
        if rng.random() < 0.5:
            w, h = h, w
        lx, hx = x0 + clearance + w / 2, x1 - clearance - w / 2
        ly, hy = y0 + clearance + h / 2, y1 - clearance - h / 2
        if lx >= hx or ly >= hy:
            continue
        b.box(float(rng.uniform(lx, hx)), float(rng.uniform(ly, hy)), w, h)


# -- generators -----------------------------------------------------------------------
def _office_v0(seed: int) -> World:
    """Rooms on both sides of a corridor, doors into it and sometimes between rooms, and furniture."""
    rng = np.random.default_rng([0x0FF1CE, seed])
    W, H = float(rng.uniform(16.0, 22.0)), float(rng.uniform(11.0, 15.0))
    cw = float(rng.uniform(1.6, 2.2))
    cy = float(rng.uniform(0.4 * H, 0.6 * H))
    b = _Builder()
    b.rect_walls(0.0, 0.0, W, H)
    lo_y, hi_y = cy - cw / 2, cy + cw / 2
    for y_wall, (ry0, ry1) in ((lo_y, (0.0, lo_y)), (hi_y, (hi_y, H))):
        cuts = _split(rng, W, 3.0, 5.5)
        gaps = []
        for xa, xb in zip(cuts[:-1], cuts[1:], strict=True):
            d0, d1 = _door(rng, xb - xa)
            gaps.append((xa + d0, xa + d1))
            _furnish(b, rng, xa, ry0, xb, ry1)
        b.wall(0.0, y_wall, W, y_wall, gaps)
        for xa in cuts[1:-1]:
            # Room dividers; a third of them have a door between neighbouring rooms.
            inner = [_door(rng, ry1 - ry0)] if rng.random() < 0.33 else []
            b.wall(xa, ry0, xa, ry1, inner)
    # A few pillars or plants in the corridor's wide end.
    if rng.random() < 0.5:
        b.box(float(rng.uniform(1.5, W - 1.5)), cy, 0.3, 0.3)
    return b.build("office-v0", seed)


def _warehouse_v0(seed: int) -> World:
    """Shelf rows with aisles between them, cross aisles, and loose pallets."""
    rng = np.random.default_rng([0x5E1F, seed])
    W, H = float(rng.uniform(18.0, 26.0)), float(rng.uniform(13.0, 18.0))
    b = _Builder()
    b.rect_walls(0.0, 0.0, W, H)
    depth = float(rng.uniform(0.7, 1.0))
    aisle = float(rng.uniform(1.4, 2.0))
    x = float(rng.uniform(2.0, 3.0))
    cross = float(rng.uniform(0.4 * H, 0.6 * H))
    while x + depth < W - 2.0:
        for ya, yb in ((2.0, cross - aisle / 2), (cross + aisle / 2, H - 2.0)):
            if yb - ya > 1.0:
                b.box(x + depth / 2, (ya + yb) / 2, depth, yb - ya)
        x += depth + aisle
    for _ in range(int(rng.integers(2, 6))):
        s = float(rng.uniform(0.6, 1.0))
        b.box(float(rng.uniform(1.0, W - 1.0)), float(rng.choice([1.0, H - 1.0])), s, s * 0.8)
    return b.build("warehouse-v0", seed)


def _maze_v0(seed: int) -> World:
    """A perfect maze of 2 m cells (depth-first carving) with a few extra openings for loops."""
    rng = np.random.default_rng([0x3A2E, seed])
    nx, ny, cell = int(rng.integers(6, 9)), int(rng.integers(4, 7)), 2.0
    # walls_h[j, i]: wall below cell (i, j); walls_v[j, i]: wall left of cell (i, j).
    wh = np.ones((ny + 1, nx), bool)
    wv = np.ones((ny, nx + 1), bool)
    seen = np.zeros((ny, nx), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:
        i, j = stack[-1]
        nbrs = [
            (i + di, j + dj)
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= i + di < nx and 0 <= j + dj < ny and not seen[j + dj, i + di]
        ]
        if not nbrs:
            stack.pop()
            continue
        ni, nj = nbrs[int(rng.integers(len(nbrs)))]
        if ni != i:
            wv[j, max(i, ni)] = False
        else:
            wh[max(j, nj), i] = False
        seen[nj, ni] = True
        stack.append((ni, nj))
    inner_h = np.argwhere(wh[1:-1])
    for k in rng.permutation(len(inner_h))[: max(1, len(inner_h) // 8)]:
        j, i = inner_h[k]
        wh[j + 1, i] = False
    b = _Builder()
    for j in range(ny + 1):
        for i in range(nx):
            if wh[j, i]:
                b.wall(i * cell, j * cell, (i + 1) * cell, j * cell)
    for j in range(ny):
        for i in range(nx + 1):
            if wv[j, i]:
                b.wall(i * cell, j * cell, i * cell, (j + 1) * cell)
    return b.build("maze-v0", seed)


def _cave_v0(seed: int) -> World:
    """Irregular rock walls: a cellular-automaton cave, traced into polygons with OpenCV contours."""
    rng = np.random.default_rng([0xCA7E, seed])
    cell = 0.25
    w, h = int(rng.integers(64, 88)), int(rng.integers(44, 60))
    rock = rng.random((h, w)) < 0.44
    for _ in range(5):
        n = cv2.filter2D(
            rock.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
        )
        rock = np.where(rock, n >= 4, n >= 5) | _frame(h, w, 2)
    # Keep the largest open region; everything else becomes rock.
    cave = largest_region(~rock)
    if cave.any():
        rock = ~cave
    grid = OccupancyGrid(np.where(rock, 5.0, -5.0).astype(np.float32), cell)
    world = world_from_grid(grid, "cave-v0", smooth_px=0.8)
    return World(
        "cave-v0", seed, world.segments, np.full(len(world.segments), 0.03), interior_xy=world.interior_xy
    )


def _frame(h: int, w: int, k: int) -> np.ndarray:
    m = np.zeros((h, w), bool)
    m[:k], m[-k:], m[:, :k], m[:, -k:] = True, True, True, True
    return m


#: The world registry: versioned id -> generator(seed).
WORLDS: dict[str, Callable[[int], World]] = {
    "office-v0": _office_v0,
    "warehouse-v0": _warehouse_v0,
    "cave-v0": _cave_v0,
    "maze-v0": _maze_v0,
}


def world_ids() -> list[str]:
    """The registered world ids, sorted."""
    return sorted(WORLDS)


# -- worlds from maps -----------------------------------------------------------------
def world_from_grid(grid: OccupancyGrid, world_id: str, *, smooth_px: float = 0.75) -> World:
    """A world whose walls are the outlines of everything a map does not show as free.

    Unknown counts as solid, so a SLAM map's unexplored gaps do not let robots
    out; the map is framed by a one-cell wall. Outlines come from
    ``cv2.findContours`` simplified by ``approxPolyDP`` (``smooth_px`` cells),
    each becoming a chain of segments half a cell thick.
    """
    if not grid.occupied.any():
        raise WorldError(f"{world_id}: the map has no walls (no occupied cells)")
    if not grid.free.any():
        raise WorldError(f"{world_id}: the map has no free space")
    solid = ~grid.free
    solid = np.pad(solid, 1, constant_values=True)
    contours, _ = cv2.findContours(solid.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    segs = []
    for cnt in contours:
        if len(cnt) < 2:
            continue
        approx = cv2.approxPolyDP(cnt, smooth_px, True).reshape(-1, 2).astype(np.float64)
        if len(approx) == 1:
            approx = np.concatenate([approx, approx + [0.01, 0.0]])
        rc = np.stack([approx[:, 1] - 1 + 0.5, approx[:, 0] - 1 + 0.5], axis=-1)  # undo the pad; centres
        xy = grid.cell_to_world(rc)
        ring = np.concatenate([xy, xy[:1]])
        segs.append(np.concatenate([ring[:-1], ring[1:]], axis=1))
    seg = np.concatenate(segs)
    seg = seg[np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 1e-9] if len(seg) > 1 else seg
    # The robots' space: the deepest point of the largest free region (unknown pockets are not it).
    biggest = largest_region(grid.free)
    if not biggest.any():
        raise WorldError(f"{world_id}: the map has no free cell for the robots to start in")
    depth = cv2.distanceTransform(biggest.astype(np.uint8), cv2.DIST_L2, 5)
    r, c = np.unravel_index(int(np.argmax(depth)), depth.shape)
    x, y = grid.cell_to_world(np.array([r + 0.5, c + 0.5]))
    return World(
        world_id,
        None,
        seg,
        np.full(len(seg), 0.5 * grid.resolution_m),
        source="map",
        interior_xy=(float(x), float(y)),
    )


def world_from_map(path: str | Path, *, resolution_m: float | None = None) -> World:
    """A world from a ROS map YAML, or a PNG/PGM floor plan (``resolution_m``, default 0.05 m/px)."""
    path = Path(path)
    if not path.exists():
        raise WorldError(f"no such world file: {path}")
    if path.suffix.lower() in (".yaml", ".yml"):
        grid = load_map(path)
    else:
        grid = load_map(path, resolution_m=resolution_m or DEFAULT_IMAGE_RESOLUTION_M)
    try:
        return world_from_grid(grid, str(path))
    except WorldError as exc:
        raise WorldError(exc.message.split(": ", 1)[-1], path=path) from None


_YAML_KEYS = ("name", "wall_thickness_m", "segments", "boxes", "polygons")
_BOX_KEYS = ("center", "size", "yaw")


def _check_keys(doc: dict, valid: tuple[str, ...], where: str, path: Path) -> None:
    for key in doc:
        if key not in valid:
            raise WorldError(unknown_name(f"key in {where}", key, valid), path=path)


def world_from_yaml(path: str | Path) -> World:
    """A world from a YAML description of wall segments, boxes and polygons.

    Example::

        name: two-rooms
        wall_thickness_m: 0.1
        segments: [[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0], [5, 0, 5, 4.5]]
        boxes: [{center: [2, 2], size: [1.2, 0.6], yaw: 0.3}]
        polygons: [[[7, 1], [8, 1.5], [7.5, 2.5]]]
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise WorldError(f"cannot read world file: {exc.strerror or exc}", path=path) from None
    except UnicodeDecodeError as exc:
        raise WorldError(f"cannot read world file: {exc}", path=path) from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "parse error"
        raise MapFormatError(f"not valid YAML: {first}", path=path) from None
    except RecursionError:
        raise MapFormatError("not valid YAML: nested too deeply", path=path) from None
    if not isinstance(doc, dict):
        raise WorldError("a world YAML must be a mapping with segments, boxes or polygons", path=path)
    if "image" in doc:  # a ROS map YAML, not a world description
        return world_from_map(path)
    _check_keys(doc, _YAML_KEYS, "the world", path)
    thick = doc.get("wall_thickness_m", 2 * WALL_RADIUS_M)
    if isinstance(thick, bool) or not isinstance(thick, int | float) or not 0 < thick <= MAX_EXTENT_M:
        raise WorldError(
            f"wall_thickness_m must be a number > 0 and <= {MAX_EXTENT_M:g}, got {thick!r}", path=path
        )
    b = _Builder(thick / 2)
    try:
        for s in doc.get("segments") or []:
            x0, y0, x1, y1 = (float(v) for v in s)
            b.wall(x0, y0, x1, y1)
        for i, box in enumerate(doc.get("boxes") or []):
            if not isinstance(box, dict):
                raise WorldError(f"boxes[{i}] must be a mapping with center and size", path=path)
            _check_keys(box, _BOX_KEYS, f"boxes[{i}]", path)
            (cx, cy), (w, h) = box["center"], box["size"]
            if not (float(w) > 0 and float(h) > 0):
                raise WorldError(f"boxes[{i}]: size must be positive, got {box['size']!r}", path=path)
            with np.errstate(over="ignore", invalid="ignore"):  # World refuses the infs (its extent check)
                b.box(float(cx), float(cy), float(w), float(h), float(box.get("yaw", 0.0)))
        for poly in doc.get("polygons") or []:
            b.polygon([[float(x), float(y)] for x, y in poly])
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise WorldError(f"malformed geometry: {exc!r}", path=path) from None
    if not b.segments and not b.polygons:
        raise WorldError("the world has no walls", path=path)
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            return b.build(str(doc.get("name", path.stem)), None, source="yaml")
    except WorldError as exc:
        raise WorldError(exc.message, path=path) from None


def make_world(world: str | Path | World, seed: int = 0, *, image_resolution_m: float | None = None) -> World:
    """A world from a registry id (with ``seed``), a world YAML, or a map (YAML or image).

    An unknown id that is not a file is an error listing the valid ids.
    """
    if isinstance(world, World):
        return world
    key = str(world)
    if key in WORLDS:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise WorldError(f"world_seed must be an integer >= 0, got {seed!r}")
        return WORLDS[key](int(seed))
    path = Path(key)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml") and path.exists():
        return world_from_yaml(path)
    if suffix in (".png", ".pgm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff") and path.exists():
        return world_from_map(path, resolution_m=image_resolution_m)
    if path.exists():
        raise WorldError(f"not a world: {key!r} (expected a .yaml world or map, or a .png/.pgm image)")
    raise WorldError(unknown_name("world", key, world_ids(), also=", or a path to a map or world YAML"))

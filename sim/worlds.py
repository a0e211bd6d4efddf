"""Worlds: procedural generators behind versioned ids, map images, and YAML descriptions.

A :class:`World` is plain geometry in world metres: wall segments (capsules of a
given radius), filled polygons (furniture, shelves, rock) and glass panes, plus
how many people walk in it and how fast. It builds the static pymunk bodies and
rasterises itself onto any grid, which gives the true map
(:func:`sim.truth.ground_truth`, glass occupied) and the raster the fast laser
casts against (glass left out: the simulation decides beam by beam whether glass
returns it). Generators take a ``seed`` and nothing else, so a world id and a
world seed name one layout, independently of the robots' seed; the people's
walks are drawn from the run's seed (:mod:`sim.people`).

The ``-v1`` worlds are the ``-v0`` layouts made lived-in, as real maps show them:
table and chair legs, desks, racks with gaps, sofas, windows and glass walls, and
people.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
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
#: Half-thickness of a glass pane (metres).
GLASS_RADIUS_M = 0.01
#: The share of beams that meeting glass return from it; the others pass through.
DEFAULT_GLASS_RETURN_RATE = 0.3
#: Walking speed of the people (metres per second).
DEFAULT_PEOPLE_SPEED_MPS = 0.8
MAX_PEOPLE = 50
MAX_PEOPLE_SPEED_MPS = 3.0


class WorldError(ConfigError):
    """An unknown world id, or a world file or image that cannot become a world."""


@dataclass(frozen=True, eq=False)
class World:
    """Static 2D geometry in world metres.

    Contract: ``segments`` is float64 ``(S, 4)`` rows ``x0, y0, x1, y1`` with a
    radius per row in ``radii`` (a wall is the capsule around the segment);
    ``polygons`` are filled, each a float64 ``(K, 2)`` ring (convex ones become
    pymunk polygons, others a chain of segments); ``glass`` is float64 ``(G, 4)``
    panes, solid to robots and to the truth, of which a laser beam meeting one
    comes back with probability ``glass_return_rate`` and passes otherwise;
    ``bounds`` is ``(xmin, ymin, xmax, ymax)`` around all of it. ``interior_xy``
    is a point of the space robots live in; without it that is the largest
    enclosed region. ``people`` walk at ``people_speed_mps`` (see :mod:`sim.people`).
    """

    id: str
    seed: int | None
    segments: np.ndarray
    radii: np.ndarray
    polygons: tuple[np.ndarray, ...] = ()
    bounds: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0))
    source: str = "procedural"
    interior_xy: tuple[float, float] | None = None
    glass: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    glass_return_rate: float = DEFAULT_GLASS_RETURN_RATE
    people: int = 0
    people_speed_mps: float = DEFAULT_PEOPLE_SPEED_MPS

    def __post_init__(self) -> None:
        seg = np.asarray(self.segments, np.float64).reshape(-1, 4)
        rad = np.broadcast_to(np.asarray(self.radii, np.float64), (len(seg),)).copy()
        polys = tuple(np.asarray(p, np.float64).reshape(-1, 2) for p in self.polygons)
        glass = np.asarray(self.glass, np.float64).reshape(-1, 4)
        for p in polys:
            if len(p) < 3:
                raise WorldError(f"world {self.id!r}: a polygon needs at least 3 vertices, got {len(p)}")
        if len(seg) == 0 and not polys:
            raise WorldError(f"world {self.id!r} has no walls")
        pane = np.hypot(glass[:, 2] - glass[:, 0], glass[:, 3] - glass[:, 1])
        with np.errstate(invalid="ignore"):
            short = np.flatnonzero(~(pane > 1e-6))
        if short.size:
            raise WorldError(
                f"world {self.id!r}: glass[{short[0]}] {glass[short[0]].tolist()} has zero length"
            )
        rate = self.glass_return_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 <= rate <= 1:
            raise WorldError(f"world {self.id!r}: glass return_rate must be in [0, 1], got {rate!r}")
        n = self.people
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n <= MAX_PEOPLE:
            raise WorldError(f"world {self.id!r}: people must be an integer in 0..{MAX_PEOPLE}, got {n!r}")
        v = self.people_speed_mps
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= MAX_PEOPLE_SPEED_MPS:
            raise WorldError(
                f"world {self.id!r}: people speed_mps must be in (0, {MAX_PEOPLE_SPEED_MPS:g}], got {v!r}"
            )
        pts = [seg[:, :2], seg[:, 2:], glass[:, :2], glass[:, 2:], *polys]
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
        for a in (seg, rad, glass):
            a.setflags(write=False)
        object.__setattr__(self, "segments", seg)
        object.__setattr__(self, "radii", rad)
        object.__setattr__(self, "polygons", polys)
        object.__setattr__(self, "glass", glass)
        object.__setattr__(self, "people", int(n))
        object.__setattr__(self, "glass_return_rate", float(rate))
        object.__setattr__(self, "people_speed_mps", float(v))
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

    def rasterize(self, spec: GridSpec, *, grow_cells: float = 0.5, glass: bool = True) -> np.ndarray:
        """Boolean ``(H, W)`` mask of the cells the geometry touches (ROS layout, row 0 at the bottom).

        A cell is occupied when its centre lies within ``radius + grow_cells *
        resolution`` of a segment (at least ``0.71 * resolution``, so that a wall
        at any angle is 4-connected and nothing leaks through it diagonally), or
        inside a polygon. The truth uses half a cell (every cell the wall
        overlaps); the laser's raster uses none, so grazing beams do not stop early,
        and leaves the glass out (``glass=False``).
        """
        h, w = spec.shape
        res = spec.resolution_m
        occ = np.zeros((h, w), bool)
        panes = self.glass if glass else np.zeros((0, 4))
        walls = zip(
            np.concatenate([self.segments, panes]),
            np.concatenate([self.radii, np.full(len(panes), GLASS_RADIUS_M)]),
            strict=True,
        )
        for (x0, y0, x1, y1), r in walls:
            reach = max(r + grow_cells * res, 0.71 * res)
            _stamp_capsule(occ, spec, (x0, y0), (x1, y1), reach)
        edge_reach = max(grow_cells, 0.71) * res if grow_cells > 0 else None
        small: dict[tuple[int, int], list[np.ndarray]] = {}
        for poly in self.polygons:
            size_m = float(np.ptp(poly, axis=0).max())
            if size_m <= SMALL_POLYGON_M:
                # Batched by vertex count and size, so that each batch's windows fit its polygons.
                small.setdefault((len(poly), int(np.searchsorted(_BATCH_SIZES_M, size_m))), []).append(poly)
                continue
            _stamp_polygon(occ, spec, poly)
            if edge_reach is not None:
                ring = np.concatenate([poly, poly[:1]])
                for a, b in zip(ring[:-1], ring[1:], strict=True):
                    _stamp_capsule(occ, spec, a, b, edge_reach)
        for polys in small.values():
            _stamp_small_polygons(occ, spec, np.stack(polys), edge_reach)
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


#: Polygons no larger than this (legs, posts, stones, stock) are stamped together, in batches.
SMALL_POLYGON_M = 2.0
_BATCH_SIZES_M = (0.1, 0.2, 0.4, 0.8, 1.2, 1.6, SMALL_POLYGON_M)


def _stamp_small_polygons(
    occ: np.ndarray, spec: GridSpec, polys: np.ndarray, edge_reach: float | None
) -> None:
    """Stamp ``polys`` ``(N, K, 2)`` at once: cells whose centres lie inside one, or within
    ``edge_reach`` of its edges; the same cells as :func:`_stamp_polygon` and
    :func:`_stamp_capsule` one by one, in a window of cells around each polygon."""
    res = spec.resolution_m
    ox, oy = spec.origin.x, spec.origin.y
    h, w = occ.shape
    reach = edge_reach or 0.0
    c0 = np.floor((polys[..., 0].min(axis=1) - reach - ox) / res).astype(np.int64)
    r0 = np.floor((polys[..., 1].min(axis=1) - reach - oy) / res).astype(np.int64)
    side = int(math.ceil((float(np.ptp(polys, axis=1).max()) + 2 * reach) / res)) + 2
    cols = c0[:, None] + np.arange(side)  # (N, side)
    rows = r0[:, None] + np.arange(side)
    px = (ox + (cols + 0.5) * res)[:, None, :]  # (N, 1, side)
    py = (oy + (rows + 0.5) * res)[:, :, None]  # (N, side, 1)
    hit = np.zeros((len(polys), side, side), bool)
    for k in range(polys.shape[1]):
        a, b = polys[:, k], polys[:, (k + 1) % polys.shape[1]]
        xa, ya, xb, yb = (v[:, None, None] for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
        hit ^= (ya != yb) & ((ya > py) != (yb > py)) & (px < x_cross)
    if edge_reach is not None:
        for k in range(polys.shape[1]):
            a, b = polys[:, k], polys[:, (k + 1) % polys.shape[1]]
            ax, ay = a[:, 0, None, None], a[:, 1, None, None]
            dx, dy = (b[:, 0] - a[:, 0])[:, None, None], (b[:, 1] - a[:, 1])[:, None, None]
            L2 = dx * dx + dy * dy
            qx, qy = px - ax, py - ay
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(L2 > 0, np.clip((qx * dx + qy * dy) / L2, 0.0, 1.0), 0.0)
            hit |= (qx - t * dx) ** 2 + (qy - t * dy) ** 2 <= reach * reach
    n, i, j = np.nonzero(hit)
    r, c = rows[n, i], cols[n, j]
    keep = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    occ[r[keep], c[keep]] = True


# -- building blocks ------------------------------------------------------------------
class _Builder:
    """Collects walls (with door gaps) and boxes while a generator runs."""

    def __init__(self, wall_radius_m: float = WALL_RADIUS_M) -> None:
        self.segments: list[tuple[float, float, float, float]] = []
        self.radii: list[float] = []
        self.polygons: list[np.ndarray] = []
        self.glass: list[tuple[float, float, float, float]] = []
        self.wall_radius_m = wall_radius_m

    def wall(self, x0, y0, x1, y1, gaps=(), radius=None, windows=()) -> None:
        """A straight wall from (x0, y0) to (x1, y1) with openings ``gaps`` = [(t_from, t_to)] in metres.

        ``windows`` are openings too, glazed: each gets a glass pane.
        """
        length = math.hypot(x1 - x0, y1 - y0)
        if length <= 0:
            return
        ux, uy = (x1 - x0) / length, (y1 - y0) / length
        t = 0.0
        for g0, g1 in sorted([*gaps, *windows]):
            g0, g1 = max(0.0, g0), min(length, g1)
            if g0 > t:
                self._seg(x0 + ux * t, y0 + uy * t, x0 + ux * g0, y0 + uy * g0, radius)
            t = max(t, g1)
        if t < length:
            self._seg(x0 + ux * t, y0 + uy * t, x1, y1, radius)
        for g0, g1 in windows:
            self.pane(x0 + ux * g0, y0 + uy * g0, x0 + ux * g1, y0 + uy * g1)

    def pane(self, x0, y0, x1, y1) -> None:
        """A glass pane from (x0, y0) to (x1, y1)."""
        self.glass.append((float(x0), float(y0), float(x1), float(y1)))

    def _seg(self, x0, y0, x1, y1, radius) -> None:
        self.segments.append((float(x0), float(y0), float(x1), float(y1)))
        self.radii.append(self.wall_radius_m if radius is None else float(radius))

    def box(self, cx, cy, w, h, yaw=0.0) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        rot = np.array([[c, -s], [s, c]])
        self.polygons.append(corners @ rot.T + [cx, cy])

    def legs(self, cx, cy, w, h, yaw=0.0, leg_m=0.05) -> None:
        """A table or chair of ``w`` x ``h`` metres as a laser sees it: four square legs at its corners."""
        c, s = math.cos(yaw), math.sin(yaw)
        for lx, ly in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            dx, dy = lx * (w - leg_m) / 2, ly * (h - leg_m) / 2
            self.box(cx + c * dx - s * dy, cy + s * dx + c * dy, leg_m, leg_m, yaw)

    def desk(self, cx, cy, w, h, yaw=0.0, panel_m=0.03) -> None:
        """A desk: two side panels across its depth ``h``, open between them."""
        c, s = math.cos(yaw), math.sin(yaw)
        for side in (-1, 1):
            dx = side * (w - panel_m) / 2
            self.box(cx + c * dx, cy + s * dx, panel_m, h, yaw)

    def rack(self, cx, cy, w, h, stock: Sequence[tuple[float, float]] = (), post_m=0.08, bay_m=1.3) -> None:
        """An upright storage rack of ``w`` x ``h`` metres (long side along y): posts every ``bay_m``
        on both long sides, and goods (solid boxes) at the spans ``stock`` = [(y_from, y_to)], in
        metres from the rack's lower end. The laser sees posts and goods, and through the gaps."""
        n_bays = max(1, round(h / bay_m))
        for k in range(n_bays + 1):
            y = cy - h / 2 + post_m / 2 + k * (h - post_m) / n_bays
            for side in (-1, 1):
                self.box(cx + side * (w - post_m) / 2, y, post_m, post_m)
        for y0, y1 in stock:
            self.box(cx, cy - h / 2 + (y0 + y1) / 2, w - 2 * post_m, y1 - y0)

    def polygon(self, pts) -> None:
        self.polygons.append(np.asarray(pts, np.float64))

    def rect_walls(self, x0, y0, x1, y1) -> None:
        self.wall(x0, y0, x1, y0)
        self.wall(x1, y0, x1, y1)
        self.wall(x1, y1, x0, y1)
        self.wall(x0, y1, x0, y0)

    def build(self, world_id: str, seed: int | None, source: str = "procedural", **extra) -> World:
        """The world; ``extra``: the :class:`World` fields beyond the geometry (people, glass return)."""
        return World(
            world_id,
            seed,
            np.array(self.segments).reshape(-1, 4),
            np.array(self.radii),
            tuple(self.polygons),
            source=source,
            glass=np.array(self.glass).reshape(-1, 4),
            **extra,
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


# -- generators -----------------------------------------------------------------------
Room = tuple[float, float, float, float]


def _office_layout(
    rng: np.random.Generator, b: _Builder, room: Callable[[Room], None], outer: Callable[[float, float], None]
) -> None:
    """Rooms on both sides of a corridor, doors into it and sometimes between rooms.

    ``outer(W, H)`` draws the outer walls; ``room((x0, y0, x1, y1))`` is called
    for every room, in the order the layout draws them (it may furnish it).
    """
    W, H = float(rng.uniform(16.0, 22.0)), float(rng.uniform(11.0, 15.0))
    cw = float(rng.uniform(1.6, 2.2))
    cy = float(rng.uniform(0.4 * H, 0.6 * H))
    outer(W, H)
    lo_y, hi_y = cy - cw / 2, cy + cw / 2
    for y_wall, (ry0, ry1) in ((lo_y, (0.0, lo_y)), (hi_y, (hi_y, H))):
        cuts = _split(rng, W, 3.0, 5.5)
        gaps = []
        for xa, xb in zip(cuts[:-1], cuts[1:], strict=True):
            d0, d1 = _door(rng, xb - xa)
            gaps.append((xa + d0, xa + d1))
            room((xa, ry0, xb, ry1))
        b.wall(0.0, y_wall, W, y_wall, gaps)
        for xa in cuts[1:-1]:
            # Room dividers; a third of them have a door between neighbouring rooms.
            inner = [_door(rng, ry1 - ry0)] if rng.random() < 0.33 else []
            b.wall(xa, ry0, xa, ry1, inner)
    # A few pillars or plants in the corridor's wide end.
    if rng.random() < 0.5:
        b.box(float(rng.uniform(1.5, W - 1.5)), cy, 0.3, 0.3)


def _office_v0(seed: int) -> World:
    """Rooms on both sides of a corridor, doors into it and sometimes between rooms, and furniture."""
    rng = np.random.default_rng([0x0FF1CE, seed])
    b = _Builder()
    _office_layout(rng, b, lambda r: _furnish(b, rng, *r), lambda W, H: b.rect_walls(0.0, 0.0, W, H))
    return b.build("office-v0", seed)


def _office_v1(seed: int) -> World:
    """An office as it is lived in: windows, desks, meeting tables and chairs on legs, sofas,
    cabinets, now and then a glass partition, and a few people walking."""
    rng = np.random.default_rng([0x0FF1CE, 1, seed])
    clutter = np.random.default_rng([0x0FF1CE, 2, seed])
    b = _Builder()
    rooms: list[Room] = []
    _office_layout(rng, b, rooms.append, lambda W, H: _windowed_walls(b, clutter, W, H, share=0.6))
    for r in rooms:
        _furnish_office(b, clutter, *r)
    return b.build(
        "office-v1",
        seed,
        people=int(clutter.integers(2, 5)),
        people_speed_mps=float(clutter.uniform(0.6, 1.1)),
    )


def _windowed_walls(b: _Builder, rng: np.random.Generator, W: float, H: float, *, share: float) -> None:
    """The outer walls of a ``W`` x ``H`` building with windows: ``share`` of the 2.5-4 m bays glazed."""
    corners = ((0.0, 0.0), (W, 0.0), (W, H), (0.0, H))
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1], strict=True):
        cuts = _split(rng, math.hypot(x1 - x0, y1 - y0), 2.5, 4.0)
        windows = []
        for ta, tb in zip(cuts[:-1], cuts[1:], strict=True):
            if rng.random() < share and tb - ta > 1.4:
                w = float(rng.uniform(0.8, min(2.0, tb - ta - 0.6)))
                t0 = (ta + tb - w) / 2
                windows.append((t0, t0 + w))
        b.wall(x0, y0, x1, y1, windows=windows)


class _Floor:
    """The free floor of one room while it is furnished: pieces keep ``gap_m`` from each other."""

    def __init__(self, x0: float, y0: float, x1: float, y1: float, margin_m: float, gap_m: float) -> None:
        self.lo, self.hi = (x0 + margin_m, y0 + margin_m), (x1 - margin_m, y1 - margin_m)
        self.gap_m = gap_m
        self.taken: list[tuple[float, float, float, float]] = []

    def place(
        self, rng: np.random.Generator, w: float, h: float, tries: int = 8
    ) -> tuple[float, float] | None:
        """A centre for an axis-aligned ``w`` x ``h`` piece clear of the others, or None."""
        for _ in range(tries):
            lx, hx = self.lo[0] + w / 2, self.hi[0] - w / 2
            ly, hy = self.lo[1] + h / 2, self.hi[1] - h / 2
            if lx > hx or ly > hy:
                return None
            cx, cy = float(rng.uniform(lx, hx)), float(rng.uniform(ly, hy))
            g = self.gap_m
            rect = (cx - w / 2 - g, cy - h / 2 - g, cx + w / 2 + g, cy + h / 2 + g)
            if all(
                rect[2] <= t[0] or t[2] <= rect[0] or rect[3] <= t[1] or t[3] <= rect[1] for t in self.taken
            ):
                self.taken.append((cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
                return cx, cy
        return None


CHAIR_M = 0.45


def _chairs_around(b: _Builder, rng: np.random.Generator, cx, cy, w, h, n: int) -> None:
    """``n`` chairs (on legs) around a ``w`` x ``h`` table, a little turned and pushed out."""
    spots = [(cx + sx * (w / 2 + 0.3), cy + t * h * 0.3, math.pi / 2) for sx in (-1, 1) for t in (0.0,)]
    spots += [(cx + t * w * 0.3, cy + sy * (h / 2 + 0.3), 0.0) for sy in (-1, 1) for t in (-1, 0, 1)]
    for k in rng.permutation(len(spots))[:n]:
        x, y, yaw = spots[k]
        b.legs(x, y, CHAIR_M, CHAIR_M, yaw + float(rng.normal(0, 0.25)), leg_m=0.03)


def _furnish_office(b: _Builder, rng: np.random.Generator, x0, y0, x1, y1) -> None:
    """Desks with chairs, or a meeting table, or a sofa corner; cabinets; sometimes a glass partition."""
    floor = _Floor(x0, y0, x1, y1, margin_m=0.45, gap_m=0.45)
    kind = rng.choice(["desks", "meeting", "lounge"], p=[0.5, 0.3, 0.2])
    if kind == "desks":
        for _ in range(int(rng.integers(1, 4))):
            w, h = float(rng.uniform(1.2, 1.6)), float(rng.uniform(0.6, 0.8))
            if (c := floor.place(rng, w, h + 0.5)) is not None:
                b.desk(c[0], c[1] + 0.25, w, h)
                b.legs(
                    c[0] + float(rng.uniform(-0.3, 0.3)),
                    c[1] - h / 2,
                    CHAIR_M,
                    CHAIR_M,
                    float(rng.normal(0, 0.4)),
                    leg_m=0.03,
                )
    elif kind == "meeting":
        w, h = float(rng.uniform(1.4, 2.4)), float(rng.uniform(0.8, 1.2))
        if (c := floor.place(rng, w + 1.2, h + 1.2)) is not None:
            b.legs(c[0], c[1], w, h)
            _chairs_around(b, rng, c[0], c[1], w, h, int(rng.integers(3, 9)))
    else:
        w, h = float(rng.uniform(1.6, 2.2)), float(rng.uniform(0.7, 0.9))
        if (c := floor.place(rng, w, h)) is not None:
            b.box(c[0], c[1], w, h)
        if (c := floor.place(rng, 0.8, 0.5)) is not None:
            b.legs(c[0], c[1], 0.8, 0.5, leg_m=0.04)
    for _ in range(int(rng.integers(0, 3))):  # cabinets and shelves, solid to the laser
        w, h = float(rng.uniform(0.4, 1.2)), float(rng.uniform(0.35, 0.5))
        if rng.random() < 0.5:
            w, h = h, w
        if (c := floor.place(rng, w, h)) is not None:
            b.box(c[0], c[1], w, h)
    # Along the outer wall (away from the corridor, so no door is blocked): radiators, bins, boxes
    # and low cabinets flush with it, which make a real map's walls ragged.
    wall_y, inward = (y0, 1.0) if y0 == 0.0 else (y1, -1.0)
    x = x0 + WALL_RADIUS_M + float(rng.uniform(0.0, 0.4))
    while x < x1 - 0.3:
        length = float(rng.uniform(0.2, 0.9))
        if rng.random() < 0.55 and x + length < x1 - WALL_RADIUS_M:
            depth = float(rng.uniform(0.08, 0.35))
            b.box(x + length / 2, wall_y + inward * (WALL_RADIUS_M + depth / 2), length, depth)
        x += length + float(rng.uniform(0.05, 0.6))
    if rng.random() < 0.25 and x1 - x0 > 3.0:
        # A glass partition across the room, open at one end.
        xm = float(rng.uniform(x0 + 1.2, x1 - 1.2))
        b.pane(xm, y0 + 1.0, xm, y1)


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


Shelf = Callable[[float, float, float, float], None]


def _warehouse_layout(
    rng: np.random.Generator, b: _Builder, shelf: Shelf, outer: Callable[[float, float], None]
) -> None:
    """Shelf rows with aisles between them, cross aisles, and loose pallets.

    ``shelf(cx, cy, depth, length)`` draws one shelf (its long side along y).
    """
    W, H = float(rng.uniform(18.0, 26.0)), float(rng.uniform(13.0, 18.0))
    outer(W, H)
    depth = float(rng.uniform(0.7, 1.0))
    aisle = float(rng.uniform(1.4, 2.0))
    x = float(rng.uniform(2.0, 3.0))
    cross = float(rng.uniform(0.4 * H, 0.6 * H))
    while x + depth < W - 2.0:
        for ya, yb in ((2.0, cross - aisle / 2), (cross + aisle / 2, H - 2.0)):
            if yb - ya > 1.0:
                shelf(x + depth / 2, (ya + yb) / 2, depth, yb - ya)
        x += depth + aisle
    for _ in range(int(rng.integers(2, 6))):
        s = float(rng.uniform(0.6, 1.0))
        b.box(float(rng.uniform(1.0, W - 1.0)), float(rng.choice([1.0, H - 1.0])), s, s * 0.8)


def _warehouse_v0(seed: int) -> World:
    """Shelf rows with aisles between them, cross aisles, and loose pallets."""
    rng = np.random.default_rng([0x5E1F, seed])
    b = _Builder()
    _warehouse_layout(rng, b, b.box, lambda W, H: b.rect_walls(0.0, 0.0, W, H))
    return b.build("warehouse-v0", seed)


def _warehouse_v1(seed: int) -> World:
    """A warehouse at work: racks of posts, part stocked, that the laser sees through; windows in
    the outer walls; pallets; people walking the aisles."""
    rng = np.random.default_rng([0x5E1F, 1, seed])
    clutter = np.random.default_rng([0x5E1F, 2, seed])
    b = _Builder()

    def rack(cx: float, cy: float, depth: float, length: float) -> None:
        stock, y = [], 0.1
        while y < length - 0.5:
            run = float(clutter.uniform(0.6, 1.6))
            if clutter.random() < 0.55:
                stock.append((y, min(y + run, length - 0.1)))
            y += run + float(clutter.uniform(0.1, 0.6))
        b.rack(cx, cy, depth, length, stock)

    _warehouse_layout(rng, b, rack, lambda W, H: _windowed_walls(b, clutter, W, H, share=0.3))
    return b.build(
        "warehouse-v1",
        seed,
        people=int(clutter.integers(1, 4)),
        people_speed_mps=float(clutter.uniform(0.8, 1.3)),
    )


CAVE_CELL_M = 0.25


def _cave_rock(rng: np.random.Generator) -> np.ndarray:
    """A cellular-automaton cave on a :data:`CAVE_CELL_M` grid: ``True`` is rock, one open region."""
    w, h = int(rng.integers(64, 88)), int(rng.integers(44, 60))
    rock = rng.random((h, w)) < 0.44
    for _ in range(5):
        n = cv2.filter2D(
            rock.astype(np.uint8), -1, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT
        )
        rock = np.where(rock, n >= 4, n >= 5) | _frame(h, w, 2)
    # Keep the largest open region; everything else becomes rock.
    cave = largest_region(~rock)
    return ~cave if cave.any() else rock


def _cave_world(rock: np.ndarray, world_id: str) -> World:
    """Irregular rock walls traced from a rock grid into polygons with OpenCV contours."""
    grid = OccupancyGrid(np.where(rock, 5.0, -5.0).astype(np.float32), CAVE_CELL_M)
    return world_from_grid(grid, world_id, smooth_px=0.8)


def _cave_v0(seed: int) -> World:
    """Irregular rock walls: a cellular-automaton cave, traced into polygons with OpenCV contours."""
    world = _cave_world(_cave_rock(np.random.default_rng([0xCA7E, seed])), "cave-v0")
    return World(
        "cave-v0", seed, world.segments, np.full(len(world.segments), 0.03), interior_xy=world.interior_xy
    )


def _cave_v1(seed: int) -> World:
    """A cave with fallen rocks (specks and stones on the floor) and a couple of cavers walking."""
    rng = np.random.default_rng([0xCA7E, 1, seed])
    clutter = np.random.default_rng([0xCA7E, 2, seed])
    rock = _cave_rock(rng)
    world = _cave_world(rock, "cave-v1")
    # Stones lie where the floor is at least 0.6 m from the rock, so no passage gets blocked.
    depth = cv2.distanceTransform((~rock).astype(np.uint8), cv2.DIST_L2, 5) * CAVE_CELL_M
    spots = np.argwhere(depth >= 0.6)
    stones = []
    for k in clutter.permutation(len(spots))[: int(clutter.integers(20, 45))]:
        r, c = spots[k]
        x, y = (c + clutter.uniform(0, 1)) * CAVE_CELL_M, (r + clutter.uniform(0, 1)) * CAVE_CELL_M
        if math.dist((x, y), world.interior_xy) < 0.6:  # the interior point stays free
            continue
        radius = float(clutter.choice([0.04, 0.06, 0.1, 0.18], p=[0.35, 0.3, 0.2, 0.15]))
        phi = np.sort(clutter.uniform(0, 2 * math.pi, 6))
        stones.append(np.stack([x + radius * np.cos(phi), y + radius * np.sin(phi)], axis=1))
    return World(
        "cave-v1",
        seed,
        world.segments,
        np.full(len(world.segments), 0.03),
        tuple(stones),
        interior_xy=world.interior_xy,
        people=int(clutter.integers(1, 3)),
        people_speed_mps=float(clutter.uniform(0.4, 0.7)),
    )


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
    "office-v1": _office_v1,
    "warehouse-v1": _warehouse_v1,
    "cave-v1": _cave_v1,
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


_YAML_KEYS = ("name", "wall_thickness_m", "segments", "boxes", "polygons", "glass", "people", "furniture")
_BOX_KEYS = ("center", "size", "yaw")
_GLASS_KEYS = ("segments", "return_rate")
_PEOPLE_KEYS = ("count", "speed_mps")
#: Furniture a world YAML may hold: kind -> how the builder draws a piece ``(cx, cy, w, h, yaw)``.
FURNITURE_KINDS: dict[str, Callable[[_Builder, float, float, float, float, float], None]] = {
    "table": lambda b, cx, cy, w, h, yaw: b.legs(cx, cy, w, h, yaw),
    "chair": lambda b, cx, cy, w, h, yaw: b.legs(cx, cy, w, h, yaw, leg_m=0.03),
    "desk": lambda b, cx, cy, w, h, yaw: b.desk(cx, cy, w, h, yaw),
    "sofa": lambda b, cx, cy, w, h, yaw: b.box(cx, cy, w, h, yaw),
    "cabinet": lambda b, cx, cy, w, h, yaw: b.box(cx, cy, w, h, yaw),
    "rack": lambda b, cx, cy, w, h, yaw: b.rack(cx, cy, w, h),
}
_FURNITURE_KEYS = ("kind", "center", "size", "yaw")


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
        glass: {segments: [[5, 4.5, 5, 6]], return_rate: 0.3}   # a glass wall
        people: {count: 2, speed_mps: 0.8}
        furniture: [{kind: table, center: [7.5, 4], size: [1.6, 0.9]}, {kind: chair, center: [7.5, 3.2]}]

    ``furniture`` kinds: see :data:`FURNITURE_KINDS` (a chair's size defaults to
    0.45 m square, a rack's yaw is 0: its long side runs along y).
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
        for i, item in enumerate(doc.get("furniture") or []):
            _yaml_furniture(b, item, i, path)
        glass = _yaml_section(doc, "glass", _GLASS_KEYS, path)
        for i, pane in enumerate(glass.get("segments") or []):
            x0, y0, x1, y1 = (float(v) for v in pane)
            if math.hypot(x1 - x0, y1 - y0) <= 1e-6:
                raise WorldError(f"glass.segments[{i}] {pane!r} has zero length", path=path)
            b.pane(x0, y0, x1, y1)
        people = _yaml_section(doc, "people", _PEOPLE_KEYS, path)
        extra = {
            "glass_return_rate": glass.get("return_rate", DEFAULT_GLASS_RETURN_RATE),
            "people": people.get("count", 0),
            "people_speed_mps": people.get("speed_mps", DEFAULT_PEOPLE_SPEED_MPS),
        }
    except (TypeError, ValueError, KeyError, OverflowError) as exc:
        raise WorldError(f"malformed geometry: {exc!r}", path=path) from None
    if not b.segments and not b.polygons:
        raise WorldError("the world has no walls", path=path)
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            world = b.build(str(doc.get("name", path.stem)), None, source="yaml", **extra)
    except WorldError as exc:
        raise WorldError(exc.message, path=path) from None
    _check_enclosed(world, path)
    return world


def _check_enclosed(world: World, path: Path) -> None:
    """Refuse, naming the file, a world whose walls enclose no free space (robots would leave the map)."""
    x0, y0, x1, y1 = world.bounds
    resolution_m = max(DEFAULT_IMAGE_RESOLUTION_M, max(x1 - x0, y1 - y0) / 2000)  # at most ~4 M cells
    occupied = world.rasterize(world.grid_spec(resolution_m))
    if not largest_region(~occupied, off_border=True).any():
        raise WorldError("the walls enclose no free space for the robots", path=path)


def _yaml_section(doc: dict, key: str, valid: tuple[str, ...], path: Path) -> dict:
    """An optional mapping of a world YAML (``glass``, ``people``), its keys checked."""
    section = doc.get(key) or {}
    if not isinstance(section, dict):
        raise WorldError(f"{key} must be a mapping with {' and '.join(valid)}, got {section!r}", path=path)
    _check_keys(section, valid, key, path)
    return section


def _yaml_furniture(b: _Builder, item, i: int, path: Path) -> None:
    if not isinstance(item, dict):
        raise WorldError(f"furniture[{i}] must be a mapping with kind and center", path=path)
    _check_keys(item, _FURNITURE_KEYS, f"furniture[{i}]", path)
    kind = item.get("kind")
    if kind not in FURNITURE_KINDS:
        raise WorldError(unknown_name(f"furniture[{i}] kind", str(kind), sorted(FURNITURE_KINDS)), path=path)
    cx, cy = (float(v) for v in item["center"])
    w, h = (float(v) for v in item.get("size", (CHAIR_M, CHAIR_M)))
    if not (w > 0 and h > 0):
        raise WorldError(f"furniture[{i}]: size must be positive, got {item.get('size')!r}", path=path)
    with np.errstate(over="ignore", invalid="ignore"):  # World refuses the infs (its extent check)
        FURNITURE_KINDS[kind](b, cx, cy, w, h, float(item.get("yaw", 0.0)))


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

"""The laser: its parameters, the pymunk reference ray cast, and the fast raster ray cast.

The reference casts each beam with ``Space.segment_query_first``, skipping the
robot's own shape through its ``ShapeFilter`` group. The fast cast samples all
beams at once on a raster of the world with ``cv2.remap`` (nearest cell, by default one
cell apart along each beam) and takes the first occupied sample, so its cost is
beams x samples and does not depend on the world's size. Samples inside the
sensor's clear disc (from a distance transform of the raster, made once) are
skipped, which changes no range. Moving circles (the other robots) are cast
exactly, ray against circle, instead of being drawn into a copy of the raster.
``tests/sim`` checks it against the reference: median error <= 1 cell, >= 97 %
of beams within 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np
import pymunk

from mapping import ConfigError, GridSpec, Pose2


@dataclass(frozen=True)
class LaserConfig:
    """A planar laser scanner. Beams are spread evenly over ``fov_rad``, centred on the heading.

    A full circle (``fov_rad`` = 2 pi) has no duplicated end beam. A reading
    at or beyond ``range_max_m`` (``inf``) means no return.
    """

    beams: int = 360
    fov_rad: float = 2 * math.pi
    range_min_m: float = 0.1
    range_max_m: float = 8.0
    rate_hz: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.beams, int | np.integer) or not 1 <= self.beams <= 8192:
            raise ConfigError(f"laser beams must be an integer in 1..8192, got beams={self.beams!r}")
        if not 0 < self.fov_rad <= 2 * math.pi + 1e-9:
            raise ConfigError(f"laser fov_rad must be in (0, 2*pi], got fov_rad={self.fov_rad!r}")
        if not 0 <= self.range_min_m < self.range_max_m <= 100:
            raise ConfigError(
                f"need 0 <= range_min_m < range_max_m <= 100, got {self.range_min_m=}, {self.range_max_m=}"
            )
        if not 0 < self.rate_hz <= 100:
            raise ConfigError(f"laser rate_hz must be in (0, 100], got rate_hz={self.rate_hz!r}")

    def angles(self) -> np.ndarray:
        """Beam angles (radians, robot frame), ``(beams,)`` float64."""
        full = self.fov_rad >= 2 * math.pi - 1e-9
        if self.beams == 1:
            return np.zeros(1)
        if full:
            return -math.pi + np.arange(self.beams) * (2 * math.pi / self.beams)
        return np.linspace(-self.fov_rad / 2, self.fov_rad / 2, self.beams)

    def as_dict(self) -> dict:
        return asdict(self)


def cast_reference(
    space: pymunk.Space,
    pose: Pose2,
    angles_rad: np.ndarray,
    laser: LaserConfig,
    shape_filter: pymunk.ShapeFilter | None = None,
) -> np.ndarray:
    """Ranges by pymunk ``segment_query_first``, one beam at a time (``inf`` = no return)."""
    flt = shape_filter or pymunk.ShapeFilter()
    out = np.full(len(angles_rad), np.inf)
    x, y = pose.x, pose.y
    for i, a in enumerate(np.asarray(angles_rad, np.float64) + pose.yaw):
        end = (x + laser.range_max_m * math.cos(a), y + laser.range_max_m * math.sin(a))
        hit = space.segment_query_first((x, y), end, 0.0, flt)
        if hit is not None:
            out[i] = hit.alpha * laser.range_max_m
    return out


class RasterCaster:
    """The fast ray cast on a boolean occupancy raster of the world (ROS layout).

    Sample offsets along every direction of a fine angular table (``angle_steps``
    directions around the circle) are computed once; a scan gathers the rows of
    its beams' directions, shifts them to the sensor and samples the raster with
    one ``cv2.remap`` per band of ranges, from the edge of the sensor's clear
    disc on. Directions are rounded to the table (2 pi / 8192 by default, 1 mm
    at 8 m).

    Parameters
    ----------
    occupied
        ``(H, W)`` bool raster of the static geometry on ``spec``.
    spec
        Its grid (axis-aligned: ``spec.origin.yaw`` must be 0).
    laser
        The scanner; samples run from ``range_min_m`` to ``range_max_m`` every ``step_cells`` cells.
    """

    def __init__(
        self,
        occupied: np.ndarray,
        spec: GridSpec,
        laser: LaserConfig,
        *,
        step_cells: float = 1.0,
        angle_steps: int = 8192,
    ) -> None:
        if abs(spec.origin.yaw) > 1e-12:
            raise ValueError("RasterCaster needs an axis-aligned grid")
        self.spec = spec
        self.laser = laser
        self.raster = np.ascontiguousarray(occupied, np.uint8)
        self.step_m = step_cells * spec.resolution_m
        n = max(1, math.ceil((laser.range_max_m - laser.range_min_m) / self.step_m))
        self.radii = laser.range_min_m + self.step_m * (np.arange(n) + 1)
        # The hit lies between the previous sample and this one: report the middle.
        self._ranges = np.where(self.radii < laser.range_max_m, self.radii - 0.5 * self.step_m, np.inf)
        edges = [0] + [int(np.searchsorted(self.radii, d)) for d in (1.5, 3.5)] + [n]
        # Distance (cells) from each cell's centre to the nearest occupied cell's centre. A sample
        # at radius r lands in a cell whose centre lies within r + sqrt(2) cells of the sensor
        # cell's centre, so the samples with r < clearance - sqrt(2) are free and need no look.
        free = (self.raster == 0).astype(np.uint8)
        self._clearance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        self._radii_cells = self.radii / spec.resolution_m
        self._n_dir = int(angle_steps)
        phi = np.arange(self._n_dir) * (2 * math.pi / self._n_dir)
        rr = self.radii / spec.resolution_m
        # (directions, samples, 2): x and y offsets in cells, interleaved as cv2.remap's CV_32FC2 map.
        offsets = np.stack(
            [np.cos(phi)[:, None] * rr[None, :], np.sin(phi)[:, None] * rr[None, :]], axis=-1
        ).astype(np.float32)
        # Bands of samples, near ones first, each band's offsets contiguous (a gather of whole rows).
        self._bands = [
            (a, b, np.ascontiguousarray(offsets[:, a:b])) for a, b in zip(edges[:-1], edges[1:], strict=True)
        ]

    def cast(self, pose: Pose2, angles_rad: np.ndarray, discs: np.ndarray | None = None) -> np.ndarray:
        """Ranges ``(B,)`` for beams at ``angles_rad`` (robot frame) from ``pose`` (``inf`` = no return).

        ``discs`` ``(K, 3)``: moving circles ``(x, y, radius)`` (world, metres), such as
        the other robots, that the beams also hit; they are cast exactly (see
        :func:`cast_discs`), so the static raster never needs a copy with them drawn in.
        """
        angles = np.asarray(angles_rad, np.float64)[None]
        return self.cast_many([pose], angles, None if discs is None else np.asarray(discs)[None])[0]

    def cast_many(
        self, poses: Sequence[Pose2], angles_rad: np.ndarray, discs: np.ndarray | None = None
    ) -> np.ndarray:
        """Ranges ``(S, B)`` of ``S`` scans at once, scan ``s`` from ``poses[s]`` along ``angles_rad[s]``.

        The same ranges as :meth:`cast` scan by scan, for less: every step runs
        once on all the beams (the simulator casts all robots' scans together).
        ``angles_rad`` ``(S, B)`` is in each robot's frame; ``discs`` ``(S, K, 3)``
        are the circles each scan sees.
        """
        spec = self.spec
        n_scans = len(poses)
        yaw = np.array([[p.yaw] for p in poses], np.float64)
        theta = np.asarray(angles_rad, np.float64).reshape(n_scans, -1) + yaw
        n_beams = theta.shape[1]
        idx = (np.rint(theta * (self._n_dir / (2 * math.pi))).astype(np.int64) % self._n_dir).ravel()
        # Each sensor in cv2's pixel coordinates (cell (r, c) is centred at (c, r) there), as one
        # complex number: adding (x, y) pairs this way is far faster than broadcasting over an axis of 2.
        inv = 1.0 / spec.resolution_m
        cols = [(p.x - spec.origin.x) * inv - 0.5 for p in poses]
        rows = [(p.y - spec.origin.y) * inv - 0.5 for p in poses]
        first_sample = min(self._first_sample(c, r) for c, r in zip(cols, rows, strict=True))
        if n_scans == 1:
            shift = np.complex64(complex(cols[0], rows[0]))
        else:
            shift = np.repeat(np.array(cols, np.float32) + 1j * np.array(rows, np.float32), n_beams)
            shift = shift.astype(np.complex64)[:, None]
        out = np.full(idx.size, np.inf)
        active = np.arange(idx.size)
        # Near samples first; only beams still without a hit go on to the next band of ranges.
        for a0, b, band in self._bands:
            a = max(a0, first_sample)
            if a >= b:
                continue
            xy = np.take(band, idx[active], axis=0)[:, a - a0 :]  # a strided view: cv2 reads it as it is
            xy_c = xy.view(np.complex64)[..., 0]  # (beams, samples)
            xy_c += shift[active] if n_scans > 1 else shift
            hits = cv2.remap(
                self.raster, xy, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
            )
            hits = hits.view(bool)  # the raster holds 0/1; bool's argmax stops at the first hit
            first = hits.argmax(axis=1)
            has = hits[np.arange(len(active)), first]
            out[active[has]] = self._ranges[a + first[has]]
            active = active[~has]
            if active.size == 0:
                break
        out = out.reshape(n_scans, n_beams)
        if discs is not None and np.size(discs):
            origins = np.array([(p.x, p.y) for p in poses], np.float64)
            np.minimum(out, cast_discs(origins, theta, discs, self.laser), out=out)
        return out

    def _first_sample(self, col: float, row: float) -> int:
        """The first sample that may hit: the ones before it lie in the sensor's clear disc.

        ``col``, ``row``: the sensor in cv2's pixel coordinates (cell centres at integers).
        """
        r, c = math.floor(row + 0.5), math.floor(col + 0.5)
        h, w = self._clearance.shape
        if not (0 <= r < h and 0 <= c < w):
            return 0
        clear = float(self._clearance[r, c]) - math.sqrt(2) - 0.05  # 0.05: float32 rounding of the offsets
        return int(np.searchsorted(self._radii_cells, clear))


def cast_discs(
    origins_xy: np.ndarray, theta_rad: np.ndarray, discs: np.ndarray, laser: LaserConfig
) -> np.ndarray:
    """Ranges ``(S, B)`` to the nearest circle of ``discs`` ``(S, K, 3)`` (x, y, radius) seen by each scan.

    Scan ``s`` starts at ``origins_xy[s]`` and runs along world angles
    ``theta_rad[s]``. Exact ray-circle intersections, vectorised over the beams
    and the (scan, circle) pairs within reach (the other robots of a big world
    are mostly beyond the range); a beam that starts inside a circle returns
    ``range_min_m``, one that meets none ``inf``.

    >>> cast_discs(np.zeros((1, 2)), np.array([[0.0, np.pi / 2]]), np.array([[[2.0, 0.0, 0.5]]]),
    ...            LaserConfig(range_min_m=0.1, range_max_m=8.0)).tolist()
    [[1.5, inf]]
    """
    o = np.asarray(origins_xy, np.float64)
    d = np.asarray(discs, np.float64).reshape(len(o), -1, 3)
    wx, wy, rad = d[..., 0] - o[:, :1], d[..., 1] - o[:, 1:], d[..., 2]  # (S, K)
    out = np.full(theta_rad.shape, np.inf)
    # Only the circles within reach: a beam enters a circle no nearer than its centre's distance
    # less its radius (the margin keeps every circle whose test below could pass by rounding).
    sk = np.nonzero(np.hypot(wx, wy) - rad < laser.range_max_m + 1e-6)
    if not sk[0].size:
        return out
    wx, wy, rad, s_of = wx[sk][:, None], wy[sk][:, None], rad[sk][:, None], sk[0]
    # along: where each beam passes closest to each circle's centre; half2: the squared half chord.
    # (pairs, B): the beams of each (scan, circle) pair's scan; cos and sin taken over all the
    # scans, as before the culling, so that no SIMD path can round a beam differently.
    along = np.cos(theta_rad)[s_of] * wx
    along += np.sin(theta_rad)[s_of] * wy
    half2 = along * along
    half2 += rad * rad - (wx * wx + wy * wy)
    pair, beam = np.nonzero(half2 >= 0)  # the few beams whose line meets a circle
    if pair.size:
        a, h = along[pair, beam], np.sqrt(half2[pair, beam])
        enter = np.maximum(a - h, laser.range_min_m)
        ok = (a + h >= laser.range_min_m) & (enter < laser.range_max_m)
        np.minimum.at(out, (s_of[pair[ok]], beam[ok]), enter[ok])
    return out


def cast_segments(
    origins_xy: np.ndarray, theta_rad: np.ndarray, segments: np.ndarray, laser: LaserConfig
) -> np.ndarray:
    """Ranges ``(S, B)`` to the nearest of ``segments`` ``(G, 4)`` (x0, y0, x1, y1) along each beam.

    Scan ``s`` starts at ``origins_xy[s]`` and runs along world angles
    ``theta_rad[s]``. Exact ray-segment intersections (the segments' thickness
    is left out), vectorised over scans, beams and segments; ``inf`` where a beam
    meets none between ``range_min_m`` and ``range_max_m``. The simulation casts
    glass panes this way, to decide beam by beam whether the glass returns it.

    >>> cast_segments(np.zeros((1, 2)), np.array([[0.0, np.pi / 2]]), np.array([[2.0, -1.0, 2.0, 1.0]]),
    ...               LaserConfig()).tolist()
    [[2.0, inf]]
    """
    o = np.asarray(origins_xy, np.float64).reshape(-1, 1, 1, 2)
    seg = np.asarray(segments, np.float64).reshape(1, 1, -1, 4)
    dx, dy = np.cos(theta_rad)[..., None], np.sin(theta_rad)[..., None]  # (S, B, 1)
    ex, ey = seg[..., 2] - seg[..., 0], seg[..., 3] - seg[..., 1]  # (1, 1, G)
    wx, wy = seg[..., 0] - o[..., 0], seg[..., 1] - o[..., 1]  # (S, 1, G)
    denom = dx * ey - dy * ex  # cross(d, e); zero for beams parallel to the segment
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom  # along the beam
        u = (wx * dy - wy * dx) / denom  # along the segment, 0..1 on it
    hit = (denom != 0) & (u >= 0) & (u <= 1) & (t >= laser.range_min_m) & (t < laser.range_max_m)
    return np.where(hit, t, np.inf).min(axis=-1, initial=np.inf)

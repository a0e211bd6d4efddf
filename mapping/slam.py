"""2D laser SLAM: a scan-matching front end and a loop-closing pose-graph back end, for any laser.

The front end works the way Hector SLAM and Cartographer's local matcher do:
a motion filter (as in gmapping and Cartographer) picks keyframes, each
keyframe's scan is matched against the robot's own map around the pose that
odometry predicts (:mod:`mapping.scan_match`: correlative search, then
Gauss-Newton), and the scan is inserted at the matched pose. A match that
scores below :attr:`SlamConfig.min_match_score` is not trusted: the pose falls
back to odometry for that scan, as gmapping does. Scans between keyframes get
the pose odometry gives from the last keyframe.

The back end (``loop_closure=True``) keeps every keyframe as a node of a 2D
pose graph (:mod:`mapping.pose_graph`) whose edges are the front end's
relative poses. Keyframes come in submaps of :attr:`SlamConfig.submap_keyframes`;
every :attr:`SlamConfig.loop_every` keyframes the current scan is matched, in
a wide window, against the older submaps near it, and a match above
:attr:`SlamConfig.loop_min_score` becomes a robust loop-closure edge. The
graph is then optimised and the map re-rendered from the optimised poses.

Ranges follow ROS REP 117: NaN is no reading (ignored), ``+inf`` or a range at
or beyond ``range_max_m`` is no return (the beam clears free space up to
``free_limit_m``), ``-inf`` is too close (ignored). Poses are in the map
frame, which starts at the first odometry pose given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mapping.errors import ConfigError, MapValueError
from mapping.grid import GridSpec, OccupancyGrid, Pose2
from mapping.integrate import integrate_scan_into
from mapping.pose_graph import Edge, optimise
from mapping.scan_match import LikelihoodField, correlative_search, refine

_IDENTITY = Pose2(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SlamConfig:
    """Settings of the front end and the back end.

    The sensor fields (``range_min_m``, ``range_max_m``, ``free_limit_m``)
    describe the laser; the rest is the algorithm. Windows are each way.
    """

    resolution_m: float = 0.05
    range_min_m: float = 0.1
    range_max_m: float = 8.0
    free_limit_m: float | None = 3.0
    # motion filter
    keyframe_distance_m: float = 0.2
    keyframe_turn_rad: float = math.radians(8.0)
    keyframe_interval_s: float = 5.0
    # front end
    max_points: int = 120
    field_sigma_m: float = 0.08
    search_xy_m: float = 0.2
    search_turn_rad: float = math.radians(6.0)
    turn_step_rad: float = math.radians(0.5)
    refine_iterations: int = 10
    min_match_score: float = 0.35
    # back end
    loop_closure: bool = True
    submap_keyframes: int = 20
    loop_every: int = 5
    loop_min_gap_keyframes: int = 40
    loop_radius_m: float = 4.0
    loop_search_xy_m: float = 1.0
    loop_search_turn_rad: float = math.radians(12.0)
    loop_turn_step_rad: float = math.radians(1.0)
    loop_min_score: float = 0.55
    sigma_match_xy_m: float = 0.02
    sigma_match_yaw_rad: float = math.radians(0.5)
    sigma_odometry_xy_m: float = 0.1
    sigma_odometry_yaw_rad: float = math.radians(3.0)
    sigma_loop_xy_m: float = 0.05
    sigma_loop_yaw_rad: float = math.radians(1.0)

    def __post_init__(self) -> None:
        positive = (
            "resolution_m", "range_max_m", "keyframe_distance_m", "keyframe_turn_rad", "keyframe_interval_s",
            "field_sigma_m", "turn_step_rad", "loop_radius_m", "loop_turn_step_rad", "sigma_match_xy_m",
            "sigma_match_yaw_rad", "sigma_odometry_xy_m", "sigma_odometry_yaw_rad", "sigma_loop_xy_m",
            "sigma_loop_yaw_rad",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a finite number > 0, got {name}={v!r}")
        for name in ("search_xy_m", "search_turn_rad", "loop_search_xy_m", "loop_search_turn_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be >= 0, got {name}={v!r}")
        if not 0 <= self.range_min_m < self.range_max_m:
            raise ConfigError(
                f"need 0 <= range_min_m < range_max_m, got {self.range_min_m=}, {self.range_max_m=}"
            )
        for name in (
            "max_points",
            "refine_iterations",
            "submap_keyframes",
            "loop_every",
            "loop_min_gap_keyframes",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (0 if name == "refine_iterations" else 1)):
                raise ConfigError(f"{name} must be a positive integer, got {name}={v!r}")
        for name in ("min_match_score", "loop_min_score"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"{name} must lie in [0, 1], got {name}={getattr(self, name)!r}")


@dataclass(frozen=True)
class LoopClosure:
    """A loop closure: keyframe ``j`` (the current one) matched against the submaps around keyframe ``i``."""

    i: int
    j: int
    measured: Pose2
    score: float


@dataclass
class _Keyframe:
    t_s: float
    pose: Pose2
    ranges: np.ndarray
    angles: np.ndarray
    matched: bool


@dataclass
class _ScanRecord:
    """A scan's pose, as its keyframe's pose composed with the offset the front end estimated."""

    t_s: float
    keyframe: int
    offset: Pose2


def _check_scan(ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> tuple[np.ndarray, np.ndarray]:
    r = np.asarray(ranges, np.float64)
    a = np.asarray(angles, np.float64)
    if r.ndim != 1 or a.ndim != 1 or r.shape != a.shape:
        raise MapValueError(
            f"ranges and angles must be 1-D arrays of one length, got {r.shape} and {a.shape}"
        )
    if len(r) == 0:
        raise MapValueError("a scan needs at least one beam, got none")
    if not np.all(np.isfinite(a)):
        raise MapValueError("beam angles must be finite")
    if not all(math.isfinite(v) for v in odom):
        raise MapValueError(f"odometry pose must be finite, got {tuple(odom)}")
    return r, a


class Slam:
    """One robot's online SLAM: feed it scans with odometry; read its poses and its map.

    ``add_scan`` returns the pose of the scan in the map frame. With
    ``config.loop_closure`` false it is the front end alone (scan matching).
    """

    def __init__(self, config: SlamConfig = SlamConfig()) -> None:
        self.config = config
        self.keyframes: list[_Keyframe] = []
        self.edges: list[Edge] = []
        self.loop_closures: list[LoopClosure] = []
        self.fallbacks = 0
        self._scans: list[_ScanRecord] = []
        self._odom_to_map: Pose2 | None = None  # the first odometry pose, the map frame's origin
        self._last_kf_odom: Pose2 | None = None
        self._logodds: np.ndarray | None = None
        self._spec: GridSpec | None = None

    # -- the map -----------------------------------------------------------------------
    @property
    def spec(self) -> GridSpec:
        return self._spec if self._spec is not None else GridSpec((1, 1), self.config.resolution_m)

    @property
    def logodds(self) -> np.ndarray:
        """The map's log-odds (a live array: it grows and is re-rendered, so do not keep it)."""
        return self._logodds if self._logodds is not None else np.zeros((1, 1), np.float32)

    def grid(self) -> OccupancyGrid:
        return OccupancyGrid(self.logodds.copy(), self.spec.resolution_m, self.spec.origin)

    def _reach(self) -> float:
        return (
            self.config.range_max_m
            if self.config.free_limit_m is None
            else max(self.config.free_limit_m, self.config.range_max_m)
        )

    def _ensure_covers(self, pose: Pose2) -> None:
        """Grow the map (by whole blocks) until a scan from ``pose`` fits in it."""
        res = self.config.resolution_m
        reach = self._reach() + 1.0
        block = max(reach, 10.0)
        lo = np.array([pose.x - reach, pose.y - reach])
        hi = np.array([pose.x + reach, pose.y + reach])
        if self._spec is None:
            origin = np.floor((lo - block / 2) / res) * res
            side = round((2 * reach + block) / res)
            self._spec = GridSpec((side, side), res, Pose2(float(origin[0]), float(origin[1]), 0.0))
            self._logodds = np.zeros(self._spec.shape, np.float32)
            return
        ox, oy, _ = self._spec.origin
        h, w = self._spec.shape
        grow = lambda need: int(math.ceil(need / block)) * round(block / res) if need > 0 else 0  # noqa: E731
        left, bottom = grow(ox - lo[0]), grow(oy - lo[1])
        right, top = grow(hi[0] - (ox + w * res)), grow(hi[1] - (oy + h * res))
        if left or bottom or right or top:
            self._logodds = np.pad(self._logodds, ((bottom, top), (left, right)))
            self._spec = GridSpec(self._logodds.shape, res, Pose2(ox - left * res, oy - bottom * res, 0.0))

    def _insert(self, ranges: np.ndarray, angles: np.ndarray, pose: Pose2) -> None:
        self._ensure_covers(pose)
        c = self.config
        keep = ~np.isnan(ranges) & (ranges != -np.inf)
        integrate_scan_into(
            self._logodds,
            self._spec,
            np.where(np.isinf(ranges[keep]), c.range_max_m, ranges[keep]),
            angles[keep],
            pose,
            range_min_m=c.range_min_m,
            range_max_m=c.range_max_m,
            free_limit_m=c.free_limit_m,
        )

    def _render(self) -> None:
        """The map again from every keyframe at its current pose (after the graph moved them)."""
        self._logodds[:] = 0.0
        for kf in self.keyframes:
            self._insert(kf.ranges, kf.angles, kf.pose)

    def _points(self, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """The scan's hits as ``(N, 2)`` points in the robot frame, thinned evenly to ``max_points``."""
        c = self.config
        hit = np.isfinite(ranges) & (ranges >= c.range_min_m) & (ranges < c.range_max_m)
        r, a = ranges[hit], angles[hit]
        if len(r) > c.max_points:
            idx = np.linspace(0, len(r) - 1, c.max_points).round().astype(np.int64)
            r, a = r[idx], a[idx]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)

    def _field_around(
        self, logodds: np.ndarray, spec: GridSpec, pose: Pose2, half_m: float
    ) -> LikelihoodField:
        """The likelihood field of the map's walls in a square window about ``pose``."""
        res = spec.resolution_m
        rc = spec.world_to_cell(np.array([pose.x, pose.y]))
        k = int(math.ceil(half_m / res))
        r0, c0 = max(int(rc[0]) - k, 0), max(int(rc[1]) - k, 0)
        r1, c1 = min(int(rc[0]) + k + 1, spec.shape[0]), min(int(rc[1]) + k + 1, spec.shape[1])
        r0, c0 = min(r0, r1 - 1), min(c0, c1 - 1)
        window = logodds[r0:r1, c0:c1]
        occupied = window > _OCCUPIED_LOGODDS
        ox, oy, _ = spec.origin
        sub = GridSpec(window.shape, res, Pose2(ox + c0 * res, oy + r0 * res, 0.0))
        return LikelihoodField.from_occupied(occupied, sub, self.config.field_sigma_m)

    # -- the front end -----------------------------------------------------------------
    def add_scan(self, t_s: float, ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> Pose2:
        """Take one scan with the odometry pose at its time; returns the scan's pose in the map frame."""
        ranges, angles = _check_scan(ranges, angles, odom)
        odom = Pose2(*map(float, odom))
        c = self.config
        if self._odom_to_map is None:  # the first scan fixes the map frame
            self._odom_to_map = odom
            self._last_kf_odom = odom
            self.keyframes.append(_Keyframe(t_s, _IDENTITY, ranges, angles, True))
            self._insert(ranges, angles, _IDENTITY)
            self._scans.append(_ScanRecord(t_s, 0, _IDENTITY))
            return _IDENTITY
        last = self.keyframes[-1]
        delta = self._last_kf_odom.inverse().compose(odom)  # motion since the last keyframe, by odometry
        predicted = last.pose.compose(delta)
        moved = math.hypot(delta.x, delta.y) >= c.keyframe_distance_m or abs(delta.yaw) >= c.keyframe_turn_rad
        if not (moved or t_s - last.t_s >= c.keyframe_interval_s):
            self._scans.append(_ScanRecord(t_s, len(self.keyframes) - 1, delta))
            return predicted
        pose, matched = self._match(ranges, angles, predicted)
        self._add_keyframe(t_s, ranges, angles, pose, matched)
        self._last_kf_odom = odom
        self._scans.append(_ScanRecord(t_s, len(self.keyframes) - 1, _IDENTITY))
        return self.keyframes[-1].pose

    def _match(self, ranges: np.ndarray, angles: np.ndarray, predicted: Pose2) -> tuple[Pose2, bool]:
        c = self.config
        points = self._points(ranges, angles)
        if len(points) < 3:
            self.fallbacks += 1
            return predicted, False
        reach = float(np.hypot(points[:, 0], points[:, 1]).max())
        fld = self._field_around(
            self._logodds, self._spec, predicted, reach + c.search_xy_m + 3 * c.field_sigma_m
        )
        best = correlative_search(
            fld,
            points,
            predicted,
            xy_window_m=c.search_xy_m,
            turn_window_rad=c.search_turn_rad,
            turn_step_rad=c.turn_step_rad,
        )
        best = refine(fld, points, best.pose, iterations=c.refine_iterations)
        if best.score < c.min_match_score:
            self.fallbacks += 1
            return predicted, False
        return best.pose, True

    # -- the back end ------------------------------------------------------------------
    def _add_keyframe(
        self, t_s: float, ranges: np.ndarray, angles: np.ndarray, pose: Pose2, matched: bool
    ) -> None:
        c = self.config
        prev = len(self.keyframes) - 1
        rel = self.keyframes[prev].pose.inverse().compose(pose)
        sxy, syaw = (
            (c.sigma_match_xy_m, c.sigma_match_yaw_rad)
            if matched
            else (c.sigma_odometry_xy_m, c.sigma_odometry_yaw_rad)
        )
        self.edges.append(Edge(prev, prev + 1, rel, sxy, syaw))
        self.keyframes.append(_Keyframe(t_s, pose, ranges, angles, matched))
        self._insert(ranges, angles, pose)
        k = len(self.keyframes) - 1
        if c.loop_closure and k % c.loop_every == 0 and k >= c.loop_min_gap_keyframes:
            closure = self._search_loop(k)
            if closure is not None:
                self.loop_closures.append(closure)
                self.edges.append(
                    Edge(
                        closure.i,
                        closure.j,
                        closure.measured,
                        c.sigma_loop_xy_m,
                        c.sigma_loop_yaw_rad,
                        robust=True,
                    )
                )
                self._optimise()

    def _search_loop(self, k: int) -> LoopClosure | None:
        """Match keyframe ``k`` against the older submaps near it; a closure when the match is good enough."""
        c = self.config
        current = self.keyframes[k]
        newest_old = k - c.loop_min_gap_keyframes
        newest_old -= newest_old % c.submap_keyframes  # whole submaps only, none still being built
        if newest_old <= 0:
            return None
        old = np.array([tuple(kf.pose) for kf in self.keyframes[:newest_old]])
        near = np.flatnonzero(
            np.hypot(old[:, 0] - current.pose.x, old[:, 1] - current.pose.y) <= c.loop_radius_m
        )
        if not len(near):
            return None
        submaps = np.unique(near // c.submap_keyframes)
        members = np.concatenate(
            [
                np.arange(s * c.submap_keyframes, min((s + 1) * c.submap_keyframes, newest_old))
                for s in submaps
            ]
        )
        points = self._points(current.ranges, current.angles)
        if len(points) < 3:
            return None
        half = float(np.hypot(points[:, 0], points[:, 1]).max()) + c.loop_search_xy_m + 3 * c.field_sigma_m
        res = c.resolution_m
        side = int(math.ceil(2 * (half + self._reach()) / res))
        spec = GridSpec(
            (side, side), res, Pose2(current.pose.x - side * res / 2, current.pose.y - side * res / 2, 0.0)
        )
        local = np.zeros(spec.shape, np.float32)
        for m in members:
            kf = self.keyframes[int(m)]
            keep = ~np.isnan(kf.ranges) & (kf.ranges != -np.inf)
            integrate_scan_into(
                local,
                spec,
                np.where(np.isinf(kf.ranges[keep]), c.range_max_m, kf.ranges[keep]),
                kf.angles[keep],
                kf.pose,
                range_min_m=c.range_min_m,
                range_max_m=c.range_max_m,
                free_limit_m=c.free_limit_m,
            )
        fld = self._field_around(local, spec, current.pose, half)
        best = correlative_search(
            fld,
            points,
            current.pose,
            xy_window_m=c.loop_search_xy_m,
            turn_window_rad=c.loop_search_turn_rad,
            turn_step_rad=c.loop_turn_step_rad,
        )
        best = refine(fld, points, best.pose, iterations=c.refine_iterations)
        if best.score < c.loop_min_score:
            return None
        i = int(near[np.argmin(np.hypot(old[near, 0] - best.pose.x, old[near, 1] - best.pose.y))])
        return LoopClosure(i, k, self.keyframes[i].pose.inverse().compose(best.pose), best.score)

    def _optimise(self) -> None:
        poses = optimise(np.array([tuple(kf.pose) for kf in self.keyframes]), self.edges)
        for kf, p in zip(self.keyframes, poses, strict=True):
            kf.pose = Pose2(*map(float, p))
        self._render()

    # -- results -----------------------------------------------------------------------
    def finish(self) -> None:
        """A last optimisation of the whole graph (when it has loop closures)."""
        if self.config.loop_closure and self.loop_closures:
            self._optimise()

    def scan_poses(self) -> list[tuple[float, Pose2]]:
        """Every scan's time and pose in the map frame, with the keyframes' poses as they are now."""
        return [(s.t_s, self.keyframes[s.keyframe].pose.compose(s.offset)) for s in self._scans]

    def pose_in_odometry_frame(self, pose: Pose2) -> Pose2:
        """A map-frame pose in the odometry frame (the map frame starts at the first odometry pose)."""
        return (self._odom_to_map or _IDENTITY).compose(pose)


#: Cells above this log-odds are walls for matching (ROS's occupied threshold, 0.65).
_OCCUPIED_LOGODDS = float(np.log(0.65 / 0.35))

"""2D laser SLAM: a scan-matching front end and a loop-closing pose-graph back end, for any laser.

The front end works the way Hector SLAM and Cartographer's local matcher do:
a motion filter (as in gmapping and Cartographer) picks keyframes, each
keyframe's scan is matched against the robot's own map around the pose that
odometry predicts (:mod:`mapping.scan_match`: correlative search, then
Gauss-Newton), and the scan is inserted at the matched pose. The map matched
against is the whole map (as Hector's) or, with :attr:`SlamConfig.local_map`,
the last finished submap and the current one (as Cartographer's local SLAM). A match that
scores below :attr:`SlamConfig.min_match_score` is not trusted: the pose falls
back to odometry for that scan, as gmapping does. With ``motion_cost`` and
``refine_prior_weight`` (0 by default) a pose pays for its distance from the
prediction, so that a scan the walls do not place, along a corridor, stays at
the prediction. Scans between keyframes get the pose odometry gives from the
last keyframe.

The back end (``loop_closure=True``) keeps every keyframe as a node of a 2D
pose graph (:mod:`mapping.pose_graph`) whose edges are the front end's
relative poses. Keyframes come in submaps of :attr:`SlamConfig.submap_keyframes`;
every :attr:`SlamConfig.loop_every` keyframes the current scan is matched, in
a wide window, against the older submaps near it, and a match above
:attr:`SlamConfig.loop_min_score` becomes a robust loop-closure edge. The
graph is then optimised and the map re-rendered from the optimised poses: every
keyframe traced anew or, with :attr:`SlamConfig.submap_render`, each finished
submap placed whole by its keyframes' motion, as Cartographer places its submaps.

Ranges follow ROS REP 117: NaN is no reading (ignored), ``+inf`` or a range at
or beyond ``range_max_m`` is no return (the beam clears free space up to
``free_limit_m``), ``-inf`` is too close (ignored). Poses are in the map
frame, which starts at the first odometry pose given.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mapping.errors import ConfigError, MapValueError, unknown_name
from mapping.geometry import union_canvas, warp_values
from mapping.grid import LOGODDS_LIMIT, OCCUPIED_THRESH, GridSpec, OccupancyGrid, Pose2
from mapping.integrate import ScanFootprint, add_footprint, scan_footprint
from mapping.pose_graph import Edge, optimise
from mapping.scan_match import LikelihoodField, Match, correlative_search, refine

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
    #: What a pose at the window's edge pays, as a share of the mean field (see ``correlative_search``).
    motion_cost: float = 0.0
    #: Pull of the refinement towards the searched pose, per point (:func:`mapping.scan_match.refine`).
    refine_prior_weight: float = 0.0
    #: Match against the last finished submap and the current one (Cartographer's local SLAM), not
    #: the whole map (Hector's): a revisit is then left to loop closure instead of the front end.
    local_map: bool = False
    #: After an optimisation, place each finished submap by the rigid motion of its keyframes
    #: (Cartographer's submaps) instead of tracing every keyframe anew: a render then costs a
    #: warp per submap, not a trace per keyframe, and submaps stay rigid inside.
    submap_render: bool = False
    # back end
    loop_closure: bool = True
    submap_keyframes: int = 20
    loop_every: int = 5
    loop_min_gap_keyframes: int = 40
    loop_radius_m: float = 6.0
    loop_search_xy_m: float = 2.0
    loop_search_turn_rad: float = math.radians(20.0)
    loop_turn_step_rad: float = math.radians(1.0)
    loop_min_score: float = 0.65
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
        for name in (
            "search_xy_m",
            "search_turn_rad",
            "loop_search_xy_m",
            "loop_search_turn_rad",
            "motion_cost",
            "refine_prior_weight",
        ):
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


def parse_settings(settings: Mapping[str, str]) -> dict[str, object]:
    """SLAM settings given as text (``{"motion_cost": "0.1"}``), each parsed as its field's type.

    For trying settings on a log from the command line (``gridmerge slam --set``);
    unknown names and unparsable values are :class:`ConfigError`. Ranges are
    checked when the settings meet a config (:func:`with_settings`).
    """
    defaults = SlamConfig()
    names = [f.name for f in dataclasses.fields(SlamConfig)]
    parsed: dict[str, object] = {}
    for name, text in settings.items():
        if name not in names:
            raise ConfigError(unknown_name("SLAM setting", name, names))
        default = getattr(defaults, name)
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false"):
                    raise ValueError
                parsed[name] = text.lower() == "true"
            elif name == "free_limit_m" and text.lower() == "none":
                parsed[name] = None
            else:
                parsed[name] = int(text) if isinstance(default, int) else float(text)
        except ValueError:
            kind = "true or false" if isinstance(default, bool) else type(default).__name__
            raise ConfigError(f"SLAM setting {name} takes {kind}, got {text!r}") from None
    return parsed


def with_settings(config: SlamConfig, settings: Mapping[str, str]) -> SlamConfig:
    """``config`` with the fields of :func:`parse_settings` replaced (and checked again as a whole)."""
    return dataclasses.replace(config, **parse_settings(settings))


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
    #: The scan's footprint and the (pose, grid) it was traced for: a keyframe goes into two or
    #: three maps at one pose, and is traced once. Dropped once no map will take it at that pose.
    traced: tuple[Pose2, GridSpec, ScanFootprint | None] | None = dataclasses.field(default=None, repr=False)

    def beams_to_insert(self, range_max_m: float) -> tuple[np.ndarray, np.ndarray]:
        """``(ranges, angles)`` as integration takes them (REP 117): no reading (NaN) and too close
        (``-inf``) dropped, no return (``+inf``) at ``range_max_m``, which clears free space."""
        keep = ~np.isnan(self.ranges) & (self.ranges != -np.inf)
        return np.where(np.isinf(self.ranges[keep]), range_max_m, self.ranges[keep]), self.angles[keep]


@dataclass(eq=False)
class _Submap:
    """A submap's scans summed on the map's cell lattice as they were traced, and the poses traced at.

    ``origin_xy`` is the map-frame corner of cell (0, 0); the map frame is the one of the
    moment of tracing, so after an optimisation :meth:`Slam._submap_motion` says where it went.
    """

    origin_xy: tuple[float, float]
    logodds: np.ndarray
    poses: list[Pose2]

    @classmethod
    def empty(cls) -> _Submap:
        """A submap before its first scan (which places it)."""
        return cls((0.0, 0.0), np.zeros((0, 0), np.float32), [])

    def spec(self, resolution_m: float) -> GridSpec:
        return GridSpec(self.logodds.shape, resolution_m, Pose2(*self.origin_xy, 0.0))

    def add(self, footprint: ScanFootprint, spec: GridSpec, margin_cells: int) -> None:
        """Add a footprint traced on ``spec`` (whose lattice this submap shares), growing to hold it."""
        res = spec.resolution_m
        rows, cols = footprint.slices
        if self.logodds.size == 0:  # the first scan: a window around it, with room to grow
            fh, fw = footprint.free.shape
            x0 = spec.origin.x + (cols.start - margin_cells) * res
            y0 = spec.origin.y + (rows.start - margin_cells) * res
            self.origin_xy = (x0, y0)
            self.logodds = np.zeros((fh + 2 * margin_cells, fw + 2 * margin_cells), np.float32)
        # the footprint's window in this submap's cells (both lattices are the map's)
        r0 = rows.start + round((spec.origin.y - self.origin_xy[1]) / res)
        c0 = cols.start + round((spec.origin.x - self.origin_xy[0]) / res)
        r1, c1 = r0 + footprint.free.shape[0], c0 + footprint.free.shape[1]
        h, w = self.logodds.shape
        below = -r0 + margin_cells if r0 < 0 else 0
        left = -c0 + margin_cells if c0 < 0 else 0
        above = r1 - h + margin_cells if r1 > h else 0
        right = c1 - w + margin_cells if c1 > w else 0
        if below or left or above or right:
            self.logodds = np.pad(self.logodds, ((below, above), (left, right)))
            self.origin_xy = (self.origin_xy[0] - left * res, self.origin_xy[1] - below * res)
            r0, r1, c0, c1 = r0 + below, r1 + below, c0 + left, c1 + left
        add_footprint(self.logodds, ScanFootprint(np.s_[r0:r1, c0:c1], footprint.free, footprint.hits))

    def shrink(self, resolution_m: float) -> None:
        """Keep only the box of the cells its scans observed: a finished submap no longer grows."""
        rows = np.flatnonzero(self.logodds.any(axis=1))
        cols = np.flatnonzero(self.logodds.any(axis=0))
        if rows.size == 0:
            self.logodds = np.zeros((0, 0), np.float32)
            return
        self.logodds = self.logodds[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1].copy()
        x0, y0 = self.origin_xy
        self.origin_xy = (x0 + cols[0] * resolution_m, y0 + rows[0] * resolution_m)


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
        self._last_kf_odom: Pose2 | None = None  # None until the first scan, which fixes the map frame
        self._spec: GridSpec | None = None
        # "all" keyframes; "old" submaps, for loop closure; "local" ones, for ``config.local_map``
        self._maps: dict[str, np.ndarray] = {}
        self._old_upto = 0  # keyframes [0, _old_upto) are in the old map
        self._submaps: list[_Submap] = []  # with ``config.submap_render``

    # -- the maps ----------------------------------------------------------------------
    @property
    def spec(self) -> GridSpec:
        return self._spec if self._spec is not None else GridSpec((1, 1), self.config.resolution_m)

    @property
    def logodds(self) -> np.ndarray:
        """The map's log-odds (a live array: it grows and is re-rendered, so do not keep it)."""
        return self._maps["all"] if self._maps else np.zeros((1, 1), np.float32)

    def grid(self) -> OccupancyGrid:
        return OccupancyGrid(self.logodds.copy(), self.spec.resolution_m, self.spec.origin)

    def _ensure_covers(self, pose: Pose2) -> None:
        """Grow the maps (by whole blocks) until a scan from ``pose`` fits in them."""
        c = self.config
        res = c.resolution_m
        reach = max(c.range_max_m, c.free_limit_m or 0.0) + 1.0
        block = round(max(reach, 10.0) / res)  # cells added at a time
        lo = np.array([pose.x - reach, pose.y - reach])
        hi = np.array([pose.x + reach, pose.y + reach])
        if self._spec is None:
            origin = np.floor(lo / res) * res - block * res / 2
            side = round(2 * reach / res) + block
            self._spec = GridSpec((side, side), res, Pose2(float(origin[0]), float(origin[1]), 0.0))
            names = ("all", "old", "local") if c.local_map else ("all", "old")
            self._maps = {k: np.zeros(self._spec.shape, np.float32) for k in names}
            return
        ox, oy, _ = self._spec.origin
        h, w = self._spec.shape

        def grow(need_m: float) -> int:
            return int(math.ceil(need_m / (block * res))) * block if need_m > 0 else 0

        left, bottom = grow(ox - lo[0]), grow(oy - lo[1])
        right, top = grow(hi[0] - (ox + w * res)), grow(hi[1] - (oy + h * res))
        if left or bottom or right or top:
            self._maps = {k: np.pad(v, ((bottom, top), (left, right))) for k, v in self._maps.items()}
            shape = self._maps["all"].shape
            self._spec = GridSpec(shape, res, Pose2(ox - left * res, oy - bottom * res, 0.0))

    def _insert(self, k: int, which: str = "all") -> ScanFootprint | None:
        """Integrate keyframe ``k``'s scan at its pose into one of the maps; returns its footprint."""
        kf = self.keyframes[k]
        self._ensure_covers(kf.pose)
        if kf.traced is None or kf.traced[:2] != (kf.pose, self._spec):
            c = self.config
            footprint = scan_footprint(
                self._spec,
                *kf.beams_to_insert(c.range_max_m),
                kf.pose,
                range_min_m=c.range_min_m,
                range_max_m=c.range_max_m,
                free_limit_m=c.free_limit_m,
            )
            if k >= self._traced_from():
                kf.traced = (kf.pose, self._spec, footprint)
        else:
            footprint = kf.traced[2]
        add_footprint(self._maps[which], footprint)
        return footprint

    def _traced_from(self) -> int:
        """The first keyframe whose footprint is kept.

        The local map holds the last two submaps, and the old map takes a keyframe up to a gap
        and a submap after it came; an older keyframe is only traced again at a new pose. With
        neither map, no keyframe goes into a second one, so none is kept.
        """
        c = self.config
        if not (c.local_map or c.loop_closure):
            return len(self.keyframes)
        return len(self.keyframes) - (c.loop_min_gap_keyframes + 2 * c.submap_keyframes)

    def _render(self) -> None:
        """The maps again from their keyframes at their current poses (after the graph moved them).

        The old map's keyframes are the first ones of the whole map, and
        integration is cellwise, so the whole map starts as a copy of the old one:
        the same additions in the same order, at half the cost.
        """
        for m in self._maps.values():
            m[:] = 0.0
        self._fill("old", 0, self._old_upto)  # may grow both maps, as inserting into both would
        self._maps["all"][:] = self._maps["old"]
        self._fill("all", self._old_upto, len(self.keyframes))
        if self.config.local_map:
            self._render_local()

    def _fill(self, which: str, first: int, last: int) -> None:
        """Keyframes ``[first, last)`` into one map at their poses: each traced anew or, with
        ``submap_render`` (``first`` then starts a submap), the finished submaps placed whole by
        their motion and the growing one traced anew."""
        if not self.config.submap_render:
            for k in range(first, last):
                self._insert(k, which)
            return
        size = self.config.submap_keyframes
        done = last // size
        for kf in self.keyframes[first : done * size]:
            self._ensure_covers(kf.pose)
        for s in range(first // size, done):
            self._place(s, which)
        if done * size < last:
            growing = self._submaps[done]
            growing.logodds[:] = 0.0
            growing.poses.clear()
            for k in range(done * size, last):
                self._add_to_submap(k, self._insert(k, which))

    def _add_to_submap(self, k: int, footprint: ScanFootprint | None) -> None:
        """Keyframe ``k``'s scan, traced at its pose, into its submap (started by its first keyframe)."""
        s = k // self.config.submap_keyframes
        if s == len(self._submaps):
            self._submaps.append(_Submap.empty())
        sub = self._submaps[s]
        sub.poses.append(self.keyframes[k].pose)
        if footprint is not None:
            sub.add(footprint, self._spec, margin_cells=round(_SUBMAP_GROWTH_M / self.config.resolution_m))
        if len(sub.poses) == self.config.submap_keyframes:
            sub.shrink(self.config.resolution_m)

    def _submap_motion(self, s: int) -> Pose2:
        """Where submap ``s`` went since it was traced: the rigid motion that best carries the poses
        its keyframes were traced at onto their poses now (least squares, heading by circular mean)."""
        sub = self._submaps[s]
        before = np.array([tuple(p) for p in sub.poses])
        first = s * self.config.submap_keyframes
        now = np.array([tuple(kf.pose) for kf in self.keyframes[first : first + len(before)]])
        turn = now[:, 2] - before[:, 2]
        yaw = math.atan2(float(np.sin(turn).mean()), float(np.cos(turn).mean()))
        (bx, by), (nx, ny) = before[:, :2].mean(axis=0), now[:, :2].mean(axis=0)
        # the turn about the traced centroid, which then goes to the centroid now
        return Pose2(float(nx), float(ny), yaw).compose(Pose2(-float(bx), -float(by), 0.0))

    def _place(self, s: int, which: str) -> None:
        """Add submap ``s``, moved by :meth:`_submap_motion`, into one of the maps, clamped to the
        log-odds limits (as a scan's update is, but once for the submap's sum)."""
        sub, spec = self._submaps[s], self._spec
        if sub.logodds.size == 0:
            return
        motion, res = self._submap_motion(s), spec.resolution_m
        box = union_canvas([sub.spec(res)], [motion], resolution_m=res)  # where it lands, in metres
        corner = np.array(box.origin[:2])
        lo = np.floor(spec.world_to_cell(corner)).astype(int)
        hi = np.ceil(spec.world_to_cell(corner + np.array(box.shape[::-1]) * res)).astype(int)
        (r0, c0), (r1, c1) = np.maximum(lo, 0), np.minimum(hi, spec.shape)
        if r0 >= r1 or c0 >= c1:
            return
        ox, oy, _ = spec.origin
        window = GridSpec((int(r1 - r0), int(c1 - c0)), res, Pose2(ox + c0 * res, oy + r0 * res, 0.0))
        roi = self._maps[which][r0:r1, c0:c1]
        roi += warp_values(sub.logodds, sub.spec(res), window, motion)
        np.clip(roi, -LOGODDS_LIMIT, LOGODDS_LIMIT, out=roi)

    def _render_local(self) -> None:
        """The local map from its keyframes: the last finished submap's and the current one's."""
        n, size = len(self.keyframes), self.config.submap_keyframes
        self._maps["local"][:] = 0.0
        for k in range(max(0, (n // size - 1) * size), n):
            self._insert(k, "local")

    def _points(self, kf: _Keyframe) -> np.ndarray:
        """The scan's hits as ``(N, 2)`` points in the robot frame, thinned evenly to ``max_points``."""
        c = self.config
        hit = np.isfinite(kf.ranges) & (kf.ranges >= c.range_min_m) & (kf.ranges < c.range_max_m)
        r, a = kf.ranges[hit], kf.angles[hit]
        if len(r) > c.max_points:
            idx = np.linspace(0, len(r) - 1, c.max_points).round().astype(np.int64)
            r, a = r[idx], a[idx]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)

    def _match(
        self, which: str, points: np.ndarray, prior: Pose2, xy_m: float, turn_rad: float, step_rad: float
    ) -> Match:
        """Correlative search then refinement of ``points`` about ``prior`` on one map's likelihood field.

        The field is made only over the points' box at ``prior`` widened by what the windows can
        move them, since the search looks nowhere else.
        """
        c = self.config
        spec, res = self._spec, self.config.resolution_m
        cy, sy = math.cos(prior.yaw), math.sin(prior.yaw)
        xy = prior[:2] + points @ np.array([[cy, sy], [-sy, cy]])
        margin = (
            xy_m + turn_rad * float(np.hypot(points[:, 0], points[:, 1]).max()) + 3 * c.field_sigma_m + res
        )
        lo, hi = spec.world_to_cell(xy.min(axis=0) - margin), spec.world_to_cell(xy.max(axis=0) + margin)
        h, w = spec.shape
        r0, c0 = min(max(int(lo[0]), 0), h - 1), min(max(int(lo[1]), 0), w - 1)
        r1, c1 = max(min(int(hi[0]) + 1, h), r0 + 1), max(min(int(hi[1]) + 1, w), c0 + 1)
        ox, oy, _ = spec.origin
        window = GridSpec((r1 - r0, c1 - c0), res, Pose2(ox + c0 * res, oy + r0 * res, 0.0))
        occupied = self._maps[which][r0:r1, c0:c1] > _OCCUPIED_LOGODDS
        fld = LikelihoodField.from_occupied(occupied, window, c.field_sigma_m)
        best = correlative_search(
            fld,
            points,
            prior,
            xy_window_m=xy_m,
            turn_window_rad=turn_rad,
            turn_step_rad=step_rad,
            motion_cost=c.motion_cost,
        )
        return refine(
            fld, points, best.pose, iterations=c.refine_iterations, prior_weight=c.refine_prior_weight
        )

    # -- the front end -----------------------------------------------------------------
    def add_scan(self, t_s: float, ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> Pose2:
        """Take one scan with the odometry pose at its time; returns the scan's pose in the map frame."""
        ranges, angles = _check_scan(ranges, angles, odom)
        odom = Pose2(*map(float, odom))
        c = self.config
        if self._last_kf_odom is None:  # the first scan fixes the map frame
            self._last_kf_odom = odom
            self._append_keyframe(_Keyframe(t_s, _IDENTITY, ranges, angles, True))
            self._scans.append(_ScanRecord(t_s, 0, _IDENTITY))
            return _IDENTITY
        last = self.keyframes[-1]
        delta = self._last_kf_odom.inverse().compose(odom)  # motion since the last keyframe, by odometry
        predicted = last.pose.compose(delta)
        moved = math.hypot(delta.x, delta.y) >= c.keyframe_distance_m or abs(delta.yaw) >= c.keyframe_turn_rad
        if not (moved or t_s - last.t_s >= c.keyframe_interval_s):
            self._scans.append(_ScanRecord(t_s, len(self.keyframes) - 1, delta))
            return predicted
        kf = _Keyframe(t_s, predicted, ranges, angles, False)
        points = self._points(kf)
        if len(points) >= 3:
            front = "local" if c.local_map else "all"
            m = self._match(front, points, predicted, c.search_xy_m, c.search_turn_rad, c.turn_step_rad)
            if m.score >= c.min_match_score:
                kf.pose, kf.matched = m.pose, True
        self.fallbacks += not kf.matched
        self._add_keyframe(kf, points)
        self._last_kf_odom = odom
        self._scans.append(_ScanRecord(t_s, len(self.keyframes) - 1, _IDENTITY))
        return kf.pose

    def _append_keyframe(self, kf: _Keyframe) -> None:
        """Add a keyframe and insert its scan into the map and, with ``local_map``, the local map."""
        self.keyframes.append(kf)
        k = len(self.keyframes) - 1
        footprint = self._insert(k)
        if self.config.submap_render:
            self._add_to_submap(k, footprint)
        if self.config.local_map:  # a finished submap starts the local map afresh; else the scan joins it
            if len(self.keyframes) % self.config.submap_keyframes == 0:
                self._render_local()
            else:
                self._insert(k, "local")
        if (stale := self._traced_from() - 1) >= 0:
            self.keyframes[stale].traced = None

    # -- the back end ------------------------------------------------------------------
    def _add_keyframe(self, kf: _Keyframe, points: np.ndarray) -> None:
        c = self.config
        prev = len(self.keyframes) - 1
        if kf.matched:
            sxy, syaw = c.sigma_match_xy_m, c.sigma_match_yaw_rad
        else:
            sxy, syaw = c.sigma_odometry_xy_m, c.sigma_odometry_yaw_rad
        self.edges.append(
            Edge(prev, prev + 1, self.keyframes[prev].pose.inverse().compose(kf.pose), sxy, syaw)
        )
        self._append_keyframe(kf)
        k = prev + 1
        if not (c.loop_closure and k % c.loop_every == 0 and len(points) >= 3):
            return
        closure = self._search_loop(k, points)
        if closure is None:
            return
        self.loop_closures.append(closure)
        self.edges.append(
            Edge(closure.i, closure.j, closure.measured, c.sigma_loop_xy_m, c.sigma_loop_yaw_rad, robust=True)
        )
        # A closure that the poses already agree with moves nothing: optimise only for the others.
        implied = self.keyframes[closure.i].pose.inverse().compose(kf.pose)
        d = implied.inverse().compose(closure.measured)
        if math.hypot(d.x, d.y) > c.resolution_m or abs(d.yaw) > c.loop_turn_step_rad / 2:
            self._optimise()

    def _search_loop(self, k: int, points: np.ndarray) -> LoopClosure | None:
        """Match keyframe ``k`` against the old submaps near it; a closure when the match is good enough.

        Old submaps are the whole submaps that ended at least
        ``loop_min_gap_keyframes`` before ``k``; they are rendered into a map
        of their own as they become old, so a search costs one field and one
        correlative search, however long the run.
        """
        c = self.config
        newest_old = k - c.loop_min_gap_keyframes
        newest_old -= newest_old % c.submap_keyframes
        for n in range(self._old_upto, newest_old):
            self._insert(n, "old")
        self._old_upto = max(newest_old, self._old_upto)
        if self._old_upto == 0:
            return None
        current = self.keyframes[k]
        old = np.array([kf.pose[:2] for kf in self.keyframes[: self._old_upto]])
        if np.hypot(*(old - current.pose[:2]).T).min() > c.loop_radius_m:
            return None
        m = self._match(
            "old", points, current.pose, c.loop_search_xy_m, c.loop_search_turn_rad, c.loop_turn_step_rad
        )
        if m.score < c.loop_min_score:
            return None
        i = int(np.argmin(np.hypot(*(old - m.pose[:2]).T)))
        return LoopClosure(i, k, self.keyframes[i].pose.inverse().compose(m.pose), m.score)

    def _optimise(self) -> None:
        """Optimise the graph; re-render the maps when some keyframe's scan moved by half a cell or more."""
        before = np.array([tuple(kf.pose) for kf in self.keyframes])
        after = optimise(before, self.edges)
        for kf, p in zip(self.keyframes, after, strict=True):
            kf.pose = Pose2(*map(float, p))
        turn = np.abs(np.remainder(after[:, 2] - before[:, 2] + np.pi, 2 * np.pi) - np.pi)
        moved = np.hypot(*(after[:, :2] - before[:, :2]).T) + self.config.range_max_m * turn
        if moved.max() >= self.config.resolution_m / 2:
            self._render()

    # -- results -----------------------------------------------------------------------
    def finish(self) -> None:
        """A last optimisation of the whole graph (when it has loop closures)."""
        if self.loop_closures:
            self._optimise()

    def scan_poses(self) -> list[tuple[float, Pose2]]:
        """Every scan's time and pose in the map frame, with the keyframes' poses as they are now."""
        return [(s.t_s, self.keyframes[s.keyframe].pose.compose(s.offset)) for s in self._scans]


#: A submap grows by this much beyond a scan that does not fit it (m), so that it seldom grows.
_SUBMAP_GROWTH_M = 5.0

#: Cells above this log-odds are walls for matching (ROS's occupied threshold).
_OCCUPIED_LOGODDS = float(np.log(OCCUPIED_THRESH / (1 - OCCUPIED_THRESH)))

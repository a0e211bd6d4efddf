"""Rerun recordings: the only module in gridmerge that imports rerun.

:class:`Recorder` is a context manager around one ``rr.RecordingStream``. It
writes to a temporary file next to the target and renames it into place when
the block ends without an error, so a reader never sees a half-written
recording and a failed run leaves none behind. Its helpers log grids, paths,
points and scalars given in *world* metres; :class:`SimRecorder` uses them to
record a simulation (it is a :class:`sim.SimObserver`).

Coordinates. Rerun's 2D views put +y down, so every position is logged as
``(x, -y)``: a map then shows the right way up, with north up. A grid is logged
as an image whose top row is the grid's last (ROS row 0 is the bottom row),
placed by a ``Transform3D`` (scale = resolution, rotation and translation from
the grid's origin and the optional pose of its frame in the world), so maps,
paths and scans overlay in metres.

Entity paths::

    world/geometry               wall segments and polygon outlines (static)
    world/glass                  glass panes, in worlds that have them (static)
    world/truth                  the true map (static)
    robots/<name>/map            the robot's map as it grows, placed with its TRUE map->world transform
    robots/<name>/pose/true      the true position (a point per scan)
    robots/<name>/pose/est       the estimated position, mapped to the world with the true transform
    robots/<name>/scan           the scan's end points in the world (from the true pose)
    robots/<name>/path/true      the true path so far (a line strip)
    robots/<name>/path/est       the estimated path so far (the mapper's: SLAM or odometry)
    robots/<name>/pose/odom      the odometry position, mapped to the world with the true transform
    robots/<name>/path/odom      the odometry path so far
    robots/<name>/loop_closures  each accepted loop closure, a segment between its two keyframes
    <anything>/...               what other commands log with the same helpers (merge/..., bench/...)

Timelines: ``sim_time`` (a duration, simulation seconds) for simulations;
other commands may add their own sequence timelines (for instance ``trial``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from mapping import OccupancyGrid, OutputError, Pose2, check_writable_dir
from mapping.io import grid_to_pixels

SIM_TIMELINE = "sim_time"
ROBOT_COLOURS = [(230, 60, 50), (40, 120, 230), (40, 170, 70), (230, 160, 20), (150, 70, 200), (20, 180, 180)]
ODOM_COLOUR = (150, 150, 150)
GLASS_COLOUR = (120, 200, 240)


def _view(xy: np.ndarray) -> np.ndarray:
    """World (x, y) to the 2D view's (x, -y)."""
    a = np.asarray(xy, np.float64).reshape(-1, 2)
    return np.stack([a[:, 0], -a[:, 1]], axis=-1)


def grid_transform(grid: OccupancyGrid, pose: Pose2 | None = None) -> rr.Transform3D:
    """The transform placing ``grid``'s image (top row first) in the 2D view, in world metres.

    ``pose`` is the pose of the grid's frame in the world (identity by default).
    """
    full = (pose or Pose2(0.0, 0.0, 0.0)).compose(grid.origin)
    c, s = math.cos(full.yaw), math.sin(full.yaw)
    res, h = grid.resolution_m, grid.shape[0]
    flip = np.diag([1.0, -1.0])
    rot = np.array([[c, -s], [s, c]])
    lin = flip @ rot @ np.diag([res, -res])  # image pixel (u, v) -> view
    t = flip @ (rot @ np.array([0.0, h * res]) + np.array([full.x, full.y]))
    m3 = np.eye(3)
    m3[:2, :2] = lin
    return rr.Transform3D(translation=[float(t[0]), float(t[1]), 0.0], mat3x3=m3)


class Recorder:
    """A rerun recording written atomically to ``path`` (see the module docstring).

    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "demo.rrd"
    >>> with Recorder(out, "gridmerge-doctest") as rec:
    ...     rec.set_time(0.5)
    ...     rec.log_scalar("demo/value", 1.0)
    >>> out.exists()
    True
    """

    def __init__(
        self, path: str | Path, app_id: str = "gridmerge", *, recording_id: str | None = None
    ) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise OutputError("the recording path is a folder; name a .rrd file", path=self.path)
        check_writable_dir(self.path.parent if str(self.path.parent) else ".")
        self.app_id = app_id
        self.recording_id = recording_id
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self.rec: rr.RecordingStream | None = None

    def __enter__(self) -> Recorder:
        self.rec = rr.RecordingStream(self.app_id, recording_id=self.recording_id, send_properties=False)
        self.rec.save(self._tmp)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.rec is not None
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None
        if exc_type is None:
            try:
                os.replace(self._tmp, self.path)
            except OSError as e:
                self._tmp.unlink(missing_ok=True)
                raise OutputError(f"cannot write the recording: {e.strerror or e}", path=self.path) from e
        else:
            self._tmp.unlink(missing_ok=True)

    # -- helpers ------------------------------------------------------------------
    def set_time(self, seconds: float, timeline: str = SIM_TIMELINE) -> None:
        self.rec.set_time(timeline, duration=float(seconds))

    def set_sequence(self, timeline: str, value: int) -> None:
        self.rec.set_time(timeline, sequence=int(value))

    def log_grid(
        self,
        entity: str,
        grid: OccupancyGrid,
        *,
        pose: Pose2 | None = None,
        static: bool = False,
        opacity: float | None = None,
    ) -> None:
        """An occupancy grid as a grey image (map_saver shades), the right way up, placed in metres."""
        self.rec.log(entity, grid_transform(grid, pose), static=static)
        self.rec.log(entity, rr.Image(grid_to_pixels(grid), color_model="L", opacity=opacity), static=static)

    def log_rgb(
        self,
        entity: str,
        rgb: np.ndarray,
        grid: OccupancyGrid,
        *,
        pose: Pose2 | None = None,
        static: bool = False,
    ) -> None:
        """An RGB image of ``grid``'s cells (top row first, e.g. a quality heatmap), placed like the grid."""
        self.rec.log(entity, grid_transform(grid, pose), static=static)
        self.rec.log(entity, rr.Image(rgb, color_model="RGB"), static=static)

    def log_path(
        self, entity: str, xy: np.ndarray, *, color=None, radius_m: float = 0.03, static: bool = False
    ) -> None:
        """A polyline through world points ``(N, 2)``."""
        self.rec.log(entity, rr.LineStrips2D([_view(xy)], colors=color, radii=radius_m), static=static)

    def log_segments(
        self,
        entity: str,
        segments: Sequence[np.ndarray],
        *,
        color=None,
        radius_m: float = 0.03,
        static: bool = False,
    ) -> None:
        """Many polylines at once (each ``(K, 2)`` world points)."""
        strips = [_view(s) for s in segments]
        self.rec.log(entity, rr.LineStrips2D(strips, colors=color, radii=radius_m), static=static)

    def log_points(
        self, entity: str, xy: np.ndarray, *, color=None, radius_m: float = 0.03, static: bool = False
    ) -> None:
        """World points ``(N, 2)``."""
        self.rec.log(entity, rr.Points2D(_view(xy), colors=color, radii=radius_m), static=static)

    def log_scalar(self, entity: str, value: float) -> None:
        self.rec.log(entity, rr.Scalars(float(value)))

    def log_text(self, entity: str, text: str, *, static: bool = True) -> None:
        self.rec.log(entity, rr.TextDocument(text, media_type="text/markdown"), static=static)


class SimRecorder:
    """Records a simulation through a :class:`Recorder` (a :class:`sim.SimObserver`).

    ``scan_every`` thins the logged scans (1 logs every scan).
    """

    def __init__(self, recorder: Recorder, *, scan_every: int = 1) -> None:
        self.r = recorder
        self.scan_every = max(1, int(scan_every))
        self.names: list[str] = []
        self.starts: list[Pose2] = []
        self._paths: list[list[tuple[float, float]]] = []
        self._est: list[list[tuple[float, float]]] = []
        self._odom: list[list[tuple[float, float]]] = []
        self._count: list[int] = []

    def start(self, world, truth: OccupancyGrid, names, starts) -> None:
        self.names, self.starts = list(names), list(starts)
        self._paths = [[] for _ in names]
        self._est = [[] for _ in names]
        self._odom = [[] for _ in names]
        self._count = [0 for _ in names]
        segs = [np.array([[x0, y0], [x1, y1]]) for x0, y0, x1, y1 in world.segments]
        segs += [np.concatenate([p, p[:1]]) for p in world.polygons]
        self.r.log_segments("world/geometry", segs, color=(90, 90, 90), radius_m=0.02, static=True)
        if len(world.glass):
            panes = [np.array([[x0, y0], [x1, y1]]) for x0, y0, x1, y1 in world.glass]
            self.r.log_segments("world/glass", panes, color=GLASS_COLOUR, radius_m=0.03, static=True)
        self.r.log_grid("world/truth", truth, static=True, opacity=0.5)

    def _colour(self, k: int):
        return ROBOT_COLOURS[k % len(ROBOT_COLOURS)]

    def scan(self, t_s, k, true_pose: Pose2, est_pose: Pose2, odom_pose: Pose2, ranges, angles) -> None:
        est_w = self.starts[k].compose(est_pose)
        odom_w = self.starts[k].compose(odom_pose)
        self._paths[k].append((true_pose.x, true_pose.y))
        self._est[k].append((est_w.x, est_w.y))
        self._odom[k].append((odom_w.x, odom_w.y))
        self._count[k] += 1
        if (self._count[k] - 1) % self.scan_every:
            return
        name = self.names[k]
        self.r.set_time(t_s)
        self.r.log_points(
            f"robots/{name}/pose/true",
            np.array([[true_pose.x, true_pose.y]]),
            color=self._colour(k),
            radius_m=0.15,
        )
        self.r.log_points(
            f"robots/{name}/pose/est", np.array([[est_w.x, est_w.y]]), color=(0, 0, 0), radius_m=0.08
        )
        self.r.log_points(
            f"robots/{name}/pose/odom", np.array([[odom_w.x, odom_w.y]]), color=ODOM_COLOUR, radius_m=0.06
        )
        ok = np.isfinite(ranges)
        th = angles[ok] + true_pose.yaw
        pts = np.stack([true_pose.x + ranges[ok] * np.cos(th), true_pose.y + ranges[ok] * np.sin(th)], -1)
        self.r.log_points(f"robots/{name}/scan", pts, color=self._colour(k), radius_m=0.02)

    def map(self, t_s, k, grid: OccupancyGrid, map_to_world: Pose2) -> None:
        name = self.names[k]
        self.r.set_time(t_s)
        self.r.log_grid(f"robots/{name}/map", grid, pose=map_to_world, opacity=0.6)
        if self._paths[k]:
            self.r.log_path(f"robots/{name}/path/true", np.array(self._paths[k]), color=self._colour(k))
            self.r.log_path(f"robots/{name}/path/est", np.array(self._est[k]), color=(0, 0, 0), radius_m=0.02)
            self.r.log_path(
                f"robots/{name}/path/odom", np.array(self._odom[k]), color=ODOM_COLOUR, radius_m=0.02
            )

    def finish(self, result) -> None:
        self.r.set_time(result.sim_time_s)
        for k, rob in enumerate(result.robots):
            self.r.log_grid(f"robots/{rob.name}/map", rob.map, pose=rob.map_to_world, opacity=0.6)
            if self._paths[k]:
                self.r.log_path(
                    f"robots/{rob.name}/path/true", np.array(self._paths[k]), color=self._colour(k)
                )
                self.r.log_path(
                    f"robots/{rob.name}/path/est", np.array(self._est[k]), color=(0, 0, 0), radius_m=0.02
                )
            if len(rob.loop_closures):
                ends = rob.loop_closures.reshape(-1, 2, 2)
                xy = np.array(
                    [[rob.map_to_world.compose(Pose2(x, y, 0.0))[:2] for x, y in seg] for seg in ends]
                )
                self.r.log_segments(
                    f"robots/{rob.name}/loop_closures",
                    list(xy),
                    color=(230, 0, 230),
                    radius_m=0.03,
                    static=False,
                )


# -- the benchmark's recording ----------------------------------------------------------
BENCH_TIMELINE = "trial"


def bench_blueprint(n_robots: int, methods: Sequence[str]):
    """The viewer layout: truth, robot maps and heatmaps, merges side by side; ψ plot below."""
    import rerun.blueprint as rrb

    maps = [rrb.Spatial2DView(origin="bench/truth", name="truth")]
    for i in range(n_robots):
        maps.append(rrb.Spatial2DView(origin=f"bench/robot_{i}/map", name=f"robot {i}"))
        maps.append(rrb.Spatial2DView(origin=f"bench/robot_{i}/quality", name=f"robot {i} quality"))
    merges = [rrb.Spatial2DView(origin=f"bench/merged/{m}", name=m) for m in methods]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*maps),
            rrb.Horizontal(*merges),
            rrb.TimeSeriesView(origin="bench/psi", name="ψ per rule (cells, observed area)"),
            row_shares=[2, 2, 1],
        ),
        collapse_panels=True,
    )


def record_bench(path: str | Path, trials: Sequence[dict]) -> Path:
    """Record benchmark trials (snapshots from :func:`benchmarks.bench.trial.load_snapshot`).

    Entity paths, on the ``trial`` sequence timeline (one step per recorded trial)::

        bench/truth                 the true map
        bench/robot_<i>/map         robot i's map on the truth's grid
        bench/robot_<i>/quality     its CNN region-quality heatmap (green good, red poor)
        bench/merged/<rule>         each rule's merged map
        bench/psi/<rule>            ψ of each rule against the truth (scalar)
        bench/info                  the trial's key and noise levels (text)
    """
    path = Path(path)
    n_robots = max((len(t["inputs"]) for t in trials), default=0)
    methods = list(trials[0]["merged"]) if trials else []
    with Recorder(path, "gridmerge-bench") as rec:
        rec.rec.send_blueprint(bench_blueprint(n_robots, methods))
        for k, t in enumerate(trials):
            rec.set_sequence(BENCH_TIMELINE, k)
            rec.log_grid("bench/truth", t["truth"])
            for i, (g, rgb) in enumerate(zip(t["inputs"], t["heatmaps"], strict=True)):
                rec.log_grid(f"bench/robot_{i}/map", g)
                rec.log_rgb(f"bench/robot_{i}/quality", rgb, g)
            for m, g in t["merged"].items():
                rec.log_grid(f"bench/merged/{m}", g)
                rec.log_scalar(f"bench/psi/{m}", t["psi"][m])
            levels = ", ".join(f"{v:g}" for v in t["noise_levels"])
            rec.log_text("bench/info", f"**{t['key']}**, noise levels {levels}", static=False)
    return path

"""One simulation run: config, the stepping loop, its result, and the files it writes.

Physics steps every :data:`PHYSICS_DT_S`; odometry is corrupted every
:data:`sim.noise.ODOM_PERIOD_S`; each robot scans at the laser rate, and only
then is its scan integrated into its map (at its *estimated* pose, in its own
map frame, which starts at its true start pose) and its controller asked for a
new command. Randomness comes from two seeds: ``world_seed`` makes the layout,
``seed`` everything else (start poses, then one stream per robot and noise
source, spawned from one ``SeedSequence``).
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import pymunk

from mapping import (
    ConfigError,
    GridSpec,
    OccupancyGrid,
    Pose2,
    atomic_write_bytes,
    check_writable_dir,
    crop_unknown,
    integrate_scan_into,
    resample_onto,
    union_canvas,
    unknown_name,
    write_map,
)
from sim.explore import CONTROLLERS
from sim.laser import LaserConfig, RasterCaster
from sim.noise import ODOM_PERIOD_S, NoiseProfile, Odometry, ScanNoise, SurfaceField, check_level
from sim.truth import ground_truth, sample_starts
from sim.worlds import World, make_world

PHYSICS_DT_S = 0.05
ROBOT_RADIUS_M = 0.15
#: The laser casts on a raster of this resolution, whatever the map's.
CAST_RESOLUTION_M = 0.05
#: A beam without a return clears at most this far (like gmapping's maxUrange below maxRange).
FREE_LIMIT_M = 3.0
#: The map canvas reaches this far beyond the world, so drift and jumps stay on it.
MAP_MARGIN_M = 4.0


@dataclass(frozen=True)
class SimConfig:
    """Everything a run depends on. ``noise_levels`` is one level per robot, or one for all.

    ``noise`` (one :class:`NoiseProfile` per robot) overrides the levels'
    presets when given, for domain randomisation beyond them.
    """

    world: str | Path = "office-v0"
    world_seed: int = 0
    robot_count: int = 2
    noise_levels: float | tuple[float, ...] = 0.0
    seed: int = 0
    duration_s: float = 60.0
    resolution_m: float = 0.05
    laser: LaserConfig = field(default_factory=LaserConfig)
    controller: str = "frontier"
    stop_coverage: float | None = 0.97
    noise: tuple[NoiseProfile, ...] | None = None
    image_resolution_m: float | None = None

    def __post_init__(self) -> None:
        n = self.robot_count
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ConfigError(f"robot_count must be an integer >= 1, got robot_count={self.robot_count!r}")
        levels = self.noise_levels
        levels = (levels,) if isinstance(levels, int | float | np.number) else tuple(levels)
        levels = tuple(check_level(v) for v in levels)
        if len(levels) == 1:
            levels = levels * int(self.robot_count)
        if len(levels) != self.robot_count:
            raise ConfigError(
                f"got {len(levels)} noise levels for {self.robot_count} robots; give one, or one per robot"
            )
        object.__setattr__(self, "noise_levels", levels)
        if self.noise is not None and len(self.noise) != self.robot_count:
            raise ConfigError(f"got {len(self.noise)} noise profiles for {self.robot_count} robots")
        for name in ("seed", "world_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise ConfigError(f"{name} must be an integer >= 0, got {name}={v!r}")
        if not (math.isfinite(self.duration_s) and 0 < self.duration_s <= 86400):
            raise ConfigError(f"duration_s must be in (0, 86400], got duration_s={self.duration_s!r}")
        if not (math.isfinite(self.resolution_m) and 0.01 <= self.resolution_m <= 0.5):
            raise ConfigError(f"resolution_m must be in [0.01, 0.5], got resolution_m={self.resolution_m!r}")
        if self.controller not in CONTROLLERS:
            raise ConfigError(unknown_name("controller", self.controller, sorted(CONTROLLERS)))
        if self.stop_coverage is not None and not 0 < self.stop_coverage <= 1:
            raise ConfigError(f"stop_coverage must be in (0, 1] or None, got {self.stop_coverage!r}")

    def profiles(self) -> tuple[NoiseProfile, ...]:
        if self.noise is not None:
            return tuple(self.noise)
        return tuple(NoiseProfile.from_level(v) for v in self.noise_levels)  # type: ignore[union-attr]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["world"] = str(self.world)
        d["noise_levels"] = list(self.noise_levels)  # type: ignore[arg-type]
        d["noise"] = [p.as_dict() for p in self.profiles()]
        return d


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses at every scan: ``t_s (N,)``, ``true (N, 3)`` in the world, ``est (N, 3)`` in the map frame."""

    t_s: np.ndarray
    true: np.ndarray
    est: np.ndarray

    def to_csv(self) -> bytes:
        rows = ["t_s,true_x,true_y,true_yaw,est_x,est_y,est_yaw"]
        for t, a, b in zip(self.t_s, self.true, self.est, strict=True):
            rows.append(f"{t:.3f},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},{b[0]:.6f},{b[1]:.6f},{b[2]:.6f}")
        return ("\n".join(rows) + "\n").encode()


@dataclass(frozen=True, eq=False)
class RobotResult:
    """One robot's output.

    ``map`` is in the robot's own frame; ``map_world`` is ``map`` warped by the
    TRUE ``map_to_world`` onto the truth's grid (same shape, resolution, origin).
    A robot's map frame starts at its start pose, as a real robot's does, so
    ``map_to_world`` is also its true start pose in the world.
    """

    name: str
    noise_level: float | None
    noise: NoiseProfile
    map_to_world: Pose2
    map: OccupancyGrid
    map_world: OccupancyGrid
    trajectory: Trajectory
    pose_jumps: int = 0


@dataclass(frozen=True, eq=False)
class SimResult:
    config: SimConfig
    world: World
    truth: OccupancyGrid
    robots: tuple[RobotResult, ...]
    sim_time_s: float
    coverage: float
    timing: dict = field(default_factory=dict)


class SimObserver(Protocol):
    """What a recorder sees of a run (all optional to act on). Poses are world frame unless ``est``."""

    def start(
        self, world: World, truth: OccupancyGrid, names: Sequence[str], starts: Sequence[Pose2]
    ) -> None: ...

    def scan(
        self, t_s: float, k: int, true_pose: Pose2, est_pose: Pose2, ranges: np.ndarray, angles: np.ndarray
    ) -> None: ...

    def map(self, t_s: float, k: int, grid: OccupancyGrid, map_to_world: Pose2) -> None: ...

    def finish(self, result: SimResult) -> None: ...


class _Robot:
    def __init__(self, k: int, space: pymunk.Space, start: Pose2) -> None:
        self.k = k
        self.name = f"robot_{k}"
        self.body = pymunk.Body(10.0, math.inf)
        self.body.position = (start.x, start.y)
        self.body.angle = start.yaw
        self.shape = pymunk.Circle(self.body, ROBOT_RADIUS_M)
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        self.shape.filter = pymunk.ShapeFilter(group=k + 1)
        self.v = 0.0
        self.w = 0.0
        # Commanded velocities are applied in velocity_func, so contacts act on them in the same step.
        self.body.velocity_func = self._velocity
        space.add(self.body, self.shape)

    def _velocity(self, body, gravity, damping, dt) -> None:
        a = body.angle
        body.velocity = (self.v * math.cos(a), self.v * math.sin(a))
        body.angular_velocity = self.w

    @property
    def pose(self) -> Pose2:
        p = self.body.position
        return Pose2(float(p.x), float(p.y), float(math.remainder(self.body.angle, 2 * math.pi)))


def build_space(world: World) -> pymunk.Space:
    """A pymunk space holding the world's static geometry (segments and polygons)."""
    space = pymunk.Space()
    sb = space.static_body
    shapes = []
    for (x0, y0, x1, y1), r in zip(world.segments, world.radii, strict=True):
        shapes.append(pymunk.Segment(sb, (x0, y0), (x1, y1), float(r)))
    for poly in world.polygons:
        pts = poly.astype(np.float32).reshape(-1, 1, 2)
        if cv2.isContourConvex(pts):
            shapes.append(pymunk.Poly(sb, [tuple(p) for p in poly.tolist()]))
        else:
            ring = np.concatenate([poly, poly[:1]])
            shapes.extend(
                pymunk.Segment(sb, tuple(a), tuple(b), 0.01)
                for a, b in zip(ring[:-1].tolist(), ring[1:].tolist(), strict=True)
            )
    for s in shapes:
        s.friction = 0.0
        s.elasticity = 0.0
    space.add(*shapes)
    return space


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    try:
        gm = version("gridmerge")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        gm = "0+unknown"
    return {
        "gridmerge": gm,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pymunk": pymunk.version,
        "opencv": cv2.__version__,
    }


def run_simulation(
    cfg: SimConfig, progress: Callable[[float], None] | None = None, observer: SimObserver | None = None
) -> SimResult:
    """Run robots in a world and return their maps, the truth and the trajectories.

    ``progress(fraction_done)`` is called now and then; ``observer`` sees every
    scan and the growing maps (see :class:`SimObserver`).
    """
    t_wall = time.perf_counter()
    world = make_world(cfg.world, cfg.world_seed, image_resolution_m=cfg.image_resolution_m)
    laser = cfg.laser
    ss = np.random.SeedSequence(cfg.seed)
    start_ss, surface_ss, *robot_ss = ss.spawn(2 + cfg.robot_count)
    starts = sample_starts(
        world,
        cfg.robot_count,
        np.random.default_rng(start_ss),
        robot_radius_m=ROBOT_RADIUS_M,
        resolution_m=min(cfg.resolution_m, 0.05),
    )
    truth = ground_truth(world, cfg.resolution_m, starts_xy=[(p.x, p.y) for p in starts])
    cast_spec = world.grid_spec(CAST_RESOLUTION_M)
    caster = RasterCaster(world.rasterize(cast_spec, grow_cells=0.0), cast_spec, laser)
    space = build_space(world)
    profiles = cfg.profiles()
    angles = laser.angles()
    surface = SurfaceField(world.bounds, np.random.default_rng(surface_ss))
    robots, odoms, scan_noise, ctrls, maps, map_specs = [], [], [], [], [], []
    for k, start in enumerate(starts):
        odom_ss, scan_ss, ctrl_ss = robot_ss[k].spawn(3)
        robots.append(_Robot(k, space, start))
        odoms.append(Odometry(profiles[k], np.random.default_rng(odom_ss), start))
        scan_noise.append(
            ScanNoise(
                profiles[k], np.random.default_rng(scan_ss), laser.range_min_m, laser.range_max_m, surface
            )
        )
        ctrls.append(CONTROLLERS[cfg.controller](np.random.default_rng(ctrl_ss), ROBOT_RADIUS_M))
        canvas = union_canvas([truth.spec], [start.inverse()], resolution_m=cfg.resolution_m)
        m = round(MAP_MARGIN_M / cfg.resolution_m)
        ox, oy, _ = canvas.origin
        spec = GridSpec(
            (canvas.shape[0] + 2 * m, canvas.shape[1] + 2 * m),
            cfg.resolution_m,
            Pose2(ox - m * cfg.resolution_m, oy - m * cfg.resolution_m, 0.0),
        )
        map_specs.append(spec)
        maps.append(np.zeros(spec.shape, np.float32))
    names = [r.name for r in robots]
    if observer is not None:
        observer.start(world, truth, names, starts)

    n_steps = max(1, round(cfg.duration_s / PHYSICS_DT_S))
    odom_every = max(1, round(ODOM_PERIOD_S / PHYSICS_DT_S))
    scan_period = 1.0 / laser.rate_hz
    next_scan = 0.0
    record_every = 2.0
    next_record = 0.0
    next_cover = 5.0
    truth_free = truth.free
    n_truth_free = max(1, int(truth_free.sum()))
    traj: list[list[tuple]] = [[] for _ in robots]
    # others[k]: every robot but k (the circles robot k's laser sees).
    others = np.array([[j for j in range(len(robots)) if j != k] for k in range(len(robots))], np.int64)
    true_poses = [r.pose for r in robots]
    coverage = 0.0
    t = 0.0
    step = 0
    report_every = max(1, n_steps // 100)
    while step < n_steps:
        t = step * PHYSICS_DT_S
        if t >= next_scan - 1e-9:
            next_scan += scan_period
            # All robots scan at once, in one cast; each sees the others as circles.
            real = np.stack([sn.jitter(angles) for sn in scan_noise])
            circles = np.array([(p.x, p.y, ROBOT_RADIUS_M) for p in true_poses])
            scans = caster.cast_many(true_poses, real, circles[others] if others.size else None)
            for k, r in enumerate(robots):
                pose = true_poses[k]
                est = odoms[k].peek(pose)
                ranges = scan_noise[k].corrupt(scans[k], pose, real[k])
                valid = ~np.isnan(ranges)
                integrate_scan_into(
                    maps[k],
                    map_specs[k],
                    ranges[valid],
                    angles[valid],
                    est,
                    range_min_m=laser.range_min_m,
                    range_max_m=laser.range_max_m,
                    free_limit_m=FREE_LIMIT_M,
                )
                r.v, r.w = ctrls[k].command(t, est, maps[k], map_specs[k], ranges, angles)
                traj[k].append((t, *pose, *est))
                if observer is not None:
                    observer.scan(t, k, pose, est, ranges, angles)
            if observer is not None and t >= next_record - 1e-9:
                next_record += record_every
                for k in range(len(robots)):
                    grown = crop_unknown(OccupancyGrid(maps[k], cfg.resolution_m, map_specs[k].origin), 2)
                    observer.map(t, k, grown, starts[k])
            if cfg.stop_coverage is not None and t >= next_cover:
                next_cover += 5.0
                coverage = _coverage(maps, map_specs, starts, truth, truth_free, n_truth_free)
                if coverage >= cfg.stop_coverage:
                    break
        space.step(PHYSICS_DT_S)
        step += 1
        true_poses = [r.pose for r in robots]
        if step % odom_every == 0:
            for k, o in enumerate(odoms):
                o.update(true_poses[k])
                o.maybe_jump(ODOM_PERIOD_S)
        if progress is not None and step % report_every == 0:
            progress(step / n_steps)
    sim_time = step * PHYSICS_DT_S
    if progress is not None:
        progress(1.0)

    results = []
    for k, r in enumerate(robots):
        full = OccupancyGrid(maps[k], cfg.resolution_m, map_specs[k].origin)
        own = crop_unknown(full, margin_cells=4)
        tr = np.array(traj[k], np.float64).reshape(-1, 7)
        results.append(
            RobotResult(
                name=r.name,
                noise_level=cfg.noise_levels[k] if cfg.noise is None else profiles[k].level,  # type: ignore[index]
                noise=profiles[k],
                map_to_world=starts[k],
                map=own,
                map_world=resample_onto(own, truth.spec, starts[k]),
                trajectory=Trajectory(tr[:, 0].copy(), tr[:, 1:4].copy(), tr[:, 4:7].copy()),
                pose_jumps=odoms[k].jumps,
            )
        )
    coverage = _coverage(maps, map_specs, starts, truth, truth_free, n_truth_free)
    wall = time.perf_counter() - t_wall
    result = SimResult(
        cfg,
        world,
        truth,
        tuple(results),
        sim_time,
        coverage,
        {"wall_s": wall, "real_time_factor": sim_time / wall if wall > 0 else math.inf},
    )
    if observer is not None:
        observer.finish(result)
    return result


def _coverage(maps, specs, starts, truth, truth_free, n_truth_free) -> float:
    """The share of the truth's free cells that some robot's map knows (mapped with the true transforms)."""
    known = np.zeros(truth.shape, bool)
    for lo, spec, start in zip(maps, specs, starts, strict=True):
        g = OccupancyGrid(lo, spec.resolution_m, spec.origin)
        known |= resample_onto(g, truth.spec, start).known
    return float((known & truth_free).sum()) / n_truth_free


def run_json(result: SimResult) -> dict:
    """The ``run.json`` document of a result (file names relative to the run folder)."""
    cfg = result.config
    return {
        "format": "gridmerge-sim-run/1",
        "seed": cfg.seed,
        "world": {
            "id": result.world.id,
            "seed": cfg.world_seed if result.world.seed is not None else None,
            "source": result.world.source,
        },
        "noise_levels": [r.noise_level for r in result.robots],
        "duration_s": cfg.duration_s,
        "sim_time_s": round(result.sim_time_s, 6),
        "coverage": round(result.coverage, 6),
        "resolution_m": cfg.resolution_m,
        "laser": cfg.laser.as_dict(),
        "controller": cfg.controller,
        "stop_coverage": cfg.stop_coverage,
        "physics_dt_s": PHYSICS_DT_S,
        "robot_radius_m": ROBOT_RADIUS_M,
        "ground_truth": "ground_truth.yaml",
        "versions": _versions(),
        "robots": [
            {
                "name": r.name,
                "noise_level": r.noise_level,
                "noise": r.noise.as_dict(),
                "map_to_world": list(r.map_to_world),
                "map": f"{r.name}.yaml",
                "map_world": f"{r.name}.world.yaml",
                "trajectory": f"{r.name}.trajectory.csv",
                "pose_jumps": r.pose_jumps,
            }
            for r in result.robots
        ],
        "timing": {k: round(v, 4) for k, v in result.timing.items()},
    }


def write_run(result: SimResult, out_dir: str | Path) -> Path:
    """Write a run's files into ``out_dir`` (see ``docs/sim.md``); return the ``run.json`` path."""
    out = check_writable_dir(out_dir)
    write_map(result.truth, out / "ground_truth.yaml")
    for r in result.robots:
        write_map(r.map, out / f"{r.name}.yaml")
        write_map(r.map_world, out / f"{r.name}.world.yaml")
        atomic_write_bytes(out / f"{r.name}.trajectory.csv", r.trajectory.to_csv())
    path = out / "run.json"
    atomic_write_bytes(path, (json.dumps(run_json(result), indent=2) + "\n").encode())
    return path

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
    resample_onto,
    union_canvas,
    unknown_name,
    warp_values,
    write_map,
)
from mapping.grid import known_cells
from sim.explore import CONTROLLERS
from sim.laser import LaserConfig, RasterCaster, cast_segments
from sim.mappers import DEFAULT_MAPPER, MAPPERS, Mapper, SlamMapper, check_mapper, map_of
from sim.noise import ODOM_PERIOD_S, NoiseProfile, Odometry, ScanNoise, SurfaceField, check_level
from sim.people import Crowd
from sim.truth import ground_truth, sample_starts
from sim.worlds import GLASS_RADIUS_M, World, make_world

PHYSICS_DT_S = 0.05
ROBOT_RADIUS_M = 0.15
#: The laser casts on a raster of this resolution, whatever the map's.
CAST_RESOLUTION_M = 0.05
#: A beam without a return clears at most this far (like gmapping's maxUrange below maxRange).
COVERAGE_PERIOD_S = 5.0  # how often the team's coverage is checked against stop_coverage
RECORD_PERIOD_S = 2.0  # how often an observer is shown the growing maps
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
    mapper: str | tuple[str, ...] = DEFAULT_MAPPER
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
        mappers = (self.mapper,) if isinstance(self.mapper, str) else tuple(self.mapper)
        mappers = tuple(check_mapper(m) for m in mappers)
        if len(mappers) == 1:
            mappers = mappers * int(self.robot_count)
        if len(mappers) != self.robot_count:
            raise ConfigError(
                f"got {len(mappers)} mappers for {self.robot_count} robots; give one, or one per robot"
            )
        object.__setattr__(self, "mapper", mappers)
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
        d["mapper"] = list(self.mapper)
        d["noise"] = [p.as_dict() for p in self.profiles()]
        return d


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Poses at every scan: ``t_s (N,)``, ``true (N, 3)`` in the world; the mapper's estimate
    ``est (N, 3)`` and odometry ``odom (N, 3)``, both in the map frame (equal for ``odometry-v0``)."""

    t_s: np.ndarray
    true: np.ndarray
    est: np.ndarray
    odom: np.ndarray

    def to_csv(self) -> bytes:
        rows = ["t_s,true_x,true_y,true_yaw,est_x,est_y,est_yaw,odom_x,odom_y,odom_yaw"]
        for t, a, b, o in zip(self.t_s, self.true, self.est, self.odom, strict=True):
            rows.append(
                f"{t:.3f},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},{b[0]:.6f},{b[1]:.6f},{b[2]:.6f},"
                f"{o[0]:.6f},{o[1]:.6f},{o[2]:.6f}"
            )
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
    mapper: str = DEFAULT_MAPPER
    mapping: dict = field(default_factory=dict)
    #: ``(C, 4)``: each loop closure's two keyframe positions (x_i, y_i, x_j, y_j), map frame.
    loop_closures: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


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
        self,
        t_s: float,
        k: int,
        true_pose: Pose2,
        est_pose: Pose2,
        odom_pose: Pose2,
        ranges: np.ndarray,
        angles: np.ndarray,
    ) -> None:
        """A scan: the true pose (world), the mapper's estimate and the odometry pose (map frame)."""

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
    """A pymunk space holding the world's static geometry (segments, glass and polygons)."""
    space = pymunk.Space()
    sb = space.static_body
    shapes = []
    for (x0, y0, x1, y1), r in zip(world.segments, world.radii, strict=True):
        shapes.append(pymunk.Segment(sb, (x0, y0), (x1, y1), float(r)))
    for x0, y0, x1, y1 in world.glass:
        shapes.append(pymunk.Segment(sb, (x0, y0), (x1, y1), GLASS_RADIUS_M))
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


class Controller(Protocol):
    """Drives one robot: from its pose estimate, its own map and its latest scan, a velocity command."""

    def command(
        self,
        t_s: float,
        est: Pose2,
        logodds: np.ndarray,
        spec: GridSpec,
        ranges: np.ndarray,
        angles: np.ndarray,
    ) -> tuple[float, float]:
        """``(v_mps, w_radps)``: forward speed and turn rate until the next scan."""


class Simulation:
    """Robots exploring a world, one physics step at a time, in the spirit of Gymnasium's ``Env``.

    :meth:`reset` builds the world, the robots, their noise, mappers and
    controllers from the config's seeds; :meth:`step` advances by one physics
    step of :data:`PHYSICS_DT_S` (scanning, mapping and commanding the robots
    when a scan is due) and says whether the run is over (duration reached, or
    the team has mapped ``stop_coverage`` of the free space); :meth:`result`
    gathers the maps and trajectories. The same config gives the same bytes.
    """

    def __init__(self, cfg: SimConfig, observer: SimObserver | None = None) -> None:
        self.cfg = cfg
        self.observer = observer
        self.done = True

    def reset(self) -> None:
        """Start over from the config: every random stream is drawn anew from ``cfg.seed``."""
        cfg = self.cfg
        self._t_wall = time.perf_counter()
        self.world = world = make_world(cfg.world, cfg.world_seed, image_resolution_m=cfg.image_resolution_m)
        laser = cfg.laser
        ss = np.random.SeedSequence(cfg.seed)
        start_ss, surface_ss, *robot_ss = ss.spawn(2 + cfg.robot_count)
        self.starts = starts = sample_starts(
            world,
            cfg.robot_count,
            np.random.default_rng(start_ss),
            robot_radius_m=ROBOT_RADIUS_M,
            resolution_m=min(cfg.resolution_m, 0.05),
        )
        self.truth = truth = ground_truth(world, cfg.resolution_m, starts_xy=[(p.x, p.y) for p in starts])
        cast_spec = world.grid_spec(CAST_RESOLUTION_M)
        self._caster = RasterCaster(world.rasterize(cast_spec, grow_cells=0.0, glass=False), cast_spec, laser)
        self._space = space = build_space(world)
        self.profiles = profiles = cfg.profiles()
        self._angles = laser.angles()
        surface = SurfaceField(world.bounds, np.random.default_rng(surface_ss))
        self._robots, self._odoms, self._scan_noise, self._ctrls, self.mappers = [], [], [], [], []
        for k, start in enumerate(starts):
            odom_ss, scan_ss, ctrl_ss = robot_ss[k].spawn(3)
            self._robots.append(_Robot(k, space, start))
            self._odoms.append(Odometry(profiles[k], np.random.default_rng(odom_ss), start))
            self._scan_noise.append(
                ScanNoise(
                    profiles[k], np.random.default_rng(scan_ss), laser.range_min_m, laser.range_max_m, surface
                )
            )
            self._ctrls.append(CONTROLLERS[cfg.controller](np.random.default_rng(ctrl_ss), ROBOT_RADIUS_M))
            canvas = union_canvas([truth.spec], [start.inverse()], resolution_m=cfg.resolution_m)
            m = round(MAP_MARGIN_M / cfg.resolution_m)
            ox, oy, _ = canvas.origin
            spec = GridSpec(
                (canvas.shape[0] + 2 * m, canvas.shape[1] + 2 * m),
                cfg.resolution_m,
                Pose2(ox - m * cfg.resolution_m, oy - m * cfg.resolution_m, 0.0),
            )
            self.mappers.append(MAPPERS[cfg.mapper[k]](spec, laser, cfg.resolution_m, profiles[k].level))
        # Spawned after the streams above, so that worlds without people or glass draw the same as ever.
        people_ss, glass_ss = ss.spawn(2)
        self.crowd = (
            Crowd(
                truth,
                world.people,
                world.people_speed_mps,
                space,
                np.random.default_rng(people_ss),
                keep_clear_xy=[(p.x, p.y) for p in starts],
            )
            if world.people
            else None
        )
        self._glass_rng = np.random.default_rng(glass_ss)
        if self.observer is not None:
            self.observer.start(world, truth, [r.name for r in self._robots], starts)
        self.n_steps = max(1, round(cfg.duration_s / PHYSICS_DT_S))
        self._odom_every = max(1, round(ODOM_PERIOD_S / PHYSICS_DT_S))
        self._scan_period = 1.0 / laser.rate_hz
        self._next_scan, self._next_record, self._next_cover = 0.0, 0.0, COVERAGE_PERIOD_S
        self._truth_free = truth.free
        self._n_truth_free = max(1, int(self._truth_free.sum()))
        self._traj: list[list[tuple]] = [[] for _ in self._robots]
        n = len(self._robots)
        # others[k]: every robot but k (the circles robot k's laser sees).
        self._others = np.array([[j for j in range(n) if j != k] for k in range(n)], np.int64)
        self._true_poses = [r.pose for r in self._robots]
        self.coverage = 0.0
        self.step_count = 0
        self.done = False

    @property
    def t_s(self) -> float:
        """Simulated time now."""
        return self.step_count * PHYSICS_DT_S

    def step(self) -> bool:
        """One physics step (and the scans due in it); returns whether the run is over."""
        if self.done:
            raise RuntimeError("the simulation is over (or not started): call reset() first")
        cfg, t = self.cfg, self.t_s
        if t >= self._next_scan - 1e-9:
            self._next_scan += self._scan_period
            self._scan_all(t)
            if cfg.stop_coverage is not None and t >= self._next_cover:
                self._next_cover += COVERAGE_PERIOD_S
                self.coverage = self._coverage()
                if self.coverage >= cfg.stop_coverage:
                    self.done = True
                    return True
        if self.crowd is not None:
            self.crowd.steer(PHYSICS_DT_S, self._robot_discs())
        self._space.step(PHYSICS_DT_S)
        self.step_count += 1
        self._true_poses = [r.pose for r in self._robots]
        if self.step_count % self._odom_every == 0:
            for k, o in enumerate(self._odoms):
                o.update(self._true_poses[k])
                o.maybe_jump(ODOM_PERIOD_S)
        self.done = self.step_count >= self.n_steps
        return self.done

    def _robot_discs(self) -> np.ndarray:
        return np.array([(p.x, p.y, ROBOT_RADIUS_M) for p in self._true_poses]).reshape(-1, 3)

    def _scan_all(self, t: float) -> None:
        """Every robot scans at once, in one cast (each sees the others and the people as circles,
        and glass returns its share of the beams), maps and is commanded."""
        angles, observer, world = self._angles, self.observer, self.world
        real = np.stack([sn.jitter(angles) for sn in self._scan_noise])
        n = len(self._robots)
        discs = self._robot_discs()[self._others] if self._others.size else np.zeros((n, 0, 3))
        if self.crowd is not None:
            people = self.crowd.circles()
            discs = np.concatenate([discs, np.broadcast_to(people, (n, *people.shape))], axis=1)
        scans = self._caster.cast_many(self._true_poses, real, discs if discs.shape[1] else None)
        if len(world.glass):
            origins = np.array([(p.x, p.y) for p in self._true_poses])
            theta = real + np.array([[p.yaw] for p in self._true_poses])
            glass = cast_segments(origins, theta, world.glass, self.cfg.laser)
            returned = self._glass_rng.random(glass.shape) < world.glass_return_rate
            scans = np.where(returned & (glass < scans), glass, scans)
        for k, r in enumerate(self._robots):
            pose = self._true_poses[k]
            odom = self._odoms[k].peek(pose)
            ranges = self._scan_noise[k].corrupt(scans[k], pose, real[k])
            mapper = self.mappers[k]
            est = mapper.update(t, ranges, angles, odom)
            r.v, r.w = self._ctrls[k].command(t, est, mapper.logodds, mapper.spec, ranges, angles)
            self._traj[k].append((t, *pose, *est, *odom))
            if observer is not None:
                observer.scan(t, k, pose, est, odom, ranges, angles)
        if observer is not None and t >= self._next_record - 1e-9:
            self._next_record += RECORD_PERIOD_S
            for k, mapper in enumerate(self.mappers):
                observer.map(t, k, crop_unknown(map_of(mapper), 2), self.starts[k])

    def _coverage(self) -> float:
        """The share of the truth's free cells some robot's map knows (placed with the true transforms)."""
        known = np.zeros(self.truth.shape, bool)
        for mapper, start in zip(self.mappers, self.starts, strict=True):
            # The known mask warped by nearest neighbour: the cells resample_onto(map).known gives,
            # without copying and validating the whole map (same resolution, so no downsampling).
            mask = known_cells(mapper.logodds).view(np.uint8)
            known |= warp_values(mask, mapper.spec, self.truth.spec, start).view(bool)
        return float((known & self._truth_free).sum()) / self._n_truth_free

    def result(self) -> SimResult:
        """The maps, trajectories and mapping statistics of the run so far (the mappers finish first)."""
        cfg = self.cfg
        results = []
        for k, (r, mapper) in enumerate(zip(self._robots, self.mappers, strict=True)):
            mapper.finish()
            own = crop_unknown(map_of(mapper), margin_cells=4)
            tr = np.array(self._traj[k], np.float64).reshape(-1, 10)
            trajectory = Trajectory(tr[:, 0].copy(), tr[:, 1:4].copy(), tr[:, 4:7].copy(), tr[:, 7:10].copy())
            results.append(
                RobotResult(
                    name=r.name,
                    noise_level=cfg.noise_levels[k] if cfg.noise is None else self.profiles[k].level,  # type: ignore[index]
                    noise=self.profiles[k],
                    map_to_world=self.starts[k],
                    map=own,
                    map_world=resample_onto(own, self.truth.spec, self.starts[k]),
                    trajectory=trajectory,
                    pose_jumps=self._odoms[k].jumps,
                    mapper=mapper.id,
                    mapping=mapping_stats(mapper, trajectory, self.starts[k]),
                    loop_closures=closure_segments(mapper),
                )
            )
        coverage = self._coverage()
        wall = time.perf_counter() - self._t_wall
        sim_time = self.t_s
        result = SimResult(
            cfg,
            self.world,
            self.truth,
            tuple(results),
            sim_time,
            coverage,
            {"wall_s": wall, "real_time_factor": sim_time / wall if wall > 0 else math.inf},
        )
        if self.observer is not None:
            self.observer.finish(result)
        return result


#: A loop closure is wrong when its relative pose is further than this from the true one.
WRONG_CLOSURE_M, WRONG_CLOSURE_RAD = 0.3, math.radians(3.0)


def mapping_stats(mapper: Mapper, trajectory: Trajectory, map_to_world: Pose2) -> dict:
    """What ``run.json`` records of a robot's mapping: fallbacks, loop closures, and how many were wrong.

    A closure is checked against the true poses of its two keyframes (from the
    trajectory, in the robot's map frame): wrong beyond :data:`WRONG_CLOSURE_M`
    or :data:`WRONG_CLOSURE_RAD`.
    """
    out = {k: v for k, v in mapper.stats().items() if k != "config"}
    if not isinstance(mapper, SlamMapper):
        return out
    slam = mapper.slam
    row = {float(t): i for i, t in enumerate(trajectory.t_s)}
    to_map = map_to_world.inverse()
    wrong = 0
    for c in slam.loop_closures:
        ti, tj = (trajectory.true[row[float(slam.keyframes[n].t_s)]] for n in (c.i, c.j))
        truth = to_map.compose(Pose2(*ti)).inverse().compose(to_map.compose(Pose2(*tj)))
        d = truth.inverse().compose(c.measured)
        wrong += math.hypot(d.x, d.y) > WRONG_CLOSURE_M or abs(d.yaw) > WRONG_CLOSURE_RAD
    out["wrong_loop_closures"] = int(wrong)
    return out


def closure_segments(mapper: Mapper) -> np.ndarray:
    """Each loop closure as the positions of its two keyframes ``(C, 4)``, in the robot's map frame."""
    if not isinstance(mapper, SlamMapper):
        return np.zeros((0, 4))
    kf = mapper.slam.keyframes
    return np.array([(*kf[c.i].pose[:2], *kf[c.j].pose[:2]) for c in mapper.slam.loop_closures]).reshape(
        -1, 4
    )


def run_simulation(
    cfg: SimConfig, progress: Callable[[float], None] | None = None, observer: SimObserver | None = None
) -> SimResult:
    """Run robots in a world and return their maps, the truth and the trajectories.

    ``progress(fraction_done)`` is called now and then; ``observer`` sees every
    scan and the growing maps (see :class:`SimObserver`).
    """
    sim = Simulation(cfg, observer)
    sim.reset()
    report_every = max(1, sim.n_steps // 100)
    while not sim.step():
        if progress is not None and sim.step_count % report_every == 0:
            progress(sim.step_count / sim.n_steps)
    if progress is not None:
        progress(1.0)
    return sim.result()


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
            "people": result.world.people,
            "glass_panes": len(result.world.glass),
        },
        "noise_levels": [r.noise_level for r in result.robots],
        "duration_s": cfg.duration_s,
        "sim_time_s": round(result.sim_time_s, 6),
        "coverage": round(result.coverage, 6),
        "resolution_m": cfg.resolution_m,
        "laser": cfg.laser.as_dict(),
        "controller": cfg.controller,
        "mapper": list(cfg.mapper),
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
                "mapper": r.mapper,
                "mapping": r.mapping,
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

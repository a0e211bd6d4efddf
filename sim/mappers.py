"""Mappers: the map a robot makes from its own scans and odometry, behind versioned ids.

* ``odometry-v0``: every scan integrated at the odometry pose (dead reckoning),
  the simulator's only mapper before SLAM; kept so that ``-v0`` runs reproduce.
* ``scan-match-v0``: :class:`mapping.slam.Slam`'s front end alone.
* ``graph-v0``: the front end plus loop closure and pose-graph optimisation.
* ``scan-match-v1`` and ``graph-v1``: the same with a motion cost in the
  correlative search and a prior in the refinement (so that a scan along a
  corridor, which the walls do not place, stays where odometry puts it instead
  of sliding to a window's edge), and a sparser motion filter (keyframes every
  0.3 m or 20°, 80 points, a loop search every 10 keyframes) for speed, and
  loop closures trusted half as much (0.1 m, 2°).
* ``scan-match-v2`` and ``graph-v2``: version 1 whose front end matches
  against a local map, the last finished submap and the current one, as
  Cartographer's local SLAM does, instead of the whole map, as Hector does. A
  revisit is then the back end's to close: with the whole map the front end
  already pulls it back when its drift lies within the search window, so
  closures had little left to mend (docs/sim.md has the figures).
* ``graph-v3``: version 2 re-rendering its map by submaps after an
  optimisation, as Cartographer does: each finished submap is placed by the
  rigid motion of its keyframes instead of every keyframe being traced anew,
  so a re-render costs a warp per submap. It changes only the back end, so it
  has no ``scan-match`` twin. ``graph-v3`` is the default of ``gridmerge
  simulate`` and ``gridmerge slam``.

The SLAM mappers read the noise level too: it sets the SLAM's weaknesses
(:class:`SlamWeakness`: the search window, the refinement's iterations, the
score a loop closure needs and, from ``-v1``, the scan points matched), so
that at high levels the algorithm fails on the scans it gets (narrow windows
miss large odometry errors, loose closures accept look-alike places) instead
of defects being painted on. A mapper's map
and poses are in the robot's own frame, which starts at its start pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from mapping import ConfigError, GridSpec, OccupancyGrid, Pose2, integrate_scan_into, unknown_name
from mapping.carmen import LaserLog
from mapping.slam import Slam, SlamConfig, with_settings
from sim.laser import LaserConfig

#: No-return beams clear free space this far (m): far enough to map rooms, short enough not to smear.
FREE_LIMIT_M = 3.0


@dataclass(frozen=True)
class SlamWeakness:
    """What a noise level takes from the SLAM: narrower searches, fewer steps and points, looser closures."""

    search_xy_m: float
    search_turn_deg: float
    refine_iterations: int
    loop_min_score: float
    max_points: int

    @classmethod
    def from_level(cls, level: float, version: int = 0) -> SlamWeakness:
        """Linear between a SLAM version's level-0 and level-1 presets (:data:`WEAKNESS_PRESETS`)."""
        lo, hi = WEAKNESS_PRESETS[version]
        mix = lambda a, b: a + (b - a) * level  # noqa: E731
        return cls(
            mix(lo.search_xy_m, hi.search_xy_m),
            mix(lo.search_turn_deg, hi.search_turn_deg),
            round(mix(lo.refine_iterations, hi.refine_iterations)),
            mix(lo.loop_min_score, hi.loop_min_score),
            round(mix(lo.max_points, hi.max_points)),
        )


#: Per SLAM version, the weaknesses at level 0 (:class:`mapping.slam.SlamConfig`'s defaults, chosen
#: on the Intel log) and at 1. Version 1's level 1 is milder, calibrated so that ψ grows with the level.
WEAKNESS_PRESETS = {
    0: (SlamWeakness(0.2, 6.0, 10, 0.65, 120), SlamWeakness(0.08, 2.0, 1, 0.45, 120)),
    1: (SlamWeakness(0.2, 6.0, 10, 0.65, 80), SlamWeakness(0.12, 3.0, 2, 0.5, 30)),
}
WEAKNESS_PRESETS[2] = WEAKNESS_PRESETS[1]  # version 2 changes the front end's map, not the weaknesses
WEAKNESS_PRESETS[3] = WEAKNESS_PRESETS[2]  # version 3 changes how the map is rendered


class Mapper(Protocol):
    """What the simulation asks of a robot's mapper, once per scan."""

    id: str

    def update(self, t_s: float, ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> Pose2:
        """Take a scan and the odometry pose; return the robot's pose estimate in its map frame."""

    @property
    def logodds(self) -> np.ndarray: ...

    @property
    def spec(self) -> GridSpec: ...

    def finish(self) -> None: ...

    def stats(self) -> dict: ...


class OdometryMapper:
    """``odometry-v0``: scans integrated at the odometry pose, on a fixed canvas."""

    id = "odometry-v0"

    def __init__(self, spec: GridSpec, laser: LaserConfig) -> None:
        self._spec, self.laser = spec, laser
        self._logodds = np.zeros(spec.shape, np.float32)

    @property
    def logodds(self) -> np.ndarray:
        return self._logodds

    @property
    def spec(self) -> GridSpec:
        return self._spec

    def update(self, t_s: float, ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> Pose2:
        valid = ~np.isnan(ranges)
        integrate_scan_into(
            self._logodds,
            self._spec,
            ranges[valid],
            angles[valid],
            odom,
            range_min_m=self.laser.range_min_m,
            range_max_m=self.laser.range_max_m,
            free_limit_m=FREE_LIMIT_M,
        )
        return odom

    def finish(self) -> None:
        pass

    def stats(self) -> dict:
        return {"mapper": self.id}


class SlamMapper:
    """``scan-match-v0`` and ``graph-v0``: :class:`mapping.slam.Slam` with the level's weaknesses."""

    def __init__(self, mapper_id: str, config: SlamConfig) -> None:
        self.id = mapper_id
        self.slam = Slam(config)

    @property
    def logodds(self) -> np.ndarray:
        return self.slam.logodds

    @property
    def spec(self) -> GridSpec:
        return self.slam.spec

    def update(self, t_s: float, ranges: np.ndarray, angles: np.ndarray, odom: Pose2) -> Pose2:
        return self.slam.add_scan(t_s, ranges, angles, odom)

    def finish(self) -> None:
        self.slam.finish()

    def stats(self) -> dict:
        s = self.slam
        return {
            "mapper": self.id,
            "keyframes": len(s.keyframes),
            "fallbacks": s.fallbacks,
            "loop_closures": len(s.loop_closures),
            "config": asdict(s.config),
        }


#: What each SLAM version changes from :class:`mapping.slam.SlamConfig`'s defaults (version 0's).
#: Version 1's values were chosen on the Intel log (docs/sim.md has the trials).
SLAM_VERSIONS: dict[int, dict] = {
    0: {},
    1: dict(
        motion_cost=0.1,
        refine_prior_weight=1.0,
        keyframe_distance_m=0.3,
        keyframe_turn_rad=math.radians(20.0),
        loop_every=10,
        # A closure is matched against older, blurrier submaps than a keyframe's match against
        # the recent map, and measured so (errors of 0.01-0.07 m and up to 1.2 deg in warehouse-v0).
        sigma_loop_xy_m=0.1,
        sigma_loop_yaw_rad=math.radians(2.0),
    ),
}
#: Version 2: version 1 matching against the local map (Cartographer's local SLAM, not Hector's whole map).
SLAM_VERSIONS[2] = {**SLAM_VERSIONS[1], "local_map": True}
#: Version 3: version 2 re-rendering by submaps (Cartographer's), not keyframe by keyframe.
SLAM_VERSIONS[3] = {**SLAM_VERSIONS[2], "submap_render": True}
#: Versions that change only the back end have no ``scan-match`` id: it would be the version before.
_BACK_END_ONLY = {3}


def slam_config(
    laser: LaserConfig, resolution_m: float, level: float, *, loop_closure: bool, version: int = 0
) -> SlamConfig:
    """The SLAM settings of a simulated robot: its laser, its map resolution, its level's weaknesses."""
    w = SlamWeakness.from_level(level, version)
    return SlamConfig(
        **SLAM_VERSIONS[version],
        resolution_m=resolution_m,
        range_min_m=laser.range_min_m,
        range_max_m=laser.range_max_m,
        free_limit_m=FREE_LIMIT_M,
        search_xy_m=w.search_xy_m,
        search_turn_rad=math.radians(w.search_turn_deg),
        refine_iterations=w.refine_iterations,
        loop_min_score=w.loop_min_score,
        max_points=w.max_points,
        loop_closure=loop_closure,
    )


MapperFactory = Callable[[GridSpec, LaserConfig, float, float], Mapper]


def _slam_factory(mapper_id: str, loop_closure: bool, version: int) -> MapperFactory:
    return lambda spec, laser, res, level: SlamMapper(
        mapper_id, slam_config(laser, res, level, loop_closure=loop_closure, version=version)
    )


#: Versioned mapper ids: each factory takes (the odometry mapper's canvas, laser, resolution, level).
MAPPERS: dict[str, MapperFactory] = {
    "odometry-v0": lambda spec, laser, res, level: OdometryMapper(spec, laser),
    **{
        f"{name}-v{version}": _slam_factory(f"{name}-v{version}", name == "graph", version)
        for version in SLAM_VERSIONS
        for name in ("scan-match", "graph")
        if not (name == "scan-match" and version in _BACK_END_ONLY)
    },
}
DEFAULT_MAPPER = "odometry-v0"
#: The SLAM the tools use unless told otherwise (``gridmerge simulate``, ``gridmerge slam``).
SLAM_MAPPER = "graph-v3"


def check_mapper(mapper_id: str) -> str:
    if mapper_id not in MAPPERS:
        raise ConfigError(unknown_name("mapper", mapper_id, MAPPERS))
    return mapper_id


def map_of(mapper: Mapper) -> OccupancyGrid:
    """A copy of the mapper's map as it is now."""
    spec = mapper.spec
    return OccupancyGrid(np.array(mapper.logodds, np.float32, copy=True), spec.resolution_m, spec.origin)


@dataclass(frozen=True, eq=False)
class LogMapping:
    """A mapper's work on a recorded log: its map, every scan's pose ``(S, 3)`` and its statistics."""

    grid: OccupancyGrid
    t_s: np.ndarray
    poses: np.ndarray
    stats: dict


#: Metres per cell of the maps made from recorded logs (the simulator's default too).
LOG_RESOLUTION_M = 0.05


def map_log(
    log: LaserLog,
    mapper_id: str,
    *,
    range_max_m: float,
    resolution_m: float = LOG_RESOLUTION_M,
    settings: Mapping[str, str] | None = None,
    progress: Callable[[int], None] | None = None,
) -> LogMapping:
    """Run a mapper over a recorded laser log, at noise level 0 (no weakness added).

    Only the sensor differs from a simulated robot: the log's beams and
    ``range_max_m`` (readings beyond it count as no return). ``settings``
    replaces fields of a SLAM mapper's :class:`mapping.slam.SlamConfig`
    (:func:`mapping.slam.with_settings`), to try other settings on the same log.
    Poses are in the map frame, which starts at the log's first odometry pose;
    ``progress(1)`` after every scan.
    """
    check_mapper(mapper_id)
    fov = float(log.angles[-1] - log.angles[0]) * len(log.angles) / max(len(log.angles) - 1, 1)
    laser = LaserConfig(beams=len(log.angles), fov_rad=min(fov, 2 * math.pi), range_max_m=range_max_m)
    first = Pose2(*log.odometry[0])
    odom = [first.inverse().compose(Pose2(*p)) for p in log.odometry]
    xy = np.array([p[:2] for p in odom])
    reach = range_max_m + 1.0
    lo = np.floor((xy.min(axis=0) - reach) / resolution_m) * resolution_m
    shape = tuple(np.ceil((xy.max(axis=0) - xy.min(axis=0) + 2 * reach) / resolution_m).astype(int)[::-1] + 1)
    canvas = GridSpec(shape, resolution_m, Pose2(float(lo[0]), float(lo[1]), 0.0))
    mapper = MAPPERS[mapper_id](canvas, laser, resolution_m, 0.0)
    if settings:
        if not isinstance(mapper, SlamMapper):
            raise ConfigError(f"SLAM settings apply to the SLAM mappers, not to {mapper_id}")
        mapper = SlamMapper(mapper_id, with_settings(mapper.slam.config, settings))
    ranges = np.where(log.ranges >= range_max_m, np.inf, log.ranges)
    poses = []
    for k in range(len(log)):
        poses.append(tuple(mapper.update(float(log.t_s[k]), ranges[k], log.angles, odom[k])))
        if progress is not None:
            progress(1)
    mapper.finish()
    if isinstance(mapper, SlamMapper):
        poses = [tuple(p) for _, p in mapper.slam.scan_poses()]
    return LogMapping(map_of(mapper), np.asarray(log.t_s, np.float64), np.array(poses), mapper.stats())

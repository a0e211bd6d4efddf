"""The simulator: pymunk worlds, laser robots with controlled noise, exploration, true maps.

Imports only ``mapping`` among gridmerge's layers.
"""

from sim.explore import FrontierExplorer, RandomWalk
from sim.laser import LaserConfig, RasterCaster, cast_reference
from sim.noise import PRESET_LEVELS, PRESETS, NoiseProfile
from sim.run import (
    PHYSICS_DT_S,
    ROBOT_RADIUS_M,
    RobotResult,
    SimConfig,
    SimObserver,
    SimResult,
    Trajectory,
    build_space,
    run_json,
    run_simulation,
    write_run,
)
from sim.truth import ground_truth, reachable_free, sample_starts
from sim.worlds import (
    WORLDS,
    World,
    WorldError,
    make_world,
    world_from_grid,
    world_from_map,
    world_from_yaml,
    world_ids,
)

__all__ = [
    "PHYSICS_DT_S",
    "PRESETS",
    "PRESET_LEVELS",
    "ROBOT_RADIUS_M",
    "WORLDS",
    "FrontierExplorer",
    "LaserConfig",
    "NoiseProfile",
    "RandomWalk",
    "RasterCaster",
    "RobotResult",
    "SimConfig",
    "SimObserver",
    "SimResult",
    "Trajectory",
    "World",
    "WorldError",
    "build_space",
    "cast_reference",
    "ground_truth",
    "make_world",
    "reachable_free",
    "run_json",
    "run_simulation",
    "sample_starts",
    "world_from_grid",
    "world_from_map",
    "world_from_yaml",
    "world_ids",
    "write_run",
]

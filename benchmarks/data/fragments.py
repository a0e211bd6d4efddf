"""Auto-labelled training fragments: simulate maps across worlds and noise levels, then label them.

This is orchestration (DESIGN.md): it runs the simulator (``sim``), applies the
domain randomisation that lets a model trained in simulation read real maps,
and hands every (map, truth) pair to the pure labelling function
:func:`quality.labels.label_fragments`. The result is ``.npz`` shards and a
``manifest.json`` (:mod:`quality.dataset`).

* **Splits are by world.** A world is an id and a world seed; train, val and
  test use disjoint world seeds (:data:`SPLIT_SEED_BASE`), every id in each.
  Seeds >= :data:`EVAL_SEED_MIN` are reserved for the evaluation report and
  never generated here.
* **Domain randomisation** per map: resolution 0.025-0.1 m, beam count and
  range, trinary or graded probabilities, an unknown-grey convention
  (205 map_saver, 128/127, or a light display grey) that the map goes through
  on its way back in via ``mapping.read_map`` exactly as a real PGM does, and
  half the maps turned by a random angle (map and truth together).
* **Sources.** ``sim`` (the default) runs :func:`sim.run_simulation`;
  ``synthetic`` paints defects onto true maps (:func:`quality.corrupt.corrupted`)
  instead: fast, for tests only, and not a second noise model.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks.bench.executors import check_executor, run_all
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import (
    ConfigError,
    MapWarning,
    OccupancyGrid,
    check_writable_dir,
    read_map,
    turned,
    write_map,
)
from mapping.io import UNKNOWN_PIXEL, encode_pgm, grid_to_pixels
from quality.corrupt import corrupted
from quality.dataset import SPLITS, write_dataset
from quality.fragments import qualifying_windows, random_positions, to_model_resolution
from quality.labels import MAX_SHIFT_CELLS, MAX_TURN_DEG, LabelConfig, label_fragments
from sim.mappers import check_mapper

#: The worlds training data and the quality evaluation are made of by default: the lived-in
#: ``-v1`` worlds (clutter, glass, people), whose maps look like real places' maps.
TRAINING_WORLDS = ("cave-v1", "office-v1", "warehouse-v1")
#: The robots' mapper for training data and the quality evaluation: scan matching and loop
#: closure, so that the defects are SLAM's (doubled walls, misrotated pieces), as in real maps.
TRAINING_MAPPER = "graph-v1"
#: World seeds of split s are SPLIT_SEED_BASE[s] + 0, 1, 2, ...: disjoint worlds per split.
SPLIT_SEED_BASE = {"train": 0, "val": 300_000, "test": 600_000}
#: Share of the maps that go to each split.
SPLIT_SHARE = {"train": 0.7, "val": 0.15, "test": 0.15}
#: Unknown greys seen in published maps: map_saver's 205, 128/127, a light display grey.
UNKNOWN_GREYS = (205, 205, 128, 127, 230)
RESOLUTIONS_M = (0.025, 0.03, 0.04, 0.05, 0.05, 0.06, 0.075, 0.1)
BEAMS = (180, 270, 360, 720)
RANGES_M = (4.0, 6.0, 8.0, 12.0)
NOISE_LEVELS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
SOURCES = ("sim", "synthetic")
SHARD_FRAGMENTS = 8192
DEFAULT_LABELS = LabelConfig()


@dataclass(frozen=True)
class FragmentsConfig:
    """What ``gridmerge fragments`` generates; resolved and saved in the manifest."""

    maps: int = 40
    seed: int = 0
    per_map: int = 200
    robots: int = 2
    duration_s: float = 60.0
    worlds: tuple[str, ...] = ()
    mapper: str = TRAINING_MAPPER
    balance: bool = False
    source: str = "sim"
    max_shift_cells: int = MAX_SHIFT_CELLS
    max_turn_deg: float = MAX_TURN_DEG

    def __post_init__(self) -> None:
        if self.maps < 3:
            raise ConfigError(f"maps must be >= 3 (one per split at least), got maps={self.maps!r}")
        if not 0 <= self.seed < EVAL_SEED_MIN:
            raise ConfigError(
                f"seed must be in [0, {EVAL_SEED_MIN}) (higher seeds are reserved for evaluation)"
            )
        if self.per_map < 1 or self.robots < 1 or not self.duration_s > 0:
            raise ConfigError("per_map and robots must be >= 1 and duration_s > 0")
        check_mapper(self.mapper)
        self.label_config()  # refuses a label search out of range
        if self.source not in SOURCES:
            raise ConfigError(f"source must be one of {SOURCES}, got source={self.source!r}")

    def label_config(self) -> LabelConfig:
        return LabelConfig(max_shift_cells=self.max_shift_cells, max_turn_deg=self.max_turn_deg)


@dataclass(frozen=True)
class MapJob:
    """One simulation run (or synthetic map) and its domain randomisation, fully determined."""

    split: str
    index: int
    world: str
    world_seed: int
    sim_seed: int
    noise_levels: tuple[float, ...]
    resolution_m: float
    beams: int
    range_max_m: float
    robots: int
    duration_s: float
    per_map: int
    source: str
    mapper: str
    randomisation: list[dict] = field(default_factory=list)


def plan_jobs(config: FragmentsConfig, world_ids: Sequence[str] = TRAINING_WORLDS) -> list[MapJob]:
    """Every map to make, in order, each with its own seeds drawn from one ``SeedSequence``."""
    worlds = list(config.worlds) or list(world_ids)
    counts = {s: max(1, round(config.maps * SPLIT_SHARE[s])) for s in ("val", "test")}
    counts["train"] = max(1, config.maps - counts["val"] - counts["test"])
    root = np.random.SeedSequence(config.seed)
    jobs = []
    for split_i, split in enumerate(SPLITS):
        for i, child in enumerate(root.spawn(counts[split])):
            rng = np.random.default_rng(child)
            world_seed = SPLIT_SEED_BASE[split] + config.seed * 1000 + i // len(worlds)
            jobs.append(
                MapJob(
                    split=split,
                    index=split_i * 100_000 + i,
                    world=worlds[i % len(worlds)],
                    world_seed=int(world_seed),
                    sim_seed=int(rng.integers(EVAL_SEED_MIN)),
                    noise_levels=tuple(float(rng.choice(NOISE_LEVELS)) for _ in range(config.robots)),
                    resolution_m=float(rng.choice(RESOLUTIONS_M)),
                    beams=int(rng.choice(BEAMS)),
                    range_max_m=float(rng.choice(RANGES_M)),
                    robots=config.robots,
                    duration_s=config.duration_s,
                    per_map=config.per_map,
                    source=config.source,
                    mapper=config.mapper,
                    randomisation=[
                        {
                            "trinary": bool(rng.random() < 0.5),
                            "unknown_grey": int(rng.choice(UNKNOWN_GREYS)),
                            "yaw_rad": float(rng.uniform(-math.pi, math.pi)) if rng.random() < 0.5 else 0.0,
                            "seed": int(rng.integers(2**31)),
                        }
                        for _ in range(config.robots)
                    ],
                )
            )
    return jobs


# -- domain randomisation -------------------------------------------------------------
def as_published(grid: OccupancyGrid, *, trinary: bool, unknown_grey: int) -> OccupancyGrid:
    """``grid`` as it reads back after being saved the way published maps are.

    The map is written as a PGM (trinary, or map_server's ``scale`` mode with
    graded greys), its unknown grey replaced by ``unknown_grey``, and read back
    with :func:`mapping.read_map`, so the shade normalisation a real map gets
    is exactly what this map gets.
    """
    mode = "trinary" if trinary else "scale"
    with tempfile.TemporaryDirectory(prefix="gridmerge-dr-") as tmp:
        yaml_path = Path(tmp) / "map.yaml"
        pgm = write_map(grid, yaml_path, mode=mode)
        if unknown_grey != UNKNOWN_PIXEL:
            pixels = grid_to_pixels(grid, mode)
            pixels[pixels == UNKNOWN_PIXEL] = unknown_grey
            pgm.write_bytes(encode_pgm(pixels))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            return read_map(yaml_path)


def rotate_pair(
    grid: OccupancyGrid, truth: OccupancyGrid, yaw_rad: float
) -> tuple[OccupancyGrid, OccupancyGrid]:
    """A map and its truth (on one grid) at the model resolution, turned together by ``yaw_rad``.

    The turn is a user's (:func:`mapping.turned`: nearest cell, at the map's own
    resolution), so the network learns the staircases a map drawn at an angle has.
    """
    if yaw_rad == 0.0:
        return to_model_resolution(grid), to_model_resolution(truth)
    return to_model_resolution(turned(grid, yaw_rad)), to_model_resolution(turned(truth, yaw_rad))


# -- one map ---------------------------------------------------------------------------
def _simulate(
    job: MapJob, *, perfect_localisation: bool = False
) -> tuple[OccupancyGrid, list[tuple[OccupancyGrid, float]]]:
    if job.source == "synthetic":
        from sim.truth import ground_truth
        from sim.worlds import make_world

        truth = ground_truth(make_world(job.world, job.world_seed), job.resolution_m)
        rng = np.random.default_rng(job.sim_seed)
        return truth, [(corrupted(truth, lv, rng), lv) for lv in job.noise_levels]
    from sim import LaserConfig, NoiseProfile, SimConfig, run_simulation

    noise = None
    if perfect_localisation:
        noise = tuple(NoiseProfile.from_level(lv).with_perfect_localisation() for lv in job.noise_levels)
    result = run_simulation(
        SimConfig(
            world=job.world,
            world_seed=job.world_seed,
            robot_count=job.robots,
            noise_levels=job.noise_levels,
            noise=noise,
            seed=job.sim_seed,
            duration_s=job.duration_s,
            mapper=job.mapper,
            resolution_m=job.resolution_m,
            laser=LaserConfig(beams=job.beams, range_max_m=job.range_max_m),
        )
    )
    return result.truth, [(r.map_world, float(r.noise_level)) for r in result.robots]


@dataclass(frozen=True)
class RobotMap:
    """One robot's randomised map and its truth on one grid at the model resolution, and fragments."""

    grid: OccupancyGrid
    truth: OccupancyGrid
    positions: np.ndarray
    noise_level: float
    randomisation: dict


def robot_maps(job: MapJob, *, perfect_localisation: bool = False) -> list[RobotMap]:
    """Simulate one job, randomise each robot's map and draw ``per_map`` random qualifying fragments.

    ``perfect_localisation`` keeps the scan noise of each level but removes its
    odometry drift and pose jumps (:meth:`sim.NoiseProfile.with_perfect_localisation`).
    """
    truth, maps = _simulate(job, perfect_localisation=perfect_localisation)
    out = []
    for (grid, level), dr in zip(maps, job.randomisation, strict=True):
        grid = as_published(grid, trinary=dr["trinary"], unknown_grey=dr["unknown_grey"])
        g, t = rotate_pair(grid, truth, dr["yaw_rad"])
        pos = random_positions(qualifying_windows(g), job.per_map, np.random.default_rng(dr["seed"]))
        out.append(RobotMap(g, t, pos, level, dr))
    return out


def label_job(job: MapJob, label_config: LabelConfig = DEFAULT_LABELS) -> list[dict]:
    """Simulate one job, randomise each robot's map, and label ``per_map`` random fragments of each."""
    out = []
    for k, rm in enumerate(robot_maps(job)):
        lab = label_fragments(rm.grid, rm.truth, rm.positions, label_config)
        out.append(
            {
                "record": {
                    "split": job.split,
                    "world": job.world,
                    "world_seed": job.world_seed,
                    "sim_seed": job.sim_seed,
                    "robot": k,
                    "noise_level": rm.noise_level,
                    "resolution_m": job.resolution_m,
                    "beams": job.beams,
                    "range_max_m": job.range_max_m,
                    "source": job.source,
                    **{key: rm.randomisation[key] for key in ("trinary", "unknown_grey", "yaw_rad")},
                    "fragments": len(lab),
                    "good": int(lab.good.sum()),
                },
                "map": lab.map.astype(np.float16),
                "truth": lab.truth.astype(np.float16),
                "psi_local": lab.psi_local,
                "good": lab.good.astype(np.uint8),
                "noise_level": np.full(len(lab), rm.noise_level, np.float32),
            }
        )
    return out


# -- the whole dataset -----------------------------------------------------------------
def generate(
    config: FragmentsConfig,
    out_dir: str | Path,
    *,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    progress=None,
) -> dict:
    """Make the dataset in ``out_dir``; returns the manifest (also written as ``manifest.json``).

    The maps are made by :func:`benchmarks.bench.executors.run_all` (in this process,
    a local pool or Ray); ``progress(n)`` is called as they finish. Results are
    put back in job order, so the bytes do not depend on the executor or the
    number of workers.
    """
    check_executor(executor, address)
    out_dir = check_writable_dir(out_dir)
    jobs = plan_jobs(config)
    label_config = config.label_config()
    order = {id(job): k for k, job in enumerate(jobs)}
    results: list = [None] * len(jobs)
    work = partial(label_job, label_config=label_config)
    for job, res in run_all(work, jobs, executor=executor, workers=workers, address=address):
        results[order[id(job)]] = res
        if progress:
            progress(1)
    maps = [piece for res in results for piece in res]
    header = {
        "seed": config.seed,
        "config": asdict(config),
        "label_config": asdict(label_config),
        "eval_seed_min": EVAL_SEED_MIN,
    }
    balance_rng = np.random.default_rng(np.random.SeedSequence([config.seed, 1])) if config.balance else None
    return write_dataset(
        out_dir, maps, header=header, balance_rng=balance_rng, shard_fragments=SHARD_FRAGMENTS
    )

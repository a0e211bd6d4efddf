"""The benchmark's scenario registry and presets, and the expansion of a preset into trials.

A scenario (versioned id) fixes the team: how many robots and which noise
levels they get. A preset fixes the size of the sweep: which scenarios, how
many trials per scenario and world, and how long each robot explores. Every
trial's seeds are drawn from one master seed through ``SeedSequence``, in the
parent, before any work is dispatched, so results do not depend on the
executor or on scheduling.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from benchmarks.seeds import EVAL_SEED_MIN
from mapping import ConfigError, unknown_name

WORLDS = ("office-v0", "warehouse-v0", "cave-v0")
#: The lived-in worlds: furniture, glass and people (see :mod:`sim.worlds`).
LIVED_IN_WORLDS = ("office-v1", "warehouse-v1", "cave-v1")


@dataclass(frozen=True)
class Scenario:
    """A team of robots: noise levels to cycle through (one tuple per trial), its worlds and its mapper."""

    id: str
    description: str
    noise_sets: tuple[tuple[float, ...], ...]
    worlds: tuple[str, ...] = WORLDS
    mapper: str = "odometry-v0"
    #: Unknown poses: each trial is run once per estimator, which places the maps from their
    #: contents (empty: the true transforms).
    estimators: tuple[str, ...] = ()

    @property
    def robots(self) -> int:
        return len(self.noise_sets[0])


_TEAMS = {
    "hetero-pair": (
        "two robots of very different noise levels",
        ((0.1, 0.9), (0.0, 0.8), (0.2, 1.0), (0.9, 0.1)),
    ),
    "homo-pair": ("two robots of similar noise levels", ((0.3, 0.3), (0.5, 0.6), (0.2, 0.3), (0.6, 0.5))),
    "team4": (
        "four robots of mixed noise levels",
        ((0.1, 0.4, 0.7, 1.0), (0.9, 0.2, 0.6, 0.3), (0.0, 0.5, 1.0, 0.3)),
    ),
}
#: Each team three times: ``-v0`` maps by dead reckoning (as every run before SLAM, reproduced byte
#: for byte), ``-v1`` by SLAM with loop closure, as real robots do, and ``-v2`` by SLAM in the
#: lived-in ``-v1`` worlds.
SCENARIOS: dict[str, Scenario] = {
    f"{team}-{version}": Scenario(
        f"{team}-{version}", f"{text} ({mapper}{where})", noise_sets, worlds, mapper
    )
    for version, mapper, worlds, where in (
        ("v0", "odometry-v0", WORLDS, ""),
        ("v1", "graph-v0", WORLDS, ""),
        ("v2", "graph-v0", LIVED_IN_WORLDS, ", lived-in worlds"),
    )
    for team, (text, noise_sets) in _TEAMS.items()
}
#: Unknown poses: three robots of the lived-in worlds, mapping with graph-v1, whose maps are placed by
#: each estimator in turn: sweep-v1 (then the default), sweep-v0, and orb-v0 (multirobot_map_merge's).
SCENARIOS["unknown-poses-v0"] = Scenario(
    "unknown-poses-v0",
    "three robots, poses unknown: placed from their maps (graph-v1, lived-in worlds)",
    ((0.1, 0.3, 0.5), (0.2, 0.4, 0.2), (0.0, 0.5, 0.3)),
    LIVED_IN_WORLDS,
    "graph-v1",
    ("sweep-v1", "sweep-v0", "orb-v0"),
)
#: The same, with a newer sweep beside sweep-v1 and orb-v0: sweep-v2 in -v1, sweep-v3 (the default)
#: in -v2.
SCENARIOS.update(
    {
        f"unknown-poses-{version}": dataclasses.replace(
            SCENARIOS["unknown-poses-v0"],
            id=f"unknown-poses-{version}",
            description="three robots, poses unknown: placed from their maps (graph-v1, lived-in "
            f"worlds; with {sweep})",
            estimators=(sweep, "sweep-v1", "orb-v0"),
        )
        for version, sweep in (("v1", "sweep-v2"), ("v2", "sweep-v3"))
    }
)
#: Scenarios are appended to a preset, never inserted: a trial's seeds depend on its place in it.
#: Each unknown-poses version took the one before's place, so it has its seeds and maps.
_QUICK = ("hetero-pair-v2", "homo-pair-v2", "team4-v2", "unknown-poses-v2")


@dataclass(frozen=True)
class Preset:
    """The size of a sweep."""

    name: str
    scenarios: tuple[str, ...]
    trials_per_world: int
    duration_s: float
    worlds: tuple[str, ...] | None = None  # None: each scenario's own worlds


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("quick", _QUICK, trials_per_world=4, duration_s=40.0),
        Preset("full", _QUICK, trials_per_world=40, duration_s=90.0),
        # For tests and smoke checks: one scenario, one world, a few short trials.
        Preset("smoke", ("hetero-pair-v0",), trials_per_world=3, duration_s=15.0, worlds=("office-v0",)),
    )
}


@dataclass(frozen=True)
class TrialSpec:
    """One trial, fully determined: everything a worker needs, and a stable key."""

    index: int
    scenario: str
    world: str
    world_seed: int
    seed: int
    noise_levels: tuple[float, ...]
    duration_s: float
    mapper: str = "odometry-v0"
    #: The estimator that places the maps; None: the true transforms.
    estimator: str | None = None
    options: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def key(self) -> str:
        base = f"{self.scenario}/{self.world}/{self.index}"
        return base if self.estimator is None else f"{base}/{self.estimator}"


def get_scenario(scenario_id: str) -> Scenario:
    try:
        return SCENARIOS[scenario_id]
    except KeyError:
        raise ConfigError(unknown_name("scenario", scenario_id, SCENARIOS)) from None


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(unknown_name("preset", name, PRESETS)) from None


def expand(
    preset: Preset,
    *,
    master_seed: int = 0,
    scenarios: tuple[str, ...] | None = None,
    estimators: tuple[str, ...] = (),
    estimate: bool = False,
    options=None,
    training: bool = False,
) -> list[TrialSpec]:
    """All trials of a preset, in a fixed order, with seeds spawned from ``master_seed``.

    The seeds are evaluation seeds (>= ``EVAL_SEED_MIN``), or with ``training``
    the training side's (below it), for tuning a rule on the benchmark's own
    scenarios without ever seeing its trials (``gridmerge eval rules``).

    ``scenarios`` picks some of them: each trial keeps the index and seeds it
    has in the whole preset, so a subset reruns exactly the rows it shares with
    a full run. Scenarios outside the preset come after its own, in the order
    given. A scenario of unknown poses (or every scenario, with ``estimate``)
    gives one trial per estimator, its own and ``estimators``, all on the same
    seeds, so that the estimators are compared on the same maps. Trial indices
    number the simulations: a trial and its twins placed by other estimators
    share one.

    >>> specs = expand(get_preset("smoke"), master_seed=7)
    >>> [s.key for s in specs]
    ['hetero-pair-v0/office-v0/0', 'hetero-pair-v0/office-v0/1', 'hetero-pair-v0/office-v0/2']
    >>> specs == expand(get_preset("smoke"), master_seed=7)
    True
    >>> [s.key for s in expand(get_preset("smoke"), estimators=("orb-v0",), estimate=True)][:1]
    ['hetero-pair-v0/office-v0/0/orb-v0']
    >>> team = expand(get_preset("quick"), scenarios=("team4-v2",))
    >>> team == [s for s in expand(get_preset("quick")) if s.scenario == "team4-v2"]
    True
    """
    wanted = list(dict.fromkeys(scenarios or preset.scenarios))
    chosen = [get_scenario(s) for s in dict.fromkeys((*preset.scenarios, *wanted))]
    plan = [
        (sc, world, k)
        for sc in chosen
        for world in (preset.worlds or sc.worlds)
        for k in range(preset.trials_per_world)
    ]
    children = np.random.SeedSequence(master_seed).spawn(len(plan))
    specs = []
    for index, ((sc, world, k), child) in enumerate(zip(plan, children, strict=True)):
        if sc.id not in wanted:
            continue
        # Benchmark worlds and robots use the evaluation seeds (>= EVAL_SEED_MIN), which
        # no training data is ever generated from.
        base = 0 if training else EVAL_SEED_MIN
        world_seed, seed = (base + int(v) for v in child.generate_state(2) % EVAL_SEED_MIN)
        unknown = bool(sc.estimators) or estimate
        placed_by = tuple(dict.fromkeys((*sc.estimators, *estimators))) if unknown else (None,)
        specs += [
            TrialSpec(
                index=index,
                scenario=sc.id,
                world=world,
                world_seed=world_seed,
                seed=seed,
                noise_levels=sc.noise_sets[k % len(sc.noise_sets)],
                duration_s=preset.duration_s,
                mapper=sc.mapper,
                estimator=estimator,
                options=dict(options or {}),
            )
            for estimator in placed_by
        ]
    return specs

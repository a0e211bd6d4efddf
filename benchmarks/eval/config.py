"""The evaluation reports' settings: light, so that the CLI can show their defaults without torch."""

from __future__ import annotations

from dataclasses import dataclass

from mapping import ConfigError
from quality.labels import LabelConfig

DEFAULT_VARIANTS = ("2:0", "4:15", "12:15")
LOCALISATIONS = ("odometry", "perfect")


def parse_variant(text: str) -> LabelConfig:
    """``"S:T"`` as the label config with an ``S``-cell shift and ``T``-degree turn search."""
    try:
        shift, turn = text.split(":")
        return LabelConfig(max_shift_cells=int(shift), max_turn_deg=float(turn))
    except ValueError:
        raise ConfigError(
            f"a label variant is SHIFT_CELLS:TURN_DEG, e.g. 2:0 or 4:15; got {text!r}"
        ) from None


@dataclass(frozen=True)
class QualityEvalConfig:
    """What the quality report depends on."""

    runs_per_level: int = 1
    duration_s: float = 60.0

    def __post_init__(self) -> None:
        if self.runs_per_level < 1 or not self.duration_s > 0:
            raise ConfigError(
                "runs_per_level must be >= 1 and duration_s > 0, "
                f"got {self.runs_per_level=}, {self.duration_s=}"
            )


@dataclass(frozen=True)
class LabelStudyConfig:
    """What the label study depends on (saved in its JSON)."""

    maps: int = 60
    seed: int = 11
    per_map: int = 300
    epochs: int = 8
    variants: tuple[str, ...] = DEFAULT_VARIANTS
    runs_per_level: int = 2
    duration_s: float = 60.0
    localisation: str = "odometry"
    big: bool = False
    big_epochs: int = 4
    workers: int = 2

    def __post_init__(self) -> None:
        if self.localisation not in LOCALISATIONS:
            raise ConfigError(f"localisation must be one of {LOCALISATIONS}, got {self.localisation!r}")
        for name in ("epochs", "big_epochs", "runs_per_level", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {name}={getattr(self, name)!r}")
        for v in self.variants:
            parse_variant(v)

    def command(self) -> str:
        """The ``gridmerge eval labels`` command line that gives this config (defaults left out)."""
        default = LabelStudyConfig()
        flags = {
            "maps": "--maps",
            "seed": "--seed",
            "per_map": "--per-map",
            "epochs": "--epochs",
            "runs_per_level": "--runs-per-level",
            "duration_s": "--duration",
            "localisation": "--localisation",
            "big_epochs": "--big-epochs",
            "workers": "--workers",
        }
        parts = ["gridmerge eval labels"]
        parts += [
            f"{flag} {getattr(self, k):g}"
            if isinstance(getattr(self, k), float)
            else f"{flag} {getattr(self, k)}"
            for k, flag in flags.items()
            if getattr(self, k) != getattr(default, k)
        ]
        if self.variants != default.variants:
            parts += [f"--variant {v}" for v in self.variants]
        if self.big:
            parts.append("--big")
        return " ".join(parts)


#: The noise levels and worlds of the realism table.
REALISM_LEVELS = (0.0, 0.5, 1.0)
REALISM_WORLDS = ("office-v1", "warehouse-v1", "cave-v1")


@dataclass(frozen=True)
class RealismConfig:
    """What the realism table depends on: the simulated maps it measures beside the real ones.

    One robot per run, as one robot made each real map, with ``gridmerge
    simulate``'s default mapper.
    """

    seeds_per_world: int = 2
    duration_s: float = 120.0
    worlds: tuple[str, ...] = REALISM_WORLDS
    levels: tuple[float, ...] = REALISM_LEVELS
    mapper: str = "graph-v1"
    workers: int = 2

    def __post_init__(self) -> None:
        if self.seeds_per_world < 1 or not self.duration_s > 0 or self.workers < 1:
            raise ConfigError(
                "seeds_per_world and workers must be >= 1 and duration_s > 0, "
                f"got {self.seeds_per_world=}, {self.duration_s=}, {self.workers=}"
            )

    def command(self) -> str:
        return (
            f"gridmerge eval realism --seeds-per-world {self.seeds_per_world} --duration {self.duration_s:g}"
        )


#: The simulated worlds of the labelled alignment set, split by world into its two parts: each
#: part has plain and lived-in worlds, and no world lies in both.
ALIGN_WORLDS = {
    "calibration": ("cave-v0", "office-v1", "warehouse-v0"),
    "test": ("cave-v1", "office-v0", "warehouse-v1"),
}
#: The noise levels of the simulated teams (three robots each), cycled over the seeds.
ALIGN_LEVELS = ((0.0, 0.3, 0.6), (0.1, 0.4, 0.8), (0.2, 0.5, 1.0))


@dataclass(frozen=True)
class AlignEvalConfig:
    """What the labelled alignment set depends on (see :mod:`benchmarks.eval.align`)."""

    seeds_per_world: int = 5
    duration_s: float = 60.0
    mapper: str = "graph-v1"
    estimators: tuple[str, ...] = ("sweep-v3", "sweep-v2", "sweep-v1", "sweep-v0", "orb-v0")
    seed: int = 0
    workers: int = 2

    def __post_init__(self) -> None:
        if self.seeds_per_world < 1 or not self.duration_s > 0 or self.workers < 1 or not self.estimators:
            raise ConfigError(
                "seeds_per_world and workers must be >= 1, duration_s > 0 and estimators not empty, "
                f"got {self.seeds_per_world=}, {self.duration_s=}, {self.workers=}, {self.estimators=}"
            )

    def command(self) -> str:
        default = AlignEvalConfig()
        parts = ["gridmerge eval align"]
        if self.seeds_per_world != default.seeds_per_world:
            parts.append(f"--seeds-per-world {self.seeds_per_world}")
        if self.duration_s != default.duration_s:
            parts.append(f"--duration {self.duration_s:g}")
        if self.estimators != default.estimators:
            parts += [f"--estimator {e}" for e in self.estimators]
        if self.seed != default.seed:
            parts.append(f"--seed {self.seed}")
        return " ".join(parts)


#: The benchmark's scenarios with true poses that the rule study replays on training-side seeds.
RULE_STUDY_SCENARIOS = ("hetero-pair-v2", "homo-pair-v2", "team4-v2")
#: The weighted rule's parameter grid: sharpness k of the softmax, and the occupied share of the vote.
RULE_SHARPNESS_GRID = (5.0, 10.0, 20.0, 40.0)
RULE_SHARE_GRID = (0.05, 0.15, 0.3, 0.5)
#: prune's thresholds: the quality under which it drops a map's cells (``reject_below``).
RULE_PRUNE_GRID = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35)


@dataclass(frozen=True)
class RuleStudyConfig:
    """What the rule study depends on: the quick preset's true-pose scenarios, on training-side seeds."""

    trials_per_world: int = 4
    duration_s: float = 40.0
    seed: int = 0
    scenarios: tuple[str, ...] = RULE_STUDY_SCENARIOS
    workers: int = 2

    def __post_init__(self) -> None:
        if self.trials_per_world < 1 or not self.duration_s > 0 or self.workers < 1 or not self.scenarios:
            raise ConfigError(
                "trials_per_world and workers must be >= 1, duration_s > 0 and scenarios not empty, "
                f"got {self.trials_per_world=}, {self.duration_s=}, {self.workers=}, {self.scenarios=}"
            )
        from benchmarks.bench.scenarios import get_scenario

        for s in self.scenarios:
            if get_scenario(s).estimators:
                raise ConfigError(f"the rule study merges with the true poses; scenario {s!r} estimates them")

    def command(self) -> str:
        default = RuleStudyConfig()
        parts = ["gridmerge eval rules"]
        if self.trials_per_world != default.trials_per_world:
            parts.append(f"--trials-per-world {self.trials_per_world}")
        if self.duration_s != default.duration_s:
            parts.append(f"--duration {self.duration_s:g}")
        if self.seed != default.seed:
            parts.append(f"--seed {self.seed}")
        if self.scenarios != default.scenarios:
            parts += [f"--scenario {s}" for s in self.scenarios]
        return " ".join(parts)

"""``gridmerge eval rules``: training-side trials, the truth-knowing references, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.bench.scenarios import expand, get_preset
from benchmarks.eval import rules
from benchmarks.eval.config import RuleStudyConfig
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import ConfigError, OccupancyGrid
from merge import METHODS, merge_maps
from quality.metrics import picture_distance
from tests.conftest import room, run_cli


def test_the_trials_are_the_quick_scenarios_on_seeds_the_benchmark_never_uses():
    specs = rules.specs(RuleStudyConfig())
    bench = expand(get_preset("quick"), scenarios=RuleStudyConfig().scenarios)
    assert [(s.scenario, s.world, s.noise_levels) for s in specs] == [
        (s.scenario, s.world, s.noise_levels) for s in bench
    ]
    assert all(s.seed < EVAL_SEED_MIN and s.world_seed < EVAL_SEED_MIN for s in specs)
    assert all(s.seed >= EVAL_SEED_MIN for s in bench)


def test_the_config_refuses_what_it_cannot_study():
    with pytest.raises(ConfigError, match="unknown-poses-v0"):
        RuleStudyConfig(scenarios=("unknown-poses-v0",))
    with pytest.raises(ConfigError, match="scenario"):
        RuleStudyConfig(scenarios=("no-such-v0",))


def _spoilt(truth: OccupancyGrid, rng: np.random.Generator, share: float) -> OccupancyGrid:
    """``truth`` with a random share of its known cells given the other class."""
    flip = truth.known & (rng.random(truth.shape) < share)
    return OccupancyGrid(np.where(flip, -truth.logodds, truth.logodds), truth.resolution_m, truth.origin)


def test_the_references_repair_what_they_should_and_only_that():
    truth = room()
    rng = np.random.default_rng(3)
    a, b = _spoilt(truth, rng, 0.05), _spoilt(truth, rng, 0.05)
    choice, drop = rules.truth_choice([a, b], truth), rules.truth_choice([a, b], truth, drop=True)
    both_wrong = (a.trinary() != truth.trinary()) & (b.trinary() != truth.trinary())
    assert both_wrong.any() and not both_wrong.all()
    np.testing.assert_array_equal(choice.trinary()[~both_wrong], truth.trinary()[~both_wrong])
    np.testing.assert_array_equal(drop.trinary()[both_wrong], -1)  # made unknown
    psi = {
        name: picture_distance(truth, g).psi_cells
        for name, g in {"max": merge_maps([a, b], "max").grid, "choice": choice, "drop": drop}.items()
    }
    assert psi["drop"] < psi["choice"] < psi["max"]


@pytest.mark.slow
def test_the_report_is_written_and_reproduces(tmp_path, capsys):
    argv = ["eval", "rules", "--trials-per-world", "1", "--duration", "6", "--scenario", "homo-pair-v2"]
    argv += ["--workers", "1"]
    code, out, err = run_cli([*argv, "--out", str(tmp_path / "a")], capsys)
    assert code == 0, err
    assert "| homo-pair-v2 | 3 |" in out
    report = json.loads((tmp_path / "a" / "rule_study.json").read_text())
    assert report["command"] == " ".join(["gridmerge", *argv[:-2]])
    (row,) = [r for r in report["rows"] if r["world"] == "office-v1"]
    assert len(row["psi"]) == len(METHODS) + 2 + 2 * len(rules.GRID) + len(rules.PRUNE_GRID)
    assert row["psi"]["oracle"] == row["psi"]["true/k=10/share=0.15"]  # the grid's defaults are the rule's
    assert row["psi"]["prune"] == row["psi"]["prune/below=0.2"]
    assert report["best_weighted"] in report["grid"] and report["best_prune"].startswith("prune/")
    code, _, err = run_cli([*argv, "--out", str(tmp_path / "b")], capsys)
    assert code == 0, err
    first, again = ((tmp_path / d / "rule_study.json").read_bytes() for d in "ab")
    assert first == again

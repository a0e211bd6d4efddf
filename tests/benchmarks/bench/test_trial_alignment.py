"""A benchmark trial with estimated transforms: what its rows say of the alignment, and its mask."""

from __future__ import annotations

import dataclasses
import math

import pytest

from benchmarks.bench.runner import BenchConfig, run_bench
from benchmarks.bench.scenarios import expand, get_preset, get_scenario
from benchmarks.bench.trial import run_trial
from mapping import ConfigError
from merge import METHODS
from tests.conftest import REPO

PLUGIN = f"{REPO / 'docs' / 'examples' / 'plugin.py'}"


def test_estimated_trial_records_its_alignment_and_keeps_the_true_mask():
    spec = expand(get_preset("smoke"), master_seed=0)[0]
    true_rows = run_trial(spec)
    est_rows = run_trial(dataclasses.replace(spec, estimator="orb-v0"))
    assert {r["estimator"] for r in true_rows} == {"true"} and {r["merged"] for r in true_rows} == {"1"}
    row = est_rows[0]
    assert row["estimator"] == "orb-v0" and row["trial"] == spec.key + "/orb-v0"
    placed = [v == "1" for v in row["placed"].split(";")]
    assert len(placed) == 2 and placed[0]  # map 0 anchors the team
    confidence = float(row["align_confidence"])
    error_m, error_deg = float(row["align_error_m"]), float(row["align_error_deg"])
    assert 0.0 <= confidence <= 1.0
    assert row["merged"] == str(int(placed[1]))
    # The same rules on the same simulation with the true transforms.
    for est, true in zip(est_rows, true_rows, strict=True):
        assert est["psi_true_poses_masked_cells"] == true["psi_masked_cells"]
    if placed[1]:
        assert error_m >= 0.0 and 0.0 <= error_deg <= 180.0
    else:
        assert math.isnan(error_m) and math.isnan(error_deg)
        # Robot 0's map alone, judged on the same cells as the merge with true transforms: the
        # other robot's cells count against it, so it cannot look better than that merge.
        assert row["input_psi_masked_cells"] == true_rows[0]["input_psi_masked_cells"].split(";")[0]
        for est, true in zip(est_rows, true_rows, strict=True):
            assert float(est["coverage"]) < float(true["coverage"])
            assert float(est["psi_masked_cells"]) > float(true["psi_masked_cells"])


def test_unknown_poses_give_one_trial_per_estimator_on_the_same_seeds():
    sc = get_scenario("unknown-poses-v0")
    assert sc.estimators == ("sweep-v1", "sweep-v0", "orb-v0") and sc.mapper == "graph-v1" and sc.robots == 3
    assert get_scenario("unknown-poses-v1").estimators == ("sweep-v2", "sweep-v1", "orb-v0")
    assert get_scenario("unknown-poses-v2").estimators == ("sweep-v3", "sweep-v1", "orb-v0")
    assert "unknown-poses-v2" in get_preset("quick").scenarios
    specs = expand(get_preset("quick"), scenarios=("unknown-poses-v2",), estimators=("orb-v0", "x.py:f"))
    by_index: dict[int, list] = {}
    for s in specs:
        by_index.setdefault(s.index, []).append(s)
    for twins in by_index.values():
        assert [s.estimator for s in twins] == ["sweep-v3", "sweep-v1", "orb-v0", "x.py:f"]
        assert len({(s.world_seed, s.seed, s.noise_levels) for s in twins}) == 1
    assert len({s.key for s in specs}) == len(specs)
    # Known poses stay known unless every scenario is estimated.
    known = expand(get_preset("smoke"), estimators=("orb-v0",))
    assert {s.estimator for s in known} == {None}
    assert {s.estimator for s in expand(get_preset("smoke"), estimate=True, estimators=("orb-v0",))} == {
        "orb-v0"
    }


def test_adding_unknown_poses_to_quick_kept_the_other_scenarios_seeds():
    """The quick preset's earlier scenarios keep their seeds: the new scenario was appended."""
    quick = get_preset("quick")
    old = expand(dataclasses.replace(quick, scenarios=quick.scenarios[:-1]))
    new = [s for s in expand(quick) if s.scenario != "unknown-poses-v2"]
    assert [(s.key, s.seed, s.world_seed) for s in old] == [(s.key, s.seed, s.world_seed) for s in new]


@pytest.mark.parametrize("earlier", ["unknown-poses-v0", "unknown-poses-v1"])
def test_each_unknown_poses_version_took_the_earlier_ones_place_in_quick_and_so_its_maps(earlier):
    """sweep-v1 and orb-v0 place the very maps in quick that they placed before each new version."""
    quick = get_preset("quick")
    before = dataclasses.replace(quick, scenarios=(*quick.scenarios[:-1], earlier))

    def sims(preset, estimators):
        return [
            (s.index, s.world, s.seed, s.world_seed, s.noise_levels, s.estimator)
            for s in expand(preset)
            if s.estimator in estimators
        ]

    assert sims(before, ("sweep-v1", "orb-v0")) == sims(quick, ("sweep-v1", "orb-v0"))


def test_a_plugin_estimator_and_rule_run_in_the_benchmark_and_are_checked_first(tmp_path):
    cfg = BenchConfig(
        preset="smoke",
        estimate=True,
        estimators=("orb-v0", f"{PLUGIN}:orb_or_sweep"),
        methods=(f"{PLUGIN}:FREE_WINS",),
        record_trials=0,
    )
    out = run_bench(cfg, tmp_path / "b", workers=1)
    rows = (tmp_path / "b" / "trials.csv").read_text().splitlines()
    assert out.ran == 6  # three simulations, each placed by orb-v0 and by the plug-in
    rules = len(METHODS) + 1  # the built-ins and the plug-in
    assert sum(f"{PLUGIN}:orb_or_sweep" in r for r in rows[1:]) == 3 * rules
    assert sum(f"{PLUGIN}:FREE_WINS" in r for r in rows[1:]) == 6
    assert "hetero-pair-v0 / orb-v0" in out.summary_md
    assert f"hetero-pair-v0 / {PLUGIN}:orb_or_sweep" in out.summary_md
    assert f"| {PLUGIN}:FREE_WINS |" in out.summary_md
    again = run_bench(cfg, tmp_path / "b", workers=1)  # resumes: nothing left to run
    assert again.ran == 0 and again.skipped == 6
    with pytest.raises(ConfigError, match="unknown estimator 'sweep-v9'"):
        BenchConfig(preset="smoke", estimate=True, estimators=("sweep-v9",))
    with pytest.raises(ConfigError, match="built-in rule"):
        BenchConfig(preset="smoke", methods=("max",))
    d = BenchConfig(preset="smoke", estimate=True).as_dict()
    assert "estimators" not in d and "methods" not in d  # as before, so that older results resume

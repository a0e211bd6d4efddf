"""A benchmark trial with estimated transforms: what its rows say of the alignment, and its mask."""

from __future__ import annotations

import dataclasses

from benchmarks.bench.scenarios import expand, get_preset
from benchmarks.bench.trial import run_trial
from merge import DEFAULT_ESTIMATOR, DEFAULT_MIN_CONFIDENCE


def test_estimated_trial_records_its_alignment_and_keeps_the_true_mask():
    spec = expand(get_preset("smoke"), master_seed=0)[0]
    true_rows = run_trial(spec)
    est_rows = run_trial(dataclasses.replace(spec, options={"estimate": True}))
    assert {r["estimator"] for r in true_rows} == {"true"} and {r["merged"] for r in true_rows} == {"1"}
    row = est_rows[0]
    assert row["estimator"] == DEFAULT_ESTIMATOR
    confidence = float(row["align_confidence"])
    error_m, error_deg = float(row["align_error_m"]), float(row["align_error_deg"])
    assert 0.0 <= confidence <= 1.0 and error_m >= 0.0 and 0.0 <= error_deg <= 180.0
    assert row["merged"] == str(int(confidence >= DEFAULT_MIN_CONFIDENCE))
    if row["merged"] == "0":
        # Robot 0's map alone, judged on the same cells as the merge with true transforms: the
        # other robot's cells count against it, so it cannot look better than that merge.
        assert row["input_psi_masked_cells"] == true_rows[0]["input_psi_masked_cells"].split(";")[0]
        for est, true in zip(est_rows, true_rows, strict=True):
            assert float(est["coverage"]) < float(true["coverage"])
            assert float(est["psi_masked_cells"]) > float(true["psi_masked_cells"])
    else:
        assert error_m < 0.5


def test_a_plugin_estimator_runs_in_the_benchmark_and_is_checked_first(tmp_path):
    import pytest

    from benchmarks.bench.runner import BenchConfig, run_bench
    from mapping import ConfigError
    from tests.conftest import REPO

    plugin = f"{REPO / 'docs' / 'examples' / 'plugin.py'}:orb_or_sweep"
    cfg = BenchConfig(preset="smoke", estimate=True, estimator=plugin, record_trials=0)
    out = run_bench(cfg, tmp_path / "b", workers=1)
    rows = (tmp_path / "b" / "trials.csv").read_text().splitlines()
    assert out.ran >= 1 and all(plugin in r for r in rows[1:]) and f"({plugin})" in out.summary_md
    with pytest.raises(ConfigError, match="needs --estimate"):
        BenchConfig(preset="smoke", estimator="orb-v0")
    with pytest.raises(ConfigError, match="unknown estimator 'sweep-v9'"):
        BenchConfig(preset="smoke", estimate=True, estimator="sweep-v9")
    assert "estimator" not in BenchConfig(preset="smoke", estimate=True).as_dict()  # older results resume

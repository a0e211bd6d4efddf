"""Benchmark plumbing: scenario expansion, executors, the resumable result store, the summary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.bench.executors import check_executor, run_all
from benchmarks.bench.results import COLUMNS, ResultStore, read_rows
from benchmarks.bench.scenarios import expand, get_preset, get_scenario
from benchmarks.bench.summary import alignment_summary, bootstrap_ci, paired_p_value, summarise, to_markdown
from benchmarks.bench.trial import TRUE_ALIGNMENT
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import ConfigError
from merge import METHODS


def test_unknown_ids_list_the_valid_ones():
    with pytest.raises(ConfigError, match="did you mean 'hetero-pair-v2'.*homo-pair-v0"):
        get_scenario("hetero-pair-v3")
    with pytest.raises(ConfigError, match="quick"):
        get_preset("quik")


def test_expansion_is_deterministic_and_uses_evaluation_seeds():
    a = expand(get_preset("quick"), master_seed=3)
    assert a == expand(get_preset("quick"), master_seed=3)
    assert a != expand(get_preset("quick"), master_seed=4)
    # Three teams of known poses, and unknown poses placed by three estimators, in three worlds.
    assert len({s.key for s in a}) == len(a) == (3 + 3) * 3 * get_preset("quick").trials_per_world
    assert all(s.world_seed >= EVAL_SEED_MIN and s.seed >= EVAL_SEED_MIN for s in a)
    assert {s.world for s in a} == {"office-v1", "warehouse-v1", "cave-v1"}
    # quick runs the SLAM scenarios in the lived-in worlds; the -v0 ones keep dead reckoning.
    assert {s.scenario for s in a} == {"hetero-pair-v2", "homo-pair-v2", "team4-v2", "unknown-poses-v2"}
    assert {s.world for s in expand(get_preset("quick"), scenarios=("team4-v1",))} == {
        "office-v0",
        "warehouse-v0",
        "cave-v0",
    }
    assert {s.mapper for s in a if s.scenario != "unknown-poses-v2"} == {"graph-v0"}
    assert {s.mapper for s in expand(get_preset("smoke"), master_seed=3)} == {"odometry-v0"}


def _square(x: int) -> int:
    return x * x


def test_local_pool_gives_the_same_results_as_inline():
    inline = dict(run_all(_square, range(6), workers=1))
    pooled = dict(run_all(_square, range(6), workers=2))
    assert inline == pooled == {i: i * i for i in range(6)}


def _torch_threads(_item) -> int:
    import torch

    return torch.get_num_threads()


def test_inline_trials_get_one_thread_and_the_caller_keeps_its_own():
    # The caller trains and scores between and after trials; its floats must not depend on --workers.
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen_between = []
        for _, trial_threads in run_all(_torch_threads, range(3), workers=1):
            assert trial_threads == 1
            seen_between.append(torch.get_num_threads())
        assert seen_between == [2, 2, 2]
        assert torch.get_num_threads() == 2
        assert dict(run_all(_torch_threads, range(2), workers=2)) == {0: 1, 1: 1}
    finally:
        torch.set_num_threads(before)


def test_executor_errors():
    with pytest.raises(ConfigError, match="unknown executor"):
        check_executor("dask")
    with pytest.raises(ConfigError, match="only meaningful"):
        check_executor("local", "ray://x:1")
    with pytest.raises(ConfigError, match="workers"):
        list(run_all(_square, [1], workers=0))


@pytest.mark.xdist_group("ray")
def test_ray_executor_agrees_with_local():
    pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    # A stdlib function: Ray workers cannot import pytest's test modules.
    local = dict(run_all(math.factorial, range(5), workers=1))
    assert dict(run_all(math.factorial, range(5), executor="ray", workers=2)) == local


def _rows(index: int, psi: dict[str, float], alignment: dict | None = None) -> list[dict]:
    return [
        {
            "trial": f"s/w/{index}" + ("" if alignment is None else f"/{alignment['estimator']}"),
            "index": index,
            "scenario": "s",
            "world": "w",
            "world_seed": 1,
            "seed": 2,
            "noise_levels": "0.1;0.9",
            "method": m,
            "psi_masked_cells": v,
            "psi_masked_m": v * 0.05,
            "psi_cells": v,
            "psi_m": v * 0.05,
            "omega": 0.9,
            "coverage": 0.5,
            "psi_true_poses_masked_cells": v,
            **(alignment or TRUE_ALIGNMENT),
            "input_psi_masked_cells": "1.0;3.0",
            "input_quality": "0.8;0.3",
            "time_s": 0.1,
        }
        for m, v in psi.items()
    ]


def test_store_is_resumable_sorted_and_refuses_duplicates(tmp_path):
    store = ResultStore(tmp_path, {"preset": "smoke"})
    store.add_trial(_rows(1, dict(reversed(ALL.items()))))
    store.add_trial(_rows(0, ALL))
    again = ResultStore(tmp_path, {"preset": "smoke"})
    assert again.done == {"s/w/0", "s/w/1"}
    assert [(r["index"], r["method"]) for r in again.rows] == [(str(i), m) for i in (0, 1) for m in ALL]
    with pytest.raises(AssertionError, match="twice"):
        again.add_trial(_rows(1, {"naive": 2.0}))
    assert (tmp_path / "trials.csv").read_text().splitlines()[0] == ",".join(COLUMNS)
    with pytest.raises(ConfigError, match="another configuration"):
        ResultStore(tmp_path, {"preset": "quick"})


ALL = {m: 1.0 for m in METHODS}


def test_summary_statistics(tmp_path):
    store = ResultStore(tmp_path, {})
    for i in range(8):
        store.add_trial(_rows(i, {"naive": 2.0 + 0.1 * i, "weighted": 1.0 + 0.1 * i}))
    summary = summarise(read_rows(tmp_path / "trials.csv"))
    naive, weighted = summary["s"]
    assert weighted["delta_vs_naive"] == pytest.approx((1.35 / 2.35) - 1)
    assert weighted["win_rate_vs_naive"] == 1.0
    # The better input has ψ 1.0: only weighted's first trial (ψ 1.0) is no worse than it.
    assert weighted["no_degradation"] == 1 / 8 and naive["no_degradation"] == 0.0
    assert weighted["p_vs_naive"] < 0.05
    assert weighted["ci_lo"] <= weighted["psi_mean"] <= weighted["ci_hi"]
    md = to_markdown(summary)
    assert "| weighted | 1.350 |" in md and md == to_markdown(summarise(read_rows(tmp_path / "trials.csv")))


def test_alignment_summary_counts_per_map_and_per_trial(tmp_path):
    """Three maps per trial (map 0 anchors): right, wrong and refused counted per map and per trial."""
    store = ResultStore(tmp_path, {})
    good = {
        "estimator": "sweep-v0",
        "merged": "1",
        "placed": "1;1;1",
        "align_confidence": "0.9;0.8",
        "align_error_m": "0.02;0.05",
        "align_error_deg": "0.3;0.1",
    }
    wrong = {**good, "align_error_m": "0.02;0.40"}  # one map 0.4 m off: the trial is a wrong accept
    refused = {**good, "placed": "1;1;0", "align_error_m": "0.02;nan", "align_error_deg": "0.3;nan"}
    alone = {
        **good,
        "merged": "0",
        "placed": "1;0;0",
        "align_error_m": "nan;nan",
        "align_error_deg": "nan;nan",
    }
    for i, a in enumerate([good, wrong, refused, alone]):
        store.add_trial(_rows(i, ALL, a))
    orb = {**good, "estimator": "orb-v0", "align_error_deg": "3.0;0.1"}
    store.add_trial(_rows(0, ALL, orb))  # the twin of trial 0, placed by another estimator
    rows = read_rows(tmp_path / "trials.csv")
    a = alignment_summary(rows)
    assert a["s / sweep-v0"] == {
        "estimator": "sweep-v0",
        "trials": 4,
        "maps": 8,
        "maps_right": 4 / 8,
        "maps_wrong": 1 / 8,
        "maps_refused": 3 / 8,
        "trials_right": 1 / 4,
        "trials_wrong": 1 / 4,
        "trials_refused": 2 / 4,
    }
    assert a["s / orb-v0"]["trials_wrong"] == 1.0 and a["s / orb-v0"]["maps_right"] == 0.5
    summary = summarise(rows)
    assert set(summary) == {"s / sweep-v0", "s / orb-v0"}
    md = to_markdown(summary, alignment=a)
    assert "| s / sweep-v0 | 4 | 8 | 50 % | 12 % | 38 % | 25 % | 25 % | 50 % |" in md
    assert "| s / orb-v0 | 1 | 2 | 50 % | 50 % | 0 % | 0 % | 100 % | 0 % |" in md
    assert "ψ, true poses |" in md
    # With true transforms there is nothing to count.
    assert alignment_summary(rows[:0]) == {}


def test_bootstrap_and_paired_test_edge_cases():
    lo, hi = bootstrap_ci(np.array([0.0, 10.0] * 10))
    assert 2 < lo < 5 < hi < 8
    assert paired_p_value(np.ones(5), np.ones(5)) == 1.0
    assert not math.isnan(paired_p_value(np.arange(6.0), np.arange(6.0) + [0, 0, 1, 0, 2, 1]))


def test_damaged_table_is_refused_before_any_work(tmp_path):
    store = ResultStore(tmp_path, {})
    store.add_trial(_rows(0, ALL))
    lines = (tmp_path / "trials.csv").read_text().splitlines()
    lines[2] = lines[2][: len(lines[2]) // 2]  # a row cut in the middle
    (tmp_path / "trials.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match="damaged"):
        ResultStore(tmp_path, {})


def test_incomplete_trials_are_dropped_and_rerun(tmp_path):
    store = ResultStore(tmp_path, {})
    store.add_trial(_rows(0, ALL))
    store.add_trial(_rows(1, {"naive": 2.0, "max": 1.0}))  # as if edited by hand
    with pytest.warns(UserWarning, match="dropping 1 incomplete trials.*s/w/1"):
        again = ResultStore(tmp_path, {})
    assert again.done == {"s/w/0"}
    again.add_trial(_rows(1, ALL))
    assert len(read_rows(tmp_path / "trials.csv")) == 2 * len(ALL)

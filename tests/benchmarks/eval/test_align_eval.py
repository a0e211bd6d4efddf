"""The labelled alignment set: its cases' geometry, the confidence fit, the threshold and the tally."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.bench import placement
from benchmarks.eval import align as ev
from benchmarks.eval.config import ALIGN_WORLDS, AlignEvalConfig
from mapping import ConfigError, Pose2
from merge.align import (
    CONFIDENCE_FEATURES,
    CONFIDENCE_MODELS,
    CONFIDENCE_SIGNS,
    ConfidenceModel,
    min_confidence_for,
    verify,
)
from tests.conftest import REAL_MAPS, room, run_cli


def test_the_parts_share_no_world_and_each_has_plain_and_lived_in_ones():
    cal, test = (set(ALIGN_WORLDS[p]) for p in ev.PARTS)
    assert not cal & test
    for part in (cal, test):
        assert {w.rsplit("-", 1)[1] for w in part} == {"v0", "v1"}
    jobs = ev.jobs(AlignEvalConfig(seeds_per_world=2))
    assert [j["index"] for j in jobs] == list(range(len(jobs)))
    for j in jobs:
        if j["kind"] == "sim":
            assert j["world"] in ALIGN_WORLDS[j["part"]]
    places = {j["group"]: j["part"] for j in jobs if j["kind"] in ("rigid", "window", "cross-slam")}
    for j in jobs:  # a real place lies in one part only, and refusal pairs stay inside it
        if j["kind"] == "cross-place":
            assert {places[p] for p in j["group"].split("+")} == {j["part"]}


def test_map_placement_recovers_a_rigid_drift():
    rng = np.random.default_rng(1)
    est = rng.uniform(-5, 5, (40, 2))
    truth = Pose2(2.0, -1.0, 0.4)
    m = truth.matrix()
    true = est @ m[:2, :2].T + m[:2, 2] + rng.normal(0, 1e-3, est.shape)
    got = placement.map_placement(true, est)
    assert got.x == pytest.approx(2.0, abs=2e-3) and got.yaw == pytest.approx(0.4, abs=1e-3)


def test_a_rigid_copy_is_where_its_truth_says():
    g = room()
    pose = Pose2(1.3, -0.7, 0.9)
    copy = ev.rigid_copy(g, pose)
    assert copy.shape != g.shape  # redrawn on a grid of its own frame
    assert ev.shared(g, copy, pose) > 0.9
    assert verify(g, copy, pose)["inlier_ratio"] > 0.95
    assert verify(g, copy, Pose2(1.3, -0.7, 0.7))["inlier_ratio"] < 0.8
    m, rad = placement.alignment_errors(copy, Pose2(1.3, -0.6, 0.9), pose)
    assert m == pytest.approx(0.1, abs=1e-9) and rad == pytest.approx(0.0, abs=1e-12)


def test_windows_overlap_or_lie_apart_as_asked():
    g = room()
    a, b = ev.window(g, 0.0, 0.6), ev.window(g, 0.4, 1.0)
    assert 0.2 < ev.shared(a, b, Pose2(0.0, 0.0, 0.0)) < 0.5
    a, b = ev.window(g, 0.0, 0.4), ev.window(g, 0.6, 1.0)
    assert ev.shared(a, b, Pose2(0.0, 0.0, 0.0)) == 0.0


def _row(features, correct, *, part="calibration", est="e", shared=0.5, refuse=False, conf=None):
    model = ConfidenceModel(0.0, (1.0, 0.0, 0.0, 0.0, 0.0), threshold=0.5)
    return {
        "part": part,
        "estimator": est,
        "kind": "sim",
        "case": "c",
        "features": list(features),
        "correct": correct,
        "must_refuse": refuse,
        "shared": shared,
        "confidence": float(model(np.array(features))) if conf is None else conf,
        "time_s": 1.0,
    }


def test_the_fit_recovers_a_logistic_law_and_keeps_the_signs():
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(600):
        x = rng.normal(0, 1, len(CONFIDENCE_FEATURES))
        p = 1 / (1 + math.exp(-(0.5 + 2.0 * x[0] - 1.5 * x[2])))
        rows.append(_row(x, bool(rng.random() < p)))
    m = ev.fit_confidence(rows, l2=0.01)
    assert m.intercept == pytest.approx(0.5, abs=0.4)
    assert m.weights[0] == pytest.approx(2.0, abs=0.5) and m.weights[2] == pytest.approx(-1.5, abs=0.5)
    for w, sign in zip(m.weights, CONFIDENCE_SIGNS, strict=True):
        assert w * sign >= 0
    # A law against a sign is held at zero, not learnt.
    flipped = [r | {"correct": not r["correct"]} for r in rows]
    assert ev.fit_confidence(flipped).weights[0] == 0.0


def test_each_confidence_version_is_refitted_on_its_own_estimators_only():
    """confidence-v1 learns sweep-v2's law, confidence-v0 its estimators' opposite one; a plug-in's
    rows are fitted on by none; each fit carries its threshold, its version's inlier prior and its
    ambiguity's form."""
    rng = np.random.default_rng(1)
    rows = []
    for est, sign in (
        ("sweep-v3", 1.0),
        ("sweep-v2", 1.0),
        ("sweep-v1", -1.0),
        ("orb-v0", -1.0),
        ("mine.py:f", 1.0),
    ):
        for _ in range(300):
            x = rng.normal(0, 1, len(CONFIDENCE_FEATURES))
            row = _row(x, bool(rng.random() < 1 / (1 + math.exp(-sign * 3.0 * x[0]))), est=est)
            rows.append(row | {"group": f"world-{len(rows) % 3}"})  # the ridge is chosen by group
    models = ev.refit(rows, ("sweep-v3", "sweep-v2", "sweep-v1", "orb-v0", "mine.py:f"))
    assert set(models) == {"confidence-v0", "confidence-v1", "confidence-v2"}
    assert models["confidence-v1"]["estimators"] == ["sweep-v2"]
    assert models["confidence-v2"]["estimators"] == ["sweep-v3"]
    assert (
        models["confidence-v2"]["fitted"]["log_ambiguity"]
        and not models["confidence-v1"]["fitted"]["log_ambiguity"]
    )
    assert models["confidence-v0"]["estimators"] == ["sweep-v1", "orb-v0"]
    assert models["confidence-v1"]["fitted"]["weights"][0] > 1.0  # sweep-v2's law
    assert models["confidence-v0"]["fitted"]["weights"][0] == 0.0  # against the sign: held at zero
    assert (
        models["confidence-v1"]["fitted"]["inlier_prior"] == CONFIDENCE_MODELS["confidence-v1"].inlier_prior
    )
    assert 0.0 < models["confidence-v1"]["fitted"]["threshold"] <= 1.0


def test_the_threshold_clears_every_wrong_case_and_the_tally_counts():
    rows = [
        _row([0] * 5, True, conf=0.95, shared=0.6),
        _row([0] * 5, True, conf=0.5, shared=0.6),
        _row([0] * 5, True, conf=0.8, shared=0.1),
        _row([0] * 5, False, conf=0.62),
        _row([0] * 5, False, conf=0.3, refuse=True),
        _row([0] * 5, None, conf=0.99),  # cross-SLAM: no truth, left out of the counts
    ]
    assert ev.choose_threshold(rows) == 0.63
    t = ev.tally(rows, 0.63)
    assert t["cases"] == 5 and t["must_refuse"] == 1 and t["correct_estimates"] == 3
    assert t["accepted"] == 2 and t["wrong_accepted"] == 0 and t["precision"] == 1.0
    assert t["recall"] == 2 / 4 and (t["correct_shared"], t["correct_shared_accepted"]) == (2, 1)
    assert ev.tally(rows, 0.6)["wrong_accepted"] == 1


def test_cross_slam_pairs_are_judged_both_ways():
    def cs(case, pose, conf=0.9):
        return {
            "kind": "cross-slam",
            "case": case,
            "estimator": "orb-v0",
            "part": "test",
            "pose": pose,
            "confidence": conf,
        }

    ab = Pose2(1.0, 0.5, 0.3)
    back = ab.inverse()
    below = min_confidence_for("orb-v0") - 0.01
    rows = [cs("a+b", list(ab)), cs("b+a", [back.x + 0.1, back.y, back.yaw], conf=below)]
    (r,) = ev.consistency(rows)  # each accepted at its estimator's own threshold
    assert r["case"] == "a+b" and r["accepted"] == [True, False]
    assert r["disagreement_m"] == pytest.approx(0.1, abs=1e-9) and r["disagreement_deg"] < 1e-9


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="seeds_per_world"):
        AlignEvalConfig(seeds_per_world=0)
    assert AlignEvalConfig().command() == "gridmerge eval align"
    assert AlignEvalConfig(estimators=("orb-v0",)).command() == "gridmerge eval align --estimator orb-v0"


@pytest.mark.skipif(not REAL_MAPS.is_dir(), reason="needs ../shared/real_maps")
def test_real_cases_are_labelled_and_estimated():
    """A real map's turned copy, its windows (overlapping, apart and touching), and a pair of
    different buildings, with orb-v0."""
    config = AlignEvalConfig(estimators=("orb-v0",))
    jobs = [j for j in ev.jobs(config) if j["group"] == "lfz_robot_navigation" and "karto" in j["names"][0]]
    rows = {r["kind"]: r for j in jobs if j["kind"] != "cross-slam" for r in ev.run_job(j)}
    assert set(rows) == {"rigid", "window", "window-apart", "window-touching"}
    assert rows["rigid"]["shared"] == 1.0 and rows["rigid"]["correct"] is True
    for kind in ("window-apart", "window-touching"):
        assert rows[kind]["must_refuse"] and rows[kind]["correct"] is False
    assert 0.0 < rows["window-touching"]["shared"] < ev.REFUSE_BELOW_SHARED  # they meet along the cut
    assert 0.02 < rows["window"]["shared"] < 1.0
    assert len(rows["rigid"]["features"]) == len(CONFIDENCE_FEATURES)
    untimed = lambda rows: [{k: v for k, v in r.items() if k != "time_s"} for r in rows]  # noqa: E731
    assert untimed(ev.run_job(jobs[0])) == untimed(ev.run_job(jobs[0]))  # the same turns and shifts


def test_cli_bad_options_are_one_line_before_any_work(tmp_path, capsys):
    code, out, err = run_cli(
        ["eval", "align", "--estimator", "sweep-v9", "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and out == "" and "unknown estimator 'sweep-v9'" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
    code, out, err = run_cli(["eval", "align", "--seeds-per-world", "0"], capsys)
    assert code == 2 and "Traceback" not in err
    code, out, err = run_cli(["eval", "align", "--help"], capsys)
    assert code == 0 and "calibration" in out and "--docs" in out

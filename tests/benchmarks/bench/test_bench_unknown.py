"""The benchmark with unknown poses: one trial per estimator, the same table however it is run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.cli import main
from merge import METHODS
from tests.benchmarks.bench.test_bench import bench, table

ARGS = ("--scenario", "unknown-poses-v2", "--no-rrd")  # the one in quick

# Under -n, the whole module goes with the other Ray tests to one worker: its Ray test compares with
# the module's fixture, which would otherwise be simulated again on a second worker.
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("unknown") / "w2"
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--preset", "smoke", *ARGS, "--out", str(out), "--workers", "2"])
    assert (exc.value.code or 0) == 0
    return out


def test_both_estimators_side_by_side_with_rates_and_true_poses(two_workers):
    rows = table(two_workers)
    assert len(rows) == 3 * 3 * len(METHODS)  # three simulations, three estimators, every rule
    names = {"sweep-v3", "sweep-v1", "orb-v0"}
    assert {r["estimator"] for r in rows} == names and {r["trial"].rsplit("/", 1)[1] for r in rows} == names
    for r in rows:
        placed = r["placed"].split(";")
        assert len(placed) == 3 and placed[0] == "1"
        assert len(r["align_confidence"].split(";")) == len(r["align_error_m"].split(";")) == 2
        assert r["merged"] == str(int(placed.count("1") >= 2))
    summary = (two_workers / "summary.md").read_text()
    for name in names:
        assert f"### unknown-poses-v2 / {name} (3 trials)" in summary
    assert "### Alignment, per estimator" in summary and "| unknown-poses-v2 / orb-v0 | 3 | 6 |" in summary
    assert "ψ, true poses |" in summary


def test_one_worker_and_a_rerun_give_the_same_table(two_workers, tmp_path, capsys):
    code, out, err = bench(capsys, *ARGS, "--out", str(tmp_path), "--workers", "1", "--json")
    assert code == 0, err
    assert table(tmp_path) == table(two_workers)
    code, out, err = bench(capsys, *ARGS, "--out", str(tmp_path), "--workers", "1", "--json")
    assert code == 0 and json.loads(out)["ran"] == 0  # resumed: every trial key, estimator and all, found
    assert table(tmp_path) == table(two_workers)


@pytest.mark.slow
def test_the_ray_executor_gives_the_same_table(two_workers, tmp_path, capsys):
    pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    code, out, err = bench(
        capsys, *ARGS, "--out", str(tmp_path), "--executor", "ray", "--workers", "2", "--json"
    )
    assert code == 0, err
    assert json.loads(out)["ran"] == 9
    assert table(tmp_path) == table(two_workers)

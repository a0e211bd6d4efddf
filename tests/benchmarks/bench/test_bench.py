"""``gridmerge bench`` end to end on the ``smoke`` preset: files, determinism, resume after a kill, Ray."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.bench.plots import COLOURS
from benchmarks.bench.results import TIMING_COLUMNS
from benchmarks.cli import main
from merge import METHODS

RERUN = Path(sys.executable).parent / "rerun"


def bench(capsys, *args: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--preset", "smoke", *args])
    out = capsys.readouterr()
    return exc.value.code or 0, out.out, out.err


def table(out_dir: Path) -> list[dict]:
    """trials.csv without the timing columns (which measure the machine, not the result)."""
    with (out_dir / "trials.csv").open(newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> Path:
    """One uninterrupted smoke run with two local workers and a recording."""
    out = tmp_path_factory.mktemp("bench") / "base"
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--preset", "smoke", "--out", str(out), "--workers", "2", "--record-trials", "2"])
    assert (exc.value.code or 0) == 0
    return out


def test_files_and_summary(baseline):
    rows = table(baseline)
    assert len(rows) == 3 * len(METHODS) and {r["method"] for r in rows} == set(METHODS)
    assert set(METHODS) == {"naive", "max", "weighted", "reject", "prune", "oracle"}
    assert set(COLOURS) == set(METHODS)  # every rule gets its colour in the figures
    summary = (baseline / "summary.md").read_text()
    assert "### hetero-pair-v0 (3 trials)" in summary and "| weighted |" in summary
    for png in ("psi_vs_noise_gap.png", "weighted_vs_oracle.png"):
        assert (baseline / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_recording_verifies_and_holds_the_entities(baseline):
    from rerun.chunk import RrdReader

    rrd = baseline / "bench.rrd"
    paths = {str(c.entity_path) for c in RrdReader(rrd).stream()}
    for entity in (
        "/bench/truth",
        "/bench/robot_0/map",
        "/bench/robot_1/quality",
        "/bench/merged/weighted",
        "/bench/psi/oracle",
    ):
        assert entity in paths, sorted(paths)
    check = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert check.returncode == 0, check.stderr


def test_rerun_resumes_and_one_worker_gives_the_same_table(baseline, tmp_path, capsys):
    code, _, err = bench(capsys, "--out", str(baseline), "--workers", "2", "--record-trials", "2")
    assert code == 0 and "3 finished trials reused, 0 run" in err
    code, _, _ = bench(capsys, "--out", str(tmp_path), "--workers", "1", "--no-rrd")
    assert code == 0
    assert table(tmp_path) == table(baseline)
    assert (tmp_path / "summary.md").read_bytes() == (baseline / "summary.md").read_bytes()


def test_kill_at_any_moment_then_resume(baseline, tmp_path):
    """SIGKILL the run once its first trial is written, rerun: no lost, no duplicated rows."""
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.cli",
        "bench",
        "--preset",
        "smoke",
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-rrd",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            csv_path = out / "trials.csv"
            if csv_path.exists() and len(csv_path.read_text().splitlines()) > 1:
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    partial = table(out)
    assert 0 < len(partial) < 3 * len(METHODS) and len(partial) % len(METHODS) == 0  # whole trials only
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert table(out) == table(baseline)


def test_fail_early(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    t0 = time.monotonic()
    code, _, err = bench(capsys, "--out", str(blocker / "out"))
    assert code == 2 and "not writable" in err and len(err.strip().splitlines()) == 1
    code, _, err = bench(capsys, "--out", str(tmp_path / "o"), "--scenario", "hetero-pair-v9")
    assert code == 2 and "homo-pair-v0" in err and "team4-v0" in err
    code, _, err = bench(capsys, "--out", str(tmp_path / "o2"), "--executor", "slurm")
    assert code == 2 and "unknown executor" in err
    assert time.monotonic() - t0 < 10  # refused before any simulation


def test_another_configuration_is_refused(baseline, capsys):
    code, _, err = bench(capsys, "--out", str(baseline), "--seed", "5")
    assert code == 2 and "another configuration" in err and "seed" in err


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
def test_ray_executor_gives_the_local_table(baseline, tmp_path, capsys):
    pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
    code, out, err = bench(
        capsys, "--out", str(tmp_path), "--executor", "ray", "--workers", "2", "--no-rrd", "--json"
    )
    assert code == 0, err
    assert json.loads(out)["ran"] == 3
    assert table(tmp_path) == table(baseline)


def test_another_quality_model_scores_the_maps_and_a_resume_must_use_it(baseline, tmp_path, capsys):
    """--model quality-v1 scores the same simulations: the rules that ignore quality merge the same
    maps, the scores differ, and bench.json pins the model and its bytes."""
    code, out, err = bench(capsys, "--out", str(tmp_path), "--model", "quality-v1", "--no-rrd", "--json")
    assert code == 0, err
    other, ours = table(tmp_path), table(baseline)
    assert [r["psi_masked_cells"] for r in other if r["method"] == "max"] == [
        r["psi_masked_cells"] for r in ours if r["method"] == "max"
    ]
    assert [r["input_quality"] for r in other] != [r["input_quality"] for r in ours]
    cfg = json.loads((tmp_path / "bench.json").read_text())
    assert cfg["model"] == "quality-v1" and len(cfg["model_sha256"]) == 64
    assert "model" not in json.loads((baseline / "bench.json").read_text())  # older results resume
    code, out, err = bench(capsys, "--out", str(tmp_path), "--no-rrd")  # the default model: refused
    assert code == 2 and "bench.json" in err and len(err.strip().splitlines()) == 1
    code, out, err = bench(capsys, "--out", str(tmp_path), "--model", "missing.pt", "--no-rrd")
    assert code == 2 and "missing.pt: model file does not exist" in err

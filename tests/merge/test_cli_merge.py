"""``gridmerge merge`` end to end: simulated pairs, transform files, refusal and bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapping import OccupancyGrid, Pose2, read_map, write_map
from merge import merge_maps, read_transforms
from quality import picture_distance

GRIDMERGE = [sys.executable, "-m", "benchmarks.cli"]


def run(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([*GRIDMERGE, *map(str, args)], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def sim_pair(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "run"
    r = run(
        "simulate", "--world", "office-v0", "--robots", "2", "--noise", "0.1,0.9", "--seed", "1", "--out", out
    )
    assert r.returncode == 0, r.stderr
    return out


def test_world_maps_keep_the_truth_grid_and_json(sim_pair, tmp_path):
    out = tmp_path / "m.yaml"
    r = run(
        "merge",
        sim_pair / "robot_0.world.yaml",
        sim_pair / "robot_1.world.yaml",
        "--method",
        "reject",
        "--truth",
        sim_pair / "ground_truth.yaml",
        "--out",
        out,
        "--json",
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    truth = read_map(sim_pair / "ground_truth.yaml")
    merged = read_map(out)
    assert merged.spec == truth.spec and out.with_suffix(".pgm").exists()
    assert d["transform"] == [0.0, 0.0, 0.0] and d["confidence"] is None
    assert sum(d["shares"].values()) == pytest.approx(1.0)
    assert all(0 <= q <= 1 for q in d["input_quality"].values())
    assert d["psi_vs_truth"]["masked"]["psi_cells"] > 0


def test_run_json_transform_matches_the_world_maps(sim_pair, tmp_path):
    names = [str(sim_pair / "robot_0.yaml"), str(sim_pair / "robot_1.yaml")]
    (pose,) = read_transforms(sim_pair / "run.json", names)
    doc = json.loads((sim_pair / "run.json").read_text())
    w0, w1 = (Pose2(*r["map_to_world"]) for r in doc["robots"])
    expected = w0.inverse().compose(w1)
    assert np.allclose(pose, expected)
    out = tmp_path / "t.yaml"
    r = run("merge", *names, "--method", "max", "--transform", sim_pair / "run.json", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    assert np.allclose(json.loads(r.stdout)["transform"], list(expected))
    # Placed in the world, the own-frame merge covers what the world-grid merge covers.
    world = merge_maps(
        [read_map(sim_pair / "robot_0.world.yaml"), read_map(sim_pair / "robot_1.world.yaml")], "max"
    )
    from mapping import resample_onto

    back = resample_onto(read_map(out), world.grid.spec, w0)
    agree = (back.known == world.grid.known).mean()
    assert agree > 0.97


def test_estimate_on_a_simulated_pair_matches_the_true_transform(sim_pair, tmp_path):
    """Two noise-free robots in one world: within 0.15 m and 2 degrees of the truth.

    With odometry drift (noise 0.2, same seed) the maps bend, the true start
    transform no longer fits them rigidly (its confidence is 0) and the
    estimate is refused rather than trusted.
    """
    d = tmp_path / "clean"
    # Dead-reckoning maps: at noise 0 they are exact, which is what this test of the estimator needs.
    # (graph-v0's maps of the same run are refused today: inlier ratio 0.70, confidence 0; the
    # alignment issue recalibrates the confidence on SLAM maps.)
    r = run(
        "simulate", "--world", "office-v0", "--robots", "2", "--noise", "0.0", "--seed", "3",
        "--mapper", "odometry-v0", "--out", d,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    names = [d / "robot_0.yaml", d / "robot_1.yaml"]
    r = run("merge", *names, "--method", "max", "--estimate", "--out", tmp_path / "e.yaml", "--json")
    if r.returncode == 3:
        pytest.fail(f"refused a simulated pair: {r.stderr}")
    assert r.returncode == 0, r.stderr
    est = Pose2(*json.loads(r.stdout)["transform"])
    (true,) = read_transforms(d / "run.json", [str(n) for n in names])
    b = read_map(names[1])
    c = b.cell_to_world(np.argwhere(b.known).mean(axis=0) + 0.5)
    pe, pt = est.matrix() @ [*c, 1.0], true.matrix() @ [*c, 1.0]
    assert math.hypot(*(pe[:2] - pt[:2])) < 0.15
    assert math.degrees(abs(est.yaw - true.yaw)) < 2.0


def test_non_overlapping_maps_are_refused_with_exit_3(tmp_path):
    """Two halves of one irregular place that share nothing. (A perfect lattice of walls, this test's
    first map, can be accepted: every lattice shift explains the walls as well; see docs/merge.md.)"""
    rng = np.random.default_rng(0)
    lo = np.full((120, 120), -5.0, np.float32)
    for _ in range(14):  # walls of random length and place, so that no shift repeats the layout
        r, c, n = rng.integers(0, 120), rng.integers(0, 120), rng.integers(10, 50)
        if rng.random() < 0.5:
            lo[r, c : c + n] = 5.0
        else:
            lo[r : r + n, c] = 5.0
    a = OccupancyGrid(lo[:, :60], 0.05)
    write_map(a, tmp_path / "a.yaml")
    write_map(OccupancyGrid(np.rot90(lo[:, 60:]).copy(), 0.05), tmp_path / "b.yaml")
    out = tmp_path / "m.yaml"
    r = run("merge", tmp_path / "a.yaml", tmp_path / "b.yaml", "--estimate", "--method", "max", "--out", out)
    assert r.returncode == 3, (r.returncode, r.stdout, r.stderr)
    assert "refused" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and not out.with_suffix(".pgm").exists()


def test_different_resolutions_are_resampled_to_the_finest(tmp_path):
    lo = np.full((40, 40), -5.0, np.float32)
    lo[10, :] = 5.0
    write_map(OccupancyGrid(lo, 0.05), tmp_path / "fine.yaml")
    write_map(OccupancyGrid(lo[::2, ::2].copy(), 0.1), tmp_path / "coarse.yaml")
    r = run(
        "merge",
        tmp_path / "fine.yaml",
        tmp_path / "coarse.yaml",
        "--method",
        "max",
        "--out",
        tmp_path / "m.yaml",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["resolution_m"] == 0.05 and d["resampled"] == [str(tmp_path / "coarse.yaml")]
    assert "resampled" in r.stderr
    assert read_map(tmp_path / "m.yaml").resolution_m == 0.05


@pytest.mark.parametrize(
    "case, content, message",
    [
        ("bad_json", "{not json", "not valid JSON"),
        ("missing_key", '{"x": 1, "y": 2}', "a pose must be"),
        ("nan", '{"x": 1, "y": 2, "yaw": NaN}', "finite"),
        ("too_many", '[{"x": 1, "y": 2, "yaw": 0}, {"x": 1, "y": 2, "yaw": 0}]', "2 pose(s) for 2 maps"),
        ("far_apart", '{"x": 1e9, "y": 0, "yaw": 0}', "do the transforms put the maps that far apart"),
    ],
)
def test_bad_transform_files_exit_2(tmp_path, case, content, message):
    lo = np.full((20, 20), -5.0, np.float32)
    lo[5] = 5.0
    write_map(OccupancyGrid(lo, 0.05), tmp_path / "a.yaml")
    t = tmp_path / f"{case}.json"
    t.write_text(content)
    out = tmp_path / "m.yaml"
    r = run(
        "merge", tmp_path / "a.yaml", tmp_path / "a.yaml", "--transform", t, "--method", "max", "--out", out
    )
    assert r.returncode == 2 and message in r.stderr and str(t) in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_bad_inputs_exit_2(tmp_path):
    lo = np.full((20, 20), -5.0, np.float32)
    lo[5] = 5.0
    write_map(OccupancyGrid(lo, 0.05), tmp_path / "a.yaml")
    write_map(OccupancyGrid(np.zeros((20, 20), np.float32), 0.05), tmp_path / "empty.yaml")
    a, out = tmp_path / "a.yaml", tmp_path / "m.yaml"
    cases = [
        (["merge", a, tmp_path / "empty.yaml", "--method", "max", "--out", out], "no known cell"),
        (["merge", a, a, "--method", "oracle", "--out", out], "needs --truth"),
        (["merge", a, a, "--method", "avg", "--out", out], "valid: naive"),
        (["merge", a, tmp_path / "nope.yaml", "--out", out], "nope.yaml"),
        (["merge", a, a, "--estimate", "--transform", a, "--out", out], "not both"),
        (["merge", a, "--out", out], "at least two maps"),
    ]
    for args, message in cases:
        r = run(*args)
        assert r.returncode == 2 and message in r.stderr, (args, r.returncode, r.stderr)
        assert "Traceback" not in r.stderr and not out.exists()


@pytest.mark.slow
def test_weighted_and_reject_beat_naive_and_max_on_very_different_pairs(tmp_path):
    """--noise 0.1,0.9 over five seeds: mean ψ (masked to observed cells) against the truth."""
    psi = {m: [] for m in ("naive", "max", "weighted", "reject")}
    for seed in (1, 2, 3, 4, 5):
        d = tmp_path / f"s{seed}"
        r = run(
            "simulate",
            "--world",
            "office-v0",
            "--robots",
            "2",
            "--noise",
            "0.1,0.9",
            "--seed",
            seed,
            "--mapper",
            "odometry-v0",  # the figures of docs/merge.md are on dead-reckoning maps
            "--out",
            d,
        )
        assert r.returncode == 0, r.stderr
        truth = read_map(d / "ground_truth.yaml")
        grids = [read_map(d / f"robot_{k}.world.yaml") for k in (0, 1)]
        observed = grids[0].known | grids[1].known
        for m in psi:
            psi[m].append(picture_distance(truth, merge_maps(grids, m).grid, mask=observed).psi_cells)
    mean = {m: float(np.mean(v)) for m, v in psi.items()}
    print("mean masked psi (cells):", mean)
    for m in ("weighted", "reject"):
        assert mean[m] < mean["naive"] and mean[m] < mean["max"], mean
    assert mean["weighted"] <= 0.9 * mean["naive"], mean


def test_recording_holds_inputs_heatmaps_and_merge(sim_pair, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "m.rrd"
    r = run(
        "merge",
        sim_pair / "robot_0.world.yaml",
        sim_pair / "robot_1.world.yaml",
        "--method",
        "max",
        "--out",
        tmp_path / "m.yaml",
        "--rrd",
        rrd,
    )
    assert r.returncode == 0, r.stderr
    paths = {str(c.entity_path) for c in RrdReader(rrd).stream()}
    for entity in (
        "/merge/inputs/0",
        "/merge/inputs/1",
        "/merge/heatmaps/0",
        "/merge/heatmaps/1",
        "/merge/merged",
    ):
        assert entity in paths, sorted(paths)
    verify = subprocess.run(
        [str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)], capture_output=True
    )
    assert verify.returncode == 0

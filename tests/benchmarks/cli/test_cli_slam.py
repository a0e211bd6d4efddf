"""``gridmerge slam`` and ``gridmerge eval slam`` on a small CARMEN log made here."""

from __future__ import annotations

import json
import math

import numpy as np

from tests.conftest import run_cli


def _log(path, n: int = 40) -> None:
    """A robot driving 2 m along the middle of a 6 m x 4 m room: FLASER lines with exact odometry."""
    lines = []
    angles = -math.pi / 2 + np.arange(180) * (math.pi / 180)
    c, s = np.cos(angles), np.sin(angles)
    for k in range(n):
        x = 0.05 * k
        with np.errstate(divide="ignore"):  # distance to the walls x = -1, x = 5, y = -2, y = 2
            tx = np.where(c > 0, (5.0 - x) / c, np.where(c < 0, (-1.0 - x) / c, np.inf))
            ty = np.where(s > 0, 2.0 / s, np.where(s < 0, -2.0 / s, np.inf))
        r = np.minimum(tx, ty)
        pose = f"{x:.3f} 0 0 {x:.3f} 0 0"
        lines.append(f"FLASER 180 {' '.join(f'{v:.3f}' for v in r)} {pose} {100 + 0.1 * k:.6f} host 0\n")
    path.write_text("".join(lines))


def test_slam_writes_the_map_and_one_pose_per_scan(tmp_path, capsys):
    log = tmp_path / "corridor.clf"
    _log(log)
    code, out, err = run_cli(["slam", str(log), "--out", str(tmp_path / "o"), "--json"], capsys)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["scans"] == 40 and summary["mapper"] == "graph-v3" and summary["keyframes"] >= 5
    rows = (tmp_path / "o" / "trajectory.csv").read_text().splitlines()
    assert rows[0] == "timestamp,x,y,yaw" and len(rows) == 41
    last = [float(v) for v in rows[-1].split(",")]
    assert abs(last[1] - 0.05 * 39) < 0.05 and abs(last[2]) < 0.05  # along the corridor
    assert (tmp_path / "o" / "map.yaml").is_file() and (tmp_path / "o" / "map.pgm").is_file()
    # Scoring the trajectory against relations made from the same odometry: no error.
    rel = tmp_path / "rel.txt"
    rel.write_text("100.000000 101.000000 0.5 0 0 0 0 0\n100.500000 103.900000 1.7 0 0 0 0 0\n")
    code, out, err = run_cli(
        [
            "eval",
            "slam",
            str(log),
            str(rel),
            "--trajectory",
            str(tmp_path / "o" / "trajectory.csv"),
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    figures = json.loads(out)
    assert figures["relations"] == 2 and figures["translation_m"]["mean"] < 0.05


def test_a_malformed_log_line_is_exit_2_with_its_number_and_no_output(tmp_path, capsys):
    log = tmp_path / "bad.clf"
    _log(log, 3)
    log.write_text(log.read_text() + "FLASER 2 1.0 zz 0 0 0 0 0 0 1.0 host 0\n")
    code, _, err = run_cli(["slam", str(log), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "line 4" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
    code, _, err = run_cli(["slam", str(log), "--out", str(tmp_path / "o"), "--mapper", "graph-v9"], capsys)
    valid = "odometry-v0, scan-match-v0, graph-v0, scan-match-v1, graph-v1, scan-match-v2, graph-v2, graph-v3"
    assert code == 2 and f"valid: {valid}" in err


def test_set_replaces_slam_settings_and_bad_ones_are_exit_2_before_any_output(tmp_path, capsys):
    log = tmp_path / "corridor.clf"
    _log(log)
    args = ["slam", str(log), "--out", str(tmp_path / "o"), "--json", "--mapper", "graph-v0"]
    code, out, err = run_cli([*args, "--set", "motion_cost=0.1", "--set", "max_points=60"], capsys)
    assert code == 0, err
    config = json.loads(out)["config"]
    assert (config["motion_cost"], config["max_points"], config["keyframe_distance_m"]) == (0.1, 60, 0.2)
    for bad, says in [
        ("motion_cost", "KEY=VALUE"),
        ("motion_costs=1", "did you mean 'motion_cost'"),
        ("max_points=8.5", "max_points takes int"),
        ("motion_cost=-1", "motion_cost must be >= 0"),
    ]:
        out_dir = tmp_path / f"bad{len(says)}"
        code, _, err = run_cli(["slam", str(log), "--out", str(out_dir), "--set", bad], capsys)
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, (bad, err)
        assert not out_dir.exists()

"""``gridmerge simulate`` and the rerun recording module: outputs, recordings, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapping import OccupancyGrid, write_map
from tests.conftest import run_cli

RERUN = Path(sys.executable).parent / "rerun"


def test_simulate_writes_the_run_and_a_recording(tmp_path, capsys):
    out, rrd = tmp_path / "run", tmp_path / "rec" / "run.rrd"
    code, stdout, err = run_cli(
        [
            "simulate",
            "--world",
            "maze-v0",
            "--robots",
            "2",
            "--noise",
            "0.1,0.9",
            "--seed",
            "4",
            "--duration",
            "6",
            "--resolution",
            "0.1",
            "--out",
            str(out),
            "--rrd",
            str(rrd),
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert [r["noise_level"] for r in summary["robots"]] == [0.1, 0.9]
    names = {p.name for p in out.iterdir()}
    for k in (0, 1):
        assert {
            f"robot_{k}.pgm",
            f"robot_{k}.yaml",
            f"robot_{k}.world.pgm",
            f"robot_{k}.world.yaml",
            f"robot_{k}.trajectory.csv",
        } <= names
    assert {"ground_truth.pgm", "ground_truth.yaml", "run.json"} <= names
    run_json = json.loads((out / "run.json").read_text())
    assert run_json["world"] == {
        "id": "maze-v0",
        "seed": 0,
        "source": "procedural",
        "people": 0,
        "glass_panes": 0,
    }
    assert "pymunk" in run_json["versions"] and len(run_json["robots"]) == 2
    # The recording: complete (renamed into place), readable, with the documented entities.
    assert rrd.exists() and not list(rrd.parent.glob(".*.tmp"))
    from rerun.chunk import RrdReader

    paths = {str(chunk.entity_path) for chunk in RrdReader(rrd).stream()}
    for entity in (
        "/world/geometry",
        "/world/truth",
        "/robots/robot_0/map",
        "/robots/robot_1/scan",
        "/robots/robot_0/path/true",
        "/robots/robot_0/path/est",
        "/robots/robot_1/pose/true",
    ):
        assert entity in paths, (entity, sorted(paths))
    if RERUN.exists():
        check = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True)
        assert check.returncode == 0, check.stderr


def test_recording_of_a_lived_in_world_shows_its_glass(tmp_path, capsys):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "run.rrd"
    code, _, err = run_cli(
        [
            "simulate",
            "--world",
            "office-v1",
            "--robots",
            "1",
            "--duration",
            "3",
            "--mapper",
            "odometry-v0",
            "--out",
            str(tmp_path / "run"),
            "--rrd",
            str(rrd),
        ],
        capsys,
    )
    assert code == 0, err
    paths = {str(chunk.entity_path) for chunk in RrdReader(rrd).stream()}
    assert {"/world/glass", "/world/geometry"} <= paths


def test_recorder_leaves_nothing_on_failure(tmp_path):
    from benchmarks.bench.recording import Recorder

    target = tmp_path / "x.rrd"
    with pytest.raises(RuntimeError), Recorder(target) as rec:
        rec.set_time(1.0)
        rec.log_points("a", np.zeros((2, 2)))
        raise RuntimeError("boom")
    assert not any(tmp_path.iterdir())


def test_log_grid_places_the_map_the_right_way_up(tmp_path):
    from benchmarks.bench.recording import grid_transform

    g = OccupancyGrid.from_trinary(np.zeros((10, 20)), 0.5, (1.0, 2.0, 0.0))
    t = grid_transform(g)
    # Image pixel (0, 0) is the grid's top-left corner, world (1, 2 + 10 * 0.5) = (1, 7): view (1, -7).
    assert np.allclose(np.asarray(t.translation.as_arrow_array().to_pylist()[0])[:2], [1.0, -7.0])


def _err_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--world", "nowhere-v9"], "valid: cave-v0, cave-v1, maze-v0, office-v0, office-v1"),
        (["--noise", "1.5"], "[0, 1]"),
        (["--noise", "-0.1"], "[0, 1]"),
        (["--noise", "0.1,0.2,0.3", "--robots", "2"], "3 levels for 2 robots"),
        (["--noise", "abc"], "--noise"),
        (["--robots", "400", "--world", "maze-v0"], "can hold only"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, args, needle):
    code, _, err = run_cli(["simulate", "--out", str(tmp_path / "o"), "--duration", "1", *args], capsys)
    assert code == 2
    assert needle in _err_line(err)
    assert not any((tmp_path / "o").glob("*.yaml")) if (tmp_path / "o").exists() else True


def test_world_image_without_walls(tmp_path, capsys):
    write_map(OccupancyGrid.from_trinary(np.zeros((30, 30)), 0.05), tmp_path / "blank.yaml")
    code, _, err = run_cli(
        ["simulate", "--world", str(tmp_path / "blank.yaml"), "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and "no walls" in _err_line(err)


def test_unwritable_out_is_refused_before_simulating(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_cli(["simulate", "--out", str(blocker / "sub"), "--duration", "3600"], capsys)
    assert code == 2 and "not writable" in _err_line(err)

"""``gridmerge info`` / ``metric``: results on real maps and one-line errors with exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks.perf.psi import psi_scipy
from mapping import OccupancyGrid, write_map
from mapping.io import encode_pgm
from tests.conftest import load_real, run_cli


def run_ok(argv, capsys):
    code, out, err = run_cli(argv, capsys)
    assert code == 0, err
    return out


NAV2 = "turtlebot3_world/turtlebot3_world.yaml"


def test_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "benchmarks.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "metric" in out.stdout and "info" in out.stdout


def test_info_json(real_maps_dir, capsys):
    info = json.loads(run_ok(["info", str(real_maps_dir / NAV2), "--json"], capsys))
    assert (info["width"], info["height"], info["resolution_m"]) == (384, 384, 0.05)
    assert 0 < info["occupied"] < info["known"] <= 1


def test_metric_on_itself_is_zero(real_maps_dir, capsys):
    path = str(real_maps_dir / NAV2)
    assert json.loads(run_ok(["metric", path, path, "--json"], capsys))["psi_cells"] == 0.0


def test_metric_against_shifted_copy_matches_independent_computation(real_maps_dir, tmp_path, capsys):
    truth = load_real(real_maps_dir / NAV2)
    shifted = truth.with_logodds(np.roll(truth.logodds, (3, -2), axis=(0, 1)))
    write_map(shifted, tmp_path / "shifted.yaml")
    got = json.loads(
        run_ok(["metric", str(real_maps_dir / NAV2), str(tmp_path / "shifted.yaml"), "--json"], capsys)
    )
    expected = psi_scipy(truth, shifted)  # an independent L1 distance transform
    assert got["psi_cells"] == pytest.approx(expected, rel=1e-6)
    assert got["psi_cells"] > 1.0 and not got["resampled"]


def test_metric_resamples_other_grids_through_origins(real_maps_dir, tmp_path, capsys):
    truth = load_real(real_maps_dir / NAV2)
    # The same map, cropped: a different grid but the same world content.
    crop = OccupancyGrid(
        truth.logodds[100:300, 50:350], 0.05, truth.cell_to_world(np.array([100.0, 50.0])).tolist() + [0.0]
    )
    write_map(crop, tmp_path / "crop.yaml")
    got = json.loads(
        run_ok(["metric", str(real_maps_dir / NAV2), str(tmp_path / "crop.yaml"), "--json"], capsys)
    )
    assert got["resampled"]
    assert got["occupied_test_to_true"] == 0.0


def _write(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


BAD_CASES = {
    "truncated_pgm": ("m.pgm", b"P5\n10 10\n255\n" + bytes(20), "truncated PGM"),
    "wrong_magic": ("m.pgm", b"P6\n2 2\n255\n" + bytes(12), "not a PGM or PNG"),
    "no_resolution": ("m.yaml", b"image: ok.pgm\norigin: [0, 0, 0]\n", "no 'resolution'"),
    "negative_resolution": (
        "m.yaml",
        b"image: ok.pgm\nresolution: -1\norigin: [0, 0, 0]\n",
        "resolution must be > 0",
    ),
    "missing_image": (
        "m.yaml",
        b"image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        "image file not found",
    ),
    "mismatch": ("m.yaml", b"image: res.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "image/YAML mismatch"),
    "nan_origin": ("m.yaml", b"image: ok.pgm\nresolution: 0.05\norigin: [.nan, 0, 0]\n", "origin"),
    "missing_yaml": ("absent.yaml", None, "not found"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys):
    name, data, match = BAD_CASES[case]
    _write(tmp_path, "ok.pgm", encode_pgm(np.full((4, 4), 254, np.uint8)))
    _write(
        tmp_path, "res.pgm", encode_pgm(np.full((4, 4), 254, np.uint8), "CREATOR: map_saver.cpp 0.100 m/pix")
    )
    path = tmp_path / name if data is None else _write(tmp_path, name, data)
    argv = ["info", str(path)] + (["--resolution", "0.05"] if name.endswith(".pgm") else [])
    code, out, err = run_cli(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and match in lines[0] and name.split(".")[0] in lines[0], err
    assert "Traceback" not in err and out == ""


def test_map_over_cell_limit(real_maps_dir, capsys):
    code, _, err = run_cli(["info", str(real_maps_dir / NAV2), "--max-cells", "1000"], capsys)
    assert code == 2 and "over the limit of 1,000" in err


def test_image_without_yaml_needs_resolution(real_maps_dir, capsys):
    code, _, err = run_cli(["info", str(real_maps_dir / "willow_garage" / "willow-full.pgm")], capsys)
    assert code == 2 and "--resolution" in err
    info = json.loads(
        run_ok(
            [
                "info",
                str(real_maps_dir / "willow_garage" / "willow-full.pgm"),
                "--resolution",
                "0.1",
                "--json",
            ],
            capsys,
        )
    )
    assert info["width"] == 584


def test_console_script_subprocess(real_maps_dir, tmp_path):
    """The installed entry point, end to end, with a relocated-image warning on stderr."""
    exe = shutil.which("gridmerge", path=str(Path(sys.executable).parent))
    assert exe, "the gridmerge console script is installed beside the interpreter"
    out = subprocess.run(
        [exe, "info", str(real_maps_dir / "whill_nus_lab" / "gmapping.yaml")], capture_output=True, text=True
    )
    assert out.returncode == 0 and "warning" in out.stderr and "384 x 384" in out.stdout
    bad = subprocess.run(
        [exe, "metric", str(tmp_path / "x.yaml"), str(tmp_path / "y.yaml")], capture_output=True, text=True
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1

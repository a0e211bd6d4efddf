"""score(): the overall score, the region map, heatmaps, resolutions, and rotation stability on a real map."""

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from benchmarks.eval.quality import TURNS_DEG
from mapping import OccupancyGrid, resample, turned, write_map
from quality import QualityReport, load_model, score, true_region_quality
from quality.score import heatmap_rgb, write_heatmap
from tests.conftest import REAL_MAPS, load_real


@pytest.fixture(scope="module")
def real_map():
    path = REAL_MAPS / "whill_nus_lab" / "cartographer.yaml"
    if not path.is_file():
        pytest.skip(f"real maps not available at {REAL_MAPS}")
    return load_real(path)


def test_report_contract(real_map):
    r = score(real_map)
    assert isinstance(r, QualityReport) and 0.0 <= r.score <= 1.0 and r.fragments > 50
    assert r.region.shape == real_map.shape and r.region.dtype == np.float32
    covered = np.isfinite(r.region)
    assert covered.any() and not covered.all()
    assert np.nanmin(r.region) >= 0.0 and np.nanmax(r.region) <= 1.0
    # The score pools 16 turned views; the map's own lattice alone (the seed's figure) is close.
    assert r.lattice_score == pytest.approx(float(r.fragment_good.mean()))
    assert abs(r.score - r.lattice_score) < 0.05 and r.as_dict()["lattice_score"] == r.lattice_score
    assert len(r.fragment_good) == len(r.positions) == r.fragments
    assert not covered[~real_map.known].all()


def test_no_qualifying_fragment_gives_none():
    g = OccupancyGrid.from_trinary(np.zeros((100, 100)), 0.05)  # all free, no wall: nothing to judge
    r = score(g)
    assert r.score is None and r.lattice_score is None and r.fragments == 0 and np.isnan(r.region).all()
    assert "no fragment qualifies" in r.as_dict()["message"]


def test_rotation_by_90_degrees_is_stable(real_map):
    base = score(real_map)
    for k in (1, 2, 3):
        turned = OccupancyGrid(np.rot90(real_map.logodds, k), real_map.resolution_m)
        r = score(turned)
        assert abs(r.score - base.score) <= 0.01, k
        # The region map turns with the map.
        np.testing.assert_allclose(np.rot90(base.region, k), r.region, atol=1e-5)


#: Real maps from three SLAM systems and two robots (0.05 m), for the any-angle check.
TURN_MAPS = (
    "whill_nus_lab/cartographer.yaml",
    "turtlebot3_world/map.yaml",
    "lfz_robot_navigation/karto.yaml",
)


@pytest.mark.parametrize("name", TURN_MAPS)
def test_rotation_by_any_angle_is_stable(name):
    path = REAL_MAPS / name
    if not path.is_file():
        pytest.skip(f"real maps not available at {REAL_MAPS}")
    grid = load_real(path)
    base = score(grid).score
    for deg in TURNS_DEG:
        assert abs(score(turned(grid, math.radians(deg))).score - base) <= 0.03, deg


def test_resolution_is_brought_to_the_models(real_map):
    fine = resample(real_map, 0.025)
    r = score(fine)
    assert r.region.shape == fine.shape and r.resolution_m == 0.05
    assert abs(r.score - score(real_map).score) < 0.05


def test_heatmap_png(tmp_path, real_map):
    r = score(real_map)
    rgb = heatmap_rgb(real_map, r.region)
    assert rgb.shape == (*real_map.shape, 3) and rgb.dtype == np.uint8
    # Unknown cells grey; covered free cells are a green/red tint (never grey).
    top_first = real_map.known[::-1]
    assert (rgb[~top_first] == 150).all()
    p = write_heatmap(tmp_path / "h.png", real_map, r)
    back = cv2.imread(str(p), cv2.IMREAD_COLOR)
    assert back.shape == rgb.shape


def test_true_region_quality_of_truth_is_all_good(real_map):
    region = true_region_quality(real_map, real_map)
    assert np.nanmin(region) == 1.0 and np.isfinite(region).sum() > 0


def test_cli_score_json_and_heatmap(tmp_path, real_map):
    yaml_path = tmp_path / "m.yaml"
    write_map(real_map, yaml_path)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks.cli",
            "score",
            str(yaml_path),
            "--json",
            "--heatmap",
            str(tmp_path / "h.png"),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    doc = json.loads(out.stdout)
    assert 0 <= doc["score"] <= 1 and doc["fragments"] > 0 and (tmp_path / "h.png").is_file()
    empty = tmp_path / "e.yaml"
    write_map(OccupancyGrid.from_trinary(np.full((50, 50), -1), 0.05), empty)
    doc = json.loads(
        subprocess.run(
            [sys.executable, "-m", "benchmarks.cli", "score", str(empty), "--json"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    assert doc["score"] is None and doc["fragments"] == 0 and doc["message"]


def test_explicit_model_argument(real_map):
    m = load_model()
    assert score(real_map, model=m).score == score(real_map, model=m.path).score


def test_quarter_turn_invariant_model_judges_each_view_once(monkeypatch):
    """quality-v1 judges a view once for its four quarter turns: the same score and region as all 16."""
    import torch

    from quality.model import QualityModel
    from quality.net import QualityNetP4

    rng = np.random.default_rng(0)
    cls = np.zeros((180, 150), np.int16)  # free rooms with walls, some speckle and an unknown corner
    cls[::30, :] = cls[:, ::30] = 100
    cls[rng.random(cls.shape) < 0.03] = 100
    cls[:40, :50] = -1
    grid = OccupancyGrid.from_trinary(cls, 0.05)
    model = QualityModel(QualityNetP4(torch.Generator().manual_seed(0)).eval())
    calls = []
    real_pass = score.__globals__["_lattice_good"]
    monkeypatch.setitem(score.__globals__, "_lattice_good", lambda *a: calls.append(1) or real_pass(*a))
    once = score(grid, model=model)
    monkeypatch.setattr(QualityNetP4, "quarter_turn_invariant", False)
    all_16 = score(grid, model=model)
    assert len(calls) == 5 + 17  # dense passes: 4 views and the own lattice, then 16 views and it
    assert once.fragments > 100 and np.isfinite(once.region).mean() > 0.5
    assert once.score == pytest.approx(all_16.score, abs=1e-6)
    np.testing.assert_allclose(once.region, all_16.region, atol=1e-5)

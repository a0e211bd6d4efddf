"""score() on small synthetic maps: clean against noisy, the report, lattice P(good), heatmap colours."""

import cv2
import numpy as np
import pytest

from mapping import OccupancyGrid, OutputError
from quality import load_model, score
from quality.fragments import extract, qualifying_windows
from quality.net import batched_good_prob
from quality.score import (
    GOOD_RGB,
    POOR_RGB,
    UNKNOWN_GREY,
    VIEW_TURNS_DEG,
    QualityReport,
    heatmap_rgb,
    lattice_good,
    write_heatmap,
)


def rooms(shape=(96, 96), pitch=16):
    r, c = np.indices(shape)
    return np.where((r % pitch == 0) | (c % pitch == 0), 100, 0)


@pytest.fixture(scope="module")
def clean_and_noisy():
    clean = rooms()
    noisy = clean.copy()
    rng = np.random.default_rng(0)
    noisy[(rng.random(noisy.shape) < 0.12) & (noisy == 0)] = 100  # speckle in free space
    noisy[(rng.random(noisy.shape) < 0.4) & (clean == 100)] = 0  # holes in the walls
    return OccupancyGrid.from_trinary(clean, 0.05), OccupancyGrid.from_trinary(noisy, 0.05)


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_a_clean_map_scores_above_a_noisy_one(clean_and_noisy, model):
    clean, noisy = (score(g, model=model) for g in clean_and_noisy)
    assert clean.score > noisy.score + 0.2
    assert clean.lattice_score > noisy.lattice_score
    assert np.nanmean(clean.region) > np.nanmean(noisy.region)
    assert clean.as_dict()["poor_fragments"] <= noisy.as_dict()["poor_fragments"]


def test_view_turns_are_sixteen_orientations_none_the_maps_own():
    """score's docstring: 4 turns, each in its 4 quarter turns, 22.5 degrees apart, never 0."""
    turns = sorted((t + 90 * k) % 360 for t in VIEW_TURNS_DEG for k in range(4))
    assert VIEW_TURNS_DEG == (11.25, 33.75, 56.25, 78.75)
    np.testing.assert_allclose(np.diff(turns), 22.5)
    assert all(t % 90 for t in turns)


def test_quarter_turned_windows_are_the_turned_maps_windows(clean_and_noisy):
    """score() turns a view's qualifying windows with np.rot90 instead of filtering each quarter turn."""
    g = clean_and_noisy[1]
    windows = qualifying_windows(g)
    for k in (1, 2, 3):
        turned = g.with_logodds(np.rot90(g.logodds, k))
        np.testing.assert_array_equal(np.rot90(windows, k), qualifying_windows(turned))


def test_lattice_good_is_the_networks_p_good_of_each_qualifying_fragment(clean_and_noisy, model):
    g = clean_and_noisy[1]
    pos, good = lattice_good(model, g)
    assert len(pos) > 0 and good.dtype == np.float32 and (pos % 8 == 0).all()
    np.testing.assert_allclose(good, batched_good_prob(model.net, extract(g.prob, pos)), atol=1e-4)
    empty = OccupancyGrid.from_trinary(np.full((40, 40), -1), 0.05)
    pos, good = lattice_good(model, empty)
    assert pos.shape[0] == 0 and good.shape == (0,) and good.dtype == np.float32


def test_report_fields(clean_and_noisy, model):
    g = clean_and_noisy[1]
    r = score(g, model=model)
    d = r.as_dict()
    assert d["score"] == r.score and d["fragments"] == r.fragments == len(r.positions)
    assert d["scored_resolution_m"] == 0.05 and "message" not in d
    assert d["covered_cells"] == int(np.isfinite(r.region).sum()) > 0
    assert d["poor_fragments"] == int((r.fragment_good < 0.5).sum())
    assert r.lattice_score == pytest.approx(float(np.mean(r.fragment_good.astype(np.float64))))
    none = QualityReport(None, 0, np.full((2, 2), np.nan, np.float32), 0.05, np.zeros(0), np.zeros((0, 2)))
    assert none.lattice_score is None and none.as_dict()["covered_cells"] == 0
    assert none.as_dict()["message"] == (
        "no fragment qualifies: none of the 32x32-cell windows has enough known and occupied cells "
        "(>= 40 % known, >= 2.5 % occupied)"
    )
    # A fragment is poor below P(good) 0.5; exactly 0.5 is not poor.
    three = QualityReport(
        0.5, 3, np.zeros((2, 2), np.float32), 0.05, np.array([0.2, 0.5, 0.7]), np.zeros((3, 2))
    )
    assert three.as_dict()["poor_fragments"] == 1 and three.as_dict()["covered_cells"] == 4


def test_heatmap_colours():
    """Seed Figures 1 and 6: green good, red poor; walls darker (0.35); uncovered black/white; unknown grey"""
    assert GOOD_RGB.tolist() == [40, 200, 60] and POOR_RGB.tolist() == [220, 40, 40] and UNKNOWN_GREY == 150
    g = OccupancyGrid.from_trinary(np.array([[0, 0, 100, 0, 100, -1], [0, 0, 0, 0, 0, 0]]), 0.05)
    region = np.full(g.shape, np.nan, np.float32)
    region[0, :3] = [1.0, 0.0, 1.0]
    region[1, 0] = 0.5
    region[1, 1] = 7.0  # clipped to 1
    region[1, 2] = -3.0  # clipped to 0
    rgb = heatmap_rgb(g, region)
    top, bottom = rgb[0], rgb[1]  # top row first: the grid's row 1 comes first
    assert bottom[0].tolist() == [40, 200, 60]  # free, quality 1
    assert bottom[1].tolist() == [220, 40, 40]  # free, quality 0
    assert bottom[2].tolist() == np.rint(GOOD_RGB * 0.35).astype(int).tolist()  # wall, quality 1
    assert bottom[3].tolist() == [255, 255, 255] and bottom[4].tolist() == [0, 0, 0]  # not covered
    assert bottom[5].tolist() == [150, 150, 150]  # unknown
    assert top[0].tolist() == np.rint((GOOD_RGB + POOR_RGB) / 2).astype(int).tolist()
    assert top[1].tolist() == [40, 200, 60] and top[2].tolist() == [220, 40, 40]
    with pytest.raises(ValueError, match="does not match"):
        heatmap_rgb(g, np.zeros((2, 5), np.float32))


def test_write_heatmap_is_the_picture_as_png(tmp_path, clean_and_noisy, model):
    g = clean_and_noisy[0]
    r = score(g, model=model)
    with pytest.raises(OutputError) as exc:
        write_heatmap(tmp_path / "h.jpg", g, r)
    assert exc.value.path == tmp_path / "h.jpg" and exc.value.message == "heatmap output must end in .png"
    assert not (tmp_path / "h.jpg").exists()
    p = write_heatmap(tmp_path / "h.PNG", g, r)
    back = cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, heatmap_rgb(g, r.region))


def test_the_model_given_is_the_model_used(tmp_path, clean_and_noisy):
    """A network whose output layer always says good (P = softmax(0, 4)[1]) scores every map the same,
    whether it is passed loaded or as a checkpoint path; the shipped model does not."""
    import torch

    from quality.model import QualityModel, save_checkpoint
    from quality.net import QualityNet

    net = QualityNet(generator=torch.Generator().manual_seed(0)).eval()
    with torch.no_grad():
        net.out.weight.zero_()
        net.out.bias.copy_(torch.tensor([0.0, 4.0]))
    want = float(torch.softmax(torch.tensor([0.0, 4.0]), 0)[1])
    g = clean_and_noisy[1]
    path = save_checkpoint(tmp_path / "always_good.pt", net)
    for model in (QualityModel(net), path, str(path)):
        r = score(g, model=model)
        assert r.score == pytest.approx(want, rel=1e-5)
        np.testing.assert_allclose(r.fragment_good, want, rtol=1e-5)
    assert score(g).score < want - 0.1

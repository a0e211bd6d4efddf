"""The evaluation report end to end, on short held-out runs (its figures are in docs/quality.md)."""

import json

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from benchmarks.cli import main
from benchmarks.data import real_maps
from benchmarks.eval import quality as quality_eval
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import OccupancyGrid, write_map
from quality.model import save_checkpoint
from quality.net import QualityNetP4


@pytest.mark.slow
def test_report_on_short_held_out_runs(tmp_path, capsys, monkeypatch):
    # One small stand-in for ../shared/real_maps (the real ones are scored in tests/quality/test_score.py).
    r, c = np.indices((120, 140))
    rooms = np.where((r % 30 == 0) | (c % 35 == 0), 100, 0)
    write_map(OccupancyGrid.from_trinary(rooms, 0.05), tmp_path / "real" / "site" / "rooms.yaml")
    monkeypatch.setattr(real_maps, "REAL_MAPS", tmp_path / "real")
    # A second architecture to judge the same maps beside the default (untrained: its figures differ).
    other = save_checkpoint(tmp_path / "p4.pt", QualityNetP4(torch.Generator().manual_seed(0)))
    with pytest.raises(SystemExit) as exc:
        main(
            ["eval", "quality", "--out", str(tmp_path), "--runs-per-level", "1", "--duration", "4", "--json"]
            + ["--compare", str(other)]
        )
    assert exc.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    report = json.loads((tmp_path / "report.json").read_text())
    worlds = quality_eval.TRAINING_WORLDS
    assert summary["maps"] == len(report["held_out"]) == len(worlds) * len(quality_eval.NOISE_LEVELS)
    assert all(r["world_seed"] >= EVAL_SEED_MIN for r in report["held_out"])
    assert summary["worlds"] == sorted(worlds) and summary["mapper"] == quality_eval.TRAINING_MAPPER
    n = sum(r["fragments"] for r in report["held_out"])
    assert summary["fragments"] == n > 0
    rows = report["held_out"]
    correct = sum(r["correct"] for r in rows)
    assert summary["fragment_accuracy"] == pytest.approx(correct / n)
    good_labels = sum(r["good_labels"] for r in rows)
    correct_good = sum(r["correct_good"] for r in rows)
    recalls = (correct_good / good_labels, (correct - correct_good) / (n - good_labels))
    assert summary["balanced_accuracy"] == pytest.approx(sum(recalls) / 2)
    bands = summary["accuracy_by_psi_local"]
    assert len(bands) == len(quality_eval.PSI_BAND_EDGES_CELLS) + 1
    assert sum(b["fragments"] for b in bands) == n
    assert sum(b["fragments"] * (b["accuracy"] or 0.0) for b in bands) == pytest.approx(correct)
    # Bands up to the threshold hold the good labels, the rest the poor ones.
    good = sum(b["fragments"] for b in bands if b["label"] == "good")
    assert good == sum(r["good_labels"] for r in report["held_out"])
    assert bands[0]["psi_local_cells"] == "[0, 0.5]" and bands[-1]["psi_local_cells"] == "(10, inf]"
    assert set(summary["spearman"]) == {
        "CNN score",
        "CNN, own lattice only (the seed's score)",
        *quality_eval.BASELINES,
    }
    scored = [r for r in rows if r["score"] is not None and r["score_own"] is not None]
    rho = spearmanr([r["score"] for r in scored], [r["psi_cells"] for r in scored]).statistic
    assert summary["spearman"]["CNN score"]["psi"] == pytest.approx(rho)
    assert rho < 0  # a higher score goes with a smaller distance to the truth
    # The labels' ceiling: how each map's share of good labels ranks the maps.
    share = [r["good_labels"] / r["fragments"] for r in scored]
    ceiling = spearmanr(share, [r["psi_cells"] for r in scored]).statistic
    assert summary["label_ceiling"]["psi"] == pytest.approx(ceiling)
    changed = sum(r["labels_changed_by_search"] for r in rows)
    assert summary["labels_changed_by_search"] == pytest.approx(changed / n)
    # The search only forgives: it can only turn poor labels good.
    assert changed == good_labels - sum(r["good_labels_no_search"] for r in rows)
    # Noise-free maps get better labels than the noisiest ones.
    share = {lv: d["good_share"] for lv, d in summary["per_noise_level"].items()}
    assert share["0.0"] > share["1.0"]
    levels = summary["per_noise_level"].values()
    assert all(d["mean_score"] is None or 0.0 <= d["mean_score"] <= 1.0 for d in levels)
    assert (tmp_path / "report.md").read_text().startswith("# Map quality without the truth")
    assert (tmp_path / "score_vs_psi.png").read_bytes()[:4] == b"\x89PNG"
    (real,) = summary["real_maps"]
    assert real["map"] == "site/rooms.yaml" and real["fragments"] > 0
    assert 0.0 <= real["lattice_score"] <= 1.0 and summary["real_map_median_score"] == real["score"]
    assert set(real["turned_score_change"]) == {f"{d:g}" for d in quality_eval.TURNS_DEG}
    assert all(abs(v) < 1.0 for v in real["turned_score_change"].values())
    assert (tmp_path / real["heatmap"]).read_bytes()[:4] == b"\x89PNG"
    turned_most = max(abs(v) for v in real["turned_score_change"].values())
    assert summary["real_map_largest_turn_change"] == turned_most
    # The compared model judged the same maps (same labels), with its own scores and heatmaps.
    compared = summary["compared"]
    assert (summary["architecture"], compared["architecture"]) == ("QualityNet", "QualityNetP4")
    assert compared["maps"] == summary["maps"] and compared["fragments"] == summary["fragments"]
    assert compared["per_noise_level"]["1.0"]["good_share"] == summary["per_noise_level"]["1.0"]["good_share"]
    assert compared["fragment_accuracy"] != summary["fragment_accuracy"]
    assert compared["real_maps"][0]["heatmap"].startswith("heatmaps-compared/")
    assert (tmp_path / compared["real_maps"][0]["heatmap"]).read_bytes()[:4] == b"\x89PNG"
    assert "## The two models on the same maps" in (tmp_path / "report.md").read_text()


def test_held_out_maps_with_perfect_localisation_differ_only_where_there_is_drift():
    from itertools import islice

    def first_world(perfect):  # the first world at every noise level, one short run each
        return list(islice(quality_eval.held_out_maps(1, 3.0, perfect_localisation=perfect), 11))

    for (rec, grid, truth), (rec_p, grid_p, truth_p) in zip(
        first_world(False), first_world(True), strict=True
    ):
        assert rec == rec_p and truth == truth_p
        same = np.array_equal(grid.logodds, grid_p.logodds)
        assert same == (rec["noise_level"] == 0.0), rec

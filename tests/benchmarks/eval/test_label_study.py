"""The label study end to end on a tiny set (its figures are in docs/quality.md)."""

import json

import pytest

from benchmarks.cli import main
from benchmarks.eval.config import LabelStudyConfig, parse_variant
from mapping import ConfigError


def test_variants_parse_and_bad_ones_are_refused():
    cfg = parse_variant("4:15")
    assert (cfg.max_shift_cells, cfg.max_turn_deg) == (4, 15.0)
    for bad in ("4", "a:b", "4:90", "-1:0"):
        with pytest.raises(ConfigError):
            parse_variant(bad)


@pytest.mark.slow
def test_study_on_a_tiny_set(tmp_path, capsys):
    args = ["--out", str(tmp_path), "--maps", "4", "--per-map", "40", "--epochs", "1", "--workers", "1"]
    args += ["--runs-per-level", "1", "--duration", "4", "--variant", "0:0", "--variant", "2:9", "--json"]
    with pytest.raises(SystemExit) as exc:
        main(["eval", "labels", *args])
    assert exc.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary == json.loads((tmp_path / "label_study.json").read_text())
    none, searched = summary["variants"]
    # A wider alignment search can only lower ψ_loc, so it never makes fewer labels good.
    assert searched["good_share"] >= none["good_share"]
    for row in summary["variants"]:
        assert row["held_out_fragments"] > 0
        # Labels come from ψ_loc, so maps with more good labels lie nearer the truth.
        assert row["spearman_label_share"] < 0
        bands = row["accuracy_by_psi_local"]
        assert sum(b["fragments"] for b in bands) == row["held_out_fragments"]
        correct = sum(b["fragments"] * (b["accuracy"] or 0.0) for b in bands)
        assert correct == pytest.approx(row["accuracy"] * row["held_out_fragments"])
    report = (tmp_path / "label_study.md").read_text()
    assert "| 2 : 9 |" in report and "| search | [0, 0.5] | (0.5, 1] |" in report
    assert summary["localisation"] == "odometry"
    assert summary["command"] == (
        "gridmerge eval labels --maps 4 --per-map 40 --epochs 1 --runs-per-level 1 --duration 4 --workers 1 "
        "--variant 0:0 --variant 2:9"
    )


def test_config_defaults_are_the_cli_defaults():
    from typer.main import get_command

    from benchmarks.cli import app

    labels = get_command(app).commands["eval"].commands["labels"]
    defaults = {p.name: p.default for p in labels.params}
    cfg = LabelStudyConfig()
    assert (defaults["maps"], defaults["epochs"], defaults["duration"]) == (
        cfg.maps,
        cfg.epochs,
        cfg.duration_s,
    )
    assert cfg.command() == "gridmerge eval labels"
    with pytest.raises(ConfigError, match="localisation"):
        LabelStudyConfig(localisation="gps")


@pytest.mark.slow
def test_study_with_perfect_localisation(tmp_path, capsys):
    args = ["--out", str(tmp_path), "--maps", "4", "--per-map", "40", "--epochs", "1", "--workers", "2"]
    args += ["--runs-per-level", "1", "--duration", "4", "--variant", "2:0", "--localisation", "perfect"]
    with pytest.raises(SystemExit) as exc:
        main(["eval", "labels", *args, "--json"])
    assert exc.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["localisation"] == "perfect"
    row = summary["variants"][0]
    assert set(row["accuracy_by_noise"]) <= {f"{lv / 10:.1f}" for lv in range(11)}
    assert "Localisation: perfect." in (tmp_path / "label_study.md").read_text()

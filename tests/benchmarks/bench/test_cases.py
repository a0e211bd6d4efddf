"""Exported case sets round-trip: another tool's merges are judged as the benchmark judges its own."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.bench.cases import export_cases, import_merges, read_manifest
from benchmarks.bench.runner import BenchConfig, run_bench
from mapping import ConfigError, Pose2, read_map, write_map
from merge import merge_maps
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cases")
    export_cases(out, preset="smoke")
    return out


def _merge_with_gridmerge(cases: Path, merged: Path, skip: int | None = None) -> None:
    """What an outside tool would do: read the exported maps, merge them, write map 0's frame."""
    merged.mkdir()
    for k, case in enumerate(read_manifest(cases)["cases"]):
        if k == skip:
            continue
        maps = [read_map(cases / m["map"]) for m in case["maps"]]
        poses = [Pose2(*t) for t in case["true_transforms"]]
        write_map(merge_maps(maps, "max", poses=poses[1:]).grid, merged / f"{case['case']}.yaml")


def test_export_writes_every_case_with_its_truth(exported):
    manifest = json.loads((exported / "manifest.json").read_text())
    assert manifest["format"] == "gridmerge-cases-v0" and len(manifest["cases"]) == 3
    case = manifest["cases"][0]
    assert case["trial"] == "hetero-pair-v0/office-v0/0" and case["true_transforms"][0] == [0.0, 0.0, 0.0]
    for m in case["maps"]:
        assert read_map(exported / m["map"]).occupied.any()
    assert read_map(exported / case["truth"]).occupied.any()
    with pytest.raises(ConfigError, match="already holds"):
        export_cases(exported, preset="smoke")


def test_imported_merges_score_as_the_benchmark_scores_the_same_rule(exported, tmp_path):
    """gridmerge's own max merge, exported and imported, lands within 2 % of the benchmark's max ψ
    (the exported maps are trinary and resampled twice); a missing merge counts as refused."""
    _merge_with_gridmerge(exported, tmp_path / "merged", skip=2)
    rows, md = import_merges(exported, tmp_path / "merged", "outside-max", tmp_path / "imp")
    bench = run_bench(BenchConfig(preset="smoke", record_trials=0), tmp_path / "bench", workers=1)
    psi = {
        line.split(",")[0]: float(line.split(",")[8])
        for line in (bench.out_dir / "trials.csv").read_text().splitlines()[1:]
        if ",max," in line
    }
    for r in rows[:2]:
        assert r["merged"] and r["trial"].endswith("/outside-max")
        assert r["psi_masked_cells"] == pytest.approx(psi[r["trial"].rsplit("/", 1)[0]], rel=0.02)
    assert not rows[2]["merged"] and rows[2]["psi_masked_cells"] == rows[2]["inputs_psi"][0]
    assert "hetero-pair-v0 / outside-max (3 trials)" in md and "Merged: 67 %" in md
    assert (tmp_path / "imp" / "summary.md").read_text() == md


def test_import_refuses_what_it_cannot_judge(exported, tmp_path, capsys):
    with pytest.raises(ConfigError, match="no manifest"):
        import_merges(tmp_path, tmp_path, "x", tmp_path / "o")
    with pytest.raises(ConfigError, match="no such folder"):
        import_merges(exported, tmp_path / "nope", "x", tmp_path / "o")
    with pytest.raises(ConfigError, match="--name"):
        import_merges(exported, tmp_path, "a,b", tmp_path / "o")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "case_00000.yaml").write_text("image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    code, out, err = run_cli(
        ["bench", "import", str(exported), str(bad), "--out", str(tmp_path / "o")], capsys
    )
    assert (
        code == 2 and "missing.pgm" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    )

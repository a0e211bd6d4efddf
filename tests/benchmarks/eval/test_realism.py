"""``gridmerge eval realism``: the table, its verdicts, the report files and the docs section."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks.data import real_maps
from benchmarks.eval import realism
from benchmarks.eval.config import RealismConfig
from mapping import LOGODDS_LIMIT, ConfigError, OccupancyGrid, write_map
from tests.conftest import run_cli

SMALL = RealismConfig(seeds_per_world=1, duration_s=4.0, worlds=("office-v1",), levels=(0.0, 1.0), workers=1)


@pytest.fixture
def one_real_map(tmp_path, monkeypatch):
    """A real-map folder holding one small map: a 4 m room with a speck in it."""
    lo = np.full((100, 100), -LOGODDS_LIMIT, np.float32)
    lo[:, :2] = lo[:, -2:] = lo[:2] = lo[-2:] = LOGODDS_LIMIT
    lo[50, 50] = LOGODDS_LIMIT
    root = tmp_path / "real"
    (root / "lab").mkdir(parents=True)
    write_map(OccupancyGrid(lo, 0.05), root / "lab" / "map.yaml")
    monkeypatch.setattr(real_maps, "REAL_MAPS", root)
    return root


def test_table_verdict_is_whether_the_real_median_lies_between_the_level_medians():
    sims = [
        {"level": 0.0, **dict.fromkeys(realism.FIGURES, 1.0)},
        {"level": 1.0, **dict.fromkeys(realism.FIGURES, 3.0)},
    ]
    inside = [{"name": "a", **dict.fromkeys(realism.FIGURES, 2.0)}]
    outside = [{"name": "a", **dict.fromkeys(realism.FIGURES, 3.5)}]
    assert all(r["within"] for r in realism.table(sims, inside, (0.0, 1.0)))
    rows = realism.table(sims, outside, (0.0, 1.0))
    assert not any(r["within"] for r in rows)
    assert rows[0]["simulated_median_per_level"] == {"0.0": 1.0, "1.0": 3.0} and rows[0]["real_median"] == 3.5


def test_report_files_and_docs_section(tmp_path, one_real_map):
    docs = tmp_path / "docs" / "sim.md"
    docs.parent.mkdir()
    docs.write_text(f"# Sim\n\nbefore\n\n{realism.DOCS_BEGIN}\nold table\n{realism.DOCS_END}\n\nafter\n")
    summary = realism.run(SMALL, tmp_path / "out", docs=docs)
    assert [r["name"] for r in summary["real"]] == ["lab/map.yaml"]
    lab = summary["real"][0]
    assert lab["specks_per_100m2"] == pytest.approx(100.0 / (100 * 100 * 0.05 * 0.05))
    assert len(summary["simulated"]) == 2 and {r["level"] for r in summary["simulated"]} == {0.0, 1.0}
    assert all(math.isfinite(r["occupied_share"]) for r in summary["simulated"])
    assert [r["figure"] for r in summary["table"]] == list(realism.FIGURES)
    out = tmp_path / "out"
    assert json.loads((out / "realism.json").read_text())["table"] == summary["table"]
    assert (out / "realism.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = docs.read_text()
    assert "old table" not in text and text.startswith("# Sim\n\nbefore") and text.endswith("after\n")
    assert "| specks per 100 m² |" in text and "images/realism.png" in text
    assert (docs.parent / "images" / "realism.png").is_file()
    # Same seeds, same table.
    again = realism.run(SMALL, tmp_path / "out2")
    assert again["table"] == summary["table"]


def test_docs_without_the_markers_is_an_error(tmp_path):
    docs = tmp_path / "sim.md"
    docs.write_text("# no markers\n")
    with pytest.raises(ConfigError, match="realism:begin"):
        realism.write_into_docs(docs, "table", realism.DOCS_BEGIN, realism.DOCS_END)
    assert docs.read_text() == "# no markers\n"


def test_cli_bad_options_are_one_line(tmp_path, capsys):
    code, out, err = run_cli(["eval", "realism", "--seeds-per-world", "0"], capsys)
    assert code == 2 and out == ""
    code, out, err = run_cli(["eval", "realism", "--help"], capsys)
    assert code == 0 and "--seeds-per-world" in out and "real maps" in out

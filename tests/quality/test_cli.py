"""The quality commands end to end: fragments -> train -> score, and their bad-input errors."""

import json
import re
from types import SimpleNamespace

import pytest

from benchmarks.cli import main
from mapping import OccupancyGrid, write_map


@pytest.fixture
def gm(capsys):
    """Run the CLI in this process (no interpreter start-up); returns returncode, stdout, stderr."""

    def run(*args, check=True):
        capsys.readouterr()
        try:
            main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = exc.code or 0
        out, err = capsys.readouterr()
        if check and code:
            raise AssertionError(f"exit {code}: {err}")
        return SimpleNamespace(returncode=code, stdout=out, stderr=err)

    return run


@pytest.fixture
def data_dir(tmp_path, gm):
    out = tmp_path / "data"
    proc = gm(
        "fragments",
        "--out",
        out,
        "--maps",
        3,
        "--per-map",
        60,
        "--source",
        "synthetic",
        "--world",
        "maze-v0",
        "--json",
    )
    doc = json.loads(proc.stdout)
    assert set(doc["splits"]) == {"train", "val", "test"}
    return out


def test_train_then_score(tmp_path, data_dir, gm):
    model = tmp_path / "m.pt"
    doc = json.loads(
        gm("train", "--data", data_dir, "--out", model, "--epochs", 2, "--seed", 1, "--json").stdout
    )
    assert {"train_accuracy", "val_accuracy", "test_accuracy", "confusion"} <= set(doc)
    assert sum(map(sum, doc["confusion"]["test"])) > 0 and 1 <= doc["best_epoch"] <= 2
    assert model.is_file() and model.with_suffix(".curves.png").is_file()
    from quality import load_model

    m = load_model(model)
    assert m.meta["config"]["seed"] == 1 and len(m.meta["dataset"]["manifest_sha256"]) == 64
    g = OccupancyGrid.from_trinary([[0, 100] * 40] * 80, 0.05)
    write_map(g, tmp_path / "g.yaml")
    doc = json.loads(gm("score", tmp_path / "g.yaml", "--model", model, "--json").stdout)
    assert doc["fragments"] > 0 and 0 <= doc["score"] <= 1


def test_bad_inputs_exit_2(tmp_path, gm):
    for args in (
        ("train", "--data", tmp_path, "--out", tmp_path / "m.pt"),
        ("fragments", "--out", tmp_path / "x", "--world", "ofice-v0", "--source", "synthetic"),
        ("score", tmp_path / "missing.yaml"),
    ):
        proc = gm(*args, check=False)
        assert proc.returncode == 2, args
        assert "Traceback" not in proc.stderr and proc.stderr.startswith("gridmerge: error:"), proc.stderr


def test_fragments_help_states_the_label_search_defaults(gm):
    from quality.labels import MAX_SHIFT_CELLS, MAX_TURN_DEG

    text = " ".join(gm("fragments", "--help").stdout.replace("│", " ").split())
    # Each default is shown next to its option (they come from FragmentsConfig, which takes the labels').
    shift = rf"--max-shift [^-]*Label shift search[^-]*\[default: {MAX_SHIFT_CELLS}[;\]]"
    assert re.search(shift, text), text
    assert re.search(rf"--max-turn [^-]*Label turn search[^-]*\[default: {MAX_TURN_DEG}[;\]]", text), text


def test_fragments_refuses_an_out_of_range_label_search(gm, tmp_path):
    r = gm("fragments", "--out", tmp_path / "d", "--max-turn", "60", check=False)
    assert r.returncode == 2 and "max-turn" in r.stderr

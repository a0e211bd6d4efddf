"""Bring your own method: plug-in estimators and rules by path, module or entry point, and their contracts."""

from __future__ import annotations

import importlib.metadata
import json

import numpy as np
import pytest

from mapping import ConfigError, Pose2, read_map, write_map
from merge import estimate, get_rule, merge_maps, plugins
from tests.conftest import REPO, moved, room, run_cli

PLUGIN = REPO / "docs" / "examples" / "plugin.py"


def test_the_example_rule_runs_from_its_file(tmp_path, capsys):
    a = room()
    lo = a.logodds.copy()
    lo[20, 10:45] = -2.0  # B saw the inner wall's row as free
    write_map(a, tmp_path / "a.yaml")
    write_map(a.with_logodds(lo), tmp_path / "b.yaml")
    for method, wall_kept in ((f"{PLUGIN}:FREE_WINS", False), ("max", True)):
        out = tmp_path / f"{wall_kept}.yaml"
        code, stdout, err = run_cli(
            [
                "merge",
                str(tmp_path / "a.yaml"),
                str(tmp_path / "b.yaml"),
                "--method",
                method,
                "--out",
                str(out),
            ],
            capsys,
        )
        assert code == 0, err
        assert bool(read_map(out).occupied[20, 10:45].all()) is wall_kept
    assert get_rule(f"{PLUGIN}:FREE_WINS").id == "free-wins-v0"


def test_the_example_estimator_aligns_and_an_entry_point_is_found(tmp_path, capsys, monkeypatch):
    g = room((70, 90))
    p = Pose2(0.4, -0.3, 0.5)
    write_map(g, tmp_path / "a.yaml")
    write_map(moved(g, p), tmp_path / "b.yaml")
    code, stdout, err = run_cli(
        [
            "align",
            str(tmp_path / "a.yaml"),
            str(tmp_path / "b.yaml"),
            "--estimator",
            f"{PLUGIN}:orb_or_sweep",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    [row] = json.loads(stdout)["maps"]
    t, true = row["transform"], p.inverse()
    assert row["accepted"] and abs(t["x"] - true.x) < 0.06 and abs(t["y"] - true.y) < 0.06
    ep = importlib.metadata.EntryPoint("mine-v0", "merge.align:estimate_sweep", plugins.ESTIMATOR_GROUP)
    monkeypatch.setattr(plugins, "_entry_points", lambda group: {"mine-v0": ep} if group == ep.group else {})
    assert estimate(g, moved(g, p), "mine-v0").confidence >= 0.7
    with pytest.raises(ConfigError, match="unknown estimator 'mine-v1'; did you mean 'mine-v0'"):
        estimate(g, g, "mine-v1")
    out = merge_maps([g, moved(g, p)], "max", estimate_alignment=True, estimator="mine-v0")
    assert out.alignments[1].estimator == "sweep-v0"  # the entry point names estimate_sweep, v0's default


@pytest.mark.parametrize(
    "option, value, says",
    [
        ("--estimator", "no_such_module:f", "could not be imported: ModuleNotFoundError"),
        ("--estimator", "missing.py:f", "no file missing.py"),
        ("--estimator", f"{PLUGIN}:nothing", "has no attribute 'nothing'"),
        ("--estimator", f"{PLUGIN}:FREE_WINS", "is not callable"),
        ("--estimator", "builtins:print", "must return an Alignment"),
        ("--method", f"{PLUGIN}:orb_or_sweep", "must be a merge.rules.MergeRule"),
        ("--method", "fastest", "unknown merge method 'fastest'"),
    ],
)
def test_a_bad_plugin_is_one_line_and_exit_2(tmp_path, capsys, option, value, says):
    write_map(room(), tmp_path / "a.yaml")
    out = tmp_path / "m.yaml"
    args = ["merge", str(tmp_path / "a.yaml"), str(tmp_path / "a.yaml"), "--out", str(out), option, value]
    code, _, err = run_cli([*args, "--estimate"] if option == "--estimator" else args, capsys)
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_rule_that_breaks_the_contract_is_named():
    from merge.rules import MergeRule

    bad = MergeRule("half-v0", lambda logodds, known: np.zeros(3), None)
    plugins_module = type("M", (), {"BAD": bad})
    import sys

    sys.modules["gridmerge_test_bad_rule"] = plugins_module
    try:
        with pytest.raises(ConfigError, match="merge method 'half-v0' must return a Fusion"):
            merge_maps([room(), room()], "gridmerge_test_bad_rule:BAD")
    finally:
        del sys.modules["gridmerge_test_bad_rule"]

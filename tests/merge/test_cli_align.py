"""``gridmerge align``: transforms, confidences, alternatives, the overlay, and its errors."""

from __future__ import annotations

import json
import math

import cv2

from mapping import Pose2, wrap_angle, write_map
from merge.align import ALTERNATIVES, DEFAULT_ESTIMATOR, min_confidence_for
from tests.conftest import moved, room, run_cli


def _pair(tmp_path, p: Pose2):
    g = room((70, 90))
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    write_map(g, a)
    write_map(moved(g, p), b)
    return a, b


def test_align_prints_the_transform_its_confidence_and_alternatives(tmp_path, capsys):
    p = Pose2(0.4, -0.3, 0.5)
    a, b = _pair(tmp_path, p)
    overlay = tmp_path / "overlay.png"
    code, out, err = run_cli(["align", str(a), str(b), "--json", "--overlay", str(overlay)], capsys)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["reference"] == str(a) and doc["estimator"] == DEFAULT_ESTIMATOR
    assert doc["min_confidence"] == min_confidence_for(DEFAULT_ESTIMATOR)  # the estimator's own
    [row] = doc["maps"]
    true = p.inverse()
    t = row["transform"]
    assert math.hypot(t["x"] - true.x, t["y"] - true.y) < 0.06 and abs(wrap_angle(t["yaw"] - true.yaw)) < 0.02
    assert row["accepted"] and row["confidence"] >= 0.7
    assert len(row["alternatives"]) <= ALTERNATIVES
    assert all(
        math.hypot(q["x"] - t["x"], q["y"] - t["y"]) > 0.1 or abs(q["yaw"] - t["yaw"]) > 0.05
        for q in row["alternatives"]
    )
    img = cv2.imread(str(overlay))
    assert img is not None and (img == (50, 60, 230)).all(axis=-1).sum() > 100  # map 1's walls, in BGR
    # Halves of one map that do not overlap: refused, exit 3, the JSON printed and the overlay drawn.
    g = room((70, 90))
    left, right = g.logodds.copy(), g.logodds.copy()
    left[:, 40:], right[:, :50] = 0.0, 0.0
    write_map(g.with_logodds(left), tmp_path / "left.yaml")
    write_map(g.with_logodds(right), tmp_path / "right.yaml")
    overlay.unlink()
    code, out, err = run_cli(
        [
            "align",
            str(tmp_path / "left.yaml"),
            str(tmp_path / "right.yaml"),
            "--json",
            "--overlay",
            str(overlay),
        ],
        capsys,
    )
    assert code == 3 and "refused" in err and err.count("\n") == 1
    assert json.loads(out)["maps"][0]["accepted"] is False and overlay.is_file()


def test_three_maps_are_each_placed_in_the_first_frame(tmp_path, capsys):
    a, b = _pair(tmp_path, Pose2(0.4, -0.3, 0.5))
    c = tmp_path / "c.yaml"
    g = room((70, 90))
    q = Pose2(-0.2, 0.25, -0.3)
    write_map(moved(g, q), c)
    code, out, err = run_cli(["align", str(a), str(b), str(c)], capsys)
    assert code == 0, err
    assert out.count("accepted") == 2 and str(b) in out and str(c) in out


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    a, b = _pair(tmp_path, Pose2(0.4, -0.3, 0.5))
    blocker = tmp_path / "file"
    blocker.write_text("")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: nope.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    for args, message in [
        (["align", str(a)], "at least two maps"),
        (["align", str(a), str(b), "--overlay", str(blocker / "o.png")], str(blocker)),
        (["align", str(a), str(bad)], "nope.pgm: image file not found"),
        (["align", str(a), str(b), "--estimator", "sweep-v9"], "did you mean 'sweep-v3'"),
    ]:
        code, out, err = run_cli(args, capsys)
        assert code == 2 and out == "" and err.count("\n") == 1 and message in err, (args, code, err)

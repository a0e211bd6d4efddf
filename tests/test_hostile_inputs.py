"""Hostile input found in review: each gets one stderr line and its exit code, and leaves no output."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.cli import main
from mapping.io import encode_pgm


def run(argv, capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return exc.value.code or 0, err


@pytest.fixture
def room(tmp_path):
    """A 60 x 60 map of a walled room with some clutter."""
    img = np.full((60, 60), 254, np.uint8)
    img[[0, -1], :] = img[:, [0, -1]] = 0
    img[20:25, 30:40] = 0
    img[40, 5:25] = 0
    (tmp_path / "room.pgm").write_bytes(encode_pgm(img))
    (tmp_path / "room.yaml").write_text("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return tmp_path / "room.yaml"


def test_merge_transform_far_away_is_refused_before_allocating(room, tmp_path, capsys):
    (tmp_path / "t.json").write_text('{"x": 1e9, "y": 0, "yaw": 0}')
    code, err = run(
        [
            "merge",
            room,
            room,
            "--method",
            "naive",
            "--transform",
            tmp_path / "t.json",
            "--out",
            tmp_path / "o.yaml",
        ],
        capsys,
    )
    assert code == 2 and "over the limit" in err and "far apart" in err
    assert not (tmp_path / "o.yaml").exists()


def test_merge_unwritable_recording_is_checked_before_writing_the_map(room, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, err = run(
        ["merge", room, room, "--method", "max", "--out", tmp_path / "o.yaml", "--rrd", blocker / "x.rrd"],
        capsys,
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.yaml").exists() and not (tmp_path / "o.pgm").exists()


def test_merge_estimate_with_a_tiny_map_is_refused(room, tmp_path, capsys):
    (tmp_path / "one.pgm").write_bytes(encode_pgm(np.zeros((1, 1), np.uint8)))
    (tmp_path / "one.yaml").write_text("image: one.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    code, err = run(
        ["merge", room, tmp_path / "one.yaml", "--method", "max", "--estimate", "--out", tmp_path / "o.yaml"],
        capsys,
    )
    assert code == 3 and "occupied cells" in err and not (tmp_path / "o.yaml").exists()


@pytest.mark.parametrize(
    ("geometry", "match"),
    [
        (
            "wall_thickness_m: abc\nsegments: [[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]]",
            "a number > 0",
        ),
        ("segments: [[0, 0, .inf, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]]", "non-finite"),
        (
            "segments: [[0, 0, 1e7, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]]",
            "are the coordinates in metres",
        ),
    ],
)
def test_world_yaml_values(tmp_path, capsys, geometry, match):
    (tmp_path / "w.yaml").write_text(geometry + "\n")
    code, err = run(
        [
            "simulate",
            "--world",
            tmp_path / "w.yaml",
            "--robots",
            "1",
            "--duration",
            "1",
            "--out",
            tmp_path / "out",
        ],
        capsys,
    )
    assert code == 2 and match in err and "w.yaml" in err
    assert not (tmp_path / "out").exists()  # a refused run leaves no empty folder behind


def test_transform_values_must_be_numbers(room, tmp_path, capsys):
    (tmp_path / "t.json").write_text('{"x": true, "y": 0, "yaw": 0}')
    code, err = run(
        [
            "merge",
            room,
            room,
            "--method",
            "max",
            "--transform",
            tmp_path / "t.json",
            "--out",
            tmp_path / "o.yaml",
        ],
        capsys,
    )
    assert code == 2 and "must be numbers" in err and not (tmp_path / "o.yaml").exists()


def test_train_on_a_shard_of_the_wrong_fragment_size(tmp_path, capsys):
    data = tmp_path / "data"
    code, err = run(
        [
            "fragments",
            "--out",
            data,
            "--maps",
            "3",
            "--per-map",
            "10",
            "--source",
            "synthetic",
            "--world",
            "office-v0",
        ],
        capsys,
    )
    assert code == 0, err
    shard = data / "train-000.npz"
    with np.load(shard) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["map"] = arrays["map"][:, :16, :16]
    np.savez(shard, **arrays)
    code, err = run(["train", "--data", data, "--out", tmp_path / "m.pt", "--epochs", "1"], capsys)
    assert code == 2 and "32x32" in err and not (tmp_path / "m.pt").exists()

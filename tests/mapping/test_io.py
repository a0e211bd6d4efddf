"""ROS map_server I/O: real-map round-trips, image formats, YAML validation, fuzzing."""

from __future__ import annotations

import shutil
import struct
import warnings
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapping import (
    GridmergeError,
    MapFormatError,
    MapValueError,
    MapWarning,
    OccupancyGrid,
    OutputError,
    Pose2,
    read_image_map,
    read_map,
    write_map,
)
from mapping.io import atomic_write_bytes, encode_pgm, read_image
from tests.conftest import load_real, real_map_yamls

REAL = real_map_yamls()


@pytest.mark.parametrize("yaml_path", REAL, ids=[f"{p.parent.name}/{p.stem}" for p in REAL])
@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_real_map_roundtrip(yaml_path, mode, tmp_path):
    """load, save, load gives the same trinary data, origin and resolution."""
    grid = load_real(yaml_path)
    out = tmp_path / "copy.yaml"
    write_map(grid, out, mode=mode)
    again = read_map(out)
    assert np.array_equal(again.trinary(), grid.trinary())
    assert again.spec == grid.spec


def test_real_maps_are_found(real_maps_dir):
    assert len(REAL) >= 8


def test_flip_on_io(tmp_path):
    """Image row 0 is the top; grid row 0 is the bottom (ROS)."""
    img = np.full((3, 2), 254, np.uint8)
    img[0, 0] = 0  # top-left pixel is occupied
    (tmp_path / "m.pgm").write_bytes(encode_pgm(img))
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\n")
    g = read_map(tmp_path / "m.yaml")
    assert g.occupied[2, 0] and g.occupied.sum() == 1
    x, y = g.cell_to_world(np.array([2.5, 0.5]))
    assert (x, y) == pytest.approx((1.05, 2.25))


def _save_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    path.write_bytes(buf.tobytes())


def _png_grey_alpha(grey: np.ndarray, alpha: np.ndarray) -> bytes:
    """A true 2-channel (grey+alpha, colour type 4) PNG, which OpenCV cannot write."""
    h, w = grey.shape
    pixels = np.dstack([grey, alpha]).astype(np.uint8)
    raw = b"".join(b"\x00" + pixels[r].tobytes() for r in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    header = struct.pack(">IIBBBBB", w, h, 8, 4, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize("kind", ["grey", "grey16", "rgb", "rgba", "grey_alpha"])
def test_png_variants_like_map_server(kind, tmp_path):
    """Colours average over channels; a transparent pixel is unknown in scale mode."""
    grey = np.array([[0, 254, 205, 128]], np.uint8)
    alpha = np.array([[255, 255, 255, 0]], np.uint8)
    if kind == "grey_alpha":
        (tmp_path / "m.png").write_bytes(_png_grey_alpha(grey, alpha))
    else:
        img = {
            "grey": grey,
            "grey16": grey.astype(np.uint16) * 257,
            "rgb": np.dstack([grey] * 3),
            "rgba": np.dstack([grey] * 3 + [alpha]),
        }[kind]
        _save_png(tmp_path / "m.png", img)
    g = read_image_map(tmp_path / "m.png", 0.05, mode="scale")
    assert g.trinary()[0, :3].tolist() == [100, 0, -1]
    has_alpha = kind in ("rgba", "grey_alpha")
    assert (g.logodds[0, 3] == 0) == has_alpha


def test_16bit_pgm(tmp_path):
    pix = np.array([[0, 65535], [52685, 65535]], ">u2")
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 2\n65535\n" + pix.tobytes())
    g = read_image_map(tmp_path / "m.pgm", 0.05)
    assert g.trinary().tolist() == [[-1, 0], [100, 0]]


def test_absolute_image_path_falls_back_beside_yaml(tmp_path):
    (tmp_path / "m.pgm").write_bytes(encode_pgm(np.full((2, 2), 254, np.uint8)))
    (tmp_path / "m.yaml").write_text("image: /home/someone/maps/m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.warns(MapWarning, match="beside the YAML"):
        g = read_map(tmp_path / "m.yaml")
    assert g.free.all()


def test_light_grey_unknown_is_normalised(tmp_path):
    img = np.full((60, 60), 235, np.uint8)
    img[20:40, 20:40] = 254
    img[20, 20:40] = 0
    (tmp_path / "m.pgm").write_bytes(encode_pgm(img))
    with pytest.warns(MapWarning, match="grey 235 read as unknown"):
        g = read_image_map(tmp_path / "m.pgm", 0.05)
    assert g.known.sum() == 400


def test_display_rendered_walls_are_walls(tmp_path):
    """Grey walls, light grey unknown, white free: the walls must not vanish."""
    img = np.full((60, 60), 230, np.uint8)
    img[20:40, 20:40] = 255
    img[20, 20:40] = 140
    img[20:40, 20] = 140
    (tmp_path / "m.png").write_bytes(cv2.imencode(".png", img)[1].tobytes())
    with pytest.warns(MapWarning, match="display-rendered"):
        g = read_image_map(tmp_path / "m.png", 0.05)
    assert g.occupied.sum() == 39
    assert not g.known[0, 0]


def test_map_saver_output_is_not_touched(tmp_path):
    img = np.full((30, 30), 205, np.uint8)
    img[10:20, 10:20] = 254
    img[10, 10:20] = 0
    (tmp_path / "m.pgm").write_bytes(encode_pgm(img))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = read_image_map(tmp_path / "m.pgm", 0.05)
    assert g.occupied.sum() == 10 and g.free.sum() == 90


# -- bad input -------------------------------------------------------------------------
def _yaml(tmp_path: Path, text: str, pixels: np.ndarray | None = None) -> Path:
    (tmp_path / "m.pgm").write_bytes(encode_pgm(np.full((4, 4), 254, np.uint8) if pixels is None else pixels))
    (tmp_path / "m.yaml").write_text(text)
    return tmp_path / "m.yaml"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("image: m.pgm\norigin: [0, 0, 0]\n", "no 'resolution'"),
        ("image: m.pgm\nresolution: -0.05\norigin: [0, 0, 0]\n", "resolution must be > 0"),
        ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n", "finite number"),
        ("image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\n", "finite number"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: [.nan, 0, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: fancy\n", "mode"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.9\n", "free_thresh"),
        ("resolution: 0.05\norigin: [0, 0, 0]\n", "'image'"),
        ("image: nope.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "not found"),
        ("[1, 2", "invalid YAML"),
        ("- a\n- b\n", "mapping"),
    ],
)
def test_bad_yaml(tmp_path, text, match):
    with pytest.raises(MapFormatError, match=match) as err:
        read_map(_yaml(tmp_path, text))
    assert "m.yaml" in str(err.value) or "nope.pgm" in str(err.value)


def test_image_yaml_resolution_mismatch(tmp_path):
    (tmp_path / "m.pgm").write_bytes(
        encode_pgm(np.full((4, 4), 254, np.uint8), "CREATOR: map_saver.cpp 0.100 m/pix")
    )
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError, match="image/YAML mismatch"):
        read_map(tmp_path / "m.yaml")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"P5\n4 4\n255\n" + bytes(10), "truncated PGM"),
        (b"P5\n4 4\n", "truncated PGM"),
        (b"P6\n4 4\n255\n" + bytes(48), "not a PGM or PNG"),
        (b"GIF89a....", "not a PGM or PNG"),
        (b"P5\n4 x\n255\n" + bytes(16), "bad PGM header"),
        (b"\x89PNG\r\n\x1a\n" + bytes(30), "corrupt or truncated PNG"),
        (b"", "not a PGM or PNG"),
    ],
)
def test_bad_images(tmp_path, data, match):
    (tmp_path / "m.pgm").write_bytes(data)
    with pytest.raises(MapFormatError, match=match):
        read_image(tmp_path / "m.pgm")


def test_cell_limit_checked_before_allocation(tmp_path):
    # A header claiming 100k x 100k cells with no data: refused on the header alone.
    (tmp_path / "m.pgm").write_bytes(b"P5\n100000 100000\n255\n" + bytes(10))
    with pytest.raises(MapValueError, match="over the limit"):
        read_image(tmp_path / "m.pgm")
    with pytest.raises(MapValueError, match="over the limit of 10"):
        read_image_map(_yaml(tmp_path, "").with_name("m.pgm"), 0.05, max_cells=10)


def test_unwritable_output_keeps_old_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    g = OccupancyGrid.from_trinary(np.zeros((2, 2)), 0.05)
    with pytest.raises(OutputError, match="cannot write"):
        write_map(g, blocker / "out.yaml")
    assert blocker.read_text() == "x"


def test_atomic_write_leaves_no_temp_files(tmp_path):
    atomic_write_bytes(tmp_path / "a.bin", b"one")
    atomic_write_bytes(tmp_path / "a.bin", b"two")
    assert (tmp_path / "a.bin").read_bytes() == b"two"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_write_then_read_preserves_origin_and_scale_values(tmp_path):
    prob = np.array([[0.0, 0.3, 0.5], [0.7, 1.0, 0.1]])
    g = OccupancyGrid.from_prob(prob, 0.025, Pose2(-3.0, 4.5, 0.0))
    write_map(g, tmp_path / "s.yaml", mode="scale")
    back = read_map(tmp_path / "s.yaml")
    assert back.spec == g.spec
    between = (g.prob > 0.196) & (g.prob < 0.65)
    assert np.allclose(back.prob[between], g.prob[between], atol=0.01)  # graded values survive
    assert np.array_equal(back.trinary(), g.trinary())  # map_server saturates the rest
    assert yaml.safe_load((tmp_path / "s.yaml").read_text())["mode"] == "scale"


# -- fuzzing: only the project's own error types may come out ---------------------------
_FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@_FUZZ
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(tmp_path, data):
    (tmp_path / "f.pgm").write_bytes(data)
    try:
        read_image_map(tmp_path / "f.pgm", 0.05)
    except GridmergeError:
        pass


def _seed_files() -> list[bytes]:
    files = [p.with_suffix(".pgm").read_bytes()[:4000] for p in REAL[:3]]
    ok, png = cv2.imencode(".png", np.full((8, 8), 205, np.uint8))
    return files + [encode_pgm(np.full((8, 8), 205, np.uint8)), png.tobytes()]


@_FUZZ
@given(st.data())
def test_fuzz_mutated_images(tmp_path, data):
    base = bytearray(data.draw(st.sampled_from(_seed_files())))
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(base) - 1))
        base[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(base)))
    (tmp_path / "f.pgm").write_bytes(bytes(base[:cut]))
    try:
        read_image_map(tmp_path / "f.pgm", 0.05, max_cells=10_000_000)
    except GridmergeError:
        pass


@_FUZZ
@given(st.text(max_size=200))
def test_fuzz_yaml_text(tmp_path, text):
    (tmp_path / "m.pgm").write_bytes(encode_pgm(np.full((4, 4), 254, np.uint8)))
    (tmp_path / "m.yaml").write_text("image: m.pgm\n" + text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)
            read_map(tmp_path / "m.yaml")
    except GridmergeError:
        pass


def test_real_yaml_copied_elsewhere(real_maps_dir, tmp_path):
    src = real_maps_dir / "lfz_robot_navigation"
    shutil.copy(src / "karto.pgm", tmp_path)
    shutil.copy(src / "karto.yaml", tmp_path)
    assert read_map(tmp_path / "karto.yaml") == load_real(src / "karto.yaml")

"""Fuzzing every file the CLI reads besides maps: transforms, run.json, world YAMLs, checkpoints.

Each property writes hostile contents, runs the command that reads the file in-process, and
requires the user-error contract: exit code 2, exactly one line on stderr naming the file, no
traceback, no output written. Contents that the reader happens to accept (random data can be
valid) are not refusals: a transform must then still end cleanly (exit 0, or exit 2 with one
line), and a valid world or model is left out (simulating or scoring with it takes seconds).
The plain tests at the end are the bugs fuzzing found, one fixed example each.
"""

from __future__ import annotations

import io
import json
import math
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.cli import main
from mapping import GridmergeError, OccupancyGrid, write_map
from merge.pipeline import read_transforms
from quality.model import DEFAULT_MODEL_PATH, model_from_checkpoint, read_checkpoint
from sim.worlds import world_from_yaml

FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
BASE_CKPT = torch.load(DEFAULT_MODEL_PATH, map_location="cpu", weights_only=True)
BASE_BYTES = DEFAULT_MODEL_PATH.read_bytes()


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> tuple[Path, Path]:
    """Two small maps, a.yaml and b.yaml: a walled room with clutter (it has fragments to score)."""
    d = tmp_path_factory.mktemp("maps")
    cells = np.zeros((64, 64), int)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    cells[20:25, 30:40] = cells[40, 5:25] = 100
    for name in ("a", "b"):
        write_map(OccupancyGrid.from_trinary(cells, 0.05), d / f"{name}.yaml")
    return d / "a.yaml", d / "b.yaml"


def cli(argv) -> tuple[int, list[str]]:
    """Run ``gridmerge`` in-process: its exit code and its stderr lines (no traceback allowed)."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    assert "Traceback" not in out.getvalue() + err.getvalue(), err.getvalue()
    return exc.value.code or 0, err.getvalue().splitlines()


def accepts(read: Callable[[], object]) -> bool:
    """Whether a reader takes the file: a GridmergeError is a refusal, any other exception a bug."""
    try:
        read()
    except GridmergeError:
        return False
    return True


def check(argv, path: Path, out: Path, accepted: bool) -> list[str]:
    """The CLI contract for a fuzzed input file ``path`` (``accepted``: its reader takes it)."""
    code, lines = cli(argv)
    if accepted:  # valid by chance: the command must still end cleanly, but may fail later on
        assert code in (0, 2) and len(lines) == code // 2, (code, lines)  # no line, or one error line
        return lines
    assert code == 2 and len(lines) == 1, (code, lines)
    assert lines[0].startswith("gridmerge: error: ") and str(path) in lines[0], lines
    assert not out.exists()
    return lines


@contextmanager
def scratch() -> Iterator[Path]:
    """A fresh folder per example (hypothesis reruns a test body many times in one tmp_path)."""
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


# -- transform files (merge --transform) -------------------------------------------------------


def check_transform(maps, content: str | bytes) -> list[str]:
    with scratch() as d:
        t, out = d / "t.json", d / "o.yaml"
        t.write_bytes(content.encode("utf-8", "surrogatepass") if isinstance(content, str) else content)
        accepted = accepts(lambda: read_transforms(t, [str(m) for m in maps]))
        argv = ["merge", *maps, "--transform", t, "--method", "max", "--out", out]
        return check(argv, t, out, accepted)


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.integers(min_value=10**300, max_value=10**4000),
)
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=20))
json_values = st.recursive(
    scalars, lambda kids: st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=8), kids, max_size=5)
)


def finite(v) -> bool:
    """Whether ``v`` is a number that converts to a finite float."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def as_json(value) -> str:
    return json.dumps(value)  # NaN and Infinity as Python writes them (which json.loads reads back)


#: JSON text for a pose value that is no finite number (hand-written text where json.dumps cannot write it).
bad_number_text = st.one_of(
    json_values.filter(lambda v: not finite(v)).map(as_json),
    st.integers(300, 6000).map(lambda n: "9" * n),  # beyond float's range, or beyond int's 4300 digits
    st.integers(1, 5000).map(lambda n: "[" * n + "0" + "]" * n),
)
#: A pose, as a JSON object's text, with one value that is no finite number, or a key missing or extra.
bad_pose_text = st.one_of(
    st.tuples(st.sampled_from(["x", "y", "yaw"]), bad_number_text).map(
        lambda kv: "{" + ", ".join(f'"{k}": {kv[1] if k == kv[0] else 0}' for k in ("x", "y", "yaw")) + "}"
    ),
    st.sets(st.sampled_from(["x", "y", "yaw", "z", "X", ""]))
    .filter(lambda keys: keys != {"x", "y", "yaw"})
    .map(lambda keys: as_json({k: 0.5 for k in sorted(keys)})),
    st.lists(st.floats(-5, 5), max_size=6).filter(lambda v: len(v) != 3).map(as_json),
)


@FUZZ
@given(content=st.binary(max_size=300) | st.text(max_size=100))
def test_transform_random_bytes(maps, content):
    check_transform(maps, content)


@FUZZ
@given(value=json_values)
def test_transform_random_json(maps, value):
    check_transform(maps, as_json(value))


@FUZZ
@given(pose=bad_pose_text, wrap=st.sampled_from(["{}", "[{}]", "[{}, {}]", "[]", "[[{}]]"]))
def test_transform_near_valid_poses(maps, pose, wrap):
    check_transform(maps, wrap.replace("{}", pose) if wrap != "[]" else "[]")


@FUZZ
@given(poses=st.lists(st.just({"x": 0.1, "y": 0.2, "yaw": 0.3}), max_size=4).filter(lambda p: len(p) != 1))
def test_transform_lists_of_the_wrong_length(maps, poses):
    assert "pose(s) for 2 maps" in check_transform(maps, as_json(poses))[0]


# -- run.json of gridmerge simulate, as a transform ---------------------------------------------

map_names = st.one_of(st.sampled_from(["a.yaml", "b.yaml", "robot_0.yaml", "a", ""]), json_values)
robot_entries = st.one_of(
    json_values,
    st.fixed_dictionaries(
        {"map": map_names, "map_world": map_names},
        optional={"map_to_world": json_values, "name": st.text(max_size=5)},
    ),
).map(as_json)
robot_entries_text = st.one_of(
    robot_entries,
    # a matching name with a pose that is no pose
    bad_pose_text.map(lambda p: '{"map": "a.yaml", "map_to_world": ' + p + "}"),
    bad_pose_text.map(lambda p: '{"map": "b.yaml", "map_to_world": ' + p + "}"),
)
robots_text = st.one_of(
    json_values.map(as_json), st.lists(robot_entries_text, max_size=4).map(lambda r: "[" + ", ".join(r) + "]")
)


@FUZZ
@given(robots=robots_text)
def test_run_json_robots(maps, robots):
    check_transform(maps, '{"world": "office-v0", "robots": ' + robots + "}")


# -- world YAMLs (simulate --world) -------------------------------------------------------------


def check_world(content: str | bytes) -> list[str]:
    with scratch() as d:
        w, out = d / "w.yaml", d / "out"
        w.write_bytes(content.encode("utf-8", "surrogatepass") if isinstance(content, str) else content)
        if accepts(lambda: world_from_yaml(w)):
            return []  # a valid world: simulating it is not what is fuzzed here
        argv = ["simulate", "--world", w, "--robots", "1", "--duration", "1", "--out", out]
        return check(argv, w, out, accepted=False)


yaml_values = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(),
        st.integers(10**300, 10**400),
        st.text(max_size=10),
    ),
    lambda kids: (
        st.lists(kids, max_size=5) | st.dictionaries(st.text(max_size=8) | st.integers(), kids, max_size=4)
    ),
)
coord = st.one_of(
    st.floats(-20, 20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(10**300, 10**400),
    st.text(max_size=4),
    st.none(),
    st.lists(st.floats(0, 1), max_size=2),
)
room = [[0, 0, 10, 0], [10, 0, 10, 6], [10, 6, 0, 6], [0, 6, 0, 0]]
bad_segment = st.lists(coord, max_size=6).filter(
    lambda s: len(s) != 4 or any(not isinstance(v, float) for v in s)
)
bad_box = st.one_of(
    yaml_values,
    st.fixed_dictionaries(
        {"center": st.lists(coord, max_size=3), "size": st.lists(coord, max_size=3)},
        optional={"yaw": coord, "colour": st.just("red")},
    ),
)
bad_polygon = st.one_of(yaml_values, st.lists(st.lists(coord, max_size=3), max_size=4))
near_valid_world = st.one_of(
    st.fixed_dictionaries(
        {"segments": st.lists(bad_segment, min_size=1, max_size=3).map(lambda s: room + s)}
    ),
    st.fixed_dictionaries({"segments": st.just(room), "boxes": st.lists(bad_box, min_size=1, max_size=2)}),
    st.fixed_dictionaries(
        {"segments": st.just(room), "polygons": st.lists(bad_polygon, min_size=1, max_size=2)}
    ),
    st.fixed_dictionaries({"segments": st.just(room), "wall_thickness_m": coord}),
    st.fixed_dictionaries({"segments": yaml_values}),
    st.fixed_dictionaries({"segments": st.just(room)}, optional={"name": yaml_values}).flatmap(
        lambda w: st.dictionaries(st.text(max_size=8), yaml_values, min_size=1, max_size=2).map(
            lambda extra: {**w, **{f"x{k}": v for k, v in extra.items()}}  # an unknown key
        )
    ),
)


@FUZZ
@given(content=st.binary(max_size=300) | st.text(max_size=100))
def test_world_random_bytes(content):
    check_world(content)


@FUZZ
@given(doc=yaml_values)
def test_world_random_yaml(doc):
    check_world(yaml.safe_dump(doc))


@FUZZ
@given(doc=near_valid_world)
def test_world_near_valid(doc):
    check_world(yaml.safe_dump(doc))


@settings(FUZZ, max_examples=10)  # PyYAML takes a second for a thousand levels
@given(depth=st.integers(1, 1000), kind=st.sampled_from(["[", "{a: "]))
def test_world_deeply_nested(depth, kind):
    close = "]" if kind == "[" else "}"
    check_world("segments: " + kind * depth + "0" + close * depth + "\n")


# -- checkpoints (score --model) -----------------------------------------------------------------


def check_checkpoint(maps, content: bytes) -> list[str]:
    with scratch() as d:
        m, out = d / "m.pt", d / "heat.png"
        m.write_bytes(content)
        if accepts(lambda: model_from_checkpoint(read_checkpoint(m), path=m)):
            return []  # a valid model: scoring with it (seconds on 2 busy cores) is not what is fuzzed here
        return check(["score", maps[0], "--model", m, "--heatmap", out], m, out, accepted=False)


def saved(obj, *, legacy: bool = False) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf, _use_new_zipfile_serialization=not legacy)
    return buf.getvalue()


tensors = st.builds(
    lambda shape, dtype, seed: (torch.randn(shape, generator=torch.Generator().manual_seed(seed)) * 3).to(
        dtype
    ),
    st.lists(st.integers(0, 4), max_size=3),
    st.sampled_from([torch.float32, torch.float64, torch.float16, torch.int64, torch.bool, torch.complex64]),
    st.integers(0, 2**31),
)
torch_values = st.recursive(
    st.one_of(scalars, tensors),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=10,
)


def wrong_weights(sd: dict, how: str, key: str, value) -> dict:
    sd = dict(sd)
    if how == "drop":
        del sd[key]
    elif how == "extra":
        sd["extra.weight"] = torch.zeros(3)
    elif how == "reshape":
        sd[key] = sd[key].reshape(-1)[:-1] if sd[key].numel() > 1 else sd[key].reshape(1, 1)
    elif how == "nan":
        sd[key] = torch.full_like(sd[key], float("nan"))
    else:
        sd[key] = value
    return sd


weights = st.builds(
    wrong_weights,
    st.just(BASE_CKPT["state_dict"]),
    st.sampled_from(["drop", "extra", "reshape", "nan", "replace"]),
    st.sampled_from(sorted(BASE_CKPT["state_dict"])),
    torch_values,
)
field_values = {
    "format": st.sampled_from(["gridmerge-qualitynet-v2", "", None]) | torch_values,
    "version": st.sampled_from([0, 2, "1", 1.0, True, None]) | tensors,
    "architecture": st.one_of(
        torch_values,
        st.tuples(st.sampled_from(sorted(BASE_CKPT["architecture"])), torch_values).map(
            lambda kv: {**BASE_CKPT["architecture"], kv[0]: kv[1]}
        ),
    ),
    "resolution_m": st.one_of(
        st.floats(allow_nan=True, allow_infinity=True), st.integers(-2, 2), st.just("0.05"), tensors
    ),
    "state_dict": weights | torch_values,
}
altered_checkpoint = st.sampled_from(sorted(field_values)).flatmap(
    lambda k: st.one_of(
        st.just({f: v for f, v in BASE_CKPT.items() if f != k}),  # the field removed
        field_values[k].map(lambda v: {**BASE_CKPT, k: v}),
    )
)


@FUZZ
@given(content=st.binary(max_size=300) | st.binary(max_size=300).map(lambda b: b"PK\x03\x04" + b))
def test_checkpoint_random_bytes(maps, content):
    check_checkpoint(maps, content)


@FUZZ
@given(cut=st.integers(0, len(BASE_BYTES) - 1))
def test_checkpoint_truncated(maps, cut):
    check_checkpoint(maps, BASE_BYTES[:cut])


@FUZZ
@given(at=st.integers(0, len(BASE_BYTES) - 1), byte=st.integers(0, 255))
def test_checkpoint_one_byte_changed(maps, at, byte):
    content = bytearray(BASE_BYTES)
    content[at] = byte
    check_checkpoint(maps, bytes(content))


@FUZZ
@given(obj=torch_values | st.just(torch.nn.Linear(3, 2).state_dict()), legacy=st.booleans())
def test_checkpoint_foreign_torch_files(maps, obj, legacy):
    check_checkpoint(maps, saved(obj, legacy=legacy))


@FUZZ
@given(ckpt=altered_checkpoint)
def test_checkpoint_fields_altered_or_removed(maps, ckpt):
    check_checkpoint(maps, saved(ckpt))


def test_the_shipped_checkpoint_is_accepted(maps):
    """The fuzzers' starting point is valid, so what they change is what gets refused."""
    assert check_checkpoint(maps, BASE_BYTES) == []
    with zipfile.ZipFile(io.BytesIO(BASE_BYTES)) as z:
        assert z.namelist()  # a zip archive, so truncation cuts into its members or directory


# -- the bugs fuzzing found ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ('{"x": 1' + "0" * 400 + ', "y": 0, "yaw": 0}', "must be finite"),  # OverflowError in float()
        ('{"x": 1' + "0" * 5000 + ', "y": 0, "yaw": 0}', "not valid JSON"),  # ValueError: > 4300 digits
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),  # RecursionError
        (
            '{"robots": [{"map_world": "a.yaml"}, {"map": "b.yaml", "map_to_world": [1'
            + "0" * 400
            + ", 0, 0]}]}",
            "must be finite",
        ),
    ],
    ids=["int-beyond-float", "int-beyond-4300-digits", "deep-nesting", "run-json-int-beyond-float"],
)
def test_transform_bugs(maps, content, match):
    assert match in check_transform(maps, content)[0]


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"\xff\xfe segments: []", "cannot read world file"),  # UnicodeDecodeError
        ("segments: [[0, 0, 1" + "0" * 400 + ", 0]]", "malformed geometry"),  # OverflowError
        ("segments: " + "[" * 1000 + "]" * 1000, "nested too deeply"),  # RecursionError
        ("segments: [[0, 0, 10, 0], {", "not valid YAML"),  # the YAML error's many lines
        ("segments: [[0, 0, 1.0e+308, 0], [0, 0, -1.0e+308, 0]]", "spans inf m"),  # numpy overflow warnings
        ("boxes: [{center: [1.7e+308, 0], size: [1.0e+308, 1]}]", "non-finite"),  # the same in a box
        ("wall_thickness_m: 1" + "0" * 400 + "\nsegments: [[0, 0, 1, 0]]", "<= 500"),  # OverflowError
    ],
    ids=[
        "not-utf8",
        "int-beyond-float",
        "deep-nesting",
        "yaml-error-lines",
        "overflow",
        "box-overflow",
        "thick",
    ],
)
def test_world_bugs(content, match):
    assert match in check_world(content)[0]


def _base(**fields) -> dict:
    return {**BASE_CKPT, **fields}


@pytest.mark.parametrize(
    ("ckpt", "match"),
    [
        (_base(version=torch.tensor([1, 1])), "version"),  # tensor == int is no bool
        (_base(architecture={**BASE_CKPT["architecture"], "fc_units": torch.tensor([50, 50])}), "fc_units"),
        (_base(architecture={**BASE_CKPT["architecture"], 7: 1}), "differs in 7"),  # sorting int and str keys
        (_base(version=torch.tensor([[4.6], [-0.9]])), "tensor([[ 4.6000], [-0.9000]])"),  # a repr's lines
        (_base(resolution_m=1e-9), "resolution_m"),  # scoring would allocate 10^18 cells
        (_base(resolution_m=1e9), "resolution_m"),
        (_base(resolution_m=math.inf), "resolution_m"),  # was refused, but without the file's name
        (_base(state_dict=wrong_weights(BASE_CKPT["state_dict"], "nan", "fc.bias", None)), "non-finite"),
        (_base(state_dict={k: v.to(torch.complex64) for k, v in BASE_CKPT["state_dict"].items()}), "complex"),
    ],
    ids=[
        "version-tensor",
        "arch-tensor",
        "arch-int-key",
        "multiline-repr",
        "res-tiny",
        "res-huge",
        "res-inf",
        "nan",
        "complex",
    ],
)
def test_checkpoint_bugs(maps, ckpt, match):
    assert match in check_checkpoint(maps, saved(ckpt))[0]

"""Commands that never judge a map start without torch (and the other heavy imports).

Each command runs in a fresh interpreter, which then reports what got imported.
The timing itself is measured by ``python -m benchmarks.perf.startup``, never asserted here.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mapping import OccupancyGrid, write_map

HEAVY = ("torch", "rerun", "ray", "matplotlib", "scipy.optimize", "scipy.stats")
PROBE = """
import json, sys
from benchmarks.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "heavy": sorted(m for m in %r if m in sys.modules)}), file=sys.stderr)
"""


def imports_of(argv: list[str]) -> dict:
    """Run ``gridmerge ARGV`` in a fresh interpreter; its exit code and the heavy modules it imported."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE % (HEAVY,), *argv], capture_output=True, text=True, timeout=120
    )
    return json.loads(proc.stderr.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def two_maps(tmp_path_factory):
    d = tmp_path_factory.mktemp("startup")
    r, c = np.indices((60, 80))
    rooms = np.where((r % 20 == 0) | (c % 25 == 0), 100, 0)
    write_map(OccupancyGrid.from_trinary(rooms, 0.05), d / "a.yaml")
    write_map(OccupancyGrid.from_trinary(np.roll(rooms, 3, axis=1), 0.05), d / "b.yaml")
    return d


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["info", "{d}/a.yaml"],
        ["metric", "{d}/a.yaml", "{d}/b.yaml"],
        ["merge", "{d}/a.yaml", "{d}/b.yaml", "--method", "max", "--out", "{d}/m.yaml"],
        ["merge", "{d}/a.yaml", "{d}/b.yaml", "--method", "naive", "--out", "{d}/n.yaml"],
        ["simulate", "--duration", "1", "--robots", "1", "--resolution", "0.1", "--out", "{d}/run"],
    ],
    ids=lambda a: a[0],
)
def test_commands_that_judge_no_map_import_no_torch(argv, two_maps):
    result = imports_of([a.format(d=two_maps) for a in argv])
    assert result == {"code": 0, "heavy": []}


def test_the_probe_sees_torch_when_a_map_is_scored(two_maps):
    # The check above can fail: scoring a map does import torch.
    result = imports_of(["score", str(two_maps / "a.yaml")])
    assert result["code"] == 0 and "torch" in result["heavy"]

"""Which CPU paths a run's bytes may depend on (docs/sim.md, "Across machines").

Another machine is stood in for by switches that make this one take other code
paths: OpenBLAS's kernels (``OPENBLAS_CORETYPE``), numpy's vector loops
(``NPY_DISABLE_CPU_FEATURES``) and OpenCV's (``OPENCV_CPU_DISABLE``). Each run is
a fresh interpreter, since the switches are read when the libraries load. A
test whose switch changes nothing in its probe skips: it would prove nothing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sim.mappers import SLAM_MAPPER

_RUN = """
import hashlib, json, sys
import cv2, numpy as np
try:
    from numpy._core._multiarray_umath import __cpu_features__
except ImportError:  # numpy 1
    from numpy.core._multiarray_umath import __cpu_features__
from mapping.slam import Slam
from sim import SimConfig, run_simulation

renders, render = [], Slam._render


def counted_render(slam):  # re-renders are counted: a run must have some to test them
    renders.append(1)
    render(slam)


Slam._render = counted_render
world, mapper, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
res = run_simulation(SimConfig(world=world, robot_count=2, noise_levels=0.3, seed=seed, duration_s=40.0,
                               mapper=mapper))
h = hashlib.sha256()
for r in res.robots:
    h.update(r.map.logodds.tobytes())
    h.update(r.map_world.logodds.tobytes())
    for poses in (r.trajectory.true, r.trajectory.est, r.trajectory.odom):  # every bit, not 6 decimals
        h.update(poses.tobytes())
    h.update(json.dumps(r.mapping, sort_keys=True).encode())
j = np.random.default_rng(0).normal(size=(120, 3))
print(json.dumps({
    "run": h.hexdigest(),
    "closures": [r.mapping.get("loop_closures", 0) for r in res.robots],
    "renders": len(renders),
    "blas": hashlib.sha256((j.T @ j).tobytes()).hexdigest(),
    "numpy_avx2_loops": bool(__cpu_features__.get("X86_V3", False)),
    "opencv_avx": bool(cv2.checkHardwareSupport(10)),  # CV_CPU_AVX
}))
"""


def _run(world: str, mapper: str, seed: int, **switches: str) -> dict:
    env = {**os.environ, **switches}
    out = subprocess.run(
        [sys.executable, "-c", _RUN, world, mapper, str(seed)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_odometry_mapping_does_not_depend_on_the_blas_kernels():
    """``odometry-v0`` maps without linear algebra: other BLAS kernels, the same bits."""
    here = _run("office-v1", "odometry-v0", 5)
    other = _run("office-v1", "odometry-v0", 5, OPENBLAS_CORETYPE="Prescott")
    if other["blas"] == here["blas"]:
        pytest.skip("OPENBLAS_CORETYPE=Prescott gives this machine's BLAS results: nothing to compare")
    assert other["run"] == here["run"]


def test_slam_does_not_depend_on_numpy_or_opencv_vector_paths():
    """The SLAM's search scores are whole numbers, its field a table and its submaps' warps nearest
    neighbour: other numpy and OpenCV loops, the same bytes, closures and re-renders included (the
    BLAS is another matter: see the module doc). The default mapper, as ``gridmerge simulate`` runs it."""
    here = _run("office-v0", SLAM_MAPPER, 1)
    if not (here["numpy_avx2_loops"] and here["opencv_avx"]):  # numpy 2's X86_V3 group: AVX2 and FMA3
        pytest.skip("no numpy X86_V3 loops or OpenCV AVX loops here to switch off")
    other = _run(
        "office-v0",
        SLAM_MAPPER,
        1,
        NPY_DISABLE_CPU_FEATURES="X86_V3",
        OPENCV_CPU_DISABLE="AVX2,AVX,FP16,SSE4.2,SSE4.1",
    )
    assert not other["numpy_avx2_loops"] and not other["opencv_avx"], "the switches did not take"
    assert sum(here["closures"]) > 0, "a run without loop closures would not test the pose graph's inputs"
    assert here["renders"] > 0, "a run without re-renders would not test the submaps' warps"
    assert other["run"] == here["run"]

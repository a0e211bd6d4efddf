"""Dense QualityNet scoring (FC layers as convolutions, tiled) against fragment-by-fragment batching.

``python -m benchmarks.perf.score_dense --json``. Both give P(good) for every
fragment on the stride-8 lattice of a 1000 x 1000 map; they must agree to 1e-4
(``max_abs_diff``) before they are timed. ``--memory`` also scores a
4000 x 4000 map in a fresh process, once with the dense pass alone
(``memory_4000_dense``) and once with the whole of ``quality.score``, 16
turned views and the region map (``memory_4000_score``), and reports each
process's peak resident memory (``ru_maxrss``), how far that peak lies above
the resident memory after the imports and the model (the map itself, 64 MiB,
and the scoring), and the seconds taken.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from benchmarks.perf.common import best_time_s, parser, report
from quality.fragments import extract
from quality.model import load_model
from quality.net import batched_good_prob, dense_good_prob, lattice_shape

_MEMORY_CHILD = """
import json, resource, time
import numpy as np
from mapping import OccupancyGrid
from quality import score
from quality.model import load_model
from quality.net import dense_good_prob
model = load_model()
status = open("/proc/self/status").read().split("VmRSS:")[1]
before = int(status.split()[0])  # current resident KiB, after imports and the model
rng = np.random.default_rng(0)
prob = (rng.random(({n}, {n}), dtype=np.float32) < 0.05).astype(np.float32)
t0 = time.perf_counter()
if "{what}" == "dense":
    shape = list(dense_good_prob(model.net, prob).shape)
else:  # the whole of quality.score: 16 turned views, region map
    shape = list(score(OccupancyGrid.from_prob(prob, 0.05), model=model).region.shape)
seconds = time.perf_counter() - t0
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({{"before_kib": before, "peak_kib": after, "outputs": shape, "seconds": seconds}}))
"""


def lattice_fragments(prob: np.ndarray) -> np.ndarray:
    rows, cols = lattice_shape(prob.shape)
    pos = np.stack(np.meshgrid(np.arange(rows) * 8, np.arange(cols) * 8, indexing="ij"), -1).reshape(-1, 2)
    return extract(prob, pos)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=1000, help="side of the timed map (cells)")
    p.add_argument("--memory", action="store_true", help="also measure peak memory on a 4000 x 4000 map")
    args = p.parse_args()
    net = load_model().net
    rng = np.random.default_rng(0)
    n = args.size
    prob = np.where(rng.random((n, n)) < 0.05, 1.0, np.where(rng.random((n, n)) < 0.3, 0.5, 0.0))
    prob = prob.astype(np.float32)
    dense = dense_good_prob(net, prob)
    batched = batched_good_prob(net, lattice_fragments(prob)).reshape(dense.shape)
    diff = float(np.abs(dense - batched).max())
    assert diff < 1e-4, f"dense and batched scoring disagree by {diff}"
    t_ref = best_time_s(lambda: batched_good_prob(net, lattice_fragments(prob)), repeat=args.repeat)
    t_fast = best_time_s(lambda: dense_good_prob(net, prob), repeat=args.repeat)
    result = {
        "benchmark": "score_dense",
        "shape": [n, n],
        "fragments": int(dense.size),
        "baseline": "batched_good_prob over every stride-8 fragment (extract + forward, batch 4096)",
        "baseline_s": t_ref,
        "fast_s": t_fast,
        "ratio": t_ref / t_fast,
        "max_abs_diff": diff,
    }
    if args.memory:
        for what in ("dense", "score"):
            proc = subprocess.run(
                [sys.executable, "-c", _MEMORY_CHILD.format(n=4000, what=what)],
                capture_output=True,
                text=True,
                check=True,
            )
            mem = json.loads(proc.stdout)
            result[f"memory_4000_{what}"] = {
                "peak_rss_gib": mem["peak_kib"] / 2**20,
                "rss_after_imports_gib": mem["before_kib"] / 2**20,
                "peak_above_imports_gib": (mem["peak_kib"] - mem["before_kib"]) / 2**20,
                "outputs": mem["outputs"],
                "seconds": mem["seconds"],
            }
    report(result, as_json=args.json)


if __name__ == "__main__":
    main()

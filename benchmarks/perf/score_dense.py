"""Dense QualityNet scoring (FC layers as convolutions, tiled) against fragment-by-fragment batching.

``python -m benchmarks.perf.score_dense --json``. Both give P(good) for every
fragment on the stride-8 lattice of a 1000 x 1000 map; they must agree to 1e-4
(``max_abs_diff``) before they are timed. Then, on a 2000 x 2000 map
(``--score-size``), the whole of ``quality.score`` with the default model
against one dense pass of the seed network (``seed-v0``) over that map
(``score_vs_dense``: the issue's limit is 8; ``view_passes`` counts the dense
passes the views take, 4 with ``quality-v1``, which judges a view once for its
four quarter turns; ``score_vs_dense_quality-v1``, the same for the other
shipped model), and the seed network's multiply-accumulates per second
against those of plain ``conv2d`` calls of the same layer shapes on one tile
(``macs``: the fused pass, pools and ReLU included, against the unfused
layers' convolutions alone). ``--memory`` also scores a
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
from functools import partial

import numpy as np
import torch

from benchmarks.perf.common import best_time_s, parser, report
from mapping import OccupancyGrid
from quality import score
from quality.fragments import EVAL_STEP, RECEPTIVE_CELLS, TILE_OUTPUTS, extract
from quality.model import SHIPPED_MODELS, load_model
from quality.net import batched_good_prob, dense_good_prob, lattice_shape
from quality.score import VIEW_TURNS_DEG

_MEMORY_CHILD = """
import json, resource, time
import numpy as np
from mapping import OccupancyGrid
from quality import score
from quality.model import SHIPPED_MODELS, load_model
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


def random_map(n: int, rng: np.random.Generator) -> np.ndarray:
    """An ``n x n`` map of probabilities, every cell known: 5 % walls, 30 % grey, the rest free."""
    prob = np.where(rng.random((n, n)) < 0.05, 1.0, np.where(rng.random((n, n)) < 0.3, 0.5, 0.0))
    return prob.astype(np.float32)


def layer_inputs(net, side: int) -> list[tuple[torch.Tensor, torch.Tensor, tuple[int, ...]]]:
    """Each convolution of the dense pass over a ``side``-cell tile: (weight, bias, its input's shape)."""
    c1, c2, c3 = net.features[0::3]
    a = (side - 2) // 2  # conv 3x3 then pool 2x2/2
    b = (a - 2) // 2
    c = (b - 2 - 3) // 2 + 1  # conv 3x3 then pool 3x3/2
    return [
        (c1.weight, c1.bias, (1, 1, side, side)),
        (c2.weight, c2.bias, (1, 8, a, a)),
        (c3.weight, c3.bias, (1, 16, b, b)),
        (net.fc.weight[:, :, None, None], net.fc.bias, (1, 32, c, c)),
        (net.out.weight[:, :, None, None], net.out.bias, (1, 50, c, c)),
    ]


@torch.no_grad()
def mac_rates(net, *, repeat: int) -> dict:
    """Multiply-accumulates per second of one dense tile, and of bare conv2d calls of its layer shapes."""
    side = EVAL_STEP * (TILE_OUTPUTS - 1) + RECEPTIVE_CELLS
    tile = torch.from_numpy(random_map(side, np.random.default_rng(1)) * 2 - 1)[None, None]
    layers = layer_inputs(net, side)
    assert net.dense_logits(tile).shape[-2:] == layers[-1][2][-2:]
    macs, plain_s = 0, 0.0
    for weight, bias, shape in layers:
        x = torch.randn(shape, generator=torch.Generator().manual_seed(0))
        y = torch.nn.functional.conv2d(x, weight, bias)
        macs += y.numel() * weight[0].numel()
        plain_s += best_time_s(partial(torch.nn.functional.conv2d, x, weight, bias), repeat=repeat)
    dense_s = best_time_s(lambda: net.dense_logits(tile), repeat=repeat)
    return {
        "tile_cells": [side, side],
        "macs": macs,
        "dense_tile_s": dense_s,
        "dense_gmac_per_s": macs / dense_s / 1e9,
        "plain_conv2d_s": plain_s,
        "plain_conv2d_gmac_per_s": macs / plain_s / 1e9,
        "dense_over_plain": dense_s / plain_s,
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=1000, help="side of the timed map (cells)")
    p.add_argument("--score-size", type=int, default=2000, help="side of the map scored whole (cells)")
    p.add_argument("--memory", action="store_true", help="also measure peak memory on a 4000 x 4000 map")
    args = p.parse_args()
    model = load_model()
    net = model.net
    rng = np.random.default_rng(0)
    n = args.size
    prob = random_map(n, rng)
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
    big = random_map(args.score_size, rng)
    grid = OccupancyGrid.from_prob(big, model.resolution_m)
    seed_net = load_model("seed-v0").net
    t_pass = best_time_s(lambda: dense_good_prob(seed_net, big), repeat=args.repeat)
    for model_id in SHIPPED_MODELS:  # the default first, the same map, the same run
        m = load_model(model_id)
        t_score = best_time_s(lambda m=m: score(grid, model=m), repeat=args.repeat)
        key = "score_vs_dense" if m is model else f"score_vs_dense_{model_id}"
        result[key] = {
            "shape": [args.score_size] * 2,
            "model": model_id,
            "views": 4 * len(VIEW_TURNS_DEG),
            "view_passes": len(VIEW_TURNS_DEG) * (1 if m.net.quarter_turn_invariant else 4),
            "dense_pass_s": t_pass,
            "model_dense_pass_s": best_time_s(lambda m=m: dense_good_prob(m.net, big), repeat=args.repeat),
            "score_s": t_score,
            "ratio": t_score / t_pass,
        }
    result["macs"] = mac_rates(seed_net, repeat=args.repeat)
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

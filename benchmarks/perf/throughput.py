"""Benchmark throughput: trials per minute with 1 and 2 workers, locally and on a local Ray instance.

``python -m benchmarks.perf.throughput --json``. All four runs execute the same
trials (the ``smoke`` preset's, or ``--trials N`` of ``quick``) in this one
process, so their ratios are measured on the same machine at the same time.
The Ray runs are skipped, and say so, when the ``cluster`` extra is absent.
"""

from __future__ import annotations

import time

from benchmarks.bench.executors import run_all
from benchmarks.bench.scenarios import expand, get_preset
from benchmarks.bench.trial import run_trial
from benchmarks.perf.common import parser, report


def _trials_per_minute(specs, executor: str, workers: int) -> float:
    t0 = time.perf_counter()
    n = sum(1 for _ in run_all(run_trial, specs, executor=executor, workers=workers))
    return 60.0 * n / (time.perf_counter() - t0)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=6, help="how many of the quick preset's trials to run")
    args = p.parse_args()
    specs = expand(get_preset("quick"), master_seed=0)[: args.trials]
    result: dict = {"benchmark": "bench", "trials": len(specs), "preset": "quick"}
    for workers in (1, 2):
        result[f"local_{workers}_trials_per_min"] = _trials_per_minute(specs, "local", workers)
    try:
        import ray  # noqa: F401

        for workers in (1, 2):
            result[f"ray_{workers}_trials_per_min"] = _trials_per_minute(specs, "ray", workers)
    except ImportError:
        result["ray"] = "skipped: the 'cluster' extra is not installed"
    result["baseline"] = "local executor, 1 worker"
    result["ratio"] = result["local_2_trials_per_min"] / result["local_1_trials_per_min"]
    if "ray_2_trials_per_min" in result:
        result["ray_ratio"] = result["ray_2_trials_per_min"] / result["ray_1_trials_per_min"]
    result["target_ratio"] = 1.6
    report(result, as_json=args.json)


if __name__ == "__main__":
    main()

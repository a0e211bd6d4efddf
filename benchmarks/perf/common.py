"""What every speed benchmark shares: a best-of-N timer, the machine's figures, the JSON report."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable


def best_time_s(fn: Callable[[], object], *, repeat: int = 3) -> float:
    """The fastest of ``repeat`` wall-clock runs of ``fn`` (the least disturbed by other load)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def machine() -> dict:
    """The figures a reader needs to compare timings across machines."""
    import numpy as np

    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    try:
        info["affinity_cpus"] = len(os.sched_getaffinity(0))
    except AttributeError:
        pass
    try:
        info["loadavg_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    return info


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--repeat", type=int, default=3, help="timed repetitions; the best is kept")
    return p


def report(result: dict, *, as_json: bool) -> None:
    """Print the result as one JSON object, or as aligned text lines."""
    result = {**result, "machine": machine()}
    if as_json:
        sys.stdout.write(json.dumps(result) + "\n")
    else:
        for k, v in result.items():
            print(f"{k:>20}: {v}")

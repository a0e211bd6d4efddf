"""Start-up: ``gridmerge --help`` and ``gridmerge info MAP`` against ``python -c "import numpy, cv2"``.

``python -m benchmarks.perf.startup [--json] [--repeat N]``. Every command is a
fresh process, timed from launch to exit, ``--repeat`` times (default 10);
the medians are reported. The baseline is what any gridmerge command must pay
(numpy and OpenCV), so ``*_over_baseline_s`` is gridmerge's own start-up; the
target is at most 0.3 s. The map is a 400 x 400 grid written to a temporary folder.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.perf.common import parser, report
from mapping import OccupancyGrid, write_map

TARGET_OVER_BASELINE_S = 0.3


def median_wall_s(argv: list[str], repeat: int) -> float:
    """The median wall time of ``repeat`` runs of ``argv`` (each must exit 0)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.set_defaults(repeat=10)
    args = p.parse_args()
    gridmerge = [sys.executable, "-m", "benchmarks.cli"]
    with tempfile.TemporaryDirectory(prefix="gridmerge-startup-") as tmp:
        r, c = np.indices((400, 400))
        rooms = np.where((r % 80 == 0) | (c % 100 == 0), 100, 0)
        yaml_path = Path(tmp) / "map.yaml"
        write_map(OccupancyGrid.from_trinary(rooms, 0.05), yaml_path)
        baseline = median_wall_s([sys.executable, "-c", "import numpy, cv2"], args.repeat)
        help_s = median_wall_s([*gridmerge, "--help"], args.repeat)
        info_s = median_wall_s([*gridmerge, "info", str(yaml_path)], args.repeat)
    report(
        {
            "benchmark": "startup",
            "repeat": args.repeat,
            "baseline": 'python -c "import numpy, cv2"',
            "baseline_s": baseline,
            "help_s": help_s,
            "info_s": info_s,
            "help_over_baseline_s": help_s - baseline,
            "info_over_baseline_s": info_s - baseline,
            "target_over_baseline_s": TARGET_OVER_BASELINE_S,
            "ratio": max(help_s, info_s) / baseline,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()

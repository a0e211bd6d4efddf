"""Rasterising the truth: each lived-in ``-v1`` world against its ``-v0`` counterpart, per cell.

``python -m benchmarks.perf.truth --json [--seeds N]``. For each family
(office, warehouse, cave) and world seed, the best of ``--repeat`` timings of
``ground_truth(world, 0.05)``, divided by the truth's cell count, since the
``-v1`` and ``-v0`` layouts of one seed differ in size. ``ratio`` is the largest
family's median ``-v1`` over median ``-v0`` time per cell; the target is 2.
"""

from __future__ import annotations

import statistics

from benchmarks.perf.common import best_time_s, parser, report
from sim import ground_truth, make_world

FAMILIES = ("office", "warehouse", "cave")


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5, help="world seeds per world")
    args = p.parse_args()
    rows = {}
    for family in FAMILIES:
        row = {}
        for version in ("v0", "v1"):
            per_cell = []
            for seed in range(args.seeds):
                world = make_world(f"{family}-{version}", seed)
                cells = ground_truth(world, 0.05).logodds.size
                per_cell.append(
                    best_time_s(lambda w=world: ground_truth(w, 0.05), repeat=args.repeat) / cells
                )
            row[f"{version}_ns_per_cell"] = 1e9 * statistics.median(per_cell)
        row["ratio"] = row["v1_ns_per_cell"] / row["v0_ns_per_cell"]
        rows[family] = row
    report(
        {
            "benchmark": "truth",
            "resolution_m": 0.05,
            "baseline": "the -v0 world of the family, per cell",
            "families": rows,
            "ratio": max(r["ratio"] for r in rows.values()),
            "target_ratio": 2.0,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()

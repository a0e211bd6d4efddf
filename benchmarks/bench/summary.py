"""The benchmark summary: per-scenario tables of ψ per rule, with uncertainty and paired tests.

For each scenario and merge rule: the mean masked ψ with a bootstrap 95 %
confidence interval over trials, the change relative to ``naive``, the win
rate against ``naive`` (share of trials with a strictly lower ψ), the
no-degradation rate (share of trials whose merge is no worse than the better
input, both judged over the same observed area) and a paired Wilcoxon
signed-rank test against ``naive``. The bootstrap uses a fixed seed, so the
same trials give the same bytes.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from merge import METHODS

BOOTSTRAP_RESAMPLES = 2000


def bootstrap_ci(values: np.ndarray, *, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean (``scipy.stats.bootstrap``, seeded); one value is its own CI.

    >>> bootstrap_ci(np.array([1.0, 1.0, 1.0]))
    (1.0, 1.0)
    """
    from scipy.stats import bootstrap  # 0.3-0.5 s to import: only once a summary is made

    values = np.asarray(values, np.float64)
    if len(values) < 2:
        return float(values.mean()), float(values.mean())
    ci = bootstrap(
        (values,),
        np.mean,
        confidence_level=level,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(seed),
    ).confidence_interval
    return float(ci.low), float(ci.high)


def paired_p_value(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value for paired samples (1.0 when they never differ)."""
    if np.allclose(a, b) or len(a) < 2:
        return 1.0
    from scipy.stats import wilcoxon

    return float(wilcoxon(a, b, zero_method="zsplit").pvalue)


def summarise(rows: list[dict]) -> dict[str, list[dict]]:
    """Per scenario, one record per rule with the statistics above."""
    by: dict[str, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        by[row["scenario"]][row["method"]][row["index"]] = row
    out: dict[str, list[dict]] = {}
    for scenario in sorted(by):
        methods = by[scenario]
        trials = sorted(set.intersection(*(set(m) for m in methods.values())))
        naive = (
            np.array([methods["naive"][i]["psi_masked_cells"] for i in trials])
            if "naive" in methods
            else None
        )
        records = []
        for method in [m for m in METHODS if m in methods]:
            psi = np.array([methods[method][i]["psi_masked_cells"] for i in trials])
            best_input = np.array([min(methods[method][i]["inputs_psi"]) for i in trials])
            lo, hi = bootstrap_ci(psi)
            rec = {
                "method": method,
                "trials": len(trials),
                "psi_mean": float(psi.mean()),
                "ci_lo": lo,
                "ci_hi": hi,
                "no_degradation": float((psi <= best_input + 1e-9).mean()),
                "coverage": float(np.mean([methods[method][i]["coverage"] for i in trials])),
            }
            if naive is not None:
                rec["delta_vs_naive"] = float(psi.mean() / naive.mean() - 1.0) if naive.mean() else math.nan
                rec["win_rate_vs_naive"] = float((psi < naive - 1e-9).mean())
                rec["p_vs_naive"] = paired_p_value(psi, naive)
            records.append(rec)
        out[scenario] = records
    return out


#: An accepted alignment further than this from the true relative pose is a wrong merge.
WRONG_ALIGNMENT_M, WRONG_ALIGNMENT_DEG = 0.15, 2.0


def alignment_summary(rows: list[dict]) -> dict[str, dict]:
    """Per scenario with estimated transforms: how often the team was merged, refused, or merged wrongly.

    Counted per trial (a trial is merged only when every map is placed) and per
    placed map; wrong is an accepted alignment beyond :data:`WRONG_ALIGNMENT_M`
    or :data:`WRONG_ALIGNMENT_DEG` of the truth.
    """
    trials: dict[str, dict[int, dict]] = defaultdict(dict)
    for row in rows:
        if row["estimator"] != "true":
            trials[row["scenario"]][row["index"]] = row
    out = {}
    for scenario in sorted(trials):
        rs = list(trials[scenario].values())
        wrong_map = [
            [
                m > WRONG_ALIGNMENT_M or d > WRONG_ALIGNMENT_DEG
                for m, d in zip(r["align_error_m"], r["align_error_deg"], strict=True)
            ]
            for r in rs
        ]
        merged = [r["merged"] for r in rs]
        maps = sum(len(w) for w in wrong_map)
        out[scenario] = {
            "estimator": rs[0]["estimator"],
            "trials": len(rs),
            "merged": sum(merged) / len(rs),
            "refused": 1 - sum(merged) / len(rs),
            "wrong_accepted": sum(m and any(w) for m, w in zip(merged, wrong_map, strict=True)) / len(rs),
            "maps_correct": sum(not x for w in wrong_map for x in w) / max(1, maps),
        }
    return out


def to_markdown(summary: dict[str, list[dict]], *, header: str = "", alignment: dict | None = None) -> str:
    """The tables as markdown (one per scenario)."""
    lines = [header.rstrip(), ""] if header else []
    for scenario, records in summary.items():
        n = records[0]["trials"] if records else 0
        lines += [
            f"### {scenario} ({n} trials)",
            "",
            "| rule | mean ψ (cells) | 95 % CI | vs naive | wins vs naive | no-degradation | Wilcoxon p "
            "| coverage |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in records:
            vs = "—" if r["method"] == "naive" else f"{100 * r['delta_vs_naive']:+.1f} %"
            win = "—" if r["method"] == "naive" else f"{100 * r['win_rate_vs_naive']:.0f} %"
            p = "—" if r["method"] == "naive" else f"{r['p_vs_naive']:.3g}"
            lines.append(
                f"| {r['method']} | {r['psi_mean']:.3f} | [{r['ci_lo']:.3f}, {r['ci_hi']:.3f}] | {vs} | "
                f"{win} | {100 * r['no_degradation']:.0f} % | {p} | {100 * r['coverage']:.0f} % |"
            )
        a = (alignment or {}).get(scenario)
        if a is not None:
            lines += [
                "",
                f"Alignment ({a['estimator']}, per trial): merged {100 * a['merged']:.0f} %, refused "
                f"{100 * a['refused']:.0f} %, merged wrongly {100 * a['wrong_accepted']:.0f} % (an "
                f"alignment beyond {WRONG_ALIGNMENT_M:g} m or {WRONG_ALIGNMENT_DEG:g}°); per map, within "
                f"those bounds: {100 * a['maps_correct']:.0f} %.",
            ]
        lines.append("")
    return "\n".join(lines)

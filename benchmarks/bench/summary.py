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


def group_of(row: dict) -> str:
    """A row's table: its scenario, and the estimator that placed its maps unless they were true."""
    return row["scenario"] if row["estimator"] == "true" else f"{row['scenario']} / {row['estimator']}"


def summarise(rows: list[dict]) -> dict[str, list[dict]]:
    """Per scenario (and estimator), one record per rule with the statistics above."""
    by: dict[str, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for row in rows:
        by[group_of(row)][row["method"]][row["index"]] = row
    out: dict[str, list[dict]] = {}
    for group in sorted(by):
        methods = by[group]
        trials = sorted(set.intersection(*(set(m) for m in methods.values())))
        naive = (
            np.array([methods["naive"][i]["psi_masked_cells"] for i in trials])
            if "naive" in methods
            else None
        )
        records = []
        for method in sorted(methods, key=lambda m: (METHODS.index(m) if m in METHODS else len(METHODS), m)):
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
                "psi_true_poses_mean": float(
                    np.mean([methods[method][i]["psi_true_poses_masked_cells"] for i in trials])
                ),
            }
            if naive is not None:
                rec["delta_vs_naive"] = float(psi.mean() / naive.mean() - 1.0) if naive.mean() else math.nan
                rec["win_rate_vs_naive"] = float((psi < naive - 1e-9).mean())
                rec["p_vs_naive"] = paired_p_value(psi, naive)
            records.append(rec)
        out[group] = records
    return out


#: A placed map further than this from where it truly lies is a wrong alignment.
WRONG_ALIGNMENT_M, WRONG_ALIGNMENT_DEG = 0.15, 2.0


def alignment_summary(rows: list[dict]) -> dict[str, dict]:
    """Per scenario and estimator: how often maps were placed right, placed wrongly, or refused.

    Counted per map (every map but the anchor, map 0) and per trial: a trial
    succeeds when every map is placed right, is a wrong accept when any map is
    placed wrongly (beyond :data:`WRONG_ALIGNMENT_M` or :data:`WRONG_ALIGNMENT_DEG`),
    and is refused otherwise.
    """
    trials: dict[str, dict[int, dict]] = defaultdict(dict)
    for row in rows:
        if row["estimator"] != "true" and row["placed"]:  # imported merges say nothing of placement
            trials[group_of(row)][row["index"]] = row
    out = {}
    for group in sorted(trials):
        rs = list(trials[group].values())
        maps = []  # per map: "right", "wrong" or "refused"
        per_trial = []
        for r in rs:
            states = [
                "refused"
                if not placed
                else ("wrong" if m > WRONG_ALIGNMENT_M or d > WRONG_ALIGNMENT_DEG else "right")
                for placed, m, d in zip(
                    r["placed"][1:], r["align_error_m"], r["align_error_deg"], strict=True
                )
            ]
            maps += states
            per_trial.append(
                "wrong" if "wrong" in states else ("refused" if "refused" in states else "right")
            )
        out[group] = {
            "estimator": rs[0]["estimator"],
            "trials": len(rs),
            "maps": len(maps),
            **{f"maps_{s}": maps.count(s) / max(1, len(maps)) for s in ("right", "wrong", "refused")},
            **{f"trials_{s}": per_trial.count(s) / len(rs) for s in ("right", "wrong", "refused")},
        }
    return out


def to_markdown(summary: dict[str, list[dict]], *, header: str = "", alignment: dict | None = None) -> str:
    """The tables as markdown (one per scenario and estimator), and the estimators side by side."""
    lines = [header.rstrip(), ""] if header else []
    for group, records in summary.items():
        n = records[0]["trials"] if records else 0
        estimated = group in (alignment or {})
        lines += [
            f"### {group} ({n} trials)",
            "",
            "| rule | mean ψ (cells) | 95 % CI | vs naive | wins vs naive | no-degradation | Wilcoxon p "
            "| coverage |" + (" ψ, true poses |" if estimated else ""),
            "|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if estimated else ""),
        ]
        for r in records:
            against = r["method"] != "naive" and "delta_vs_naive" in r  # no naive: nothing to compare
            vs = f"{100 * r['delta_vs_naive']:+.1f} %" if against else "—"
            win = f"{100 * r['win_rate_vs_naive']:.0f} %" if against else "—"
            p = f"{r['p_vs_naive']:.3g}" if against else "—"
            lines.append(
                f"| {r['method']} | {r['psi_mean']:.3f} | [{r['ci_lo']:.3f}, {r['ci_hi']:.3f}] | {vs} | "
                f"{win} | {100 * r['no_degradation']:.0f} % | {p} | {100 * r['coverage']:.0f} % |"
                + (f" {r['psi_true_poses_mean']:.3f} |" if estimated else "")
            )
        lines.append("")
    if alignment:
        lines += [
            "### Alignment, per estimator",
            "",
            f"A map is placed right within {WRONG_ALIGNMENT_M:g} m and {WRONG_ALIGNMENT_DEG:g}° of where "
            "it truly lies; a trial succeeds when every map is placed right, and is a wrong accept "
            "when any map is placed wrongly.",
            "",
            "| scenario / estimator | trials | maps | right (maps) | wrong (maps) | refused (maps) "
            "| right (trials) | wrong (trials) | refused (trials) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for group, a in alignment.items():
            rates = " | ".join(
                f"{100 * a[f'{unit}_{s}']:.0f} %"
                for unit in ("maps", "trials")
                for s in ("right", "wrong", "refused")
            )
            lines.append(f"| {group} | {a['trials']} | {a['maps']} | {rates} |")
        lines.append("")
    return "\n".join(lines)

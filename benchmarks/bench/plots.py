"""The benchmark's figures: ψ per rule against the noise gap, and CNN-weighted against oracle."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from mapping import atomic_write_bytes
from mapping.figures import png_bytes, pyplot
from merge import METHODS

COLOURS = {
    "naive": "#7f7f7f",
    "max": "#1f77b4",
    "weighted": "#2ca02c",
    "reject": "#9467bd",
    "prune": "#ff7f0e",
    "oracle": "#d62728",
}


def _save(fig, path: Path) -> Path:
    atomic_write_bytes(path, png_bytes(fig, dpi=120))
    return path


def plot_psi_vs_gap(rows: list[dict], path: Path) -> Path:
    """Mean masked ψ per rule against the noise gap (max minus min level of the team)."""
    fig, ax = pyplot().subplots(figsize=(6.4, 4.2))
    by: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        gap = round(max(row["noise"]) - min(row["noise"]), 2)
        by[row["method"]][gap].append(row["psi_masked_cells"])
    for method in [m for m in METHODS if m in by]:
        gaps = sorted(by[method])
        means = [float(np.mean(by[method][g])) for g in gaps]
        ax.plot(gaps, means, "o-", color=COLOURS[method], label=method)
    ax.set_xlabel("noise gap between robots (max − min level)")
    ax.set_ylabel("ψ against the truth, observed area (cells)")
    ax.set_title("Merge error against noise gap")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_weighted_vs_oracle(rows: list[dict], path: Path) -> Path:
    """Per trial: ψ of CNN-weighted merging against ψ of the oracle (true local quality)."""
    plt = pyplot()
    psi: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
    for row in rows:
        psi[(row["scenario"], row["index"])][row["method"]] = row["psi_masked_cells"]
    pairs = [
        (v["oracle"], v["weighted"], k[0]) for k, v in sorted(psi.items()) if {"oracle", "weighted"} <= set(v)
    ]
    fig, ax = plt.subplots(figsize=(4.8, 4.6))
    for scenario in sorted({p[2] for p in pairs}):
        xs = [p[0] for p in pairs if p[2] == scenario]
        ys = [p[1] for p in pairs if p[2] == scenario]
        ax.scatter(xs, ys, s=18, label=scenario)
    if pairs:
        hi = max(max(p[0], p[1]) for p in pairs) * 1.05
        ax.plot([0, hi], [0, hi], "k--", lw=1, label="equal")
        ax.set_xlim(0, hi)
        ax.set_ylim(0, hi)
    ax.set_xlabel("ψ, oracle (true local quality)")
    ax.set_ylabel("ψ, weighted (CNN quality)")
    ax.set_title("CNN-weighted against oracle")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)

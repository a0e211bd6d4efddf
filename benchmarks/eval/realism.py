"""The realism table: simulated maps of the lived-in worlds beside the real SLAM maps, in figures
that need no truth (:mod:`mapping.appearance`).

Every map is first brought to the quality model's 0.05 m, class-aware, as the
scorer does. The simulated maps come from one robot per run, mapping with the
default mapper, at noise levels 0, 0.5 and 1, several evaluation seeds per
``-v1`` world; a run ends when the robot has mapped the place (the simulator's
``stop_coverage``) or at its duration, as a mapping session does. The target,
for every figure: the real maps' median lies between the smallest and the
largest per-level median of the simulated maps.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from benchmarks.bench.executors import run_all
from benchmarks.data.real_maps import load_real, real_map_paths
from benchmarks.eval.config import RealismConfig
from benchmarks.eval.docs import write_into_docs
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import OccupancyGrid, atomic_write_bytes, check_writable_dir
from mapping.appearance import FIGURES, appearance
from mapping.figures import png_bytes, pyplot
from quality.fragments import to_model_resolution

#: Where the table goes in a document given to ``--docs``.
DOCS_BEGIN, DOCS_END = "<!-- realism:begin -->", "<!-- realism:end -->"
#: The real map shown beside a simulated one.
PICTURE_REAL = "whill_nus_lab/gmapping.yaml"
LABELS = {
    "occupied_share": "occupied share of known",
    "wall_thickness_m": "wall thickness (m)",
    "specks_per_100m2": "specks per 100 m²",
    "spikes_per_100m2": "spikes per 100 m²",
    "open_share": "free > 3 m from walls, share of known",
}


def jobs(config: RealismConfig) -> list[dict]:
    """Every simulation of the table, in a fixed order, on evaluation seeds."""
    out = []
    for w, world in enumerate(config.worlds):
        for level in config.levels:
            for k in range(config.seeds_per_world):
                out.append(
                    {
                        "world": world,
                        "world_seed": EVAL_SEED_MIN + 1000 * w + k,
                        "seed": EVAL_SEED_MIN + 1000 * w + 100 * k + round(10 * level),
                        "level": level,
                        "duration_s": config.duration_s,
                        "mapper": config.mapper,
                    }
                )
    return out


def simulate(job: dict) -> tuple[dict, OccupancyGrid]:
    """One run's map at 0.05 m and its figures (a module-level function, so workers can run it)."""
    from sim import SimConfig, run_simulation

    cfg = SimConfig(
        world=job["world"],
        world_seed=job["world_seed"],
        robot_count=1,
        noise_levels=job["level"],
        seed=job["seed"],
        duration_s=job["duration_s"],
        mapper=job["mapper"],
    )
    grid = to_model_resolution(run_simulation(cfg).robots[0].map)
    return appearance(grid).as_dict(), grid


def run(
    config: RealismConfig,
    out_dir: Path,
    *,
    docs: Path | None = None,
    progress: Callable[[], None] | None = None,
) -> dict:
    """Measure every map, write OUT/realism.md, .json and .png, and the table into ``docs`` if given."""
    out = check_writable_dir(out_dir)
    real = []
    for name, path in real_map_paths():
        grid = to_model_resolution(load_real(name, path))
        real.append({"name": name, **appearance(grid).as_dict(), "_grid": grid})
    sims = []
    for job, (figures, grid) in run_all(simulate, jobs(config), workers=config.workers):
        sims.append({**job, **figures, "_grid": grid})
        if progress is not None:
            progress()
    sims.sort(key=lambda r: (config.worlds.index(r["world"]), r["level"], r["seed"]))
    summary = {
        "config": asdict(config),
        "command": config.command() + (f" --docs {docs}" if docs is not None else ""),
        "table": table(sims, real, config.levels),
        "simulated": [_public(r) for r in sims],
        "real": [_public(r) for r in real],
    }
    picture = side_by_side_png(sims, real, config)
    atomic_write_bytes(out / "realism.json", (json.dumps(summary, indent=2) + "\n").encode())
    atomic_write_bytes(out / "realism.md", markdown(summary, "realism.png").encode())
    atomic_write_bytes(out / "realism.png", picture)
    if docs is not None:
        image = docs.parent / "images" / "realism.png"
        write_into_docs(docs, markdown(summary, str(image.relative_to(docs.parent))), DOCS_BEGIN, DOCS_END)
        atomic_write_bytes(image, picture)
    return summary


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith("_")}


def table(sims: list[dict], real: list[dict], levels: tuple[float, ...]) -> list[dict]:
    """Per figure: the simulated median per level, the real median, and whether it lies between them."""
    rows = []
    for fig in FIGURES:
        per_level = [float(np.nanmedian([r[fig] for r in sims if r["level"] == lv])) for lv in levels]
        real_median = float(np.nanmedian([r[fig] for r in real])) if real else float("nan")
        rows.append(
            {
                "figure": fig,
                "simulated_median_per_level": dict(zip(map(str, levels), per_level, strict=True)),
                "real_median": real_median,
                "within": bool(min(per_level) <= real_median <= max(per_level)),
            }
        )
    return rows


def markdown(summary: dict, picture: str) -> str:
    """The table, its command and the picture, as Markdown."""
    levels = summary["config"]["levels"]
    n_real, n_sim = len(summary["real"]), len(summary["simulated"])
    head = " | ".join(f"level {lv:g}" for lv in levels)
    lines = [
        f"Measured with `{summary['command']}`: {n_sim} simulated maps "
        f"({', '.join(summary['config']['worlds'])}; {summary['config']['seeds_per_world']} seeds per "
        f"world and level; 1 robot, {summary['config']['mapper']}, {summary['config']['duration_s']:g} s) "
        f"and {n_real} real maps, all at 0.05 m.",
        "",
        f"| figure | {head} | real maps (median) | real within the simulated range? |",
        "|---|" + "---:|" * len(levels) + "---:|---|",
    ]
    for row in summary["table"]:
        sim = " | ".join(_fmt(v) for v in row["simulated_median_per_level"].values())
        verdict = "yes" if row["within"] else "**no**"
        lines.append(f"| {LABELS[row['figure']]} | {sim} | {_fmt(row['real_median'])} | {verdict} |")
    lines += ["", "Per real map:", "", "| map | " + " | ".join(LABELS[f] for f in FIGURES) + " |"]
    lines.append("|---|" + "---:|" * len(FIGURES))
    for r in summary["real"]:
        lines.append(f"| {r['name']} | " + " | ".join(_fmt(r[f]) for f in FIGURES) + " |")
    lines += ["", f"![A simulated map and a real one]({picture})", ""]
    return "\n".join(lines)


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"


def side_by_side_png(sims: list[dict], real: list[dict], config: RealismConfig) -> bytes:
    """A simulated map (the first world, the middle level) beside a real one, same scale."""
    plt = pyplot()
    mid = config.levels[len(config.levels) // 2]
    sim = next(r for r in sims if r["level"] == mid)
    shown = [(f"simulated: {sim['world']}, level {sim['level']:g}, {sim['mapper']}", sim["_grid"])]
    match = [r for r in real if r["name"] == PICTURE_REAL] or real[:1]
    shown += [(f"real: {r['name']}", r["_grid"]) for r in match]
    fig, axes = plt.subplots(1, len(shown), figsize=(6 * len(shown), 5))
    for ax, (title, grid) in zip(np.atleast_1d(axes), shown, strict=True):
        img = np.full(grid.shape, 0.8)
        img[grid.free], img[grid.occupied] = 1.0, 0.0
        h, w = grid.shape
        res = grid.resolution_m
        ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=(0, w * res, 0, h * res))
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("m")
    fig.tight_layout()
    return png_bytes(fig)

"""Frozen case sets: the benchmark's inputs for other tools, and those tools' merges on its tables.

``export_cases`` runs a preset's simulations and writes, per simulation, each
robot's map in its own frame and the true map, as map_server files, with a
manifest of the true transforms. A tool such as ROS ``multirobot_map_merge``
then merges each case in its own way and writes the merge, in map 0's frame, as
``MERGED/<case>.yaml``. ``import_merges`` judges those merges exactly as the
benchmark judges its own rules (:func:`benchmarks.bench.trial.judge`, on the
same mask: every input placed where it truly was) and writes the same tables.
A case without a merge counts as refused: robot 0's map alone is judged.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.bench.executors import run_all
from benchmarks.bench.scenarios import TrialSpec, expand, get_preset
from mapping import ConfigError, Pose2, atomic_write_bytes, check_writable_dir, read_map, resample_onto
from mapping import write_map as write_map_files

FORMAT = "gridmerge-cases-v0"
MANIFEST = "manifest.json"


def _case_name(spec: TrialSpec) -> str:
    return f"case_{spec.index:05d}"


def case_specs(preset: str, seed: int, scenarios: tuple[str, ...] | None) -> list[TrialSpec]:
    """One spec per simulation of the preset (twins placed by other estimators share it)."""
    seen, out = set(), []
    for s in expand(get_preset(preset), master_seed=seed, scenarios=scenarios):
        if s.index not in seen:
            seen.add(s.index)
            out.append(s)
    return out


def _export_one(job: tuple[TrialSpec, str]) -> dict:
    """Simulate one case and write its maps; its manifest entry."""
    from benchmarks.bench.trial import simulate, trial_columns

    spec, out = job
    sim = simulate(spec)
    folder = Path(out) / _case_name(spec)
    folder.mkdir(parents=True, exist_ok=True)
    maps = []
    for k, r in enumerate(sim.robots):
        write_map_files(r.map, folder / f"robot_{k}.yaml")
        maps.append({"map": f"{folder.name}/robot_{k}.yaml", "map_to_world": list(r.map_to_world)})
    write_map_files(sim.truth, folder / "truth.yaml")
    anchor = sim.robots[0].map_to_world
    return {
        "case": folder.name,
        **trial_columns(spec),
        "duration_s": spec.duration_s,
        "mapper": spec.mapper,
        "truth": f"{folder.name}/truth.yaml",
        "maps": maps,
        # What a merging tool should find: each map's frame in map 0's frame.
        "true_transforms": [[0.0, 0.0, 0.0]]
        + [list(anchor.inverse().compose(Pose2(*m["map_to_world"]))) for m in maps[1:]],
    }


def export_cases(
    out_dir: Path,
    *,
    preset: str = "smoke",
    seed: int = 0,
    scenarios: tuple[str, ...] | None = None,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Write every case of a preset into ``out_dir`` and, last, its manifest (see the module)."""
    out = check_writable_dir(out_dir)
    if (out / MANIFEST).exists():
        raise ConfigError("already holds an exported case set; use another folder", path=out / MANIFEST)
    specs = case_specs(preset, seed, scenarios)
    entries = []
    for _, entry in run_all(_export_one, [(s, str(out)) for s in specs], workers=workers):
        entries.append(entry)
        if progress:
            progress(1)
    entries.sort(key=lambda e: e["index"])
    manifest = {
        "format": FORMAT,
        "preset": preset,
        "seed": seed,
        "scenarios": list(scenarios) if scenarios else None,
        "frame": "each robot_k map is in its own frame (its start pose); merges go in map 0's frame",
        "cases": entries,
    }
    atomic_write_bytes(out / MANIFEST, (json.dumps(manifest, indent=1) + "\n").encode())
    return manifest


def read_manifest(cases_dir: Path) -> dict:
    """An exported case set's manifest, checked."""
    path = Path(cases_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(
            "no manifest: not a folder written by `gridmerge bench export`", path=path
        ) from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"unreadable manifest: {exc}", path=path) from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or "cases" not in manifest:
        raise ConfigError(f"not a {FORMAT} manifest", path=path)
    return manifest


def import_merges(cases_dir: Path, merged_dir: Path, name: str, out_dir: Path) -> tuple[list[dict], str]:
    """Judge ``MERGED/<case>.yaml`` of every case; write OUT/trials.csv and OUT/summary.md."""
    from benchmarks.bench.results import COLUMNS, _encode, read_rows
    from benchmarks.bench.summary import summarise, to_markdown
    from benchmarks.bench.trial import judge
    from quality.metrics import picture_distance

    if not name or any(c in name for c in ",;\n/"):
        raise ConfigError(f"--name must be a short label without , ; / or newlines, got {name!r}")
    cases_dir, merged_dir = Path(cases_dir), Path(merged_dir)
    manifest = read_manifest(cases_dir)
    if not merged_dir.is_dir():
        raise ConfigError("no such folder of merged maps", path=merged_dir)
    out = check_writable_dir(out_dir)
    rows = []
    for case in manifest["cases"]:
        truth = read_map(cases_dir / case["truth"])
        poses = [Pose2(*m["map_to_world"]) for m in case["maps"]]
        placed = [
            resample_onto(read_map(cases_dir / m["map"]), truth.spec, p)
            for m, p in zip(case["maps"], poses, strict=True)
        ]
        observed = np.logical_or.reduce([g.known for g in placed])
        merged_path = merged_dir / f"{case['case']}.yaml"
        if merged_path.exists():
            # A bad file is one clear error naming it (read_map's), like every other input.
            grid, merged = resample_onto(read_map(merged_path), truth.spec, poses[0]), True
        else:  # the tool refused: robot 0's map alone, as the benchmark judges a refusal
            grid, merged = placed[0], False
        psi = judge(truth, grid, observed)
        rows.append(
            {
                **{k: case[k] for k in ("index", "scenario", "world", "world_seed", "seed", "noise_levels")},
                "trial": f"{case['trial']}/{name}",
                "method": name,
                **psi,
                "psi_true_poses_masked_cells": "nan",
                "estimator": name,
                "merged": str(int(merged)),
                "placed": "",
                "align_confidence": "",
                "align_error_m": "",
                "align_error_deg": "",
                "input_psi_masked_cells": ";".join(
                    repr(picture_distance(truth, g, mask=observed).psi_cells) for g in placed
                ),
                "input_quality": ";".join("" for _ in placed),
                "time_s": "0",
            }
        )
    atomic_write_bytes(out / "trials.csv", _encode([{k: r[k] for k in COLUMNS} for r in rows]))
    parsed = read_rows(out / "trials.csv")
    merged_share = sum(r["merged"] for r in parsed) / max(1, len(parsed))
    md = to_markdown(
        summarise(parsed),
        header=f"# gridmerge bench import: `{name}` on {len(parsed)} cases of `{manifest['preset']}`, "
        f"seed {manifest['seed']}\n\nJudged as `gridmerge bench` judges its rules (ψ over the cells "
        f"some input observed, every input placed where it truly was). Merged: {100 * merged_share:.0f} % "
        "of the cases; the others count as robot 0's map alone.",
    )
    atomic_write_bytes(out / "summary.md", md.encode())
    return parsed, md

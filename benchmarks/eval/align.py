"""The labelled set of alignment cases, the confidence fitted on it, and its report.

A case is a pair of maps, with the true pose of B's frame in A's frame where
one exists, and how much of the smaller map the other shares. Four kinds:

* ``sim``: two robots of one simulated team (three robots, the SLAM mapper),
  each in its own frame; the truth is where each SLAM map best lies in the
  area they share, fitted to the true poses of its scans there
  (:func:`benchmarks.bench.placement.local_placement`).
* ``rigid``: a real map and a copy of it turned and shifted at random, redrawn
  on an axis-aligned grid; ``window``: two overlapping windows of a real map,
  the second turned and shifted the same way.
* ``sim-apart``, ``cross-place``, ``window-apart``, ``window-touching``: pairs
  that must be refused: maps of different buildings (simulated and real), and
  windows of one map that do not overlap or only touch along a cut; simulated
  pairs that share too little must be refused too.
* ``cross-slam``: maps of one real place made by different SLAM systems. No
  truth exists, so these are judged by consistency: each pair estimated both
  ways must agree, and around a trio the estimates must close the cycle.

The set is split by world and by real place into a ``calibration`` and a
``test`` part. The confidence model (:class:`merge.align.ConfidenceModel`) and
the default threshold are chosen on the calibration part only; the test part
says whether they hold. A case counts as correct within 0.15 m and 2 degrees
(simulated) or 2 cells and 0.01 rad (copies of real maps), the position error
taken at the centroid of map B's walls.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.bench.executors import run_all
from benchmarks.bench.placement import alignment_errors, local_placement
from benchmarks.data.real_maps import load_real, real_map_paths
from benchmarks.eval.config import ALIGN_LEVELS, ALIGN_WORLDS, AlignEvalConfig
from benchmarks.eval.docs import write_into_docs
from mapping import (
    GridSpec,
    OccupancyGrid,
    Pose2,
    atomic_write_bytes,
    check_writable_dir,
    crop_unknown,
    resample_onto,
    union_canvas,
    wrap_angle,
)
from mapping.figures import png_bytes, pyplot
from merge.align import (
    CONFIDENCE_FEATURES,
    CONFIDENCE_MODELS,
    CONFIDENCE_SIGNS,
    ESTIMATOR_CONFIDENCE,
    AlignmentRefused,
    ConfidenceModel,
    confidence_model,
    estimate,
    min_confidence_for,
)

PARTS = ("calibration", "test")
#: Correct within these (m, rad): simulated pairs, and copies of real maps (per cell of resolution).
SIM_TOLERANCE = (0.15, math.radians(2.0))
RIGID_TOLERANCE_CELLS, RIGID_TOLERANCE_RAD = 2.0, 1e-2
#: The acceptance target counts the correct estimates of pairs that share at least this much.
TARGET_SHARED = 0.3
#: A pair sharing less than this of the smaller map must be refused: nothing to align on.
REFUSE_BELOW_SHARED = 0.02
#: Windows of a real map: the share of its longer side each one spans, overlapping and apart (two
#: of half the side touch along the cut: no overlap to verify a pose on, so they must be refused).
WINDOW_OVERLAPPING, WINDOW_APART = 0.6, 0.4
#: Where the report goes in a document given to ``--docs``.
DOCS_BEGIN, DOCS_END = "<!-- align-eval:begin -->", "<!-- align-eval:end -->"


# -- the cases ------------------------------------------------------------------------------
def real_places() -> dict[str, list[str]]:
    """The real maps by place (their folder), in sorted order."""
    places: dict[str, list[str]] = {}
    for name, _ in real_map_paths():
        places.setdefault(name.split("/")[0], []).append(name)
    return places


def jobs(config: AlignEvalConfig) -> list[dict]:
    """Every job of the set, in a fixed order; each builds one or more cases."""
    out: list[dict] = []
    for part, worlds in ALIGN_WORLDS.items():
        for world in worlds:
            for k in range(config.seeds_per_world):
                out.append({"kind": "sim", "part": part, "group": world, "world": world, "k": k})
        for k in range(config.seeds_per_world):  # different buildings: robots of two worlds
            pair = (worlds[k % len(worlds)], worlds[(k + 1) % len(worlds)])
            out.append({"kind": "sim-apart", "part": part, "group": "+".join(pair), "worlds": pair, "k": k})
    places = real_places()
    parts = {place: PARTS[i % 2] for i, place in enumerate(sorted(places))}
    for place, names in places.items():
        for name in names:
            for kind in ("rigid", "window", "window-apart"):
                out.append({"kind": kind, "part": parts[place], "group": place, "names": (name,)})
        for a, b in itertools.combinations(names, 2):
            out.append({"kind": "cross-slam", "part": parts[place], "group": place, "names": (a, b)})
    for p, q in itertools.combinations(sorted(places), 2):
        if parts[p] == parts[q]:
            for a, b in itertools.product(places[p], places[q]):
                out.append({"kind": "cross-place", "part": parts[p], "group": f"{p}+{q}", "names": (a, b)})
    # Appended, so that the jobs before keep their index and so their random turns and shifts.
    for place, names in places.items():
        for name in names:
            out.append({"kind": "window-touching", "part": parts[place], "group": place, "names": (name,)})
    for i, job in enumerate(out):
        job["index"] = i
        job["config"] = dataclasses.asdict(config)
    return out


def _rng(job: dict) -> np.random.Generator:
    return np.random.default_rng([job["config"]["seed"], job["index"]])


def _simulate(world: str, robots: int, levels, seed: int, config: dict):
    from sim import SimConfig, run_simulation  # the simulator only where it is used

    return run_simulation(
        SimConfig(
            world=world,
            world_seed=seed,
            robot_count=robots,
            noise_levels=levels,
            seed=seed,
            duration_s=config["duration_s"],
            mapper=config["mapper"],
        )
    )


def shared(a: OccupancyGrid, b: OccupancyGrid, truth: Pose2) -> float:
    """The share of the smaller map's known cells that the other knows, B placed at ``truth``."""
    bw = resample_onto(b, a.spec, truth)
    smaller = min(int(a.known.sum()), int(b.known.sum()))
    return float((a.known & bw.known).sum() / smaller) if smaller else 0.0


def rigid_copy(grid: OccupancyGrid, pose: Pose2) -> OccupancyGrid:
    """``grid`` redrawn on an axis-aligned grid of a frame whose pose in ``grid``'s frame is ``pose``."""
    to_copy = pose.inverse()
    return crop_unknown(resample_onto(grid, union_canvas([grid.spec], [to_copy]), to_copy), 2)


def window(grid: OccupancyGrid, start: float, stop: float) -> OccupancyGrid:
    """The part of ``grid`` between ``start`` and ``stop`` (shares) of its longer side."""
    h, w = grid.shape
    axis = 0 if h >= w else 1
    n = grid.shape[axis]
    lo, hi = int(round(start * n)), int(round(stop * n))
    shape = (hi - lo, w) if axis == 0 else (h, hi - lo)
    corner = (0.0, lo * grid.resolution_m) if axis == 0 else (lo * grid.resolution_m, 0.0)
    origin = grid.origin.compose(Pose2(corner[0], corner[1], 0.0))
    return resample_onto(grid, GridSpec(shape, grid.resolution_m, origin))


def _random_pose(rng: np.random.Generator, grid: OccupancyGrid) -> Pose2:
    """A turn anywhere and a shift of up to half the map's size."""
    half = 0.5 * np.array(grid.spec.size_m)
    dx, dy = rng.uniform(-half, half)
    return Pose2(float(dx), float(dy), float(rng.uniform(-math.pi, math.pi)))


def build_cases(job: dict) -> list[dict]:
    """The job's cases: ``{"name", "a", "b", "truth", "shared", "tolerance", "must_refuse"}``."""
    kind, config, rng = job["kind"], job["config"], _rng(job)
    seed = int(rng.integers(0, 2**31 - 1))
    if kind == "sim":
        levels = ALIGN_LEVELS[job["k"] % len(ALIGN_LEVELS)]
        sim = _simulate(job["world"], len(levels), levels, seed, config)
        robots = sim.robots
        cases = []
        for i, j in itertools.combinations(range(len(robots)), 2):
            a, b = robots[i], robots[j]
            both = a.map_world.known & b.map_world.known
            place_a, place_b = (local_placement(r, both, sim.truth) for r in (a, b))
            truth = place_a.inverse().compose(place_b)
            s = shared(a.map, b.map, truth)
            name = f"{job['world']}/{job['k']}/r{i}-r{j}"
            cases.append(_case(name, a.map, b.map, truth, s, s < REFUSE_BELOW_SHARED))
        return cases
    if kind == "sim-apart":
        maps = [_simulate(w, 1, 0.2, seed + n, config).robots[0].map for n, w in enumerate(job["worlds"])]
        return [_case(f"{job['group']}/{job['k']}", maps[0], maps[1], None, 0.0, True)]
    paths = dict(real_map_paths())
    grids = [load_real(name, paths[name]) for name in job["names"]]
    name = "+".join(job["names"])
    if kind == "cross-place":
        return [_case(name, grids[0], grids[1], None, 0.0, True)]
    if kind == "cross-slam":  # both ways, so that the two estimates can be checked against each other
        a, b = job["names"]
        return [
            _case(f"{a}+{b}", grids[0], grids[1], None, math.nan, False),
            _case(f"{b}+{a}", grids[1], grids[0], None, math.nan, False),
        ]
    g = crop_unknown(grids[0], 2)
    pose = _random_pose(rng, g)
    tolerance = (RIGID_TOLERANCE_CELLS * g.resolution_m, RIGID_TOLERANCE_RAD)
    if kind == "rigid":
        return [_case(name, g, rigid_copy(g, pose), pose, 1.0, False, tolerance)]
    span = {"window": WINDOW_OVERLAPPING, "window-apart": WINDOW_APART, "window-touching": 0.5}[kind]
    a, b_src = window(g, 0.0, span), window(g, 1.0 - span, 1.0)
    b = rigid_copy(b_src, pose)
    truth = pose  # the window keeps the map's frame, so the copy's frame sits at ``pose`` in A's
    s = shared(a, b, truth)
    return [_case(f"{name}/{kind}", a, b, truth, s, s < REFUSE_BELOW_SHARED, tolerance)]


def _case(name, a, b, truth, shared_, must_refuse, tolerance=SIM_TOLERANCE) -> dict:
    return {
        "name": name,
        "a": a,
        "b": b,
        "truth": truth,
        "shared": shared_,
        "tolerance": tolerance,
        "must_refuse": must_refuse,
    }


def run_job(job: dict) -> list[dict]:
    """Every estimator on every case of ``job``: one row per case and estimator."""
    rows = []
    for case in build_cases(job):
        for name in job["config"]["estimators"]:
            t0 = time.perf_counter()
            try:
                al = estimate(case["a"], case["b"], name)
                pose, confidence, details = al.pose, al.confidence, al.details
            except AlignmentRefused:  # too little wall: refused before any estimate
                pose, confidence, details = None, 0.0, {}
            row = {
                "case": case["name"],
                "kind": job["kind"],
                "part": job["part"],
                "group": job["group"],
                "estimator": name,
                "shared": case["shared"],
                "must_refuse": bool(case["must_refuse"]),
                "confidence": float(confidence),
                "pose": None if pose is None else [float(v) for v in pose],
                "truth": None if case["truth"] is None else [float(v) for v in case["truth"]],
                "features": (
                    confidence_model(name).features(details).tolist()
                    if "overlap_occupied" in details
                    else None
                ),
                "time_s": time.perf_counter() - t0,
            }
            if case["truth"] is not None and pose is not None:
                err_m, err_rad = alignment_errors(case["b"], pose, case["truth"])
                tol_m, tol_rad = case["tolerance"]
                row |= {"error_m": err_m, "error_deg": math.degrees(err_rad)}
                row["correct"] = bool(err_m <= tol_m and err_rad <= tol_rad and not case["must_refuse"])
            else:
                row["correct"] = False if case["must_refuse"] or pose is None else None
            rows.append(row)
    return rows


# -- fitting and choosing ---------------------------------------------------------------------
def labelled(rows: list[dict]) -> list[dict]:
    """The rows whose correctness is known (every kind but ``cross-slam``)."""
    return [r for r in rows if r["correct"] is not None]


def fit_confidence(
    rows: list[dict], *, l2: float = 1.0, form: ConfidenceModel | None = None
) -> ConfidenceModel:
    """The logistic regression of correctness on the features, over ``rows``.

    Ridge ``l2`` on the weights, each held to its sign
    (:data:`merge.align.CONFIDENCE_SIGNS`), so that a few calibration cases
    cannot teach it that less overlap means more confidence. Its threshold is
    the smallest that accepts no wrong row under it (:func:`choose_threshold`).
    ``form``: the model whose features the rows hold (its inlier prior,
    ambiguity form and inlier radius, which the fitted model keeps); None: the
    plain form.
    """
    import scipy.optimize

    data = [r for r in labelled(rows) if r["features"] is not None]
    x = np.array([r["features"] for r in data], np.float64)
    y = np.array([float(r["correct"]) for r in data])

    def loss(theta: np.ndarray) -> tuple[float, np.ndarray]:
        z = theta[0] + x @ theta[1:]
        p = 1.0 / (1.0 + np.exp(-z))
        nll = float(np.sum(np.logaddexp(0.0, z) - y * z)) + l2 * float(theta[1:] @ theta[1:])
        g = np.concatenate([[np.sum(p - y)], x.T @ (p - y) + 2 * l2 * theta[1:]])
        return nll, g

    bounds = [(None, None)] + [(0, None) if sign > 0 else (None, 0) for sign in CONFIDENCE_SIGNS]
    res = scipy.optimize.minimize(loss, np.zeros(1 + x.shape[1]), jac=True, method="L-BFGS-B", bounds=bounds)
    theta = np.round(res.x, 3)
    plain = ConfidenceModel(0.0, (0.0,) * len(CONFIDENCE_SIGNS), 1.0)
    model = dataclasses.replace(
        form or plain, intercept=float(theta[0]), weights=tuple(float(v) for v in theta[1:])
    )
    return dataclasses.replace(model, threshold=choose_threshold(with_confidence(rows, model)))


#: The ridge strengths tried; the one that predicts held-out groups best is used.
L2_GRID = (0.1, 1.0, 10.0, 100.0)


def choose_l2(rows: list[dict]) -> float:
    """The ridge strength of :data:`L2_GRID` with the best leave-one-group-out log-likelihood.

    Each world and real place is held out in turn, so the choice rewards a model
    that carries over to places it was not fitted on, as the test part asks.
    """
    data = [r for r in labelled(rows) if r["features"] is not None]
    groups = sorted({r["group"] for r in data})

    def held_out_loss(l2: float) -> float:
        total = 0.0
        for g in groups:
            model = fit_confidence([r for r in data if r["group"] != g], l2=l2)
            for r in (r for r in data if r["group"] == g):
                p = min(max(float(model(np.array(r["features"]))), 1e-6), 1 - 1e-6)
                total -= math.log(p if r["correct"] else 1 - p)
        return total

    return min(L2_GRID, key=held_out_loss)


def with_confidence(rows: list[dict], model: ConfidenceModel) -> list[dict]:
    """``rows`` with the built-in estimators' confidence recomputed under ``model``."""
    return [
        r | {"confidence": float(model(np.array(r["features"])))} if r["features"] is not None else r
        for r in rows
    ]


def refit(rows: list[dict], estimators) -> dict[str, dict]:
    """Per confidence version that ``estimators`` use: the model fitted on its estimators'
    calibration rows, with its threshold, beside the shipped one.

    Each version is fitted on the estimators that pin it (:data:`merge.align.ESTIMATOR_CONFIDENCE`)
    alone, as it was when shipped; plug-ins bring their own confidence and are fitted on by none.
    """
    out = {}
    for version in sorted({ESTIMATOR_CONFIDENCE[e] for e in estimators if e in ESTIMATOR_CONFIDENCE}):
        users = [e for e in estimators if ESTIMATOR_CONFIDENCE.get(e) == version]
        calibration = [r for r in rows if r["part"] == "calibration" and r["estimator"] in users]
        l2 = choose_l2(calibration)
        shipped = CONFIDENCE_MODELS[version]
        out[version] = {
            "estimators": users,
            "fitted": dataclasses.asdict(fit_confidence(calibration, l2=l2, form=shipped)),
            "l2": l2,
            "shipped": dataclasses.asdict(shipped),
        }
    return out


def choose_threshold(rows: list[dict], step: float = 0.01) -> float:
    """The smallest threshold (a multiple of ``step``) above every wrong row's confidence."""
    wrong = [r["confidence"] for r in labelled(rows) if not r["correct"]]
    top = max(wrong, default=0.0)
    return round(min(1.0, (math.floor(top / step + 1e-9) + 1) * step), 6)


def tally(rows: list[dict], threshold: float) -> dict:
    """What a threshold does to ``rows`` (one estimator, one part)."""
    data = labelled(rows)
    accepted = [r for r in data if r["confidence"] >= threshold]
    right = [r for r in accepted if r["correct"]]
    positives = [r for r in data if not r["must_refuse"]]
    correct_shared = [r for r in data if r["correct"] and r["shared"] >= TARGET_SHARED]
    return {
        "cases": len(data),
        "must_refuse": sum(r["must_refuse"] for r in data),
        "correct_estimates": sum(bool(r["correct"]) for r in data),
        "accepted": len(accepted),
        "wrong_accepted": len(accepted) - len(right),
        "precision": len(right) / len(accepted) if accepted else math.nan,
        "recall": len(right) / len(positives) if positives else math.nan,
        "correct_shared": len(correct_shared),
        "correct_shared_accepted": sum(r["confidence"] >= threshold for r in correct_shared),
        "median_time_s": float(np.median([r["time_s"] for r in rows])) if rows else math.nan,
    }


def consistency(rows: list[dict]) -> list[dict]:
    """The cross-SLAM pairs: the estimate each way, whether each is accepted at its estimator's
    threshold, and how far the two are from inverse."""
    by = {(r["estimator"], r["case"]): r for r in rows if r["kind"] == "cross-slam"}
    out = []
    for (est, case), fwd in by.items():
        a, b = case.split("+")
        back = by.get((est, f"{b}+{a}"))
        if back is None or (a, b) > (b, a):
            continue
        row = {"case": case, "part": fwd["part"], "estimator": est, "pose": fwd["pose"]}
        row["confidence"] = [fwd["confidence"], back["confidence"]]
        row["accepted"] = [c >= min_confidence_for(est) for c in row["confidence"]]
        if fwd["pose"] and back["pose"]:
            loop = Pose2(*fwd["pose"]).compose(Pose2(*back["pose"]))
            row["disagreement_m"] = math.hypot(loop.x, loop.y)
            row["disagreement_deg"] = abs(math.degrees(wrap_angle(loop.yaw)))
        out.append(row)
    return out


def cycles(rows: list[dict]) -> list[dict]:
    """Around every trio of one place's maps: how far the estimates are from closing the cycle."""
    out = []
    by = {(r["estimator"], r["case"]): r for r in rows if r["kind"] == "cross-slam" and r["pose"]}
    for place, names in real_places().items():
        for a, b, c in itertools.combinations(names, 3):
            for est in sorted({e for e, _ in by}):
                legs = [by.get((est, f"{p}+{q}")) for p, q in ((a, b), (b, c), (a, c))]
                if None in legs:
                    continue
                ab, bc, ac = (Pose2(*leg["pose"]) for leg in legs)
                loop = ab.compose(bc).compose(ac.inverse())
                out.append(
                    {
                        "place": place,
                        "estimator": est,
                        "maps": [a, b, c],
                        "residual_m": math.hypot(loop.x, loop.y),
                        "residual_deg": abs(math.degrees(wrap_angle(loop.yaw))),
                        "min_confidence": min(leg["confidence"] for leg in legs),
                    }
                )
    return out


# -- the report -------------------------------------------------------------------------------
def run(
    config: AlignEvalConfig,
    out_dir: Path,
    *,
    docs: Path | None = None,
    progress: Callable[[], None] | None = None,
) -> dict:
    """Build the set, estimate every case, fit and choose on the calibration part, judge on the test part.

    Writes OUT/align_eval.md, .png and .json (which holds every row: one per case and estimator).
    """
    out = check_writable_dir(out_dir)
    rows: list[dict] = []
    for _, got in run_all(run_job, jobs(config), workers=config.workers):
        rows += got
        if progress is not None:
            progress()
    rows.sort(key=lambda r: (PARTS.index(r["part"]), r["kind"], r["case"], r["estimator"]))
    summary = {
        "config": dataclasses.asdict(config),
        "command": config.command() + (f" --docs {docs}" if docs is not None else ""),
        "features": list(CONFIDENCE_FEATURES),
        "models": refit(rows, config.estimators),
        "thresholds": {est: min_confidence_for(est) for est in config.estimators},
        "tally": {
            f"{est}/{part}": tally(
                [r for r in rows if r["estimator"] == est and r["part"] == part], min_confidence_for(est)
            )
            for est in config.estimators
            for part in PARTS
        },
        "cross_slam": consistency(rows),
        "cycles": cycles(rows),
        "rows": rows,
    }
    picture = curve_png(rows, config.estimators)
    text = markdown(summary, "align_eval.png")
    atomic_write_bytes(out / "align_eval.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "align_eval.md", text.encode())
    atomic_write_bytes(out / "align_eval.png", picture)
    if docs is not None:
        image = docs.parent / "images" / "align_eval.png"
        write_into_docs(docs, markdown(summary, str(image.relative_to(docs.parent))), DOCS_BEGIN, DOCS_END)
        atomic_write_bytes(image, picture)
    return summary


def curve_png(rows: list[dict], estimators) -> bytes:
    """Wrong accepts, and the share of correct estimates accepted, over the threshold; per estimator
    and part, each estimator's own threshold dotted in its colour."""
    plt = pyplot()
    grid = np.linspace(0.0, 1.0, 101)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True)
    colours = dict(zip(estimators, ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#7f7f7f"), strict=False))
    for est in estimators:
        for part, style in zip(PARTS, ("-", "--"), strict=True):
            subset = [r for r in rows if r["estimator"] == est and r["part"] == part]
            tallies = [tally(subset, t) for t in grid]
            wrong = [t["wrong_accepted"] for t in tallies]
            kept = [t["correct_shared_accepted"] / max(1, t["correct_shared"]) for t in tallies]
            label = f"{est}, {part}"
            axes[0].plot(grid, wrong, style, color=colours.get(est), label=label)
            axes[1].plot(grid, kept, style, color=colours.get(est), label=label)
    axes[0].set_ylabel("wrong alignments accepted (count)")
    axes[1].set_ylabel(f"kept: correct estimates accepted (share ≥ {TARGET_SHARED:.0%})")
    for ax in axes:
        for est in estimators:
            ax.axvline(min_confidence_for(est), color=colours.get(est), lw=0.8, ls=":")
        ax.set_xlabel("confidence threshold")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return png_bytes(fig)


def _pct(num: float, den: float) -> str:
    return f"{num}/{den} ({100 * num / den:.0f} %)" if den else "n/a"


def markdown(summary: dict, picture: str) -> str:
    """The report as Markdown."""
    names = ", ".join(f"`{f}`" for f in summary["features"])
    lines = [
        f"Measured with `{summary['command']}`. The confidence is a logistic regression of "
        f"correctness on {names}, one version per estimator, each fitted on the calibration part "
        "of the estimators that pin it; its threshold is the smallest above every wrong calibration "
        "case under it:",
        "",
        "| confidence | estimators | fitted here | threshold | shipped | threshold |",
        "|---|---|---|---:|---|---:|",
    ]
    for version, m in summary["models"].items():
        lines.append(
            f"| {version} | {', '.join(m['estimators'])} | {_model(m['fitted'])} | "
            f"{m['fitted']['threshold']:g} | {_model(m['shipped'])} | {m['shipped']['threshold']:g} |"
        )
    thresholds = ", ".join(f"{e} {t:g}" for e, t in summary["thresholds"].items())
    lines += [
        "",
        f"At each estimator's shipped threshold ({thresholds}; a case is correct within 0.15 m and 2° "
        "when simulated, 2 cells and 0.01 rad when a copy of a real map; *kept* counts the correct "
        f"estimates, among pairs sharing at least {TARGET_SHARED:.0%} of the smaller map, that are "
        "accepted):",
        "",
        "| estimator | part | cases | must refuse | correct estimates | accepted | wrong accepted "
        "| precision | recall | kept | median time (s) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key, t in summary["tally"].items():
        est, part = key.split("/")
        lines.append(
            f"| {est} | {part} | {t['cases']} | {t['must_refuse']} | {t['correct_estimates']} | "
            f"{t['accepted']} | {t['wrong_accepted']} | {t['precision']:.3f} | {t['recall']:.3f} | "
            f"{_pct(t['correct_shared_accepted'], t['correct_shared'])} | {t['median_time_s']:.2f} |"
        )
    lines += ["", "Cross-SLAM pairs of one real place (no truth: judged by consistency):", ""]
    lines += [
        "| A + B | part | estimator | confidence A→B, B→A | accepted | x (m) | y (m) | yaw (°) "
        "| A→B∘B→A off by (m) | (°) |",
        "|---|---|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in summary["cross_slam"]:
        x, y, yaw = r["pose"] or (math.nan,) * 3
        accepted = ", ".join("yes" if v else "no" for v in r["accepted"])
        lines.append(
            f"| {r['case']} | {r['part']} | {r['estimator']} | "
            f"{r['confidence'][0]:.3f}, {r['confidence'][1]:.3f} | {accepted} | {x:.3f} | {y:.3f} | "
            f"{math.degrees(yaw):.2f} | {r.get('disagreement_m', math.nan):.3f} | "
            f"{r.get('disagreement_deg', math.nan):.2f} |"
        )
    if summary["cycles"]:
        lines += ["", "Around each trio of one place's maps (A→B, B→C against A→C):", ""]
        lines += [
            "| place | estimator | cycle residual (m) | (°) | smallest confidence |",
            "|---|---|---:|---:|---:|",
        ]
        for c in summary["cycles"]:
            lines.append(
                f"| {c['place']} | {c['estimator']} | {c['residual_m']:.3f} | {c['residual_deg']:.2f} | "
                f"{c['min_confidence']:.3f} |"
            )
    lines += ["", f"![Wrong accepts and kept correct estimates over the threshold]({picture})", ""]
    return "\n".join(lines)


def _model(m: dict) -> str:
    w = ", ".join(f"{v:+.3f}" for v in m["weights"])
    return f"intercept {m['intercept']:+.3f}, weights ({w})"

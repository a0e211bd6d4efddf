"""The merge benchmark: expand a preset into trials, run them anywhere, tabulate, plot, record.

A trial is simulate -> score every robot map with the quality model -> merge
with every rule -> judge each merge against the truth (:mod:`benchmarks.bench.trial`).
This module is the orchestration around it: resumable results
(:class:`benchmarks.bench.results.ResultStore`), the summary, the figures, and the
rerun recording, which is built at the end from the per-trial snapshots kept
in ``DIR/record/`` so that a resumed run still records its first trials.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from benchmarks.bench.executors import check_executor, run_all
from benchmarks.bench.scenarios import expand, get_preset, get_scenario
from mapping import ConfigError, atomic_write_bytes, check_writable_dir

DEFAULT_OUT = Path("gridmerge-results")


@dataclass(frozen=True)
class BenchConfig:
    """What the results depend on (saved as ``bench.json``; a resume must match it)."""

    preset: str = "quick"
    seed: int = 0
    scenarios: tuple[str, ...] | None = None
    #: Place every scenario's maps with estimators, even where the scenario knows the true poses.
    estimate: bool = False
    #: Estimators run beside the scenarios' own (built-in ids or plug-ins, see ``merge.plugins``);
    #: with ``estimate`` and none given, the default estimator.
    estimators: tuple[str, ...] = ()
    #: Merge-rule plug-ins run beside the built-in rules.
    methods: tuple[str, ...] = ()
    record_trials: int = 3
    #: The quality model that scores every robot map: a shipped id or a checkpoint (None: the default).
    model: str | None = None

    def __post_init__(self) -> None:
        get_preset(self.preset)
        for s in self.scenarios or ():
            get_scenario(s)
        from merge import METHODS, get_rule
        from merge.align import resolve_estimator

        for name in self.estimators:
            resolve_estimator(name)  # an unknown or broken plug-in is refused before any work
        for name in self.methods:
            if name in METHODS:
                raise ConfigError(f"--method {name} is a built-in rule, which every trial runs already")
            get_rule(name)
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")
        if self.record_trials < 0:
            raise ConfigError(f"--record-trials must be >= 0, got {self.record_trials}")
        if self.model is not None:
            from quality.model import load_model

            load_model(self.model)  # a missing or bad checkpoint is refused before any work

    @property
    def placed_by(self) -> tuple[str, ...]:
        """The estimators of every trial beside the scenarios' own."""
        if self.estimate and not self.estimators:
            from merge.align import DEFAULT_ESTIMATOR

            return (DEFAULT_ESTIMATOR,)
        return self.estimators

    def as_dict(self) -> dict:
        d = asdict(self)
        d["scenarios"] = list(self.scenarios) if self.scenarios else None
        if self.scenarios:  # a subset keeps the preset's seeds; older subsets spawned their own
            d["subset_seeds"] = "preset"
        for k in ("estimators", "methods"):  # left out when empty, so that older results resume
            if d[k]:
                d[k] = list(d[k])
            else:
                del d[k]
        if self.model is None:
            del d["model"]
        else:  # the checkpoint's bytes, so that a resume with the file changed under it is refused
            from quality.model import checkpoint_path

            d["model_sha256"] = hashlib.sha256(checkpoint_path(self.model).read_bytes()).hexdigest()
        return d


@dataclass
class BenchOutcome:
    out_dir: Path
    summary_md: str
    ran: int
    skipped: int
    files: dict[str, Path] = field(default_factory=dict)


def run_bench(
    cfg: BenchConfig,
    out_dir: Path = DEFAULT_OUT,
    *,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
    rrd: Path | None = None,
    fresh: bool = False,
    progress: Callable[[int], None] | None = None,
    total: Callable[[int], None] | None = None,
) -> BenchOutcome:
    """Run (or resume) a benchmark into ``out_dir``; every check happens before any work."""
    # Here, not at the top: the CLI imports this module for BenchConfig's defaults, and the trial
    # pulls in the simulator, the merge rules and the quality model.
    from benchmarks.bench.plots import plot_psi_vs_gap, plot_weighted_vs_oracle
    from benchmarks.bench.results import ResultStore, read_rows
    from benchmarks.bench.summary import alignment_summary, summarise, to_markdown
    from benchmarks.bench.trial import load_snapshot, run_trial
    from merge import METHODS

    check_executor(executor, address)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    out_dir = check_writable_dir(out_dir)
    if rrd is not None:
        check_writable_dir(Path(rrd).parent)
    if fresh:
        for name in ("trials.csv", "bench.json", "summary.md"):
            (out_dir / name).unlink(missing_ok=True)
        shutil.rmtree(out_dir / "record", ignore_errors=True)
    specs = expand(
        get_preset(cfg.preset),
        master_seed=cfg.seed,
        scenarios=cfg.scenarios,
        estimators=cfg.placed_by,
        estimate=cfg.estimate,
        options={
            **({"methods": cfg.methods} if cfg.methods else {}),
            **({"model": cfg.model} if cfg.model is not None else {}),
        },
    )
    store = ResultStore(out_dir, cfg.as_dict(), methods=(*METHODS, *cfg.methods))
    record_dir = out_dir / "record"
    recorded = {s.key for s in specs[: cfg.record_trials]} if rrd is not None else set()
    todo = [
        replace(
            s, options={**s.options, "snapshot": str(_snapshot(record_dir, s)) if s.key in recorded else None}
        )
        for s in specs
        if s.key not in store.done or (s.key in recorded and not _snapshot(record_dir, s).exists())
    ]
    if total:
        total(len(todo))
    for spec, result in run_all(run_trial, todo, executor=executor, workers=workers, address=address):
        if spec.key not in store.done:
            store.add_trial(result)
        if progress:
            progress(1)
    rows = read_rows(store.csv_path)
    summary = summarise(rows)
    header = (
        f"# gridmerge bench: preset `{cfg.preset}`, seed {cfg.seed}\n\n"
        "ψ is the picture distance to the true map over the cells at least one input observed, every "
        "input placed where it truly was (cells; lower is better); coverage is the share of the true "
        "free space the merge knows. A table titled `scenario / estimator` places the maps with that "
        "estimator (`ψ, true poses`: the same trials and rules with the true transforms); the others "
        "use the true transforms."
    )
    md = to_markdown(summary, header=header, alignment=alignment_summary(rows))
    files = {"trials": store.csv_path, "summary": out_dir / "summary.md"}
    atomic_write_bytes(files["summary"], md.encode("utf-8"))
    # The figures compare rules, so they hold the trials of true poses (all trials when there are none):
    # a refused placement would put its own, much larger ψ among them.
    shown = [r for r in rows if r["estimator"] == "true"] or rows
    files["plot_gap"] = plot_psi_vs_gap(shown, out_dir / "psi_vs_noise_gap.png")
    files["plot_oracle"] = plot_weighted_vs_oracle(shown, out_dir / "weighted_vs_oracle.png")
    if rrd is not None:
        from benchmarks.bench.recording import record_bench

        snaps = [load_snapshot(_snapshot(record_dir, s)) for s in specs if s.key in recorded]
        files["recording"] = record_bench(Path(rrd), snaps)
    return BenchOutcome(out_dir, md, ran=len(todo), skipped=len(specs) - len(todo), files=files)


def _snapshot(record_dir: Path, spec) -> Path:
    """Where a recorded trial's snapshot goes: by index, and estimator for a twin placed by one."""
    tail = "" if spec.estimator is None else "_" + re.sub(r"[^A-Za-z0-9.-]+", "_", spec.estimator)
    return record_dir / f"trial_{spec.index:05d}{tail}.npz"

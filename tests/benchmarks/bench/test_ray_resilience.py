"""A Ray worker SIGKILLed in the middle of a sweep: Ray reruns its trial, and the table is unchanged.

Ray retries a task whose worker process died (``max_retries``, 3 by default for tasks,
``ray._private.ray_constants.DEFAULT_TASK_MAX_RETRIES``), so ``_run_ray`` needs no retry
loop of its own; this test makes sure that stays true.
"""

from __future__ import annotations

import csv
import os
import signal
import time
from pathlib import Path

import pytest

from benchmarks.bench.results import TIMING_COLUMNS
from benchmarks.bench.runner import BenchConfig, run_bench

ray = pytest.importorskip("ray", reason="the 'cluster' extra is not installed")
psutil = pytest.importorskip("psutil")

#: The title Ray gives a worker process while it runs ``_ray_call`` (an idle one is ``ray::IDLE``).
BUSY = "ray::_ray_call"


def table_bytes(out_dir: Path) -> list[list[str]]:
    """trials.csv cell for cell, without the timing columns (which measure the machine)."""
    with (out_dir / "trials.csv").open(newline="") as fh:
        header, *rows = csv.reader(fh)
    keep = [i for i, name in enumerate(header) if name not in TIMING_COLUMNS]
    assert len(keep) == len(header) - len(TIMING_COLUMNS)
    return [[row[i] for i in keep] for row in [header, *rows]]


def descendants(but: set[int] = frozenset()) -> list[psutil.Process]:
    """This process's descendants (never another session's Ray), but those with a pid in ``but``."""
    return [p for p in psutil.Process().children(recursive=True) if p.pid not in but]


def busy_workers() -> list[psutil.Process]:
    busy = []
    for p in descendants():
        try:
            if p.cmdline()[:1] and p.cmdline()[0].startswith(BUSY):
                busy.append(p)
        except psutil.NoSuchProcess:
            pass
    return busy


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
def test_a_worker_killed_mid_sweep_is_retried_and_the_table_is_unchanged(tmp_path):
    cfg = BenchConfig(preset="smoke")
    # The reference: uninterrupted, on local workers (ray and local give the same bytes, test_bench.py).
    run_bench(cfg, tmp_path / "reference", workers=2)
    killed: list[dict] = []
    before = {p.pid for p in descendants()}  # e.g. the reference run's fork server

    def kill_a_busy_worker(_n: int) -> None:
        """After the first finished trial: SIGKILL one worker that is running another trial."""
        if killed:
            return
        deadline = time.monotonic() + 30
        while not (busy := busy_workers()):
            assert time.monotonic() < deadline, "no Ray worker was running a trial"
            time.sleep(0.05)
        victim = busy[0]
        title = victim.cmdline()[0]
        os.kill(victim.pid, signal.SIGKILL)
        killed.append({"pid": victim.pid, "title": title})

    try:
        outcome = run_bench(
            cfg, tmp_path / "ray", executor="ray", workers=2, fresh=True, progress=kill_a_busy_worker
        )
    finally:
        if ray.is_initialized():  # run_bench shuts down the Ray it started; this is for a failure
            ray.shutdown()
        leftover = _reap(descendants(but=before))  # what the Ray sweep started
    assert not leftover, f"Ray processes outlived ray.shutdown() (killed now): {leftover}"
    assert len(killed) == 1 and killed[0]["title"].startswith(BUSY), killed
    assert _dead(killed[0]["pid"])
    assert outcome.ran == 3 and outcome.skipped == 0
    assert table_bytes(tmp_path / "ray") == table_bytes(tmp_path / "reference")
    summary = [(tmp_path / run / "summary.md").read_bytes() for run in ("ray", "reference")]
    assert summary[0] == summary[1]


def _reap(procs: list[psutil.Process]) -> list[int]:
    """Wait for the processes the Ray sweep started to go; kill (by pid) those still there after 15 s."""
    _, alive = psutil.wait_procs(procs, timeout=15)
    for p in alive:
        p.kill()
    psutil.wait_procs(alive, timeout=5)
    return [p.pid for p in alive]


def _dead(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True

"""Where trials run: in this process, on a local process pool, or on a Ray cluster.

All three yield ``(item, result)`` pairs as work finishes, in whatever order
it finishes; callers must not depend on that order (the result store sorts).
Only the calling process writes files, so no two workers ever race on one.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import TypeVar

from mapping import ConfigError, unknown_name

T = TypeVar("T")
R = TypeVar("R")
EXECUTORS = ("local", "ray")


def _init_worker() -> None:
    """One torch and one OpenCV thread for every trial, wherever it runs.

    Parallelism comes from running trials side by side; threads inside a trial
    would only fight the other workers for the cores. And float32 reductions
    summed by a different number of threads differ in their last bits: with
    one thread everywhere, inline, pool and Ray runs give the same bytes.
    """
    import cv2
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch.set_num_threads(1)
    cv2.setNumThreads(1)


@contextmanager
def _one_thread() -> Iterator[None]:
    """:func:`_init_worker` for one inline trial, then the caller's thread counts back.

    The caller's own work (training, scoring between trials) must run with the
    same threads whatever ``--workers`` is, or its floats would depend on it.
    """
    import cv2
    import torch

    torch_threads, cv2_threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        torch.set_num_threads(torch_threads)
        cv2.setNumThreads(cv2_threads)


def check_executor(executor: str, address: str | None = None) -> None:
    """Fail before any work when the executor is unknown or its extra is not installed."""
    if executor not in EXECUTORS:
        raise ConfigError(unknown_name("executor", executor, EXECUTORS))
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError(
                "--executor ray needs the 'cluster' extra: python -m pip install -e '.[cluster]'"
            ) from None
    elif address is not None:
        raise ConfigError("--address is only meaningful with --executor ray")


def run_all(
    fn: Callable[[T], R],
    items: Iterable[T],
    *,
    executor: str = "local",
    workers: int = 1,
    address: str | None = None,
) -> Iterator[tuple[T, R]]:
    """Apply ``fn`` to every item, yielding ``(item, fn(item))`` as each one finishes.

    ``fn`` must be a picklable module-level function. ``workers == 1`` with the
    local executor runs in this process (no pool), which is also the easiest to debug.
    """
    check_executor(executor, address)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    items = list(items)
    if executor == "ray":
        yield from _run_ray(fn, items, workers=workers, address=address)
    elif workers == 1:
        for item in items:
            with _one_thread():
                result = fn(item)
            yield item, result
    else:
        yield from _run_pool(fn, items, workers=workers)


def _run_pool(fn, items, *, workers: int):
    # Not a plain fork: torch and OpenCV keep threads that a fork would copy in a bad state.
    # A fork server is a fresh single-threaded process; it imports the trial's modules once
    # (the preload), and every worker forks from it already warm.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([getattr(getattr(fn, "func", fn), "__module__", "__main__")])
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
        pending = {pool.submit(fn, item): item for item in items}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def _run_ray(fn, items, *, workers: int, address: str | None):
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        kwargs = {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
        ray.init(log_to_driver=False, configure_logging=False, **kwargs)
    try:
        remote = ray.remote(num_cpus=1)(_ray_call)
        refs = {remote.remote(fn, item): item for item in items}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                yield refs.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _ray_call(fn, item):
    _init_worker()
    return fn(item)

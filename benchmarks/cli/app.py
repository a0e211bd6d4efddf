"""The ``gridmerge`` Typer application and what every command shares.

Commands live beside this module in :mod:`benchmarks.cli`, one module per topic,
and attach themselves to :data:`app`. User errors (:class:`mapping.GridmergeError`) become
one line on stderr and the error's exit code; only bugs give a traceback.
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from mapping import DEFAULT_MAX_CELLS, GridmergeError, OccupancyGrid, load_map

app = typer.Typer(
    name="gridmerge",
    help="Multi-robot occupancy-grid merging: simulate, score map quality, merge, benchmark.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain click help and usage errors: typer's rich formatter imports rich's Markdown and
    # pygments, a fifth of the start-up of `gridmerge --help` (benchmarks/perf/startup.py).
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)

err_console = Console(stderr=True)

JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
#: ``--model``: a quality checkpoint or a shipped id (``quality.model.SHIPPED_MODELS``, not imported
#: here so that ``--help`` stays fast).
ModelOpt = Annotated[
    Path | None,
    typer.Option("--model", help="A checkpoint, or a shipped model id: seed-v0 (the default) or quality-v1."),
]
MaxCellsOpt = Annotated[
    int, typer.Option("--max-cells", min=1, help="Refuse maps with more cells than this.")
]
ResolutionOpt = Annotated[
    float | None,
    typer.Option("--resolution", help="Metres per cell, for an image given without a YAML."),
]


def load_user_map(
    path: Path, *, resolution_m: float | None = None, max_cells: int = DEFAULT_MAX_CELLS
) -> OccupancyGrid:
    """Load a map named on the command line (YAML, or image plus ``--resolution``)."""
    return load_map(path, resolution_m=resolution_m, max_cells=max_cells)


def emit_json(obj: dict) -> None:
    """The ``--json`` contract: exactly one JSON object on stdout."""
    sys.stdout.write(json.dumps(obj, allow_nan=False, default=_json_default) + "\n")


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


@contextmanager
def progress_bar(description: str, total: int | None) -> Iterator:
    """A progress bar on a terminal's stderr; silent when stderr is not a terminal."""
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err_console,
        disable=not err_console.is_terminal,
        transient=True,
    )
    with progress:
        yield _Bar(progress, progress.add_task(description, total=total))


class _Bar:
    """Call it to advance the bar; ``set_total`` once the amount of work is known."""

    def __init__(self, progress: Progress, task) -> None:
        self._progress, self._task = progress, task

    def __call__(self, n: int = 1) -> None:
        self._progress.advance(self._task, n)

    def set_total(self, total: int) -> None:
        self._progress.update(self._task, total=total)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    err_console.print(f"gridmerge: warning: {message}", highlight=False, soft_wrap=True)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point."""
    from cv2.utils import logging as cv_logging

    # OpenCV logs decoder complaints itself; gridmerge reports the failure in its own one line.
    cv_logging.setLogLevel(cv_logging.LOG_LEVEL_SILENT)
    warnings.showwarning = _show_warning
    try:
        app(args=argv, prog_name="gridmerge")
    except GridmergeError as exc:
        err_console.print(f"gridmerge: error: {exc}", highlight=False, soft_wrap=True, markup=False)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("gridmerge: interrupted")
        sys.exit(130)

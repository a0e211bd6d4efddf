"""The ``gridmerge`` command line: the Typer app (:mod:`benchmarks.cli.app`) and one module per topic.

Importing this package registers every command on :data:`app`. The command
modules import only what ``--help`` needs; each command imports its heavy
dependencies (torch, rerun, ray, matplotlib) when it runs.
"""

from benchmarks.cli import bench, evaluate, maps, merge, quality, simulate, slam  # noqa: E402,F401,I001
from benchmarks.cli.app import app, main

__all__ = ["app", "main"]

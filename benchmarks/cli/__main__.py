"""``python -m benchmarks.cli``: the same as the ``gridmerge`` command."""

from benchmarks.cli import main

main()

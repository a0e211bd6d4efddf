"""``gridmerge``: the command-line entry point (see :mod:`benchmarks.app`)."""

from benchmarks.app import app, main

__all__ = ["app", "main"]

if __name__ == "__main__":
    main()

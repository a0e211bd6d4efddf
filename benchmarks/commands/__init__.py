"""The CLI's commands, one module per topic; importing this registers them all."""

from benchmarks.commands import maps, quality, simulate  # noqa: F401
from benchmarks.commands import merge  # noqa: F401

"""The CLI's commands, one module per topic; importing this registers them all."""

from benchmarks.commands import maps  # noqa: F401
from benchmarks.commands import quality  # noqa: F401

"""The CLI's commands, one module per topic; importing this registers them all."""

from benchmarks.commands import bench, maps, merge, quality, simulate  # noqa: F401

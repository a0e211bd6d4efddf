"""Orchestration: the CLI, scenarios, sweeps, executors, tables, plots and rerun recording.

The top layer: it may import every other one, and it alone imports rerun.
"""

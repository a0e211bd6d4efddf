"""The merge benchmark: scenarios, trials, executors, the result table, summary, plots and recording.

:mod:`benchmarks.bench.runner` runs a preset (:func:`~benchmarks.bench.runner.run_bench`);
:mod:`benchmarks.bench.recording` is the only module in gridmerge that imports rerun.
"""

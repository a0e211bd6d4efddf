"""The seed split between training and evaluation, in one place.

World and simulation seeds at or above :data:`EVAL_SEED_MIN` are reserved for
evaluation (the benchmark's trials and the quality report's held-out maps);
training data is never generated from them (DESIGN.md).
"""

EVAL_SEED_MIN = 1_000_000

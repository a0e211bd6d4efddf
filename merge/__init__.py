"""Merging: alignment (given or estimated) and the merge rules, for two or more maps.

Imports ``mapping`` and ``quality`` only. :mod:`merge.align` estimates the
pose between two maps and how far to trust it, :mod:`merge.consistency`
places N maps from all their pairs made consistent, :mod:`merge.rules` holds
the five rules as pure functions over aligned grids, and :mod:`merge.pipeline`
puts them together (:func:`merge_maps`).
"""

from merge.align import (
    DEFAULT_ESTIMATOR,
    DEFAULT_MIN_CONFIDENCE,
    ESTIMATORS,
    Alignment,
    AlignmentRefused,
    check_confidence,
    estimate,
    estimate_features,
    estimate_sweep,
    min_confidence_for,
    verify,
)
from merge.consistency import Pair, Placement, place_consistently
from merge.pipeline import (
    MergeOutput,
    RegionQuality,
    estimate_poses,
    merge_maps,
    place,
    read_transforms,
    region_qualities,
    warp_field,
)
from merge.rules import DEFAULT_METHOD, METHODS, RULES, Fusion, MergeRule, RuleParams, get_rule, merge_aligned

__all__ = [
    "DEFAULT_ESTIMATOR",
    "DEFAULT_METHOD",
    "DEFAULT_MIN_CONFIDENCE",
    "ESTIMATORS",
    "METHODS",
    "RULES",
    "Alignment",
    "AlignmentRefused",
    "Fusion",
    "MergeOutput",
    "MergeRule",
    "Pair",
    "Placement",
    "RegionQuality",
    "RuleParams",
    "check_confidence",
    "estimate",
    "estimate_features",
    "estimate_poses",
    "estimate_sweep",
    "get_rule",
    "merge_aligned",
    "merge_maps",
    "min_confidence_for",
    "place",
    "place_consistently",
    "read_transforms",
    "region_qualities",
    "verify",
    "warp_field",
]

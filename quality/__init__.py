"""Map quality: the ψ yardstick, fragments and auto-labels, QualityNet, scores and heatmaps.

Imports only ``mapping`` among gridmerge's layers; the only layer besides it
that may import torch. The public API for the layers above is :func:`score`
(no-reference quality of a map and its regions), :func:`true_region_quality`
(the same region map from the truth, for the merge oracle) and
:func:`load_model`.
"""

from quality.labels import LabelConfig, LabelledFragments, label_fragments, local_psi, true_region_quality
from quality.metrics import PictureDistance, acceptance_index, picture_distance
from quality.model import ModelError, QualityModel, load_model
from quality.score import QualityReport, score, write_heatmap

__all__ = [
    "LabelConfig",
    "LabelledFragments",
    "ModelError",
    "PictureDistance",
    "QualityModel",
    "QualityReport",
    "acceptance_index",
    "label_fragments",
    "load_model",
    "local_psi",
    "picture_distance",
    "score",
    "true_region_quality",
    "write_heatmap",
]

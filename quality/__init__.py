"""Map quality: the ψ yardstick, fragments and auto-labels, QualityNet, scores and heatmaps.

Imports only ``mapping`` among gridmerge's layers; the only layer besides it
that may import torch.
"""

from quality.metrics import PictureDistance, acceptance_index, picture_distance

__all__ = ["PictureDistance", "acceptance_index", "picture_distance"]

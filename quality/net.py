"""QualityNet, the seed's fragment classifier, and its dense (whole-map) form.

The architecture is exactly the seed's; the one choice the seed leaves open is
padding, and it is *valid* (none). That makes the network's total stride 8
with no border effects, so recasting the fully connected layers as 1 x 1
convolutions and running the convolutional trunk over a whole map gives, in
one pass, exactly the outputs of every fragment on the stride-8 lattice
(:func:`dense_good_prob`). Large maps are cut into overlapping tiles whose
outputs abut, so the result does not depend on the tiling and memory stays
bounded.

With valid padding and the seed's floor-mode pools, one output depends on
:data:`RECEPTIVE_CELLS` = 26 input cells per axis, not 32 (the last pool
drops a row, see :class:`QualityNet`). The network therefore looks at the
*central* 26 x 26 cells of each 32 x 32 fragment (offset :data:`VIEW_OFFSET`
= 3), and the auto-labels (:mod:`quality.labels`) measure those same cells.

The input is ``2 p - 1`` for occupancy probability ``p``: free -1, occupied
+1, unknown exactly 0.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from quality.fragments import EVAL_STEP, FRAGMENT_CELLS, RECEPTIVE_CELLS, TILE_OUTPUTS, VIEW_OFFSET

#: What a checkpoint must declare to be loaded into :class:`QualityNet`.
ARCHITECTURE = {
    "name": "QualityNet",
    "version": 1,
    "fragment_cells": FRAGMENT_CELLS,
    "conv_filters": [8, 16, 32],
    "conv_kernel": 3,
    "pools": [2, 2, 3],
    "pool_stride": 2,
    "padding": "valid",
    "fc_units": 50,
    "dropout": 0.4,
    "classes": ["poor", "good"],
    "input": "2p-1",
}


def init_parameters(module: nn.Module, generator: torch.Generator) -> None:
    """PyTorch's default initialisation of ``module``'s convolutions and linear layers, from ``generator``."""
    for layer in module.modules():
        if isinstance(layer, nn.Conv2d | nn.Linear):
            nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
            bound = 1.0 / math.sqrt(layer.weight[0].numel())
            nn.init.uniform_(layer.bias, -bound, bound, generator=generator)


class QualityNet(nn.Module):
    """The seed's CNN: three conv/ReLU/max-pool blocks, FC 50 + ReLU + dropout 0.4, two outputs.

    Shapes for one 32 x 32 fragment (valid padding, all strides as in the seed)::

        input            1 x 32 x 32
        conv 3x3, 8      8 x 30 x 30   -> ReLU -> max-pool 2x2/2   8 x 15 x 15
        conv 3x3, 16    16 x 13 x 13   -> ReLU -> max-pool 2x2/2  16 x  6 x  6
        conv 3x3, 32    32 x  4 x  4   -> ReLU -> max-pool 3x3/2  32 x  1 x  1
        FC 50 + ReLU + dropout 0.4     50
        FC 2                           2   (logits for {poor, good}; softmax gives P)

    The total stride is 2 x 2 x 2 = 8, the seed's evaluation step. With valid
    padding no output depends on zero padding, which is what makes the dense
    form exact (7,640 parameters in all). The receptive field is 26 cells:
    the 3 x 3/2 pool over 4 cells uses 3, which need 10 cells of the second
    block, 24 of the first pool's input and 26 of the map. :meth:`forward`
    therefore feeds the central 26 x 26 of a 32 x 32 fragment, which gives the
    very same output as the full fragment would at offset 3.

    >>> net = QualityNet()
    >>> net(torch.zeros(3, 1, 32, 32)).shape
    torch.Size([3, 2])
    >>> sum(p.numel() for p in net.parameters())
    7640
    """

    def __init__(self, generator: torch.Generator | None = None) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(1, 8, 3),
            nn.ReLU(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(8, 16, 3),
            nn.ReLU(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(16, 32, 3),
            nn.ReLU(),
            nn.MaxPool2d(3, 2),
        )
        self.fc = nn.Linear(32, 50)
        self.dropout = nn.Dropout(0.4)
        self.out = nn.Linear(50, 2)
        if generator is not None:
            self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator) -> None:
        """PyTorch's default initialisation, drawn from ``generator`` instead of the global RNG."""
        init_parameters(self, generator)

    def forward(self, x: torch.Tensor, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """Logits ``(N, 2)`` for fragments ``(N, 1, 32, 32)`` encoded as ``2 p - 1``.

        In training mode, ``generator`` (on ``x``'s device) draws the dropout
        mask, so that training is reproducible without torch's global RNG.
        """
        o, n = VIEW_OFFSET, RECEPTIVE_CELLS
        f = self.features(x[..., o : o + n, o : o + n]).flatten(1)  # (N, 32, 1, 1) -> (N, 32)
        h = torch.relu(self.fc(f))
        if self.training and generator is not None:
            keep = torch.rand(h.shape, generator=generator, device=h.device) >= self.dropout.p
            h = h * keep / (1.0 - self.dropout.p)
        else:
            h = self.dropout(h)
        return self.out(h)

    def dense_logits(self, x: torch.Tensor) -> torch.Tensor:
        """Logits ``(N, 2, h, w)`` of the trunk slid over maps ``(N, 1, H, W)`` at stride 8.

        Output (i, j) depends on cells ``8 i .. 8 i + 25`` (rows) and
        ``8 j .. 8 j + 25`` (columns); :func:`dense_good_prob` aligns that view
        with the fragments. The FC layers act as 1 x 1 convolutions (dropout is
        the identity in eval mode, where this is used).
        """
        c1, c2, c3 = self.features[0::3]
        # Max-pool before ReLU: the same values (ReLU is monotone). The first block's
        # convolution and 2 x 2 pool are fused (see _conv_pool_2): its full-resolution
        # 8-channel output made the pass memory-bound. The second block runs channels-last,
        # where CPU convolutions and pools of 8-16 channels are faster.
        f = torch.relu_(_conv_pool_2(x, c1)).contiguous(memory_format=torch.channels_last)
        f = torch.relu_(nn.functional.max_pool2d(c2(f), 2))
        f = torch.relu_(_max_pool_3_2(c3(f)))  # (N, 32, h, w)
        hidden = torch.relu(nn.functional.conv2d(f, self.fc.weight[:, :, None, None], self.fc.bias))
        return nn.functional.conv2d(hidden, self.out.weight[:, :, None, None], self.out.bias)  # (N, 2, h, w)


def _conv_pool_2(x: torch.Tensor, conv: nn.Conv2d) -> torch.Tensor:
    """``max_pool2d(conv(x), 2)`` as the maximum of the convolution's four stride-2 phases.

    Each phase is the convolution at stride 2 from offset (a, b) in {0, 1}^2, so
    the full-resolution output is never stored (equal to the unfused layers to
    the bit in ``tests/quality/test_net.py``).
    """
    rows, cols = (x.shape[-2] - 2) // 2, (x.shape[-1] - 2) // 2  # a 3 x 3 valid conv, then pool 2 x 2/2
    out = None
    for a in (0, 1):
        for b in (0, 1):
            phase = nn.functional.conv2d(x[..., a:, b:], conv.weight, conv.bias, stride=2)
            phase = phase[..., :rows, :cols]
            out = phase if out is None else torch.maximum(out, phase)
    return out


def _max_pool_3_2(f: torch.Tensor) -> torch.Tensor:
    """``max_pool2d(f, 3, stride=2)`` (floor mode), as a row then a column maximum of strided slices."""
    r = torch.maximum(torch.maximum(f[:, :, :-2:2], f[:, :, 1:-1:2]), f[:, :, 2::2])
    return torch.maximum(torch.maximum(r[..., :-2:2], r[..., 1:-1:2]), r[..., 2::2])


def encode(prob: np.ndarray) -> torch.Tensor:
    """Occupancy probabilities ``(..., H, W)`` -> the network's ``2 p - 1`` float32 tensor."""
    return torch.from_numpy(np.asarray(prob, np.float32) * 2.0 - 1.0)


def lattice_shape(
    shape: tuple[int, int], size: int = FRAGMENT_CELLS, step: int = EVAL_STEP
) -> tuple[int, int]:
    """Rows and columns of the stride-``step`` fragment lattice of a map of ``shape``."""
    return tuple(max((n - size) // step + 1, 0) for n in shape)  # type: ignore[return-value]


@torch.no_grad()
def dense_good_prob(
    net: QualityNet,
    prob: np.ndarray,
    *,
    tile_outputs: int = TILE_OUTPUTS,
    needed: np.ndarray | None = None,
    device: str = "cpu",
) -> np.ndarray:
    """P(good) of every stride-8 fragment of a map, ``(rows, cols)`` float32 (see :func:`lattice_shape`).

    Output (i, j) is the fragment whose first cell is (8 i, 8 j): the trunk
    runs over the map from cell (3, 3) on, so each output sees that
    fragment's central 26 x 26 view. The map is cut into tiles of
    ``tile_outputs x tile_outputs`` outputs; a tile's input is
    ``8 * tile_outputs + 18`` cells wide, so neighbouring tiles overlap by the
    18 cells their edge views share and their outputs abut exactly. Peak
    memory is bounded by the tile size (about ``8 x (8 t + 18)^2`` floats for
    the first feature map), not by the map's.

    ``needed``, a boolean ``(rows, cols)`` mask, skips the tiles that hold no
    needed output (they are left 0): a turned view's empty corners and a
    real map's unexplored margins cost nothing.
    """
    if tile_outputs < 1:
        raise ValueError(f"tile_outputs must be >= 1, got {tile_outputs=}")
    net.eval()
    rows, cols = lattice_shape(prob.shape)
    if needed is not None and needed.shape != (rows, cols):
        raise ValueError(f"needed has shape {needed.shape}, the lattice {(rows, cols)}")
    out = np.zeros((rows, cols), np.float32)
    span = EVAL_STEP * (tile_outputs - 1) + RECEPTIVE_CELLS
    for i0 in range(0, rows, tile_outputs):
        for j0 in range(0, cols, tile_outputs):
            if needed is not None and not needed[i0 : i0 + tile_outputs, j0 : j0 + tile_outputs].any():
                continue
            r, c = i0 * EVAL_STEP + VIEW_OFFSET, j0 * EVAL_STEP + VIEW_OFFSET
            tile = encode(prob[r : r + span, c : c + span])[None, None].to(device)  # (1, 1, th, tw)
            p = torch.softmax(net.dense_logits(tile), dim=1)[0, 1]  # (th', tw')
            # The last tile may hold one more view than there are whole fragments: drop it.
            n_i, n_j = min(p.shape[0], rows - i0), min(p.shape[1], cols - j0)
            out[i0 : i0 + n_i, j0 : j0 + n_j] = p[:n_i, :n_j].cpu().numpy()
    return out


@torch.no_grad()
def batched_good_prob(
    net: QualityNet, fragments: np.ndarray, *, batch: int = 4096, device: str = "cpu"
) -> np.ndarray:
    """P(good) of fragments ``(N, 32, 32)`` given as occupancy probabilities, batch by batch."""
    net.eval()
    out = np.zeros(len(fragments), np.float32)
    for i in range(0, len(fragments), batch):
        x = encode(fragments[i : i + batch])[:, None].to(device)  # (n, 1, 32, 32)
        out[i : i + batch] = torch.softmax(net(x), dim=1)[:, 1].cpu().numpy()
    return out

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

:class:`QualityNetP4` (shipped as ``quality-v1``) is the same network as p4
group convolutions: invariant to quarter turns by construction, with the
same dense form and cost.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from quality.fragments import EVAL_STEP, FRAGMENT_CELLS, RECEPTIVE_CELLS, TILE_OUTPUTS, VIEW_OFFSET

#: A dense form's plain weights and biases: three convolutions, then the two FC layers as 1 x 1 ones.
DenseWeights = list[tuple[torch.Tensor, torch.Tensor]]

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
        if isinstance(layer, P4Conv):
            layer.reset_parameters(generator)
        elif isinstance(layer, nn.Conv2d | nn.Linear):
            nn.init.kaiming_uniform_(layer.weight, a=math.sqrt(5), generator=generator)
            bound = 1.0 / math.sqrt(layer.weight[0].numel())
            nn.init.uniform_(layer.bias, -bound, bound, generator=generator)


class DenseNet(nn.Module):
    """What the dense pass needs of a quality network: its plain weights and its orientations.

    A subclass gives :meth:`dense_weights` (see :func:`_dense_logits`) and
    ``orientations``, the number of consecutive hidden FC channels maximised
    over (more than 1: invariant to quarter turns, so the scorer judges a
    view once for its four quarter turns).
    """

    orientations = 1

    @property
    def quarter_turn_invariant(self) -> bool:
        return self.orientations > 1

    def dense_weights(self) -> DenseWeights:
        raise NotImplementedError

    def dense_logits(self, x: torch.Tensor) -> torch.Tensor:
        """Logits ``(N, 2, h, w)`` of the network slid over maps ``(N, 1, H, W)`` at stride 8.

        Output (i, j) depends on cells ``8 i .. 8 i + 25`` (rows) and
        ``8 j .. 8 j + 25`` (columns); :func:`dense_good_prob` aligns that view
        with the fragments. Dropout is the identity in eval mode, where this is used.
        """
        return _dense_logits(x, self.dense_weights(), self.orientations)


class QualityNet(DenseNet):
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

    ARCHITECTURE = ARCHITECTURE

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
        return self.out(_dropout(h, self.dropout, self.training, generator))

    def dense_weights(self) -> DenseWeights:
        """The weights of the dense form: the three convolutions, then the FC layers as 1 x 1 convolutions."""
        convs = [(c.weight, c.bias) for c in self.features[0::3]]
        return convs + [(fc.weight[:, :, None, None], fc.bias) for fc in (self.fc, self.out)]


#: Orientations of :class:`QualityNetP4`'s feature maps: the four quarter turns.
ORIENTATIONS = 4

#: What a checkpoint must declare to be loaded into :class:`QualityNetP4` (shipped as ``quality-v1``).
ARCHITECTURE_P4 = {
    "name": "QualityNetP4",
    "version": 1,
    "fragment_cells": FRAGMENT_CELLS,
    "conv_filters": [2, 4, 8],
    "orientations": ORIENTATIONS,
    "conv_kernel": 3,
    "pools": [2, 2, 3],
    "pool_stride": 2,
    "padding": "valid",
    "fc_units": 24,
    "dropout": 0.4,
    "classes": ["poor", "good"],
    "input": "2p-1",
}


class P4Conv(nn.Module):
    """A p4 group convolution (Cohen and Welling, 2016): ``in_ch`` x 4 orientation channels to ``out_ch`` x 4.

    One base filter bank is stored; orientation r's filters are the base
    ones turned by r quarter turns, with their input orientations shifted
    by r. So turning the input by a quarter turn turns every output map and
    shifts its orientations by one, and a maximum over the orientations is
    unchanged by it. ``lifting`` takes a plain one-orientation input (the
    map). Channel ``4 c + r`` is channel c at orientation r.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel: int, *, lifting: bool = False) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(out_ch, in_ch, 1 if lifting else ORIENTATIONS, kernel, kernel))
        self.bias = nn.Parameter(torch.empty(out_ch))

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Uniform in +-1/sqrt(fan-in), as PyTorch initialises a plain convolution (weights and bias)."""
        bound = 1.0 / math.sqrt(self.weight[0].numel())
        for p in (self.weight, self.bias):
            nn.init.uniform_(p, -bound, bound, generator=generator)

    def expanded(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The plain ``conv2d`` weight ``(4 out_ch, in_ch x orientations, k, k)`` and bias."""
        w = self.weight
        turned = [torch.rot90(torch.roll(w, r, dims=2), r, dims=(3, 4)) for r in range(ORIENTATIONS)]
        out_ch, in_ch, orient, k, _ = w.shape
        weight = torch.stack(turned, dim=1).reshape(out_ch * ORIENTATIONS, in_ch * orient, k, k)
        return weight, self.bias.repeat_interleave(ORIENTATIONS)


class QualityNetP4(DenseNet):
    """``quality-v1``: QualityNet's blocks as p4 group convolutions, so that a quarter turn changes nothing.

    The same three conv/ReLU/max-pool blocks, strides and 26-cell view as
    :class:`QualityNet`, with 2, 4 and 8 filters in each of 4 orientations:
    the plain layers it expands to have the seed's 8, 16 and 32 channels, so
    a dense pass costs what the seed's does. The FC layer is a p4 layer too
    (24 units per orientation); the maximum over the orientations, then
    dropout and the 2 outputs follow. The output is invariant to quarter
    turns of a fragment (to float rounding; tested), so the scorer judges
    each turned view once instead of in its four quarter turns
    (:func:`quality.score.score`).

    >>> net = QualityNetP4(torch.Generator().manual_seed(0))
    >>> x = torch.randn(3, 1, 32, 32, generator=torch.Generator().manual_seed(1))
    >>> bool(torch.allclose(net.eval()(x), net(torch.rot90(x, 1, dims=(2, 3))), atol=1e-5))
    True
    """

    ARCHITECTURE = ARCHITECTURE_P4
    orientations = ORIENTATIONS

    def __init__(self, generator: torch.Generator | None = None) -> None:
        super().__init__()
        f1, f2, f3 = ARCHITECTURE_P4["conv_filters"]
        units = ARCHITECTURE_P4["fc_units"]
        self.convs = nn.ModuleList([P4Conv(1, f1, 3, lifting=True), P4Conv(f1, f2, 3), P4Conv(f2, f3, 3)])
        self.fc = P4Conv(f3, units, 1)
        self.dropout = nn.Dropout(ARCHITECTURE_P4["dropout"])
        self.out = nn.Linear(units, 2)
        if generator is not None:
            self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator) -> None:
        init_parameters(self, generator)

    def forward(self, x: torch.Tensor, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """Logits ``(N, 2)`` for fragments ``(N, 1, 32, 32)``, as :meth:`QualityNet.forward`."""
        o, n = VIEW_OFFSET, RECEPTIVE_CELLS
        f = x[..., o : o + n, o : o + n]
        for conv, pool in zip(self.convs, (2, 2, 3), strict=True):
            weight, bias = conv.expanded()
            f = nn.functional.max_pool2d(torch.relu(nn.functional.conv2d(f, weight, bias)), pool, 2)
        weight, bias = self.fc.expanded()
        h = torch.relu(nn.functional.conv2d(f, weight, bias)).flatten(1)  # (N, 4 units)
        h = h.view(len(h), -1, ORIENTATIONS).amax(2)  # (N, units): the maximum over orientations
        return self.out(_dropout(h, self.dropout, self.training, generator))

    def dense_weights(self) -> DenseWeights:
        """The plain weights of the dense form (see :meth:`QualityNet.dense_weights`), expanded once."""
        out = (self.out.weight[:, :, None, None], self.out.bias)
        return [conv.expanded() for conv in self.convs] + [self.fc.expanded(), out]


#: The architectures by model id: ``seed-v0`` is the seed's QualityNet, ``quality-v1`` its p4 form.
NETS: dict[str, type[DenseNet]] = {"seed-v0": QualityNet, "quality-v1": QualityNetP4}


def _dropout(h: torch.Tensor, layer: nn.Dropout, training: bool, generator: torch.Generator | None):
    """``layer(h)``, with its mask drawn from ``generator`` when one is given in training."""
    if training and generator is not None:
        keep = torch.rand(h.shape, generator=generator, device=h.device) >= layer.p
        return h * keep / (1.0 - layer.p)
    return layer(h)


def _dense_logits(x: torch.Tensor, weights: DenseWeights, orientations: int) -> torch.Tensor:
    """Logits ``(N, 2, h, w)`` of a network's dense form over maps ``(N, 1, H, W)``.

    ``weights``: the three convolutions' and the two FC layers' (as 1 x 1
    convolutions) plain weights and biases. The hidden FC units are maximised
    over ``orientations`` consecutive channels (1: none, as in the seed).
    Max-pool before ReLU: the same values (ReLU is monotone). The first
    block's convolution and 2 x 2 pool are fused (see :func:`_conv_pool_2`):
    its full-resolution output made the pass memory-bound. The second block
    runs channels-last, where CPU convolutions and pools of 8-16 channels are
    faster.
    """
    (w1, b1), (w2, b2), (w3, b3), (w_fc, b_fc), (w_out, b_out) = weights
    f = torch.relu_(_conv_pool_2(x, w1, b1)).contiguous(memory_format=torch.channels_last)
    f = torch.relu_(nn.functional.max_pool2d(nn.functional.conv2d(f, w2, b2), 2))
    f = torch.relu_(_max_pool_3_2(nn.functional.conv2d(f, w3, b3)))
    hidden = torch.relu_(nn.functional.conv2d(f, w_fc, b_fc))
    if orientations > 1:
        n, _, h, w = hidden.shape
        hidden = hidden.view(n, -1, orientations, h, w).amax(2)
    return nn.functional.conv2d(hidden, w_out, b_out)


def _conv_pool_2(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``max_pool2d(conv(x), 2)`` as the maximum of the convolution's four stride-2 phases.

    Each phase is the convolution at stride 2 from offset (a, b) in {0, 1}^2, so
    the full-resolution output is never stored (equal to the unfused layers to
    the bit in ``tests/quality/test_net.py``).
    """
    rows, cols = (x.shape[-2] - 2) // 2, (x.shape[-1] - 2) // 2  # a 3 x 3 valid conv, then pool 2 x 2/2
    out = None
    for a in (0, 1):
        for b in (0, 1):
            phase = nn.functional.conv2d(x[..., a:, b:], weight, bias, stride=2)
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
    net: DenseNet,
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
    weights = [(w.to(device), b.to(device)) for w, b in net.dense_weights()]  # expanded once, not per tile
    for i0 in range(0, rows, tile_outputs):
        for j0 in range(0, cols, tile_outputs):
            if needed is not None and not needed[i0 : i0 + tile_outputs, j0 : j0 + tile_outputs].any():
                continue
            r, c = i0 * EVAL_STEP + VIEW_OFFSET, j0 * EVAL_STEP + VIEW_OFFSET
            tile = encode(prob[r : r + span, c : c + span])[None, None].to(device)  # (1, 1, th, tw)
            p = torch.softmax(_dense_logits(tile, weights, net.orientations), dim=1)[0, 1]  # (th', tw')
            # The last tile may hold one more view than there are whole fragments: drop it.
            n_i, n_j = min(p.shape[0], rows - i0), min(p.shape[1], cols - j0)
            out[i0 : i0 + n_i, j0 : j0 + n_j] = p[:n_i, :n_j].cpu().numpy()
    return out


@torch.no_grad()
def batched_good_prob(
    net: DenseNet, fragments: np.ndarray, *, batch: int = 4096, device: str = "cpu"
) -> np.ndarray:
    """P(good) of fragments ``(N, 32, 32)`` given as occupancy probabilities, batch by batch."""
    net.eval()
    out = np.zeros(len(fragments), np.float32)
    for i in range(0, len(fragments), batch):
        x = encode(fragments[i : i + batch])[:, None].to(device)  # (n, 1, 32, 32)
        out[i : i + batch] = torch.softmax(net(x), dim=1)[:, 1].cpu().numpy()
    return out

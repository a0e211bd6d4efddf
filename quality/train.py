"""Training QualityNet the seed's way: Adam 1e-3, cross-entropy, batch 20, best by validation loss.

Beyond the seed: every batch is augmented with the eight 90-degree rotations
and flips (a map's quality does not depend on its orientation), and all
randomness (initialisation, shuffling, augmentation, dropout) comes from
generators seeded from :attr:`TrainConfig.seed`, never from torch's global
RNG, so a seed gives the same weights on the same machine and device. The
seed paper saw overfitting after about 30 epochs, so the weights kept are
those of the epoch with the lowest validation loss.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mapping import ConfigError
from mapping.figures import png_bytes, pyplot
from quality.dataset import FragmentSet
from quality.metrics import balanced_accuracy

if TYPE_CHECKING:
    import torch
    from torch import nn

# torch is imported by the functions that train or evaluate, so that the CLI can show
# TrainConfig's defaults in ``gridmerge train --help`` without paying for it.

DEVICES = ("auto", "cpu", "cuda")
#: The architectures :func:`train` builds, by model id (:data:`quality.net.NETS`; kept here too so
#: that ``gridmerge train --help`` lists them without importing torch).
ARCHS = ("seed-v0", "quality-v1")


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; the defaults are the seed's (epochs: its overfitting point)."""

    epochs: int = 30
    batch: int = 20
    lr: float = 1e-3
    seed: int = 0
    device: str = "auto"
    augment: bool = True
    arch: str = "seed-v0"

    def __post_init__(self) -> None:
        for name in ("epochs", "batch"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {name}={getattr(self, name)!r}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got lr={self.lr!r}")
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {DEVICES}, got device={self.device!r}")
        if self.arch not in ARCHS:
            raise ConfigError(f"arch must be one of {ARCHS}, got arch={self.arch!r}")


@dataclass
class TrainResult:
    """The best network (eval mode), the per-epoch history and the epoch it came from."""

    net: nn.Module
    history: dict[str, list[float]] = field(default_factory=dict)
    best_epoch: int = 0
    config: dict = field(default_factory=dict)
    device: str = "cpu"


def resolve_device(name: str) -> torch.device:
    """``auto`` takes a GPU when there is one; ``cuda`` without one is a :class:`ConfigError`."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda was asked for but no CUDA GPU is available (use auto or cpu)")
    return torch.device(name)


def dihedral(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Apply transform ``k[i]`` in 0..7 to ``x[i]``: ``k % 4`` quarter turns, then a flip if ``k >= 4``.

    ``x`` is ``(N, 1, H, W)``. One vectorised rotation per group of samples.
    """
    import torch

    out = x.clone()
    for t in range(8):
        idx = torch.nonzero(k == t).flatten()
        if idx.numel():
            y = torch.rot90(x[idx], t % 4, dims=(2, 3))
            out[idx] = torch.flip(y, dims=(3,)) if t >= 4 else y
    return out


def evaluate(
    net: nn.Module, data: FragmentSet, *, device: torch.device | str = "cpu", batch: int = 4096
) -> dict:
    """Loss, accuracy and confusion matrix (rows true, columns predicted; poor, good) on ``data``."""
    import torch
    from torch import nn

    from quality.net import encode

    net.eval()
    loss_sum, confusion = 0.0, np.zeros((2, 2), np.int64)
    with torch.no_grad():
        for i in range(0, len(data), batch):
            x = encode(data.x[i : i + batch])[:, None].to(device)  # (n, 1, 32, 32)
            y = torch.from_numpy(data.y[i : i + batch]).to(device)
            logits = net(x)
            loss_sum += float(nn.functional.cross_entropy(logits, y, reduction="sum"))
            np.add.at(confusion, (data.y[i : i + batch], logits.argmax(1).cpu().numpy()), 1)
    n = max(len(data), 1)
    return {
        "loss": loss_sum / n,
        "accuracy": float(np.trace(confusion)) / n,
        "balanced_accuracy": balanced_accuracy(confusion),
        "confusion": confusion.tolist(),
        "fragments": len(data),
    }


def train(
    train_set: FragmentSet,
    val_set: FragmentSet,
    config: TrainConfig = TrainConfig(),
    *,
    net: nn.Module | None = None,
    on_step: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train a network; returns the weights of the epoch with the lowest validation loss.

    ``net`` is the network of ``config.arch`` seeded from ``config.seed`` by default. Any other
    network takes ``(N, 1, 32, 32)`` inputs, returns ``(N, 2)`` logits (poor,
    good) and accepts ``generator=`` in its ``forward`` for its dropout, as
    :class:`~quality.net.QualityNet` does; the caller initialises it.
    ``on_step(n)`` is called after every ``n`` batches (a progress bar hook).
    """
    import torch
    from torch import nn

    from quality.net import NETS, encode

    if len(train_set) == 0 or len(val_set) == 0:
        raise ConfigError(
            f"training needs fragments in train and val, got {len(train_set)} and {len(val_set)}"
        )
    device = resolve_device(config.device)
    gen = torch.Generator().manual_seed(config.seed)
    dropout_gen = torch.Generator(device=device).manual_seed(config.seed + 1)
    net = (NETS[config.arch](generator=gen) if net is None else net).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    x_all = encode(train_set.x)[:, None].to(device)  # (N, 1, 32, 32)
    y_all = torch.from_numpy(train_set.y).to(device)
    history: dict[str, list[float]] = {
        k: [] for k in ("train_loss", "train_accuracy", "val_loss", "val_accuracy")
    }
    best_loss, best_state, best_epoch = float("inf"), None, 0
    for epoch in range(config.epochs):
        net.train()
        order = torch.randperm(len(train_set), generator=gen).to(device)
        loss_sum, correct = 0.0, 0
        for i in range(0, len(order), config.batch):
            idx = order[i : i + config.batch]
            x, y = x_all[idx], y_all[idx]
            if config.augment:
                x = dihedral(x, torch.randint(0, 8, (len(idx),), generator=gen).to(device))
            logits = net(x, generator=dropout_gen)
            loss = nn.functional.cross_entropy(logits, y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += loss.item() * len(idx)
            correct += int((logits.argmax(1) == y).sum())
            if on_step is not None:
                on_step(1)
        val = evaluate(net, val_set, device=device)
        history["train_loss"].append(loss_sum / len(train_set))
        history["train_accuracy"].append(correct / len(train_set))
        history["val_loss"].append(val["loss"])
        history["val_accuracy"].append(val["accuracy"])
        if val["loss"] < best_loss:
            best_loss, best_state, best_epoch = val["loss"], copy.deepcopy(net.state_dict()), epoch + 1
    net.load_state_dict(best_state)
    net.eval()
    return TrainResult(net, history, best_epoch, asdict(config), str(device))


def curves_png(history: dict[str, list[float]], best_epoch: int) -> bytes:
    """Training and validation loss and accuracy per epoch (like the seed's Figure 5), as PNG bytes."""
    plt = pyplot()
    epochs = np.arange(1, len(history["train_loss"]) + 1)
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, title in ((ax_loss, "loss", "cross-entropy loss"), (ax_acc, "accuracy", "accuracy")):
        ax.plot(epochs, history[f"train_{key}"], label="train")
        ax.plot(epochs, history[f"val_{key}"], label="validation")
        ax.axvline(best_epoch, color="grey", linestyle=":", label=f"kept (epoch {best_epoch})")
        ax.set_xlabel("epoch")
        ax.set_title(title)
        ax.legend()
    fig.tight_layout()
    return png_bytes(fig)

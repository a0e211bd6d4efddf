"""Quality network checkpoints: saving, safe loading, and the shipped models.

A checkpoint is a plain ``dict`` saved with ``torch.save``: the weights, the
architecture description (:data:`quality.net.ARCHITECTURE` or ``ARCHITECTURE_P4``), the model
resolution, the training config, the dataset manifest's SHA-256 and the
training history. It is loaded with ``weights_only=True``, so a checkpoint can
hold tensors and plain values only and loading one never runs code. A file
that is not such a checkpoint, or that describes another architecture, is a
:class:`ModelError` (exit code 2 on the CLI), never a traceback.
"""

from __future__ import annotations

import functools
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from mapping import GridmergeError, atomic_write_bytes
from quality.fragments import MODEL_RESOLUTION_M

if TYPE_CHECKING:
    from quality.net import QualityNet, QualityNetP4

# torch and quality.net (1-2 s to import) are imported by the functions that touch a network,
# so that the commands that never do (info, metric, merge with naive or max) start at once.

#: The model that ships with the package (``score`` uses it when given none).
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "default.pt"
#: Shipped models by id (``load_model("seed-v0")``, ``--model quality-v1``), both trained by
#: ``scripts/train_default_model.sh`` on the same data: the seed's QualityNet (the default) and
#: its p4 form :class:`~quality.net.QualityNetP4`, which judges each turned view once (see quality.score).
SHIPPED_MODELS = {"seed-v0": DEFAULT_MODEL_PATH, "quality-v1": DEFAULT_MODEL_PATH.with_name("quality-v1.pt")}
#: Identifies gridmerge QualityNet checkpoints among other torch files.
CHECKPOINT_FORMAT = "gridmerge-qualitynet"
CHECKPOINT_VERSION = 1


class ModelError(GridmergeError):
    """A model checkpoint that is missing, corrupt, or of another architecture."""


@dataclass
class QualityModel:
    """A trained quality network (QualityNet or QualityNetP4, in eval mode) and what its checkpoint says."""

    net: QualityNet | QualityNetP4
    resolution_m: float = MODEL_RESOLUTION_M
    meta: dict = field(default_factory=dict)
    path: Path | None = None


def checkpoint_dict(
    net: QualityNet | QualityNetP4, *, resolution_m: float = MODEL_RESOLUTION_M, **meta
) -> dict:
    """The checkpoint of ``net``: weights, architecture, resolution and the ``meta`` fields given."""
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "architecture": dict(net.ARCHITECTURE),
        "resolution_m": float(resolution_m),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        **meta,
    }


def save_checkpoint(path: str | Path, net: QualityNet | QualityNetP4, **meta) -> Path:
    """Write ``net``'s checkpoint to ``path`` atomically (see :func:`checkpoint_dict`)."""
    import torch

    buf = io.BytesIO()
    torch.save(checkpoint_dict(net, **meta), buf)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


def model_from_checkpoint(ckpt: object, *, path: Path | None = None) -> QualityModel:
    """Build a :class:`QualityModel` from a loaded checkpoint dict, checking what it claims."""
    import torch

    from quality.net import NETS

    where = {"path": path}

    def quote(value) -> str:  # on one line: a tensor's repr has many
        return " ".join(repr(value).split())

    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ModelError("not a gridmerge QualityNet checkpoint (no 'format' marker)", **where)
    if type(ckpt.get("version")) is not int or ckpt["version"] != CHECKPOINT_VERSION:
        version = quote(ckpt.get("version"))
        raise ModelError(
            f"checkpoint version {version} is not supported (expected {CHECKPOINT_VERSION})", **where
        )
    arch = ckpt.get("architecture")
    if not isinstance(arch, dict):
        raise ModelError(f"checkpoint has no architecture description, got {type(arch).__name__}", **where)
    nets = {net_class.ARCHITECTURE["name"]: net_class for net_class in NETS.values()}
    name = arch.get("name")
    net_class = nets.get(name) if isinstance(name, str) else None
    if net_class is None:
        known = ", ".join(nets)
        raise ModelError(f"checkpoint architecture {quote(name)} is none of {known}", **where)
    want = net_class.ARCHITECTURE
    # Compared by repr: the values may be tensors, whose == is no bool.
    diff = sorted(quote(k) for k in {*want, *arch} if repr(arch.get(k)) != repr(want.get(k)))
    if diff:
        raise ModelError(f"checkpoint is of another architecture (differs in {', '.join(diff)})", **where)
    resolution_m = ckpt.get("resolution_m")
    lo, hi = MODEL_RESOLUTION_M / 2, MODEL_RESOLUTION_M * 2  # scoring resamples maps to it: keep it near
    if not isinstance(resolution_m, float) or not lo <= resolution_m <= hi:
        raise ModelError(
            f"checkpoint resolution_m must lie in [{lo:g}, {hi:g}], got {quote(resolution_m)}", **where
        )
    weights = ckpt.get("state_dict")
    for k, v in weights.items() if isinstance(weights, dict) else ():
        if not (isinstance(v, torch.Tensor) and v.is_floating_point()):
            got = v.dtype if isinstance(v, torch.Tensor) else type(v).__name__
            raise ModelError(f"checkpoint weight {quote(k)} must be a float tensor, got {got}", **where)
        if not v.isfinite().all():
            raise ModelError(f"checkpoint weight {quote(k)} holds non-finite values", **where)
    net = net_class()
    try:
        net.load_state_dict(weights, strict=True)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ModelError(f"checkpoint weights do not fit {arch['name']}: {first}", **where) from None
    net.eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("state_dict", "format", "version")}
    return QualityModel(net, resolution_m, meta, path)


def read_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint file safely (``weights_only=True``); any failure is a :class:`ModelError`."""
    import torch

    path = Path(path)
    if not path.is_file():
        shipped = ", ".join(SHIPPED_MODELS)
        raise ModelError(f"model file does not exist (shipped models are named by id: {shipped})", path=path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch's unpickler raises anything (KeyError, ...) on garbage
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ModelError(f"not a readable model checkpoint ({first[:200]})", path=path) from None


def checkpoint_path(model: str | Path | None) -> Path:
    """The checkpoint file of a shipped id (:data:`SHIPPED_MODELS`) or a path; None: the default's."""
    return DEFAULT_MODEL_PATH if model is None else SHIPPED_MODELS.get(str(model), Path(model))


def load_model(path: str | Path | None = None) -> QualityModel:
    """Load a QualityNet checkpoint; ``None`` or a shipped id (:data:`SHIPPED_MODELS`) loads a shipped one.

    >>> load_model().net.training, load_model("seed-v0") is load_model()
    (False, True)
    """
    path = checkpoint_path(path)
    if path == DEFAULT_MODEL_PATH:
        return _default_model()
    return model_from_checkpoint(read_checkpoint(path), path=path)


@functools.lru_cache(maxsize=1)
def _default_model() -> QualityModel:
    # Loaded once per process: merge and bench score many maps with it.
    return model_from_checkpoint(read_checkpoint(DEFAULT_MODEL_PATH), path=DEFAULT_MODEL_PATH)

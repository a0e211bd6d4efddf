"""Labelled-fragment datasets on disk: ``.npz`` shards plus a ``manifest.json``.

:func:`write_dataset` writes them (``benchmarks.data.fragments`` simulates and
labels the maps and hands them here); training reads them. A shard holds one split's fragments as arrays; the
manifest lists the shards of each split with its worlds, counts and label
balance. The manifest's SHA-256 identifies a dataset in a model checkpoint.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mapping import GridmergeError, atomic_write_bytes
from quality.fragments import FRAGMENT_CELLS

DATASET_FORMAT = "gridmerge-fragments"
DATASET_VERSION = 1
SPLITS = ("train", "val", "test")
#: Arrays every shard holds, with their dtypes on disk.
SHARD_FIELDS = {
    "map": np.float16,  # (N, 32, 32) occupancy probability, 0.5 unknown
    "truth": np.float16,  # (N, 32, 32) the world-aligned true fragment
    "psi_local": np.float32,  # (N,) local ψ in cells
    "good": np.uint8,  # (N,) 1 good, 0 poor
    "noise_level": np.float32,  # (N,) the simulated robot's noise level
    "map_index": np.int32,  # (N,) index into the manifest's "maps" list
}


class DatasetError(GridmergeError):
    """A fragment dataset folder, manifest or shard that is missing or malformed."""


@dataclass(frozen=True)
class FragmentSet:
    """One split in memory: fragments ``x`` float32 ``(N, 32, 32)``, labels ``y`` int64 ``(N,)`` (1 good)."""

    x: np.ndarray
    y: np.ndarray
    psi_local: np.ndarray
    noise_level: np.ndarray

    def __len__(self) -> int:
        return int(self.y.shape[0])


def shard_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed ``.npz`` of one shard, checked against :data:`SHARD_FIELDS`."""
    missing = set(SHARD_FIELDS) - set(arrays)
    if missing:
        raise ValueError(f"shard lacks fields {sorted(missing)}")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(arrays[k]).astype(t) for k, t in SHARD_FIELDS.items()})
    return buf.getvalue()


def write_shard(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write one shard atomically."""
    atomic_write_bytes(path, shard_bytes(arrays))
    return Path(path)


def label_balance(good: np.ndarray, noise: np.ndarray) -> dict[str, dict]:
    """Fragments and share of good labels per noise level."""
    out = {}
    for lv in np.unique(noise):
        sel = noise == lv
        out[f"{float(lv):.2f}"] = {
            "fragments": int(sel.sum()),
            "good": int(good[sel].sum()),
            "good_share": float(good[sel].mean()),
        }
    return out


def _balanced(parts: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """As many poor as good fragments, drawn at random, in their original order."""
    good = parts["good"].astype(bool)
    n = int(min(good.sum(), (~good).sum()))
    keep = np.sort(
        np.concatenate(
            [rng.permutation(np.flatnonzero(good))[:n], rng.permutation(np.flatnonzero(~good))[:n]]
        )
    )
    return {k: v[keep] for k, v in parts.items()}


#: The per-fragment arrays each labelled map brings to :func:`write_dataset`.
MAP_FIELDS = tuple(k for k in SHARD_FIELDS if k != "map_index")


def write_dataset(
    out_dir: str | Path,
    maps: Sequence[dict],
    *,
    header: dict,
    balance_rng: np.random.Generator | None = None,
    shard_fragments: int = 8192,
) -> dict:
    """Write the shards and ``manifest.json`` of labelled maps; returns the manifest.

    ``maps`` holds one dict per robot map, in a fixed order: ``record`` (what
    the manifest lists about the map: at least ``split``, ``world`` and
    ``world_seed``) and the arrays of :data:`MAP_FIELDS`. ``header`` (seed,
    configs) goes into the manifest as it is. With ``balance_rng``, each split
    keeps as many poor as good fragments. Every file is written atomically,
    the manifest last, so a folder with a manifest is whole.
    """
    out_dir = Path(out_dir)
    records, splits, balance = [], {}, {}
    for split in SPLITS:
        pieces = [m for m in maps if m["record"]["split"] == split]
        for p in pieces:
            p["record"]["map_index"] = len(records)
            records.append(p["record"])
        parts = {k: np.concatenate([p[k] for p in pieces]) for k in MAP_FIELDS}
        parts["map_index"] = np.concatenate(
            [np.full(len(p["good"]), p["record"]["map_index"], np.int32) for p in pieces]
        )
        balance[split] = {"before_balancing": label_balance(parts["good"], parts["noise_level"])}
        if balance_rng is not None:
            parts = _balanced(parts, balance_rng)
        balance[split]["kept"] = label_balance(parts["good"], parts["noise_level"])
        shards = []
        for k, i in enumerate(range(0, len(parts["good"]), shard_fragments)):
            name = f"{split}-{k:03d}.npz"
            write_shard(out_dir / name, {key: v[i : i + shard_fragments] for key, v in parts.items()})
            shards.append(name)
        recs = [p["record"] for p in pieces]
        splits[split] = {
            "world_ids": sorted({r["world"] for r in recs}),
            "worlds": sorted({f"{r['world']}@{r['world_seed']}" for r in recs}),
            "world_seeds": sorted({r["world_seed"] for r in recs}),
            "maps": len(recs),
            "fragments": int(len(parts["good"])),
            "good": int(parts["good"].sum()),
            "shards": shards,
        }
    manifest = {
        "format": DATASET_FORMAT,
        "version": DATASET_VERSION,
        **header,
        "splits": splits,
        "label_balance": balance,
        "maps": records,
    }
    atomic_write_bytes(out_dir / "manifest.json", (json.dumps(manifest, indent=1) + "\n").encode())
    return manifest


def read_manifest(data_dir: str | Path) -> dict:
    """The manifest of a dataset folder, validated enough to train from."""
    path = Path(data_dir) / "manifest.json"
    if not path.is_file():
        raise DatasetError(
            "no manifest.json here (make one with `gridmerge fragments --out DIR`)", path=data_dir
        )
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"manifest is not valid JSON ({exc})", path=path) from None
    if not isinstance(manifest, dict) or manifest.get("format") != DATASET_FORMAT:
        raise DatasetError(f"not a {DATASET_FORMAT} manifest", path=path)
    if manifest.get("version") != DATASET_VERSION:
        raise DatasetError(
            f"manifest version {manifest.get('version')!r}, expected {DATASET_VERSION}", path=path
        )
    for split in SPLITS:
        if not isinstance(manifest.get("splits", {}).get(split, {}).get("shards"), list):
            raise DatasetError(f"manifest has no shard list for split {split!r}", path=path)
    return manifest


def manifest_sha256(data_dir: str | Path) -> str:
    """SHA-256 of the manifest's bytes: the dataset's identity in a checkpoint."""
    return hashlib.sha256((Path(data_dir) / "manifest.json").read_bytes()).hexdigest()


def load_split(data_dir: str | Path, split: str, manifest: dict | None = None) -> FragmentSet:
    """Concatenate a split's shards into memory."""
    data_dir = Path(data_dir)
    manifest = manifest or read_manifest(data_dir)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in SHARD_FIELDS}
    for name in manifest["splits"][split]["shards"]:
        path = data_dir / name
        try:
            with np.load(path, allow_pickle=False) as z:
                shard = {k: z[k] for k in SHARD_FIELDS}
        except FileNotFoundError:
            raise DatasetError(f"shard listed in the manifest is missing ({split})", path=path) from None
        except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise DatasetError(f"unreadable shard ({exc})", path=path) from None
        n = len(shard["map"])
        if shard["map"].shape[1:] != (FRAGMENT_CELLS, FRAGMENT_CELLS):
            raise DatasetError(
                f"fragments must be {FRAGMENT_CELLS}x{FRAGMENT_CELLS}, got {shard['map'].shape[1:]}",
                path=path,
            )
        if any(len(shard[k]) != n for k in SHARD_FIELDS):
            raise DatasetError(
                f"shard arrays differ in length: { {k: len(v) for k, v in shard.items()} }", path=path
            )
        for k in SHARD_FIELDS:
            parts[k].append(shard[k])
    if not parts["good"]:
        return FragmentSet(
            np.zeros((0, FRAGMENT_CELLS, FRAGMENT_CELLS), np.float32),
            np.zeros(0, np.int64),
            np.zeros(0),
            np.zeros(0),
        )
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return FragmentSet(
        cat["map"].astype(np.float32), cat["good"].astype(np.int64), cat["psi_local"], cat["noise_level"]
    )

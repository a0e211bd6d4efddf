"""How the label definition bounds the quality figures: one small model per label variant, on held-out maps.

``gridmerge eval labels [--maps N] [--epochs E] [--variant S:T ...] [--out DIR] [--json]``
makes one training set of simulated, randomised robot maps (as ``gridmerge
fragments`` does, dataset seed ``--seed``) and the held-out maps of
:mod:`benchmarks.eval.quality`, then, for each label variant ``S:T`` (local
alignment search of ``S`` cells and ``T`` degrees each way):

* labels the same fragments with it and trains QualityNet (``--epochs``, seed 0);
* reports, on the held-out maps' stride-8 fragments, the share of good labels
  (noise-free maps and all), the model's accuracy and balanced accuracy, and the
  Spearman correlation with ψ (observed area) of the model's map score and of
  the *share of good labels*: the correlation a perfect classifier of those
  labels would reach, which bounds what any model trained on them can do.

``--localisation perfect`` simulates every map (training and held-out) with
the levels' scan noise but no odometry drift and no pose jumps: how much of
the labels' difficulty drift, which a fragment cannot show, causes.

``--big`` adds, per variant, a CNN of about 290,000 parameters (38 times
QualityNet, batch-normalised 3 x 3 blocks of 32, 64 and 128 filters, global
pooling) trained on the same labels: if it does no better than QualityNet on
validation, the labels, not the network's size, set the accuracy. It writes
``DIR/label_study.md`` and ``DIR/label_study.json``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from functools import partial
from pathlib import Path

import numpy as np
import torch
from scipy.stats import spearmanr
from torch import nn

from benchmarks.bench.executors import run_all
from benchmarks.data.fragments import FragmentsConfig, plan_jobs, robot_maps
from benchmarks.eval.config import LabelStudyConfig, parse_variant
from benchmarks.eval.quality import accuracy_by_psi_band, held_out_maps, observed_mask, psi_band_counts
from mapping import atomic_write_bytes, check_writable_dir
from quality import LabelConfig, label_fragments, picture_distance, score
from quality.dataset import FragmentSet
from quality.fragments import to_model_resolution
from quality.metrics import balanced_accuracy
from quality.model import QualityModel
from quality.net import init_parameters
from quality.train import TrainConfig, train


def fragment_set(maps, config: LabelConfig) -> FragmentSet:
    labs = [(rm, label_fragments(rm.grid, rm.truth, rm.positions, config)) for rm in maps]
    return FragmentSet(
        np.concatenate([lab.map for _, lab in labs]),
        np.concatenate([lab.good for _, lab in labs]).astype(np.int64),
        np.concatenate([lab.psi_local for _, lab in labs]),
        np.concatenate([np.full(len(lab), rm.noise_level, np.float32) for rm, lab in labs]),
    )


def big_cnn_val_accuracy(train_set: FragmentSet, val_set: FragmentSet, epochs: int, seed: int) -> list[float]:
    """Validation accuracy per epoch of a much larger CNN on the same labels (batch 64).

    About 290,000 parameters (38 times QualityNet): batch-normalised 3 x 3 blocks
    of 32, 64 and 128 filters, global pooling, no dropout. If it does no better
    than QualityNet, the labels, not the network's size, set the accuracy.
    """

    class WideNet(nn.Module):
        def __init__(self, generator: torch.Generator) -> None:
            super().__init__()

            def block(i: int, o: int) -> list[nn.Module]:
                return [
                    nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(),
                    nn.Conv2d(o, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(),
                ]  # fmt: skip

            self.layers = nn.Sequential(
                *block(1, 32), nn.MaxPool2d(2), *block(32, 64), nn.MaxPool2d(2), *block(64, 128),
                nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(128, 2),
            )  # fmt: skip
            init_parameters(self, generator)

        def forward(self, x: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
            return self.layers(x)  # (N, 1, 32, 32) -> (N, 2)

    config = TrainConfig(epochs=epochs, batch=64, seed=seed, device="cpu")
    net = WideNet(torch.Generator().manual_seed(seed))
    return train(train_set, val_set, config, net=net).history["val_accuracy"]


def study_variant(config: LabelConfig, train_maps, val_maps, held_out, study: LabelStudyConfig) -> dict:
    train_set, val_set = fragment_set(train_maps, config), fragment_set(val_maps, config)
    result = train(train_set, val_set, TrainConfig(epochs=study.epochs, seed=0, device="cpu"))
    model = QualityModel(result.net)
    pred, good, noise, scores, shares, psis, bands = [], [], [], [], [], [], []
    for rec, g_model, t_model, grid, truth in held_out:
        rep = score(grid, model=model)
        if rep.score is None:  # no qualifying fragment
            continue
        lab = label_fragments(g_model, t_model, rep.positions, config)
        pred.append(rep.fragment_good >= 0.5)
        bands.append(psi_band_counts(lab.psi_local, lab.good, rep.fragment_good))
        good.append(lab.good)
        noise.append(np.full(len(lab), rec["noise_level"]))
        scores.append(rep.score)
        shares.append(float(lab.good.mean()))
        psis.append(
            picture_distance(truth, grid, mask=observed_mask(grid, config.truth_reach_cells)).psi_cells
        )
    p, g, n = np.concatenate(pred), np.concatenate(good), np.concatenate(noise)
    confusion = np.zeros((2, 2), np.int64)  # rows true, columns predicted: poor, good
    np.add.at(confusion, (g.astype(np.intp), p.astype(np.intp)), 1)
    row = {
        "label_config": asdict(config),
        "train_fragments": len(train_set),
        "train_good_share": float(train_set.y.mean()),
        "val_accuracy_best": max(result.history["val_accuracy"]),
        "held_out_fragments": int(len(g)),
        "good_share_noise_free": float(g[n == 0].mean()),
        "good_share": float(g.mean()),
        "accuracy": float((p == g).mean()),
        "majority_rate": float(max(g.mean(), 1 - g.mean())),
        "balanced_accuracy": balanced_accuracy(confusion),
        "accuracy_by_noise": {f"{lv:.1f}": float((p == g)[n == lv].mean()) for lv in np.unique(n)},
        "accuracy_by_psi_local": accuracy_by_psi_band(bands),
        "spearman_score": float(spearmanr(scores, psis).statistic),
        "spearman_label_share": float(spearmanr(shares, psis).statistic),
    }
    if study.big:
        row["big_cnn_val_accuracy"] = big_cnn_val_accuracy(train_set, val_set, study.big_epochs, seed=0)
    return row


def markdown(summary: dict) -> str:
    lines = [
        "# Label study: what each label definition allows",
        "",
        f"Command: `{summary['command']}`. Training maps: {summary['train_maps']} robot maps (dataset seed "
        f"{summary['seed']}); held-out maps: {summary['held_out_maps']} (world seeds >= 1,000,000). "
        f"Localisation: {summary['localisation']}.",
        "",
        "| search (cells : degrees) | good, noise-free | good, all | accuracy | majority rate "
        "| balanced accuracy | ρ(score, ψ) | ρ(share of good labels, ψ) | big CNN val accuracy |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["variants"]:
        c = r["label_config"]
        big = r.get("big_cnn_val_accuracy")
        big_txt = f"{max(big):.3f} (QualityNet {r['val_accuracy_best']:.3f})" if big else "n/a"
        lines.append(
            f"| {c['max_shift_cells']} : {c['max_turn_deg']:g} | {r['good_share_noise_free']:.3f} "
            f"| {r['good_share']:.3f} | {r['accuracy']:.3f} | {r['majority_rate']:.3f} "
            f"| {r['balanced_accuracy']:.3f} | {r['spearman_score']:+.3f} | {r['spearman_label_share']:+.3f} "
            f"| {big_txt} |"
        )
    bands = [b["psi_local_cells"] for b in summary["variants"][0]["accuracy_by_psi_local"]]
    lines += [
        "",
        "Accuracy per band of ψ_loc (cells; good up to the threshold, poor above):",
        "",
        "| search | " + " | ".join(bands) + " |",
        "|---" * (len(bands) + 1) + "|",
    ]
    for r in summary["variants"]:
        c = r["label_config"]
        acc = ["n/a" if b["accuracy"] is None else f"{b['accuracy']:.3f}" for b in r["accuracy_by_psi_local"]]
        lines.append(f"| {c['max_shift_cells']} : {c['max_turn_deg']:g} | " + " | ".join(acc) + " |")
    return "\n".join(lines) + "\n"


def run(
    config: LabelStudyConfig,
    out: Path,
    *,
    command: str = "gridmerge eval labels",
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Run the study into ``out`` and return its summary; ``progress(1)`` after each variant."""
    out = check_writable_dir(out)
    variants = [parse_variant(v) for v in config.variants]
    jobs = plan_jobs(FragmentsConfig(maps=config.maps, seed=config.seed, per_map=config.per_map))
    maps = {"train": [], "val": []}
    perfect = config.localisation == "perfect"
    simulate = partial(robot_maps, perfect_localisation=perfect)
    for job, res in run_all(simulate, [j for j in jobs if j.split in maps], workers=config.workers):
        maps[job.split].append((job.index, res))
    train_maps, val_maps = (
        [rm for _, res in sorted(maps[s], key=lambda t: t[0]) for rm in res] for s in maps
    )
    held_out = [
        (rec, to_model_resolution(grid), to_model_resolution(truth), grid, truth)
        for rec, grid, truth in held_out_maps(
            config.runs_per_level, config.duration_s, perfect_localisation=perfect
        )
    ]
    rows = []
    for label_config in variants:
        rows.append(study_variant(label_config, train_maps, val_maps, held_out, config))
        if progress:
            progress(1)
    summary = {
        "command": command,
        "config": asdict(config),
        "seed": config.seed,
        "localisation": config.localisation,
        "train_maps": len(train_maps),
        "held_out_maps": len(held_out),
        "variants": rows,
    }
    atomic_write_bytes(out / "label_study.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "label_study.md", markdown(summary).encode())
    return summary

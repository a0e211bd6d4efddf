"""How the label definition bounds the quality figures: one small model per label variant, on held-out maps.

``python -m benchmarks.label_study [--maps N] [--epochs E] [--variant S:T ...] [--out DIR] [--json]``
makes one training set of simulated, randomised robot maps (as ``gridmerge
fragments`` does, dataset seed ``--seed``) and the held-out maps of
:mod:`benchmarks.quality_eval`, then, for each label variant ``S:T`` (local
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

import argparse
import json
import sys
from dataclasses import asdict
from functools import partial

import numpy as np
import torch
from scipy.stats import spearmanr

from benchmarks.datasets import FragmentsConfig, plan_jobs, robot_maps
from benchmarks.executors import run_all
from benchmarks.quality_eval import accuracy_by_psi_band, held_out_maps, observed_mask, psi_band_counts
from mapping import ConfigError, atomic_write_bytes, check_writable_dir
from quality import LabelConfig, label_fragments, picture_distance, score
from quality.dataset import FragmentSet
from quality.fragments import to_model_resolution
from quality.model import QualityModel
from quality.net import encode, init_parameters
from quality.train import TrainConfig, dihedral, train

DEFAULT_VARIANTS = ("2:0", "4:15", "12:15")


def parse_variant(text: str) -> LabelConfig:
    """``"S:T"`` as the label config with an ``S``-cell shift and ``T``-degree turn search."""
    try:
        shift, turn = text.split(":")
        return LabelConfig(max_shift_cells=int(shift), max_turn_deg=float(turn))
    except ValueError:
        raise ConfigError(
            f"a label variant is SHIFT_CELLS:TURN_DEG, e.g. 2:0 or 4:15; got {text!r}"
        ) from None


def fragment_set(maps, config: LabelConfig) -> FragmentSet:
    labs = [(rm, label_fragments(rm.grid, rm.truth, rm.positions, config)) for rm in maps]
    return FragmentSet(
        np.concatenate([lab.map for _, lab in labs]),
        np.concatenate([lab.good for _, lab in labs]).astype(np.int64),
        np.concatenate([lab.psi_local for _, lab in labs]),
        np.concatenate([np.full(len(lab), rm.noise_level, np.float32) for rm, lab in labs]),
    )


def big_cnn_val_accuracy(train_set: FragmentSet, val_set: FragmentSet, epochs: int, seed: int) -> list[float]:
    """Validation accuracy per epoch of a much larger CNN on the same labels (the capacity check)."""
    from torch import nn

    def block(i: int, o: int) -> list[nn.Module]:
        return [
            nn.Conv2d(i, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(),
            nn.Conv2d(o, o, 3, padding=1), nn.BatchNorm2d(o), nn.ReLU(),
        ]  # fmt: skip

    gen = torch.Generator().manual_seed(seed)
    net = nn.Sequential(
        *block(1, 32), nn.MaxPool2d(2), *block(32, 64), nn.MaxPool2d(2), *block(64, 128),
        nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(128, 2),
    )  # fmt: skip
    init_parameters(net, gen)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    x, y = encode(train_set.x)[:, None], torch.from_numpy(train_set.y)
    xv, yv = encode(val_set.x)[:, None], torch.from_numpy(val_set.y)
    out = []
    for _ in range(epochs):
        net.train()
        order = torch.randperm(len(y), generator=gen)
        for i in range(0, len(y), 64):
            b = order[i : i + 64]
            xb = dihedral(x[b], torch.randint(0, 8, (len(b),), generator=gen))
            loss = nn.functional.cross_entropy(net(xb), y[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            pred = torch.cat([net(xv[i : i + 2048]).argmax(1) for i in range(0, len(yv), 2048)])
        out.append(float((pred == yv).float().mean()))
    return out


def study_variant(config: LabelConfig, train_maps, val_maps, held_out, args) -> dict:
    train_set, val_set = fragment_set(train_maps, config), fragment_set(val_maps, config)
    result = train(train_set, val_set, TrainConfig(epochs=args.epochs, seed=0, device="cpu"))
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
        "balanced_accuracy": float(0.5 * (p[g].mean() + (~p[~g]).mean())),
        "accuracy_by_noise": {f"{lv:.1f}": float((p == g)[n == lv].mean()) for lv in np.unique(n)},
        "accuracy_by_psi_local": accuracy_by_psi_band(bands),
        "spearman_score": float(spearmanr(scores, psis).statistic),
        "spearman_label_share": float(spearmanr(shares, psis).statistic),
    }
    if args.big:
        row["big_cnn_val_accuracy"] = big_cnn_val_accuracy(train_set, val_set, args.big_epochs, seed=0)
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


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="gridmerge-results/label_study")
    p.add_argument("--maps", type=int, default=60, help="simulation runs for train and val (2 robots each)")
    p.add_argument("--seed", type=int, default=11, help="dataset seed (< 1,000,000)")
    p.add_argument("--per-map", type=int, default=300, help="random fragments per robot map")
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--variant", action="append", help="SHIFT_CELLS:TURN_DEG (repeatable)")
    p.add_argument("--runs-per-level", type=int, default=2, help="held-out runs per world and noise level")
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per held-out run")
    p.add_argument(
        "--localisation",
        choices=("odometry", "perfect"),
        default="odometry",
        help="odometry: the levels' drift and pose jumps (as everywhere else); perfect: scan noise only",
    )
    p.add_argument("--big", action="store_true", help="also train the large CNN (slow: minutes per epoch)")
    p.add_argument("--big-epochs", type=int, default=4)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    out = check_writable_dir(args.out)
    variants = [parse_variant(v) for v in (args.variant or DEFAULT_VARIANTS)]
    from sim.worlds import world_ids

    jobs = plan_jobs(FragmentsConfig(maps=args.maps, seed=args.seed, per_map=args.per_map), world_ids())
    maps = {"train": [], "val": []}
    perfect = args.localisation == "perfect"
    simulate = partial(robot_maps, perfect_localisation=perfect)
    for job, res in run_all(simulate, [j for j in jobs if j.split in maps], workers=args.workers):
        maps[job.split].append((job.index, res))
    train_maps, val_maps = (
        [rm for _, res in sorted(maps[s], key=lambda t: t[0]) for rm in res] for s in maps
    )
    held_out = [
        (rec, to_model_resolution(grid), to_model_resolution(truth), grid, truth)
        for rec, grid, truth in held_out_maps(
            args.runs_per_level, args.duration, perfect_localisation=perfect
        )
    ]
    rows = []
    for config in variants:
        rows.append(study_variant(config, train_maps, val_maps, held_out, args))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    summary = {
        "command": "python -m benchmarks.label_study " + " ".join(sys.argv[1:] if argv is None else argv),
        "seed": args.seed,
        "localisation": args.localisation,
        "train_maps": len(train_maps),
        "held_out_maps": len(held_out),
        "variants": rows,
    }
    atomic_write_bytes(out / "label_study.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "label_study.md", markdown(summary).encode())
    sys.stdout.write(json.dumps(summary) + "\n" if args.json else markdown(summary))


if __name__ == "__main__":
    main()

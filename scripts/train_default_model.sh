#!/usr/bin/env bash
# Reproduce the shipped default model, quality/models/default.pt, from scratch.
#
#   scripts/train_default_model.sh [WORK_DIR]
#
# 1. `gridmerge fragments` simulates 120 runs (2 robots each, graph-v1 SLAM) over the
#    lived-in -v1 worlds, with domain randomisation, and auto-labels 200 random fragments
#    per robot map with the 12-cell / 15 degree alignment search (dataset seed 0; world
#    seeds < 1,000,000; splits by world).
# 2. `gridmerge train` trains QualityNet for 30 epochs (seed 0, Adam 1e-3, batch 20),
#    keeping the epoch with the lowest validation loss, and writes the checkpoint
#    (with the dataset manifest's SHA-256, its seed and config) and its curves.
# 3. The checkpoint is copied into the package.
# About 3 minutes of simulation and labelling and 4 of training on 2 CPU cores (measured 2026-12-16).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK="${1:-build/default-model}"
GM="${GRIDMERGE:-.venv/bin/gridmerge}"
rm -rf "$WORK/data"
mkdir -p "$WORK"
"$GM" fragments --out "$WORK/data" --maps 120 --per-map 200 --seed 0 --workers 2 --json | tee "$WORK/fragments.json"
"$GM" train --data "$WORK/data" --out "$WORK/default.pt" --seed 0 --epochs 30 --batch 20 --device auto --json | tee "$WORK/train.json"
cp "$WORK/default.pt" quality/models/default.pt
cp "$WORK/default.curves.png" quality/models/default.curves.png
echo "wrote quality/models/default.pt"

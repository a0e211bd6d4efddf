#!/usr/bin/env bash
# Reproduce the shipped models from scratch: quality/models/default.pt (seed-v0) and quality-v1.pt.
#
#   scripts/train_default_model.sh [WORK_DIR]
#
# 1. `gridmerge fragments` simulates 120 runs (2 robots each, graph-v1 SLAM) over the
#    lived-in -v1 worlds, with domain randomisation, and auto-labels 200 random fragments
#    per robot map with the 12-cell / 15 degree alignment search (dataset seed 0; world
#    seeds < 1,000,000; splits by world).
# 2. `gridmerge train` trains QualityNet (seed-v0, the default) and its p4 form (quality-v1)
#    for 30 epochs each (seed 0, Adam 1e-3, batch 20), keeping the epoch with the lowest
#    validation loss, and writes each checkpoint (with the dataset manifest's SHA-256, its
#    seed and config) and its curves.
# 3. The checkpoints are copied into the package.
# About 3 minutes of simulation and labelling and 4 + 5 of training on 2 CPU cores (2026-12-16).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK="${1:-build/default-model}"
GM="${GRIDMERGE:-.venv/bin/gridmerge}"
rm -rf "$WORK/data"
mkdir -p "$WORK"
"$GM" fragments --out "$WORK/data" --maps 120 --per-map 200 --seed 0 --workers 2 --json | tee "$WORK/fragments.json"
"$GM" train --data "$WORK/data" --out "$WORK/default.pt" --seed 0 --epochs 30 --batch 20 --device auto --json | tee "$WORK/train.json"
"$GM" train --data "$WORK/data" --out "$WORK/quality-v1.pt" --seed 0 --epochs 30 --batch 20 --device auto \
    --arch quality-v1 --json | tee "$WORK/train-quality-v1.json"
cp "$WORK/default.pt" quality/models/default.pt
cp "$WORK/default.curves.png" quality/models/default.curves.png
cp "$WORK/quality-v1.pt" quality/models/quality-v1.pt
cp "$WORK/quality-v1.curves.png" quality/models/quality-v1.curves.png
echo "wrote quality/models/default.pt (seed-v0) and quality/models/quality-v1.pt"

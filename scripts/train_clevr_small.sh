#!/usr/bin/env bash
# Reproduces the bundled CPU checkpoint core_model/checkpoints/clevr_small.pt (docs/training.md).
# Everything is regenerated from seeds: the data (seed 2026) and the model (seed 0). On a 2-core CPU the
# data takes ~10-15 min and training ~44 min; run it in chunks with --resume if needed:
#   neural-assembler train ... --resume runs/clevr_small/last.pt
set -euo pipefail
cd "$(dirname "$0")/.."
NA=.venv/bin/neural-assembler
$NA generate --kind clevr --count 3000 --seed 2026 --out data/clevr3k --workers 0
$NA train --data data/clevr3k --config small --epochs 7 --batch-size 8 --lr 5e-4 --lr-decay 0.8 \
    --out runs/clevr_small --max-minutes 44 "$@"
cp runs/clevr_small/model.pt core_model/checkpoints/clevr_small.pt
$NA evaluate --data data/clevr3k --split test --json docs/results/clevr_small_test.json

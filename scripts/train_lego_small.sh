#!/usr/bin/env bash
# Reproduces the bundled CPU checkpoint core_model/checkpoints/lego_small.pt (docs/training.md).
# The data is regenerated from its seed (2027); the model starts from the bundled CLEVR checkpoint's
# weights (the backbone, decoder and pose heads; the shape/texture class layers are sized to the LEGO
# library and start fresh). On a 2-core CPU the data takes ~3 min with 2 workers, training ~32 + 14 min (the shipped run was cut at 32 min and resumed for 14).
# Continue a cut run with --resume runs/lego_small/last.pt (and without --init-from).
set -euo pipefail
cd "$(dirname "$0")/.."
NA=.venv/bin/neural-assembler
$NA generate --kind lego --count 2500 --seed 2027 --out data/lego2k5 --workers 2   # 2000/100/400 split
$NA train --data data/lego2k5 --config small --init-from core_model/checkpoints/clevr_small.pt --head-weight 0.3 \
    --lr 3e-4 --lr-decay 0.9 --epochs 30 --batch-size 8 --out runs/lego_small --max-minutes 32 "$@"
$NA train --data data/lego2k5 --resume runs/lego_small/last.pt --epochs 30 --out runs/lego_small --max-minutes 14
cp runs/lego_small/model.pt core_model/checkpoints/lego_small.pt
$NA evaluate --data data/lego2k5 --split test --json docs/results/lego_small_test.json

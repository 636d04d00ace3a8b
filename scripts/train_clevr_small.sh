#!/usr/bin/env bash
# Reproduces the bundled CPU checkpoint core_model/checkpoints/clevr_small.pt (docs/training.md).
# Everything is regenerated from seeds: the data (seed 2026) and the model (seed 0). On a 2-core CPU the
# data takes ~10-15 min and the two training stages ~44 and ~98 min. A stage can run in chunks of any
# length: stop it, then repeat its command with --resume runs/<stage>/last.pt (and without --init-from).
# --max-minutes cut each stage's last epoch on the development machine (epoch 7 of stage 1 at 293 of 300
# steps, epoch 18 of stage 2); on another machine the cut falls elsewhere, so the figures differ a little.
set -euo pipefail
cd "$(dirname "$0")/.."
NA=.venv/bin/neural-assembler
$NA generate --kind clevr --count 3000 --seed 2026 --out data/clevr3k --workers 0
# stage 1 (runs 1-4 of docs/training.md): the model before PixelCues, the paper's schedule
$NA train --data data/clevr3k --config small --no-pixel-cues --epochs 7 --batch-size 8 --lr 5e-4 \
    --lr-decay 0.8 --out runs/clevr_small --max-minutes 44
# stage 2 (run 5): grow PixelCues onto it, loss weight 0.3 for rotation/shape/texture, a new schedule
$NA train --data data/clevr3k --config small --init-from runs/clevr_small/last.pt --head-weight 0.3 \
    --lr 3e-4 --lr-decay 0.9 --epochs 30 --batch-size 8 --out runs/clevr_cues --max-minutes 98 "$@"
cp runs/clevr_cues/model.pt core_model/checkpoints/clevr_small.pt
$NA evaluate --data data/clevr3k --split test --json docs/results/clevr_small_test.json

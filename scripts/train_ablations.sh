#!/usr/bin/env bash
# Reproduces the ablation table of docs/training.md ("Ablations") from seeds: every row is the `small`
# config trained with the same reduced budget (one epoch of the 2400 CLEVR-Assembly training scenes of
# data seed 2026, batch 8, lr 5e-4 x 0.8 per epoch, training seed 0, 1 thread) and scored on the same
# held-out test split (480 scenes) with the views it was trained with.
#
#   bash scripts/train_ablations.sh                    # every row, one after the other
#   bash scripts/train_ablations.sh views2 views3      # only these rows (two shells run two rows at once)
#   STAGE=train bash scripts/train_ablations.sh ...    # train (and copy) only; STAGE=score: score the
#                                                      # committed checkpoints only (default: both)
#
# Rows: control (the full model), no_consensus, views2, views3, lstm (the BiLSTM edge head) and detr3d
# (the DETR3D baseline, --config detr3d). Each row writes runs/ablations/<row>/ (checkpoints, log.json),
# its shipped weights (the run's model.pt: float16 weights, config and meta, no optimizer) to
# core_model/checkpoints/ablations/<row>.pt, docs/results/ablations/<row>_log.json and
# docs/results/ablations/<row>_test.json / .txt; detr3d's weights and scores go where docs/model.md
# names them: core_model/checkpoints/detr3d_clevr_small.pt, docs/results/detr3d_clevr_test.json / .txt.
# A row took 7-52 min to train on the 2-core development VM, depending on its load, and a few minutes to
# score (docs/training.md, "Ablations").
set -euo pipefail
cd "$(dirname "$0")/.."
NA=.venv/bin/neural-assembler
DATA=data/clevr3k
ALL_ROWS=(control no_consensus views2 views3 lstm detr3d)

# The data: regenerated from its seed unless the full 2400/120/480 split is already there.
if ! .venv/bin/python -c "import json, sys; c = json.load(open('$DATA/dataset.json'))['counts']; \
sys.exit(not (c['train'], c['val'], c['test']) == (2400, 120, 480))" 2>/dev/null; then
    $NA generate --kind clevr --count 3000 --seed 2026 --out $DATA --workers 0
fi

# The ablation budget: the same for every row (and for DETR3D).
BUDGET=(--data $DATA --epochs 1 --batch-size 8 --lr 5e-4 --lr-decay 0.8 --seed 0 --threads 1)

row_args() {   # the row's training options, the views it is scored with, where its files go
    CKPT=core_model/checkpoints/ablations/$1.pt
    RESULT=docs/results/ablations/$1_test
    case "$1" in
        control)      TRAIN=(--config small);                      VIEWS=4 ;;
        no_consensus) TRAIN=(--config small --no-consensus);       VIEWS=4 ;;
        views2)       TRAIN=(--config small --num-views 2);        VIEWS=2 ;;
        views3)       TRAIN=(--config small --num-views 3);        VIEWS=3 ;;
        lstm)         TRAIN=(--config small --order-head lstm);    VIEWS=4 ;;
        detr3d)       TRAIN=(--config detr3d);                     VIEWS=4
                      CKPT=core_model/checkpoints/detr3d_clevr_small.pt; RESULT=docs/results/detr3d_clevr_test ;;
        *) echo "train_ablations.sh: $1: unknown row (rows: ${ALL_ROWS[*]})" >&2; exit 2 ;;
    esac
}

STAGE=${STAGE:-all}
case "$STAGE" in all|train|score) ;; *) echo "train_ablations.sh: STAGE=$STAGE: expected all, train or score" >&2; exit 2 ;; esac
mkdir -p core_model/checkpoints/ablations docs/results/ablations
for row in "${@:-${ALL_ROWS[@]}}"; do
    row_args "$row"
    if [ "$STAGE" != score ]; then
        nice -n 10 $NA train "${BUDGET[@]}" "${TRAIN[@]}" --out runs/ablations/$row --no-progress
        cp runs/ablations/$row/model.pt $CKPT
        cp runs/ablations/$row/log.json docs/results/ablations/${row}_log.json
    fi
    [ "$STAGE" = train ] && continue
    nice -n 10 $NA evaluate --checkpoint $CKPT --data $DATA --split test --num-views $VIEWS --threads 1 \
        --no-progress --json $RESULT.json | tee $RESULT.txt
done

#!/bin/bash
# The ablation table of the README: for each row, train `small` on data/sumo-abl without one
# part (or without none: the full model), then score it on every 4th validation scene with the
# served fuse exponent. Rows share data, seed and epochs. Usage (from the repository root,
# after `cargo build --release --bin amp-model` and the two `amp-model sumo` commands of the
# README): bash model/train/scripts/ablation.sh [EPOCHS] [ROW ...]
# Rows: full relpose tpe rope spatial short-goals extra-targets bn-freeze. Each run lands in
# runs/ablation-eEPOCHS/ROW, so tables at different budgets do not overwrite each other.
# bn-freeze differs from full only from the freeze epoch on (epoch index 3/5 of EPOCHS, rounded
# up, of indices 0..EPOCHS): it needs EPOCHS >= 3, and the default rows hold it only then.
set -euo pipefail
epochs=${1:-1}
shift || true
rows=("$@")
if [ ${#rows[@]} -eq 0 ]; then
    rows=(full relpose tpe rope spatial short-goals extra-targets)
    if [ "$epochs" -ge 3 ]; then rows+=(bn-freeze); fi
fi
for row in "${rows[@]}"; do
    if [ "$row" = bn-freeze ] && [ "$epochs" -lt 3 ]; then
        echo "bn-freeze needs EPOCHS >= 3: with $epochs the freeze epoch never comes" >&2
        exit 2
    fi
done
for row in "${rows[@]}"; do
    without=()
    [ "$row" = full ] || without=(--without "$row")
    out=runs/ablation-e$epochs/$row
    mkdir -p "runs/ablation-e$epochs"
    ./target/release/amp-model train --train data/sumo-abl/train.tfrecord \
        --val data/sumo-val/val.tfrecord --val-scenes 16 --out "$out" --config small \
        --epochs "$epochs" --batch-size 8 --learning-rate 1e-3 --seed 1 --data-parallel 2 \
        "${without[@]}" > "$out.train.log" 2>&1
    ./target/release/amp-model eval --model "$out/model.ampw" \
        --scenarios data/sumo-val/val.tfrecord --every 4 --decode-modes 32 --fuse-taus=-1 \
        --bootstrap 200 --out "$out/eval" > "$out.eval.log" 2>&1
    echo "$row: $out/eval/metrics.json"
done

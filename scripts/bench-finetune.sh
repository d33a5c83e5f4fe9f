#!/usr/bin/env bash
# A fine-tuned model on its shared set: the model and its base model (both
# shielded) and PIBT, paired instance by instance with LaCAM3's first
# solution (../shared/docs/peer-results-movingai.tsv).
#
# usage: scripts/bench-finetune.sh OUT_DIR SET MODEL COUNTS [extra eval flags...]
#   e.g. scripts/bench-finetune.sh runs/ft-bench warehouse-10-20-10-2-2 runs/ft/warehouse-10-20-10-2-2.safetensors 0100,0200,0400
#   BASE=models/himap-default.safetensors by default.
# Run from the repository root, alone on the machine (2 cores).
set -euo pipefail
out=$1; set_name=$2; model=$3; counts=$4; shift 4
shared=${SHARED:-../shared}
bin=${BIN:-target/release/himap}
base=${BASE:-models/himap-default.safetensors}
mkdir -p "$out"
dirs=()
IFS=, read -ra ks <<< "$counts"
for k in "${ks[@]}"; do dirs+=("$shared/benchmarks/$set_name/agents-$k"); done
"$bin" eval --mode shielded --model "$model" --quiet --csv "$out/$set_name-finetuned.csv" "${dirs[@]}" "$@" | grep -v '^$' || true
"$bin" eval --mode shielded --model "$base" --quiet --csv "$out/$set_name-base.csv" "${dirs[@]}" "$@" | grep -v '^$' || true
"$bin" eval --mode pibt --quiet --csv "$out/$set_name-pibt.csv" "${dirs[@]}" "$@" | grep -v '^$' || true
python3 scripts/compare-finetune.py "$shared/docs/peer-results-movingai.tsv" "$set_name" \
  finetuned="$out/$set_name-finetuned.csv" base="$out/$set_name-base.csv" pibt="$out/$set_name-pibt.csv" | tee "$out/$set_name.md"

#!/usr/bin/env bash
# Issue 15's benchmarks: the learned policy in every mode that uses it, against
# PIBT with the same fallback. Each stage writes runs/policy/<stage>.{json,csv,txt};
# name stages to run only those (default: order, dcc and large, about 40
# minutes on 2 cores with AMX).
#
#   order   how the shield uses the policy (blend 0.3 / 1 / 3, ties, sample)
#           against PIBT, on generated 40x40 maps (pockets, seed 4242, 30 per
#           count at 32 and 64 agents): never the test set
#   dcc     all 200 instances of every dcc-40x40 folder, step limit 256:
#           paper mode (3 seeds) with MODEL, shielded (3 seeds) and pibt (3 seeds)
#   dcc-paper  paper mode (3 seeds) with PAPER_MODEL, the same folders
#   large   generated 80x80 maps (pockets, seed 2026), 128 and 256 agents,
#           step limit 386, the first LARGE_LIMIT (all 50) per count: shielded, pibt
#
# MODEL (default models/himap-default.safetensors) is the model under test;
# PAPER_MODEL (models/himap-paper.safetensors) the paper-observation one;
# BLEND the shield's order for the dcc and large stages (default: the shipped
# one). PRECISION (default auto, himap's rule: the fastest on this CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/himap
[ -x "$bin" ] || bash scripts/setup.sh
model=${MODEL:-models/himap-default.safetensors}
paper_model=${PAPER_MODEL:-models/himap-paper.safetensors}
# auto: himap's own rule (the fastest precision on this CPU).
PRECISION=${PRECISION:-auto}
dcc=../shared/benchmarks/dcc-40x40-d0.3
folders=("$dcc"/agents-004 "$dcc"/agents-008 "$dcc"/agents-016 "$dcc"/agents-032 "$dcc"/agents-064)
out=runs/policy
mkdir -p "$out"
common=(--precision "$PRECISION" --threads "${THREADS:-2}" --quiet)
blend=()
[ -n "${BLEND:-}" ] && blend=(--blend "$BLEND")
stages=("$@")
[ ${#stages[@]} -gt 0 ] || stages=(order dcc large)
for stage in "${stages[@]}"; do
  echo "== $stage ($(date -u +%H:%M:%S), $PRECISION, $model)"
  case "$stage" in
    order)
      set40=runs/gen40-pockets-4242
      [ -d "$set40" ] || "$bin" generate --size 40 --density 0.3 --maps 30 --agents 32,64 \
        --seed 4242 --style pockets --out "$set40"
      for order in 0.3 1 3 ties sample; do
        "$bin" eval --model "$model" --mode shielded --blend "$order" "${common[@]}" \
          --json "$out/order-$order.json" --csv "$out/order-$order.csv" "$set40"/agents-032 "$set40"/agents-064 \
          | tee "$out/order-$order.txt"
      done
      "$bin" eval --mode pibt "${common[@]}" --json "$out/order-pibt.json" --csv "$out/order-pibt.csv" \
        "$set40"/agents-032 "$set40"/agents-064 | tee "$out/order-pibt.txt" ;;
    dcc)
      "$bin" eval --model "$model" --mode himap --seeds 3 "${common[@]}" --json "$out/dcc-himap.json" \
        --csv "$out/dcc-himap.csv" --plot "$out/dcc-himap.svg" "${folders[@]}" | tee "$out/dcc-himap.txt"
      "$bin" eval --model "$model" --mode shielded,pibt --seeds 3 "${blend[@]}" "${common[@]}" \
        --json "$out/dcc-modes.json" --csv "$out/dcc-modes.csv" --plot "$out/dcc-modes.svg" "${folders[@]}" \
        | tee "$out/dcc-modes.txt" ;;
    dcc-paper)
      "$bin" eval --model "$paper_model" --mode himap --seeds 3 "${common[@]}" --json "$out/dcc-himap-paper.json" \
        --csv "$out/dcc-himap-paper.csv" "${folders[@]}" | tee "$out/dcc-himap-paper.txt" ;;
    large)
      [ -d runs/bench80 ] || "$bin" generate --size 80 --density 0.3 --maps 50 --agents 128,256,512 \
        --seed 2026 --style pockets --out runs/bench80
      "$bin" eval --model "$model" --mode shielded,pibt --limit "${LARGE_LIMIT:-50}" "${blend[@]}" "${common[@]}" \
        --json "$out/large.json" --csv "$out/large.csv" runs/bench80/agents-128 runs/bench80/agents-256 \
        | tee "$out/large.txt" ;;
    *) echo "unknown stage: $stage" >&2; exit 2 ;;
  esac
done

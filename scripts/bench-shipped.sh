#!/usr/bin/env bash
# The paper-observation model's benchmarks (BENCHMARKS.md, "The paper-observation model" and
# "Modes"). Each stage writes runs/bench/<stage>.{json,csv,txt}; name stages to
# run only those (default: all, several hours on 2 cores).
#
#   paper      paper mode on all 1000 dcc-40x40 instances, 3 seeds, + the plot
#   ablations  no history / no TCAO / neither / greedy / tau = 1, first 50 per folder
#   large      50 generated 80x80 instances with 128, 256, 512 agents (seed 2026,
#              pockets style like the DCC maps), paper and shielded modes
#              (LARGE_LIMIT=N: the first N only)
#   modes      shielded, pibt, lacam on all 1000 dcc instances, 1 seed; shielded
#              without fallback (NO_FALLBACK_LIMIT=N: first N per folder)
#   cost       the shield's cost per step: shielded without fallback against
#              himap, one episode in flight, first 50 of agents-064
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/himap
[ -x "$bin" ] || bash scripts/setup.sh
dcc=../shared/benchmarks/dcc-40x40-d0.3
folders=("$dcc"/agents-004 "$dcc"/agents-008 "$dcc"/agents-016 "$dcc"/agents-032 "$dcc"/agents-064)
out=runs/bench
mkdir -p "$out"
# fp32: on CPUs without AMX bf16 is slower (BENCHMARKS.md, "The paper-observation model").
# MODEL: the model under test (default: the paper-observation model these
# sections measured; the cost-to-go default model has scripts/bench-policy.sh).
# BLEND: the shield's order, 0.3 (the default when these sections were measured).
common=(--model "${MODEL:-models/himap-paper.safetensors}" --blend "${BLEND:-0.3}" --precision f32
  --threads "${THREADS:-2}" --quiet)
stages=("$@")
[ ${#stages[@]} -gt 0 ] || stages=(paper ablations large modes cost)
for stage in "${stages[@]}"; do
  echo "== $stage ($(date -u +%H:%M:%S))"
  case "$stage" in
    paper)
      "$bin" eval --mode himap --seeds 3 "${common[@]}" --json "$out/paper.json" --csv "$out/paper.csv" \
        --plot "$out/paper.svg" "${folders[@]}" | tee "$out/paper.txt" ;;
    ablations)
      "$bin" eval --mode himap --ablations --limit 50 "${common[@]}" --json "$out/ablations.json" \
        "${folders[@]}" | tee "$out/ablations.txt" ;;
    large)
      [ -d runs/bench80 ] || "$bin" generate --size 80 --density 0.3 --maps 50 --agents 128,256,512 \
        --seed 2026 --style pockets --out runs/bench80
      "$bin" eval --mode himap,shielded --limit "${LARGE_LIMIT:-50}" "${common[@]}" --json "$out/large.json" --csv "$out/large.csv" \
        runs/bench80/agents-128 runs/bench80/agents-256 runs/bench80/agents-512 | tee "$out/large.txt" ;;
    modes)
      # himap's seed-0 runs are in the paper stage's CSV.
      "$bin" eval --mode shielded,pibt,lacam --time-limit 10 "${common[@]}" --json "$out/modes.json" \
        --csv "$out/modes.csv" --plot "$out/modes.svg" "${folders[@]}" | tee "$out/modes.txt"
      "$bin" eval --mode shielded --no-fallback --limit "${NO_FALLBACK_LIMIT:-200}" "${common[@]}" \
        --json "$out/modes-no-fallback.json" --csv "$out/modes-no-fallback.csv" "${folders[@]}" \
        | tee "$out/modes-no-fallback.txt" ;;
    cost)
      "$bin" eval --mode himap,shielded --no-fallback --in-flight 1 --limit 50 "${common[@]}" \
        "$dcc"/agents-064 | tee "$out/cost.txt" ;;
    *) echo "unknown stage: $stage" >&2; exit 2 ;;
  esac
done

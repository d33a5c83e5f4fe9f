#!/usr/bin/env bash
# Issue 24's lifelong figures: `himap lifelong` (grid model) on the shared
# LoRR 2024 problems, 1 s budget per step, with the congestion-free bound,
# each result replayed by `himap validate --lifelong`; each problem in every
# mode asked for, one after the other (side by side in one run).
#
#   scripts/bench-lifelong.sh [OUT]      # default runs/lifelong; STEPS=1000; ONLY="p1 p2" for some;
#                                        # MODES="pibt shielded" (default pibt);
#                                        # GUIDES="flow off" (default flow)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HIMAP_BIN:-target/release/himap}  # HIMAP_BIN: a copy, to rebuild while it runs
[ -x "$bin" ] || bash scripts/setup.sh
out=${1:-runs/lifelong}
steps=${STEPS:-1000}
lorr=../shared/lifelong/lorr-2024
mkdir -p "$out"
problems=(random_32_32_20_100 paris_1_256_250 brc202d_500 sortation_large_2000 warehouse_large_5000)
for n in 1000 2000 3000 4000 8000 10000; do problems+=("warehouse_large_$n"); done
for n in 1200 3000 5000 8000 10000; do problems+=("sortation_large_$n"); done
if [ -n "${ONLY:-}" ]; then read -r -a problems <<<"$ONLY"; fi
read -r -a modes <<<"${MODES:-pibt}"
read -r -a guides <<<"${GUIDES:-flow}"
echo "| problem | mode | guides | robots | tasks | tasks / step | bound / step | / bound | policy rows / step | step p50 ms | p99 ms | max ms | overruns | before step 1 s | peak RSS MiB | replay |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for p in "${problems[@]}"; do
  for mode in "${modes[@]}"; do
  for guide in "${guides[@]}"; do
    run="$out/$p.$mode.$guide"
    if ! "$bin" lifelong --problem "$lorr/$p.json" --mode "$mode" --guides "$guide" --steps "$steps" --bound --quiet \
      --out "$run.json" >"$run.txt" 2>"$run.err"; then
      echo "| $p | $mode | $guide | refused: $(tail -1 "$run.err") |"
      continue
    fi
    replay=$("$bin" validate --lifelong "$run.json" --problem "$lorr/$p.json" | sed -n 1p | cut -d: -f1)  # sed reads it all: no SIGPIPE under pipefail
    python3 - "$run.txt" "$p" "$mode" "$guide" "$replay" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
patterns = [r"(\d+) robots", r"(\d+) tasks finished", r"finished, ([0-9.]+) per step",
            r"bound: \d+ tasks \(([0-9.]+) per step", r"bound = ([0-9.]+)", r"policy rows: (\d+)",
            r"p50 ([0-9.]+) ms", r"p99 ([0-9.]+) ms", r"max ([0-9.]+) ms", r"(\d+) overruns",
            r"([0-9.]+) s before", r"peak RSS (\d+) MiB?"]
found = [re.search(p, text) for p in patterns]
cells = sys.argv[2:5] + [m.group(1) if m else "0" for m in found] + [sys.argv[5]]
print("| " + " | ".join(cells) + " |")
PY
    rm -f "$run.json"  # tens of MB each at 10 000 robots; rerun one to keep it
  done
  done
done

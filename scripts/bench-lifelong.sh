#!/usr/bin/env bash
# Issue 24's lifelong figures: `himap lifelong` (pibt, grid model) on the
# shared LoRR 2024 problems, 1 s budget per step, with the congestion-free
# bound, each result replayed by `himap validate --lifelong`.
#
#   scripts/bench-lifelong.sh [OUT]      # default runs/lifelong; STEPS=1000; ONLY="p1 p2" for some
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/himap
[ -x "$bin" ] || bash scripts/setup.sh
out=${1:-runs/lifelong}
steps=${STEPS:-1000}
lorr=../shared/lifelong/lorr-2024
mkdir -p "$out"
problems=(random_32_32_20_100 paris_1_256_250 brc202d_500 sortation_large_2000 warehouse_large_5000)
for n in 1000 2000 3000 4000 8000 10000; do problems+=("warehouse_large_$n"); done
for n in 1200 3000 5000 8000 10000; do problems+=("sortation_large_$n"); done
if [ -n "${ONLY:-}" ]; then read -r -a problems <<<"$ONLY"; fi
echo "| problem | robots | tasks | tasks / step | bound / step | / bound | step p50 ms | p99 ms | max ms | overruns | before step 1 s | peak RSS MiB | replay |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for p in "${problems[@]}"; do
  if ! "$bin" lifelong --problem "$lorr/$p.json" --steps "$steps" --bound --quiet --out "$out/$p.json" >"$out/$p.txt" 2>"$out/$p.err"; then
    echo "| $p | refused: $(cat "$out/$p.err") |"
    continue
  fi
  replay=$("$bin" validate --lifelong "$out/$p.json" --problem "$lorr/$p.json" | head -1 | cut -d: -f1)
  python3 - "$out/$p.txt" "$p" "$replay" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
patterns = [r"(\d+) robots", r"(\d+) tasks finished", r"finished, ([0-9.]+) per step",
            r"bound: \d+ tasks \(([0-9.]+) per step", r"bound = ([0-9.]+)", r"p50 ([0-9.]+) ms",
            r"p99 ([0-9.]+) ms", r"max ([0-9.]+) ms", r"(\d+) overruns", r"([0-9.]+) s before",
            r"peak RSS (\d+) MiB?"]
cells = [sys.argv[2]] + [re.search(p, text).group(1) for p in patterns] + [sys.argv[3]]
print("| " + " | ".join(cells) + " |")
PY
  rm -f "$out/$p.json"  # tens of MB each at 10 000 robots; rerun one to keep it
done

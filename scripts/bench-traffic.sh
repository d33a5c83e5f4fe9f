#!/usr/bin/env bash
# Issue 27's generated sets: POGEMA-sized warehouse floors (33 x 46, shelves
# in aisles), goals uniform over the free cells, one open task per robot (a
# robot that finishes takes the goal revealed in its place), grid model,
# 256 steps at 1 s per step. Every robot count and seed runs in `pibt` and in
# `shielded` with each model asked for, one after the other; each result is
# replayed by `himap validate --lifelong`. Prints one row per run, then the
# mean tasks per count and each variant's ratio to `pibt` on the same runs.
#
#   scripts/bench-traffic.sh [OUT]     # default runs/traffic
#       COUNTS="32 64 96 128 160 192"; SEEDS="0 1 2 3 4"; STEPS=256
#       MODELS="models/himap-default.safetensors" (shielded with each);
#       BLENDS="ties" (shielded with each policy order, as `--blend`);
#       REACHES="every" (shielded with each policy reach, as `--reach`);
#       THREADS=1 (libtorch threads for shielded)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HIMAP_BIN:-target/release/himap}
[ -x "$bin" ] || bash scripts/setup.sh
out=${1:-runs/traffic}
steps=${STEPS:-256}
read -r -a counts <<<"${COUNTS:-32 64 96 128 160 192}"
read -r -a seeds <<<"${SEEDS:-0 1 2 3 4}"
read -r -a models <<<"${MODELS:-models/himap-default.safetensors}"
read -r -a blends <<<"${BLENDS:-ties}"
read -r -a reaches <<<"${REACHES:-every}"
threads=${THREADS:-1}
mkdir -p "$out"
rows="$out/runs.tsv"
: >"$rows"
for n in "${counts[@]}"; do
  for s in "${seeds[@]}"; do
    problem=$(python3 scripts/gen-lifelong.py "$out/problems" --layout warehouse --rows 33 --cols 46 \
      --robots "$n" --seed "$s" --errands uniform --reveal 1 --tasks 20000)
    variants=("pibt")
    for m in "${models[@]}"; do for b in "${blends[@]}"; do for r in "${reaches[@]}"; do
      variants+=("shielded|$b|$r|$m")
    done; done; done
    for v in "${variants[@]}"; do
      mode=${v%%|*}
      tag=$mode
      args=(--mode "$mode")
      if [ "$mode" = shielded ]; then
        blend=$(cut -d'|' -f2 <<<"$v")
        reach=$(cut -d'|' -f3 <<<"$v")
        model=$(cut -d'|' -f4- <<<"$v")
        # The default reach keeps the tags (and run names) of earlier runs.
        tag="shielded $blend $(basename "$model" .safetensors)"
        [ "$reach" = every ] || tag="shielded $blend $reach $(basename "$model" .safetensors)"
        args+=(--model "$model" --threads "$threads" --blend "$blend" --reach "$reach")
      fi
      run="$out/$(basename "$problem" .json).$(tr ' :' '.-' <<<"$tag")"
      "$bin" lifelong --problem "$problem" --steps "$steps" "${args[@]}" --bound --quiet \
        --out "$run.json" >"$run.txt" 2>"$run.err"
      said=$("$bin" validate --lifelong "$run.json" --problem "$problem" 2>&1 || true)
      replay=$(head -1 <<<"$said" | cut -d: -f1)
      python3 - "$run.txt" "$n" "$s" "$tag" "$replay" >>"$rows" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
grab = lambda p: (re.search(p, text) or [None, "0"])[1]
print("\t".join(sys.argv[2:5] + [grab(r"(\d+) tasks finished"), grab(r"bound: (\d+) tasks"),
                                  grab(r"p99 ([0-9.]+) ms"), grab(r"(\d+) overruns"), sys.argv[5],
                                  grab(r"policy rows: (\d+) a step")]))
PY
      rm -f "$run.json"
    done
  done
done
python3 - "$rows" <<'PY'
import collections, sys
runs = [line.split("\t") for line in open(sys.argv[1]).read().splitlines()]
print("| robots | seed | variant | tasks | bound | step p99 ms | overruns | replay | policy rows / step |")
print("|---|---|---|---|---|---|---|---|---|")
for r in runs:
    print("| " + " | ".join(r) + " |")
tasks = collections.defaultdict(dict)
for n, s, tag, t, b, *_ in runs:
    tasks[(int(n), tag)][s] = int(t)
    tasks[(int(n), "bound")][s] = int(b)
variants = sorted({tag for _, _, tag, *_ in runs} - {"pibt"})
print()
print("| robots | pibt: mean tasks | bound | pibt / bound | " + " | ".join(f"{v}: mean | ÷ pibt | worst seed ÷ pibt" for v in variants) + " |")
print("|---|---|---|---|" + "---|---|---|" * len(variants))
for n in sorted({k[0] for k in tasks}):
    pibt = tasks[(n, "pibt")]
    mean = lambda d: sum(d.values()) / len(d)
    cells = [str(n), f"{mean(pibt):.1f}", f"{mean(tasks[(n, 'bound')]):.1f}", f"{mean(pibt) / mean(tasks[(n, 'bound')]):.3f}"]
    for v in variants:
        d = tasks[(n, v)]
        cells += [f"{mean(d):.1f}", f"{sum(d.values()) / sum(pibt[s] for s in d):.3f}",
                  f"{min(d[s] / pibt[s] for s in d):.3f}"]
    print("| " + " | ".join(cells) + " |")
# The policy's share of the step: its rows, and the slowest seed's step p99.
print()
print("| robots | variant | policy rows / step (mean over seeds) | step p99 ms (largest seed) |")
print("|---|---|---|---|")
for n in sorted({int(r[0]) for r in runs}):
    for v in ["pibt"] + variants:
        mine = [r for r in runs if int(r[0]) == n and r[2] == v]
        rows = sum(int(r[8]) for r in mine) / len(mine)
        print(f"| {n} | {v} | {rows:.1f} | {max(float(r[5]) for r in mine):.1f} |")
PY

#!/usr/bin/env bash
# Issue 23's figures, as BENCHMARKS.md records them:
#   1. "Precision by CPU": the shipped model's forward pass and the default
#      64-agent plan in each precision, and what `auto` chose on this CPU;
#   2. "Memory per plan": peak RSS of `himap plan` at 200, 400 and 800 robots
#      on warehouse-20-40-10-2-1, and the bytes per robot per map cell.
#
#   scripts/bench-defaults.sh [OUT]     # default runs/defaults; ROUNDS=3
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/himap
[ -x "$bin" ] || bash scripts/setup.sh
out=${1:-runs/defaults}
rounds=${ROUNDS:-3}
mkdir -p "$out"
bench=../shared/benchmarks

echo "## machine"
lscpu | grep -E '^(Model name|CPU\(s\))' | sed 's/  */ /g'
for flag in amx_bf16 avx512_bf16; do
  if grep -qw "$flag" /proc/cpuinfo; then echo "$flag: yes"; else echo "$flag: no"; fi
done

echo "## forward pass (bench-net, batch 64, 1 thread)"
"$bin" bench-net --model models/himap-default.safetensors --batch 64 --threads 1 --seconds 2 | tee "$out/forward.jsonl"

echo "## the default plan, dcc-40x40-d0.3/agents-064/000, $rounds rounds (precisions interleaved)"
dcc=$bench/dcc-40x40-d0.3/agents-064
: >"$out/plans.tsv"
for r in $(seq "$rounds"); do
  for p in auto f32 bf16; do
    line=$("$bin" plan --map "$dcc/000.map" --scen "$dcc/000.scen" --precision "$p" --out "$out/plan-$p.solution" 2>/dev/null | tail -1)
    chose=$(head -1 "$out/plan-$p.solution" | sed -E 's/.*precision=([A-Za-z0-9]+).*/\1/')
    seconds=$(echo "$line" | sed -E 's/.*, ([0-9.]+) s$/\1/')
    printf '%s\t%s\t%s\t%s\n' "$r" "$p" "$chose" "$seconds" >>"$out/plans.tsv"
  done
done
python3 - "$out/plans.tsv" <<'EOF'
import statistics, sys
rows = [l.split("\t") for l in open(sys.argv[1]).read().splitlines()]
print("| --precision | ran as | plan seconds (median of rounds) | all rounds |")
print("|---|---|---|---|")
for p in ["auto", "f32", "bf16"]:
    mine = [r for r in rows if r[1] == p]
    secs = [float(r[3]) for r in mine]
    print(f"| {p} | {mine[0][2]} | {statistics.median(secs):.2f} | {', '.join(f'{s:.2f}' for s in secs)} |")
EOF

echo "## memory per plan, warehouse-20-40-10-2-1 (321 x 123), peak RSS of himap plan"
wh=$bench/warehouse-20-40-10-2-1
: >"$out/memory.tsv"
for mode in shielded pibt; do
  for k in 0200 0400 0800; do
    /usr/bin/time -f '%M' -o "$out/rss" "$bin" plan --mode "$mode" --map "$wh/agents-$k/000.map" \
      --scen "$wh/agents-$k/000.scen" --out "$out/mem.solution" >/dev/null 2>&1
    kb=$(tail -1 "$out/rss")
    printf '%s\t%s\t%s\n' "$mode" "$((10#$k))" "$kb" >>"$out/memory.tsv"
  done
done
python3 - "$out/memory.tsv" <<'EOF'
import sys
cells = 321 * 123
rows = [l.split("\t") for l in open(sys.argv[1]).read().splitlines()]
print("| mode | robots | peak RSS MB |")
print("|---|---|---|")
for mode, k, kb in rows:
    print(f"| {mode} | {k} | {int(kb) / 1024:.0f} |")
for mode in ["shielded", "pibt"]:
    pts = [(int(k), int(kb) * 1024) for m, k, kb in rows if m == mode]
    n = len(pts)
    mx = sum(x for x, _ in pts) / n
    my = sum(y for _, y in pts) / n
    slope = sum((x - mx) * (y - my) for x, y in pts) / sum((x - mx) ** 2 for x, _ in pts)
    print(f"{mode}: {slope / 1e6:.3f} MB per robot = {slope / cells:.1f} bytes per robot per cell; "
          f"intercept {(my - slope * mx) / 1e6:.0f} MB")
EOF

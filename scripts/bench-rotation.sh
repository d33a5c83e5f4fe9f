#!/usr/bin/env bash
# Issue 25's side-by-side figures: `himap lifelong --action-model rotation`
# on the shared LoRR 2024 problems, 1 s per step, each result replayed by
# `himap validate --lifelong`. With KIT_BIN set to a League of Robot Runners
# start-kit binary you built yourself (`lifelong`, v2.1.2), the kit runs the
# same problem at the same time on the other core (taskset: one core each),
# writing its full output (`-c 1`: our replay needs its schedule), which our
# validator replays too.
#
#   KIT_BIN=/tmp/kit/build/lifelong scripts/bench-rotation.sh [OUT]
#       STEPS=1000 (default); ONLY="p1 p2" for some; KIT_ONLY="p1" to run the kit on fewer
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${HIMAP_BIN:-target/release/himap}  # HIMAP_BIN: a copy, to rebuild while it runs
[ -x "$bin" ] || bash scripts/setup.sh
out=${1:-runs/rotation}
steps=${STEPS:-1000}
lorr=$(cd "${LORR:-../shared/lifelong/lorr-2024}" && pwd)  # LORR: another folder of problems
mkdir -p "$out"
problems=(random_32_32_20_100 paris_1_256_250 brc202d_500 sortation_large_2000 warehouse_large_5000
  sortation_large_5000 warehouse_large_10000 sortation_large_10000)
if [ -n "${ONLY:-}" ]; then read -r -a problems <<<"$ONLY"; fi
kit_on() { [ -n "${KIT_BIN:-}" ] && { [ -z "${KIT_ONLY:-}" ] || [[ " $KIT_ONLY " == *" $1 "* ]]; }; }
# What a result replays to under our validator: "valid, N tasks", or its first line (the violation).
replay() {
  local said
  said=$("$bin" validate --lifelong "$1" --problem "$lorr/$2.json" 2>&1 || true)
  case "$said" in
    valid:*) echo "valid, $(grep -o 'tasks finished: [0-9]*' <<<"$said" | grep -o '[0-9]*$') tasks" ;;
    *) head -1 <<<"$said" ;;
  esac
}
echo "| problem | robots | steps | ours: tasks | kit: tasks | ours / kit | ours: p99 ms | max ms | overruns | ours: peak RSS MiB | kit: peak RSS MiB | RSS ours / kit | ours: replay | kit: replay |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for p in "${problems[@]}"; do
  kit_pid=""
  if kit_on "$p"; then
    /usr/bin/time -f "%M" -o "$out/$p.kit.rss" taskset -c 1 "$KIT_BIN" -i "$lorr/$p.json" -o "$out/$p.kit.json" \
      -s "$steps" -t 1000 -c 1 >"$out/$p.kit.log" 2>&1 &
    kit_pid=$!
  fi
  if ! taskset -c 0 "$bin" lifelong --problem "$lorr/$p.json" --action-model rotation --steps "$steps" --quiet \
    --out "$out/$p.ours.json" >"$out/$p.ours.txt" 2>"$out/$p.ours.err"; then
    [ -z "$kit_pid" ] || wait "$kit_pid" || true
    echo "| $p | refused: $(tail -1 "$out/$p.ours.err") |"
    continue
  fi
  ours_replay=$(replay "$out/$p.ours.json" "$p")
  kit_tasks="-"; kit_rss="-"; kit_replay="-"
  if [ -n "$kit_pid" ]; then
    wait "$kit_pid" || true
    kit_tasks=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["numTaskFinished"])' "$out/$p.kit.json")
    kit_rss=$(( $(tail -1 "$out/$p.kit.rss") / 1024 ))
    kit_replay=$(replay "$out/$p.kit.json" "$p")
  fi
  python3 - "$out/$p.ours.txt" "$p" "$steps" "$kit_tasks" "$kit_rss" "$ours_replay" "$kit_replay" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
def grab(pattern):
    m = re.search(pattern, text)
    return m.group(1) if m else "?"
robots, tasks = grab(r"(\d+) robots"), grab(r"(\d+) tasks finished")
p99, mx, overruns, rss = grab(r"p99 ([0-9.]+) ms"), grab(r"max ([0-9.]+) ms"), grab(r"(\d+) overruns"), grab(r"peak RSS (\d+) MiB")
kit_tasks, kit_rss = sys.argv[4], sys.argv[5]
ratio = f"{int(tasks) / int(kit_tasks):.2f}" if kit_tasks.isdigit() and tasks.isdigit() and int(kit_tasks) else "-"
rss_ratio = f"{int(rss) / int(kit_rss):.3f}" if kit_rss.isdigit() and rss.isdigit() and int(kit_rss) else "-"
print("| " + " | ".join([sys.argv[2], robots, sys.argv[3], tasks, kit_tasks, ratio, p99, mx, overruns, rss,
                         kit_rss, rss_ratio, sys.argv[6], sys.argv[7]]) + " |")
PY
done

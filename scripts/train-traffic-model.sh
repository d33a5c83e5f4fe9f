#!/usr/bin/env bash
# Issue 27's recipe: the traffic model, models/himap-traffic.safetensors
# (config/pipeline-traffic.toml: the shipped model widened onto the traffic
# observation, trained on with one-shot labels on warehouse-like floors,
# then aggregation rounds whose rollouts are fleet sessions). Then the
# comparison on the generated POGEMA-sized sets (scripts/bench-traffic.sh):
# pibt, the shipped model and the traffic model, each model in the `ties`
# and `rank:1` orders, asked of every robot and of the contested only.
#
# Interrupted? Run it again: every stage resumes (the pipeline's own rules).
#   scripts/train-traffic-model.sh            # COMPARE=0 to skip the comparison
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x target/release/himap ] || bash scripts/setup.sh
floors=runs/traffic-floors
python3 scripts/gen-lifelong.py "$floors" --layout warehouse --rows 30 --cols 40 --robots 1 --seed 0 --tasks 1 >/dev/null
python3 scripts/gen-lifelong.py "$floors" --layout warehouse --rows 36 --cols 52 --robots 1 --seed 0 --tasks 1 >/dev/null
target/release/himap pipeline --config config/pipeline-traffic.toml
last=$(ls -d runs/traffic-model/aggregate/round-* | sort | tail -1)
cp "$last/train/best.safetensors" models/himap-traffic.safetensors
cp runs/traffic-model/aggregate/manifest.json models/himap-traffic.aggregate.json
# The model's metadata (the trainer writes it into the safetensors header).
python3 - models/himap-traffic.safetensors >models/himap-traffic.json <<'PY'
import json, struct, sys
with open(sys.argv[1], "rb") as f:
    (n,) = struct.unpack("<Q", f.read(8))
    header = json.loads(f.read(n))
print(json.dumps(json.loads(header["__metadata__"]["himap"]), indent=2))
PY
if [ "${COMPARE:-1}" = 1 ]; then
  MODELS="models/himap-default.safetensors models/himap-traffic.safetensors" BLENDS="ties rank:1" \
    REACHES="every contested" \
    scripts/bench-traffic.sh runs/traffic-compare
fi

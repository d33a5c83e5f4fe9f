#!/usr/bin/env bash
# Reproduces the shipped model, models/himap-default.safetensors: the whole
# pipeline of config/pipeline-ship.toml (200 random maps, EECBS w = 1.2 labels,
# the dataset, training within its 85-minute budget, a short evaluation), then
# copies the best epoch's model, its metadata and its training log to models/.
# Interrupted? Run it again: every stage resumes (training from its last
# per-epoch checkpoint).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x target/release/himap ] || bash scripts/setup.sh
started=$SECONDS
target/release/himap pipeline --config config/pipeline-ship.toml "$@"
mkdir -p models
cp runs/ship/train/best.safetensors models/himap-default.safetensors
cp runs/ship/train/train-log.jsonl models/himap-default.train-log.jsonl
# The model's metadata (written by the trainer into the safetensors header).
python3 - models/himap-default.safetensors > models/himap-default.json <<'PY'
import json, struct, sys
with open(sys.argv[1], "rb") as f:
    (n,) = struct.unpack("<Q", f.read(8))
    header = json.loads(f.read(n))
print(json.dumps(json.loads(header["__metadata__"]["himap"]), indent=2))
PY
echo "models/himap-default.* written in $((SECONDS - started)) s"

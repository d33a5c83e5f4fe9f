#!/usr/bin/env bash
# Reproduces the shipped models (README, "The shipped models"):
#
#   default  models/himap-default.*: config/pipeline-c2g.toml, the cost-to-go
#            observation (200 random maps, EECBS w = 1.2 labels, 8 epochs at
#            hidden 128 in bf16, then three aggregation rounds); the last
#            round's best epoch. The default of plan, eval and the service.
#   paper    models/himap-paper.*: config/pipeline-ship.toml, the paper's
#            observation (same data, 4 epochs at hidden 128 in f32); for the
#            paper mode as the paper defines it.
#
# Name the models to make (default: both). Interrupted? Run it again: every
# stage resumes (training from its last per-epoch checkpoint, aggregation
# inside its round).
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x target/release/himap ] || bash scripts/setup.sh
models=("$@")
[ ${#models[@]} -gt 0 ] || models=(default paper)

# The model's metadata (written by the trainer into the safetensors header).
metadata() {
  python3 - "$1" <<'PY'
import json, struct, sys
with open(sys.argv[1], "rb") as f:
    (n,) = struct.unpack("<Q", f.read(8))
    header = json.loads(f.read(n))
print(json.dumps(json.loads(header["__metadata__"]["himap"]), indent=2))
PY
}

mkdir -p models
for model in "${models[@]}"; do
  started=$SECONDS
  case "$model" in
    default)
      target/release/himap pipeline --config config/pipeline-c2g.toml
      last=$(ls -d runs/c2g/aggregate/round-* | sort | tail -1)
      cp "$last/train/best.safetensors" models/himap-default.safetensors
      cp runs/c2g/aggregate/manifest.json models/himap-default.aggregate.json
      # One log: the base epochs, then every round's, each line tagged with its stage.
      python3 - > models/himap-default.train-log.jsonl <<'PY'
import glob, json
stages = [("base", "runs/c2g/train/train-log.jsonl")]
stages += [(d.split("/")[-1], d + "/train/train-log.jsonl") for d in sorted(glob.glob("runs/c2g/aggregate/round-*"))]
for stage, path in stages:
    for line in open(path):
        print(json.dumps({"stage": stage, **json.loads(line)}))
PY
      ;;
    paper)
      target/release/himap pipeline --config config/pipeline-ship.toml
      cp runs/ship/train/best.safetensors models/himap-paper.safetensors
      cp runs/ship/train/train-log.jsonl models/himap-paper.train-log.jsonl
      ;;
    *) echo "unknown model: $model (default, paper)" >&2; exit 2 ;;
  esac
  metadata "models/himap-$model.safetensors" > "models/himap-$model.json"
  echo "models/himap-$model.* written in $((SECONDS - started)) s"
done

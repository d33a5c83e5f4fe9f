#!/usr/bin/env bash
# Installs everything himap needs on a fresh machine (libtorch in .venv, and
# Debian's chromium for the viewer's browser test), builds it, and runs the
# main job on the shipped default.
#
#   scripts/setup.sh          CPU-only libtorch (the PyTorch 2.15.0 wheel without
#                             its Python deps or CUDA libraries: ~1.3 GB)
#   scripts/setup.sh --cuda   the full PyTorch 2.15.0 wheel with CUDA (~5.3 GB)
#
# Re-running is cheap: an existing venv with the requested variant is reused.
set -euo pipefail
cd "$(dirname "$0")/.."

variant=cpu
for arg in "$@"; do
  case "$arg" in
    --cuda) variant=cuda ;;
    *) echo "unknown option: $arg" >&2; exit 2 ;;
  esac
done

marker=.venv/.himap-torch
if [ "$(cat "$marker" 2>/dev/null)" != "$variant" ]; then
  echo "== installing libtorch ($variant) into .venv"
  python3 -m venv .venv
  .venv/bin/pip install --quiet --upgrade pip
  if [ "$variant" = cuda ]; then
    .venv/bin/pip install --quiet torch==2.15.0
  else
    # libtorch only: torch's Python dependencies are not needed by the Rust build.
    .venv/bin/pip install --quiet --no-deps torch==2.15.0 nvidia-cuda-runtime==13.2.86 nvidia-cuda-cupti==13.2.86
  fi
  echo "$variant" > "$marker"
  echo "   libtorch installed in ${SECONDS}s"
fi

# The viewer's browser test (tests/browser) drives Debian's headless Chromium.
# A failed install does not stop set-up: that test then fails under CI (and
# skips with a message elsewhere), naming this step.
install_chromium() {
  local as_root=()
  [ "$(id -u)" -ne 0 ] && as_root=(sudo)
  export DEBIAN_FRONTEND=noninteractive
  "${as_root[@]}" apt-get install -y chromium >/dev/null 2>&1 \
    || { "${as_root[@]}" apt-get update >/dev/null && "${as_root[@]}" apt-get install -y chromium >/dev/null; }
}
if ! command -v chromium >/dev/null 2>&1 && [ -z "${HIMAP_CHROMIUM:-}" ]; then
  echo "== installing chromium (for the viewer's browser test)"
  started=$SECONDS
  if install_chromium; then
    echo "   chromium installed in $((SECONDS - started))s"
  else
    echo "   WARNING: could not install chromium (apt-get, as root or with sudo); the browser test needs it" >&2
  fi
fi

# The replica tests run a throwaway PostgreSQL (scripts/postgres.sh):
# Debian's server. As with chromium, a failed install does not stop set-up.
if ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1 && ! command -v pg_ctl >/dev/null 2>&1; then
  echo "== installing postgresql (for the replica tests)"
  started=$SECONDS
  as_root=()
  [ "$(id -u)" -ne 0 ] && as_root=(sudo)
  if DEBIAN_FRONTEND=noninteractive "${as_root[@]}" apt-get install -y postgresql >/dev/null 2>&1 \
    || { "${as_root[@]}" apt-get update >/dev/null && DEBIAN_FRONTEND=noninteractive "${as_root[@]}" apt-get install -y postgresql >/dev/null; }; then
    echo "   postgresql installed in $((SECONDS - started))s"
  else
    echo "   WARNING: could not install postgresql (apt-get, as root or with sudo); the replica tests need it" >&2
  fi
fi

# .cargo/config.toml points LIBTORCH at .venv; build.rs embeds the rpath.
echo "== building (release)"
started=$SECONDS
cargo build --release --quiet
echo "   built in $((SECONDS - started))s"

echo "== main job on the shipped example (examples/demo.*)"
bin=target/release/himap
demo=target/demo
mkdir -p "$demo"
"$bin" torch-info
# The EECBS expert plans the example; the independent validator checks the plan.
"$bin" expert --map examples/demo.map --scen examples/demo.scen --out "$demo/expert.solution"
"$bin" validate --map examples/demo.map --scen examples/demo.scen --solution "$demo/expert.solution"
# The learned planner with the shipped model (models/himap-default.safetensors),
# in the shielded mode and in the paper's mode; each plan validated.
"$bin" plan --mode shielded --map examples/demo.map --scen examples/demo.scen --seed 1 --out "$demo/shielded.solution"
"$bin" validate --map examples/demo.map --scen examples/demo.scen --solution "$demo/shielded.solution"
"$bin" plan --mode himap --map examples/demo.map --scen examples/demo.scen --seed 1 --out "$demo/himap.solution"
"$bin" validate --map examples/demo.map --scen examples/demo.scen --solution "$demo/himap.solution"
# A freshly generated training-style instance, as `himap generate` writes them.
"$bin" generate --size 40 --density 0.3 --maps 1 --agents 8 --seed 1 --out "$demo/generated"

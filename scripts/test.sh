#!/usr/bin/env bash
# Runs the whole test suite on any checkout, fresh or not: sets up first when
# the venv or the build is missing (reusing an existing venv).
#
#   scripts/test.sh           the suite CI runs
#   scripts/test.sh --slow    also the slow checks (tests marked #[ignore])
set -euo pipefail
cd "$(dirname "$0")/.."

slow=()
for arg in "$@"; do
  case "$arg" in
    --slow) slow=(--include-ignored) ;;
    *) echo "unknown option: $arg" >&2; exit 2 ;;
  esac
done

# Chromium too: under CI the browser test fails without it rather than skip.
if [ ! -f .venv/.himap-torch ] || [ ! -x target/release/himap ] \
  || { ! command -v chromium >/dev/null 2>&1 && [ -z "${HIMAP_CHROMIUM:-}" ]; }; then
  scripts/setup.sh
fi

cargo fmt --all -- --check
# Release profile: the same compiled dependencies as the binary setup.sh built.
cargo test --release -- "${slow[@]}"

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

# A throwaway PostgreSQL for the replica tests (tests/api/replicas.rs and the
# durable tests' postgres runs), stopped and removed on exit. Without one
# those tests fail under CI and skip elsewhere, saying so.
if [ -z "${HIMAP_TEST_POSTGRES:-}" ]; then
  export HIMAP_PG_DIR
  HIMAP_PG_DIR=$(mktemp -d /tmp/himap-pg.XXXXXX)
  if HIMAP_TEST_POSTGRES=$(scripts/postgres.sh start); then
    export HIMAP_TEST_POSTGRES
    trap 'scripts/postgres.sh stop' EXIT
  else
    echo "WARNING: could not start PostgreSQL (scripts/postgres.sh); the replica tests need it" >&2
    rm -rf "$HIMAP_PG_DIR"
  fi
fi

# Release profile: the same compiled dependencies as the binary setup.sh built.
cargo test --release -- "${slow[@]}"

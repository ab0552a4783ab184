#!/usr/bin/env bash
# The test command of README.md: sets up the Python interop peers, then builds once (release)
# and runs every test of the workspace (after a formatting check), then every fuzz target
# briefly (scripts/fuzz.sh, docs/fuzzing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r requirements-test.txt
export NAVTWIN_PYTHON="$PWD/.venv/bin/python"
cargo fmt --all --check
cargo test --release --workspace --all-targets --locked
./scripts/fuzz.sh

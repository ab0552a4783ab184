#!/usr/bin/env bash
# The test command of README.md: sets up the Python interop peers, then builds once (release)
# and runs every test of the workspace (after a formatting and a lint check), then every fuzz
# target briefly (scripts/fuzz.sh, docs/fuzzing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r requirements-test.txt
export NAVTWIN_PYTHON="$PWD/.venv/bin/python"
cargo fmt --all --check
# The workspace lints (root Cargo.toml, docs/architecture.md): no unwrap, expect or print in
# library code.
cargo clippy --release --workspace --all-targets --locked -- -D warnings
# No import circle between the modules of any crate (issue 30; docs/architecture.md says
# how each crate's circles were broken).
python3 scripts/module_cycles.py core model sim devices viz lab nav scenarios python .
cargo test --release --workspace --all-targets --locked
# The Python package (python/, docs/python.md): its wheel built by maturin in release on the
# build above (same target dir, --locked), installed into .venv, then its pytest suite.
.venv/bin/pip install --quiet --disable-pip-version-check -r python/requirements-test.txt
rm -rf target/wheels/navtwin
.venv/bin/maturin build --release --locked --quiet -m python/Cargo.toml --out target/wheels/navtwin --interpreter .venv/bin/python
.venv/bin/pip install --quiet --disable-pip-version-check --no-deps --force-reinstall target/wheels/navtwin/navtwin-*.whl
.venv/bin/python -m pytest -q python/tests
# docs/batch.md's Slurm array and afterok merge on a one-node Slurm (scripts/slurm-test.sh).
timeout 900 ./scripts/slurm-test.sh
./scripts/fuzz.sh

#!/usr/bin/env bash
# Fuzzing in CI (docs/fuzzing.md; called by scripts/test.sh after the tests). Builds the two
# libFuzzer crates (devices/fuzz/, fuzz/) on the stable toolchain, with the coverage
# instrumentation cargo-fuzz would set passed by hand (no nightly, no sanitizer), and runs
# every target a fixed number of inputs from a fixed seed, starting from the repository's
# reference messages (devices/tests/data) and the committed seeds (*/fuzz*/seeds/TARGET/,
# regression inputs among them). Stops at the first crash or failed assertion, keeping the
# input under target/fuzz/artifacts/TARGET/.
#
#   scripts/fuzz.sh [TARGET...]   build, then run the targets (default: all six)
#   scripts/fuzz.sh --relock      rewrite the fuzz crates' Cargo.lock from the workspace's
#                                 (after a dependency of navtwin-core or -devices changed)
#   FUZZ_RUNS=N   inputs per target (default 1000000; at least 10000 are required)
#   FUZZ_SEED=S   libFuzzer's random seed (default 1)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
crates=(devices/fuzz fuzz)

if [ "${1:-}" = "--relock" ]; then
  for c in "${crates[@]}"; do
    cp Cargo.lock "$c/Cargo.lock"
    (cd "$c" && cargo metadata --format-version 1 >/dev/null)
    echo "fuzz: $c/Cargo.lock rewritten from Cargo.lock"
  done
  exit 0
fi

runs=${FUZZ_RUNS:-1000000}
seed=${FUZZ_SEED:-1}
min_runs=10000
if [ "$runs" -lt "$min_runs" ]; then
  echo "fuzz: FUZZ_RUNS=$runs is below the $min_runs inputs each target must run" >&2
  exit 1
fi

# Own target dir inside the ignored target/ tree: the instrumented build never mixes with
# the workspace's. Host target given explicitly so that build scripts and proc macros are
# built without the instrumentation (they would not link without libFuzzer).
export CARGO_TARGET_DIR="$root/target/fuzz"
host=$(rustc -vV | sed -n 's/^host: //p')
bin="$CARGO_TARGET_DIR/$host/release"
flags="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4"
flags+=" -Cllvm-args=-sanitizer-coverage-inline-8bit-counters"
flags+=" -Cllvm-args=-sanitizer-coverage-pc-table -Cllvm-args=-sanitizer-coverage-trace-compares"
flags+=" -Cdebug-assertions -Coverflow-checks"

t0=$(date +%s)
for c in "${crates[@]}"; do
  if ! (cd "$c" && cargo metadata --locked --format-version 1 >/dev/null 2>&1); then
    echo "fuzz: $c/Cargo.lock does not match the manifests (a dependency of navtwin-core or" >&2
    echo "      navtwin-devices changed?): run scripts/fuzz.sh --relock and commit it" >&2
    exit 1
  fi
  (cd "$c" && RUSTFLAGS="$flags" cargo build --release --locked --target "$host" --bins)
done
t1=$(date +%s)
echo "fuzz: both crates built in $((t1 - t0)) s"

# Seeds made from the reference messages: a NatNet datagram is preceded by the version's
# minor number (the target's first byte), 7 (Motive 1.7.2's 2.7) and 6 (the 2.6 layout).
gen="$CARGO_TARGET_DIR/seeds"
rm -rf "$gen"
mkdir -p "$gen/natnet_decode"
for f in devices/tests/data/natnet/*.bin; do
  for minor in 7 6; do
    { printf "\\x0$minor"; cat "$f"; } >"$gen/natnet_decode/$minor-$(basename "$f")"
  done
done

seed_dirs() {
  case $1 in
    natnet_decode) echo "$gen/natnet_decode" ;;
    igtl_decode) echo devices/tests/data/openigtlink ;;
  esac
  for d in devices/fuzz/seeds/$1 fuzz/seeds/$1; do
    [ -d "$d" ] && echo "$d"
  done
  return 0
}

all=(natnet_decode igtl_decode record_read kvp_decode text_formats calibration_files)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${all[@]}")
total=0
for t in "${targets[@]}"; do
  [ -x "$bin/$t" ] || { echo "fuzz: no target $t (${all[*]})" >&2; exit 1; }
  work="$CARGO_TARGET_DIR/corpus/$t"
  art="$CARGO_TARGET_DIR/artifacts/$t"
  log="$CARGO_TARGET_DIR/logs/$t.log"
  rm -rf "$work"
  mkdir -p "$work" "$art" "$(dirname "$log")"
  mapfile -t seeds < <(seed_dirs "$t")
  n_seeds=$(find "${seeds[@]}" -type f | wc -l)
  s0=$(date +%s.%N)
  # The fresh first directory takes what the run adds; the seed directories are only read.
  if ! "$bin/$t" -runs="$runs" -seed="$seed" -max_len=4096 -timeout=10 -rss_limit_mb=2048 \
    -max_total_time=600 -print_final_stats=1 -artifact_prefix="$art/" \
    "$work" "${seeds[@]}" >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "fuzz: $t FAILED (log $log; the input is in $art/)" >&2
    exit 1
  fi
  s1=$(date +%s.%N)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  done_line=$(grep -E '^#[0-9]+[[:space:]]+DONE' "$log" | tail -n 1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$done_line")
  corp=$(sed -n 's/.* corp: \([0-9]*\).*/\1/p' <<<"$done_line")
  if [ -z "$execs" ] || [ "$execs" -lt "$min_runs" ]; then
    echo "fuzz: $t ran ${execs:-no} inputs, fewer than $min_runs (log $log)" >&2
    exit 1
  fi
  total=$((total + execs))
  printf 'fuzz: %-17s %8d inputs in %5.1f s  (%d seeds, coverage %s, corpus %s), no crash\n' \
    "$t" "$execs" "$(awk "BEGIN { print $s1 - $s0 }")" "$n_seeds" "${cov:-?}" "${corp:-?}"
done
echo "fuzz: ${#targets[@]} targets, $total inputs, seed $seed, no crash; $(($(date +%s) - t0)) s with the build"

#!/usr/bin/env bash
# Mutation testing (cargo-mutants): plant small bugs in the code that must be
# right and count how many the tests catch.
#
#   scripts/mutants.sh                 # everything below, every mutant (hours)
#   scripts/mutants.sh --shard 3/40    # one slice of it (round-robin)
#   scripts/mutants.sh --ci            # the fixed small shard .ci/run runs
#
# Targets, each with the tests that judge it:
#   runtime  runtime/src/core/*.rs, judged by the tests of exo-runtime, exo-sim
#            and the workspace's integration tests (tests/);
#   model    synth/src/model.rs, carried.rs, lmi.rs, barrier.rs, feasibility.rs, judged by
#            exo-synth's.
# Built with the `mutants` profile (Cargo.toml): about 15 s per runtime mutant
# and 12 s per model mutant on 2 cores, where a debug build's solver tests
# alone take a minute.
# Outcomes go to target/mutation/<target>/mutants.out; the last line is
#   mutants: caught=N missed=M timeout=T unviable=U
# (summed over the targets run). Installs cargo-mutants when missing.
set -euo pipefail
cd "$(dirname "$0")/.."
shard=()
case "${1:-}" in
  --ci) shard=(--shard 0/64) ;;
  --shard) shard=(--shard "$2") ;;
  "") ;;
  *) echo "usage: scripts/mutants.sh [--ci | --shard K/N]" >&2; exit 2 ;;
esac
command -v cargo-mutants >/dev/null || cargo install cargo-mutants --locked
run() { # name, then cargo-mutants arguments
  local name=$1; shift
  local out=target/mutation/$name
  mkdir -p "$out"
  echo "== mutants: $name ${shard[*]}" >&2
  # Exit status 2 means "missed mutants", not a failure of the run: the summary says.
  cargo mutants --no-shuffle --sharding round-robin "${shard[@]}" --profile mutants --timeout 120 -j 1 -o "$out" "$@" >"$out/log.txt" 2>&1 || true
  # A baseline that failed or timed out leaves no verdict: that is a failure, never a score.
  if grep -q "in an unmutated tree" "$out/log.txt"; then
    echo "mutants: $name: the tests fail without any mutant (see $out/log.txt)" >&2
    exit 1
  fi
  python3 - "$out/mutants.out/outcomes.json" <<'PY' >>target/mutation/counts.txt
import json, sys
try:
    o = json.load(open(sys.argv[1]))
except FileNotFoundError:
    print(0, 0, 0, 0); sys.exit()
print(o.get("caught", 0), o.get("missed", 0), o.get("timeout", 0), o.get("unviable", 0))
PY
  grep -E "^MISSED" "$out/log.txt" | sed "s/^/  $name: /" >&2 || true
}
rm -f target/mutation/counts.txt
mkdir -p target/mutation
# The integration tests read ../shared/data; cargo-mutants runs them in a copy of the tree.
if [ -d ../shared/data ]; then export EXO_SHARED_DATA=$PWD/../shared/data; fi
run runtime -p exo-runtime -f 'runtime/src/core/*.rs' --test-package exo-runtime,exo-sim,exo-tests
run model -p exo-synth -f synth/src/model.rs -f synth/src/carried.rs -f synth/src/lmi.rs -f synth/src/barrier.rs -f synth/src/feasibility.rs
awk '{c+=$1; m+=$2; t+=$3; u+=$4} END {printf "mutants: caught=%d missed=%d timeout=%d unviable=%d\n", c, m, t, u}' target/mutation/counts.txt

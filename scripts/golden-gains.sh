#!/usr/bin/env bash
# Rebuild every gains/*.toml and fail when the bytes differ from the
# committed gains/*.gains (a change of model, solver or defaults must show
# up as a reviewed diff of gains). Prints the semantic diff on a mismatch.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p exo-synth
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
status=0
for toml in gains/*.toml; do
  name="$(basename "$toml" .toml)"
  committed="gains/$name.gains"
  if [ ! -f "$committed" ]; then
    echo "golden: $committed is missing (run: exo-synth build $toml)"; status=1; continue
  fi
  target/release/exo-synth build -q "$toml" -o "$tmp/$name.gains" >/dev/null
  if cmp -s "$tmp/$name.gains" "$committed"; then
    echo "golden: $committed is up to date"
  else
    echo "golden: $committed differs from a rebuild of $toml:"
    target/release/exo-synth diff "$committed" "$tmp/$name.gains" || true
    status=1
  fi
done
exit $status

#!/usr/bin/env bash
# The main job: synthesise the paper's subject (gains/paper.toml), run every
# proof, write gains/paper.gains and print the proof report.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --release -q -p exo-synth
target/release/exo-synth build gains/paper.toml
target/release/exo-synth inspect gains/paper.gains

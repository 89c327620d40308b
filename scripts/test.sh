#!/usr/bin/env bash
# Every test of the workspace (unit, integration, end-to-end, CLI).
# Tests that read recordings from ../shared/data skip with a message when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo test --workspace --release "$@"

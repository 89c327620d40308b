#!/usr/bin/env bash
# Every test of the workspace (unit, integration, end-to-end, CLI).
# Tests that read recordings from ../shared/data skip with a message when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
if [ ! -d ../shared/data ]; then
  echo "test: ../shared/data is absent: the tests on real recordings (BROAD IMU trials, gaitmap gait events) skip" >&2
fi
cargo test --workspace --release "$@"

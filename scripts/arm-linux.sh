#!/usr/bin/env bash
# exo-run for ARM Linux boards (BeagleBone Black: armv7; Raspberry Pi 3/4/5
# with a CAN HAT: aarch64), cross-built with Debian's cross compilers, and
# exo-run's session test (sim/tests/session.rs: ports → tick → ports,
# shutdown, logs, against the simulated nodes) run on each under qemu-user.
# Installs what is missing (Debian/Ubuntu: the cross gcc and libc, qemu-user;
# rustup: the targets). The binaries land in
# target/<triple>/release/exo-run; copy one to the board with its .gains.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/apt.sh

need=()
command -v aarch64-linux-gnu-gcc >/dev/null || need+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
command -v arm-linux-gnueabihf-gcc >/dev/null || need+=(gcc-arm-linux-gnueabihf libc6-dev-armhf-cross)
command -v qemu-aarch64 >/dev/null && command -v qemu-arm >/dev/null || need+=(qemu-user)
apt_install arm-linux "the cross compilers and qemu-user" "${need[@]}"

# triple, cross gcc prefix, qemu-user binary
targets=(
  "aarch64-unknown-linux-gnu aarch64-linux-gnu qemu-aarch64"
  "armv7-unknown-linux-gnueabihf arm-linux-gnueabihf qemu-arm"
)
for t in "${targets[@]}"; do
  read -r triple gcc qemu <<<"$t"
  rustup target list --installed | grep -qx "$triple" || rustup target add "$triple"
  env_triple=$(echo "$triple" | tr 'a-z-' 'A-Z_')
  # The linker, and the runner that makes `cargo test` run the test binary
  # under qemu-user with the cross libc as its sysroot.
  export "CARGO_TARGET_${env_triple}_LINKER=${gcc}-gcc"
  export "CARGO_TARGET_${env_triple}_RUNNER=${qemu} -L /usr/${gcc}"
  echo "== exo-run for $triple"
  cargo build --release -q -p exo-runtime --features socketcan --bin exo-run --target "$triple"
  file "target/$triple/release/exo-run" | sed 's/, BuildID.*//'
  echo "== sim/tests/session.rs on $triple under $qemu"
  cargo test --release -q -p exo-sim --test session --target "$triple"
done
echo "arm-linux: exo-run built for aarch64 and armv7; the session test passed on both under qemu-user"

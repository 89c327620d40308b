#!/usr/bin/env bash
# Everything CI checks of the firmware (.ci/run calls this): formatting and
# lints of its workspace, the host tests of its logic, the STM32G474 image
# (built, and its size printed), and the QEMU check against the host
# (qemu-check.sh). Installs the thumbv7em-none-eabihf target when missing.
set -euo pipefail
cd "$(dirname "$0")"
. ../scripts/lib/apt.sh
T=thumbv7em-none-eabihf
rustup target list --installed | grep -qx $T || rustup target add $T
echo "== firmware: fmt, clippy -D warnings"
cargo fmt --all -- --check
cargo clippy -q --release -p exo-firmware -p exo-firmware-record --all-targets -- -D warnings
cargo clippy -q --release -p exo-firmware-stm32g4 --target $T -- -D warnings
mkdir -p target/check
[ -f target/check/inputs.bin ] || : >target/check/inputs.bin # any files: clippy only needs the paths
[ -f target/check/signed.gains ] || : >target/check/signed.gains
EXO_FIRMWARE_INPUTS="$PWD/target/check/inputs.bin" EXO_FIRMWARE_GAINS="$PWD/target/check/signed.gains" EXO_HOST_CHECKSUM=0 \
  cargo clippy -q --release -p exo-firmware-qemu --target $T -- -D warnings
echo "== firmware: host tests of its logic (recording, telemetry framing)"
cargo test -q -p exo-firmware
echo "== firmware: the STM32G474 image (embassy, FDCAN, gains partition, watchdog)"
cargo build --release -q -p exo-firmware-stm32g4 --target $T
# nm and size: binutils-arm-none-eabi's, or llvm's (each package has both).
if ! command -v arm-none-eabi-size >/dev/null && ! command -v llvm-size >/dev/null; then
  apt_install firmware "nm and size for the image" binutils-arm-none-eabi
fi
size=$(command -v arm-none-eabi-size || command -v llvm-size)
nm=$(command -v arm-none-eabi-nm || command -v llvm-nm)
read -r text data bss _ < <($size target/$T/release/exo-firmware-stm32g4 | awk 'NR==2')
echo "stm32g4: flash=$((text + data)) ram=$((data + bss)) (text $text, data $data, bss $bss)"
# The image's budget: a bootloader, two firmware slots and two gains
# partitions in the G474RE's 512 KB leave 128 KB per slot.
if [ $((text + data)) -gt 131072 ]; then
  echo "stm32g4: the image is $((text + data)) bytes, over its 131072-byte slot"
  exit 1
fi
# defmt formats the log's numbers on the host: core's float formatting
# (17 KB) in the image means some path formats an f32 on the target (f32's
# clamp panics with both bounds formatted: runtime/src/bus/canopen.rs).
# grep reads all of nm's output: with -q it would stop at the first match,
# nm would die of SIGPIPE, and under pipefail the match would not count.
if $nm -C target/$T/release/exo-firmware-stm32g4 | grep 'core::fmt::float' >/dev/null; then
  echo "stm32g4: core's float formatting is linked into the image; find the f32 formatted on the target"
  exit 1
fi
echo "stm32g4: no float formatting in the image"
echo "== firmware: the QEMU check (Cortex-M4F, bit for bit against the host)"
./qemu-check.sh
echo "== firmware: its UART telemetry decodes (telemetry.py on the replay's stream)"
python3 telemetry.py target/check/telemetry.bin > target/check/telemetry.csv
python3 - <<'PY'
import csv
rows = list(csv.DictReader(open("target/check/telemetry.csv")))
ticks = int(open("target/check/inputs.bin", "rb").read()[8:12][::-1].hex(), 16)
assert len(rows) == 2 * ticks, (len(rows), ticks)
assert [r["leg"] for r in rows[:2]] == ["0", "1"]
assert all(r["tick"] == str(i // 2) for i, r in enumerate(rows))
running = [r for r in rows if r["supervisor"] == "running"]
assert running and all(r["reason"] == "" for r in running), "running with a latched reason"
print(f"telemetry: {len(rows)} records decoded, {len(running)} running, ticks in order")
PY

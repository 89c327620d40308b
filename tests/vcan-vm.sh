#!/usr/bin/env bash
# The vcan VM test: exo-run over a real SocketCAN (this machine's kernel has
# no CAN). Boots Debian's kernel in qemu with an initramfs holding busybox,
# the kernel's can, can-raw, can-dev and vcan modules, iproute2's `ip`,
# exo-run, exo-nodes (the simulated EPOS, F/T, IMUs, link encoder and a
# wearer who walks once the drive is enabled), gains/paper-physical.gains and
# copies of it and of gains/paper.gains signed with a throwaway key made for
# this run; inside, vcan0 comes up and
#   0. exo-run refuses the unsigned artifact (exit 2) when it trusts a key,
#      and the signed paper.gains, which is marked for simulation only;
#   1. exo-run and exo-nodes close the loop: the operator arms once the leg
#      is ready, and 4 s later exo-run gets SIGINT: quick stop, disable,
#      NMT reset, exit 0;
#   2. both legs, on vcan0 and vcan1, each with its own exo-nodes; the
#      right leg's nodes put a bus-off error frame on vcan1 at 16 s (armed
#      by then): exo-run must latch it on that leg and exit 1;
#   3. every way a session can end, each armed and walking first, each
#      ending with the simulated drive disabled (exo-nodes reports its state,
#      power stage, NMT state and heartbeat watch after exo-run is gone):
#      a line that is not text on stdin (ignored, then `quit` works);
#      the end of stdin (the legs stop, then SIGTERM); SIGHUP; SIGTERM while
#      walking; SIGKILL (the drive's own heartbeat watch stops it); NMT
#      pre-operational from a second node (the stop goes by SDO, confirmed by
#      the statusword, then `quit`); standard output closed by its reader
#      (a quit). The candump of each run shows the controlwords and the
#      statusword that confirms the stop (tests/candump_check.py --ends-disabled).
# The host checks the result lines (drive enabled, frames per tick, every
# setpoint within the limit, loop timing) and decodes the candump log with
# python-can, cantools and canopen (tests/candump_check.py), and exo-run's
# MCAP log of run 1 with mcap.dev's reader against the same candump, and
# exo-nodes' log of the world's truth (tests/mcap_check.py), and `exo-lab
# analyze` of run 1 against the same reader (tests/analyze_check.py).
#
#   tests/vcan-vm.sh            # needs root or sudo for apt-get the first time
#
# Downloads (cached in target/vcan-vm): the linux-image package of the
# running Debian release. Installs when missing: qemu-system-x86,
# busybox-static, cpio; pip: python-can, cantools, canopen, mcap, jsonschema.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
work=$root/target/vcan-vm
mkdir -p "$work"
. scripts/lib/apt.sh
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
# A static busybox (ldd fails on it, so its status must not fail the pipe).
{ ldd /bin/busybox 2>&1 || true; } | grep -q "not a dynamic" || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
apt_install vcan-vm "the VM, its initramfs' busybox and cpio" "${need[@]}"
python3 -c "import can, cantools, canopen, mcap, jsonschema" 2>/dev/null || {
  echo "vcan-vm: installing python-can, cantools, canopen, mcap, jsonschema (PyPI) for the candump and MCAP checks" >&2
  pkgs="python-can cantools canopen mcap jsonschema"
  python3 -m pip install -q --break-system-packages $pkgs 2>/dev/null || python3 -m pip install -q $pkgs
}

# The kernel: Debian's current linux-image, unpacked once.
kernel_package() { apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-/ {print $2; exit}'; }
kpkg=$(kernel_package)
if [ -z "$kpkg" ]; then $SUDO apt-get update -qq && kpkg=$(kernel_package); fi
[ -n "$kpkg" ] || { echo "vcan-vm: cannot find Debian's linux-image-amd64 package in the apt lists" >&2; exit 2; }
kver=${kpkg#linux-image-}
if [ ! -f "$work/kernel/boot/vmlinuz-$kver" ]; then
  echo "vcan-vm: fetching $kpkg" >&2
  (cd "$work" && rm -f linux-image-*.deb && apt-get download "$kpkg" >/dev/null 2>&1 && rm -rf kernel && dpkg -x linux-image-*.deb kernel)
fi

echo "vcan-vm: building exo-run and exo-nodes (--features socketcan)" >&2
cargo build --release -q -p exo-runtime --features socketcan --bin exo-run
cargo build --release -q -p exo-sim --features socketcan --bin exo-nodes
cargo build --release -q -p exo-synth --bin exo-synth
# A throwaway signing key for this run, and the paper artifact signed with it.
rm -f "$work/vm.key" "$work/vm.key.pub"
"$root/target/release/exo-synth" keygen "$work/vm.key" --comment "vcan VM test (throwaway)" >/dev/null
for subject in paper-physical paper; do
  "$root/target/release/exo-synth" build "gains/$subject.toml" -o "$work/$subject.signed.gains" --sign "$work/vm.key" -q >/dev/null
done

# The initramfs.
rd=$work/initramfs
rm -rf "$rd" && mkdir -p "$rd"/{bin,dev,proc,sys,tmp,lib/modules,data}
cp /bin/busybox "$rd/bin/"
for a in sh mount insmod sleep kill cat echo poweroff wc grep mkdir gzip base64; do ln -s busybox "$rd/bin/$a"; done
mods=$work/kernel/lib/modules/$kver/kernel
for m in net/can/can.ko net/can/can-raw.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
  cp "$mods/$m" "$rd/lib/modules/"
done
copy_with_libs() { # binary → /bin, and every shared library it links at the same path
  cp "$1" "$rd/bin/"
  strip "$rd/bin/$(basename "$1")" 2>/dev/null || true
  ldd "$1" | grep -o '/[^ ]*' | while read -r lib; do
    mkdir -p "$rd$(dirname "$lib")" && cp -L "$lib" "$rd$lib"
  done
}
copy_with_libs "$(command -v ip)"
copy_with_libs "$root/target/release/exo-run"
copy_with_libs "$root/target/release/exo-nodes"
cp "$root/gains/paper-physical.gains" "$work/paper-physical.signed.gains" "$work/paper.signed.gains" "$work/vm.key.pub" "$rd/data/"
cat > "$rd/init" <<'EOF'
#!/bin/sh
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
for m in can can-raw can-dev vcan; do insmod /lib/modules/$m.ko || echo "VM: insmod $m failed"; done
for i in vcan0 vcan1; do ip link add dev $i type vcan && ip link set up $i || echo "VM: $i did not come up"; done
echo "VM: vcan0 up"
# The operator: arms once every leg has printed `ready` (the drive configured,
# the sensors fresh, the estimator settled: estimator.settle_s), then stays on
# exo-run's stdin until exo-run prints its result line.
# Each wait gives up after 60 s with what the log holds (a leg that stops
# before running must fail the test with its reason, not hang the VM).
wait_for() {
  n=0
  while ! grep -q "$2" "$1"; do
    sleep 0.2; n=$((n + 1))
    if [ $n -ge 300 ]; then echo "VM: gave up waiting for '$2' in $1:"; cat "$1"; return 1; fi
  done
}
operator() {
  n=0
  while [ "$(grep -c ': ready' "$1")" -lt "$2" ]; do
    sleep 0.2; n=$((n + 1)); [ $n -lt 300 ] || return 1
  done
  echo arm; wait_for "$1" 'exo-run: result'
}
trust="--trusted-key /data/vm.key.pub"
# 0. The unsigned artifact, with a trusted key configured: refused before any bus traffic.
exo-run /data/paper-physical.gains --iface vcan0 $trust --seconds 1 > /tmp/run0.txt 2>&1 < /dev/null
echo "VM: run0 exit $?"
exo-run /data/paper.signed.gains --iface vcan0 $trust --seconds 1 >> /tmp/run0.txt 2>&1 < /dev/null
echo "VM: run0b exit $?"
sed 's/^/run0: /' /tmp/run0.txt
# 1. A closed loop, ended by SIGINT 4 s after arming.
exo-nodes /data/paper-physical.signed.gains --iface vcan0 --seconds 22 --mcap /tmp/nodes1.mcap > /tmp/nodes1.txt 2>&1 &
nodes=$!
# The drive is powered before the controller starts, as on a real robot: a
# boot-up frame after exo-run's start is a drive that restarted (latched).
wait_for /tmp/nodes1.txt 'exo-nodes: '
: > /tmp/run1.txt
operator /tmp/run1.txt 1 | exo-run /data/paper-physical.signed.gains $trust --iface vcan0 --candump /tmp/run1.log --telemetry /tmp/run1.csv --mcap /tmp/run1.mcap > /tmp/run1.txt 2>&1 &
run=$!
wait_for /tmp/run1.txt ': running'
sleep 4
kill -INT $run
wait $run; echo "VM: run1 exit $?"
wait $nodes
cat /tmp/run1.txt /tmp/nodes1.txt
echo "VM: telemetry rows $(wc -l < /tmp/run1.csv)"
echo "VM: candump begin"; cat /tmp/run1.log; echo "VM: candump end"
echo "VM: mcap begin"; gzip -c /tmp/run1.mcap | base64; echo "VM: mcap end"
echo "VM: nodes mcap begin"; gzip -c /tmp/nodes1.mcap | base64; echo "VM: nodes mcap end"
# 2. Both legs; bus-off on the right leg's bus at 16 s (armed by then).
exo-nodes /data/paper-physical.signed.gains --iface vcan0 --seconds 19 --seed 1 > /tmp/nodes2l.txt 2>&1 &
left=$!
exo-nodes /data/paper-physical.signed.gains --iface vcan1 --seconds 19 --seed 2 --bus-off-at 16 > /tmp/nodes2r.txt 2>&1 &
right=$!
wait_for /tmp/nodes2l.txt 'exo-nodes: ' && wait_for /tmp/nodes2r.txt 'exo-nodes: '
: > /tmp/run2.txt
operator /tmp/run2.txt 2 | exo-run /data/paper-physical.signed.gains $trust --iface vcan0 --iface vcan1 --seconds 18 > /tmp/run2.txt 2>&1
echo "VM: run2 exit $?"
wait $left $right
cat /tmp/run2.txt /tmp/nodes2l.txt /tmp/nodes2r.txt | sed 's/^/run2: /'
# 3. Every way a session can end. Each: the nodes first, exo-run armed once
# ready, an ending, the nodes' report of the drive after exo-run is gone.
# end_session NAME NODE_SECONDS NODE_ARGS OPERATOR_FUNCTION ACTION_FUNCTION
end_session() {
  name=$1
  exo-nodes /data/paper-physical.signed.gains --iface vcan0 --seconds $2 --seed 3 $3 > /tmp/nodes_$name.txt 2>&1 &
  nodes=$!
  wait_for /tmp/nodes_$name.txt 'exo-nodes: '
  : > /tmp/run_$name.txt
  $4 /tmp/run_$name.txt | exo-run /data/paper-physical.signed.gains $trust --iface vcan0 --candump /tmp/run_$name.log > /tmp/run_$name.txt 2>&1 &
  run=$!
  wait_for /tmp/run_$name.txt ': running'
  $5 $run
  wait $run; echo "VM: run_$name exit $?"
  wait $nodes
  cat /tmp/run_$name.txt /tmp/nodes_$name.txt | sed "s/^/$name: /"
  echo "VM: candump $name begin"; gzip -c /tmp/run_$name.log | base64; echo "VM: candump $name end"
}
# Operators: arm once ready, then their ending, each waiting at most 60 s.
arm_when_ready() { n=0; while ! grep -q ': ready' "$1"; do sleep 0.2; n=$((n + 1)); [ $n -lt 300 ] || return 1; done; echo arm; }
badbyte_then_quit() { arm_when_ready "$1"; wait_for "$1" ': running' >/dev/null; sleep 2; printf '\377\376\n'; sleep 1; echo quit; wait_for "$1" 'exo-run: result' >/dev/null; }
eof_after_running() { arm_when_ready "$1"; wait_for "$1" ': running' >/dev/null; sleep 2; }
hold_5s() { arm_when_ready "$1"; wait_for "$1" ': running' >/dev/null; sleep 5; }
quit_after_drive_fault() { arm_when_ready "$1"; wait_for "$1" 'drive fault' >/dev/null; sleep 1; echo quit; wait_for "$1" 'exo-run: result' >/dev/null; }
# Endings, given exo-run's pid.
nothing() { :; }
term_after_eof() { wait_for /tmp/run_eof.txt 'input ended' >/dev/null; sleep 1; kill -TERM $1; }
hup() { sleep 2; kill -HUP $1; }
term() { sleep 2; kill -TERM $1; }
kill9() { sleep 2; kill -KILL $1; }
end_session badbyte 22 "" badbyte_then_quit nothing
end_session eof 24 "" eof_after_running term_after_eof
end_session hup 22 "" hold_5s hup
end_session term 22 "" hold_5s term
end_session kill 22 "" hold_5s kill9
end_session preop 22 "--nmt-preop-at 14" quit_after_drive_fault nothing
# The console's reader goes away while the leg runs (exo-run's output piped
# to a viewer that exits): exo-run finds it without writing (poll) and quits
# (--seconds 30 only ends a run that missed it).
exo-nodes /data/paper-physical.signed.gains --iface vcan0 --seconds 22 --seed 3 > /tmp/nodes_pipe.txt 2>&1 &
nodes=$!
wait_for /tmp/nodes_pipe.txt 'exo-nodes: '
: > /tmp/run_pipe.txt; : > /tmp/run_pipe.err
viewer() { while IFS= read -r l; do echo "$l" >> /tmp/run_pipe.txt; case "$l" in *': running') sleep 2; return 0;; esac; done; }
pipe_operator() { arm_when_ready /tmp/run_pipe.txt; wait_for /tmp/run_pipe.err 'exo-run: the console' >/dev/null; sleep 5; }
pipe_operator | { exo-run /data/paper-physical.signed.gains $trust --iface vcan0 --seconds 30 --candump /tmp/run_pipe.log 2> /tmp/run_pipe.err; echo "VM: run_pipe exit $?" > /tmp/run_pipe.rc; } | viewer
cat /tmp/run_pipe.rc
wait $nodes
cat /tmp/run_pipe.txt /tmp/run_pipe.err /tmp/nodes_pipe.txt | sed "s/^/pipe: /"
echo "VM: candump pipe begin"; gzip -c /tmp/run_pipe.log | base64; echo "VM: candump pipe end"
echo "VM: done"
poweroff -f
EOF
chmod +x "$rd/init"
(cd "$rd" && find . | cpio -o -H newc --quiet | gzip -1) > "$work/initramfs.cpio.gz"

# Emulation (TCG) with the guest's clock driven by its instruction count
# (-icount shift=0: 1 ns per instruction, a 1 GHz guest; sleep=off: when every
# process waits, the clock jumps to the next timer). The guest's time is then
# independent of how busy the host is: a loaded host makes the run take longer,
# it does not make exo-run late. Before (2026-12-21), with the guest's clock on
# the host's, a loaded 2-core CI host stalled exo-run for 20-50 ms at a time
# (overruns 116-2048 of 2300-15000 ticks) and the supervisor stopped the leg on
# a stale IMU or a missing heartbeat, as it must; 7 of 9 runs failed that way.
# With icount, 160 s on an idle host, overruns 0, late max 2 ms. The loop-
# jitter figures are therefore an emulated 1 GHz CPU's, not a board's. KVM
# hangs at boot on this machine's nested virtualisation. One vCPU: icount
# needs single-threaded TCG. On a loaded host the run takes longer (763 s
# of wall time with a cargo build and a second VM beside it, 170 s alone):
# the timeout only ends a guest that hangs.
echo "vcan-vm: booting $kpkg in qemu" >&2
start=$(date +%s)
timeout 3600 qemu-system-x86_64 -accel tcg -icount shift=0,sleep=off -m 512 -smp 1 -nographic -no-reboot \
  -kernel "$work/kernel/boot/vmlinuz-$kver" -initrd "$work/initramfs.cpio.gz" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1 edd=off" > "$work/console.txt" 2>&1 || true
echo "vcan-vm: VM ran $(($(date +%s) - start)) s" >&2
tr -d '\r' < "$work/console.txt" > "$work/console.clean.txt"
out=$work/console.clean.txt
sed -n '/VM: candump begin$/,/VM: candump end$/p' "$out" | sed '1d;$d' > "$work/run1.candump.log"
sed -n '/VM: mcap begin$/,/VM: mcap end$/p' "$out" | sed '1d;$d' | base64 -d | gunzip > "$work/run1.mcap" || true
sed -n '/VM: nodes mcap begin$/,/VM: nodes mcap end$/p' "$out" | sed '1d;$d' | base64 -d | gunzip > "$work/nodes1.mcap" || true
endings="badbyte eof hup term kill preop pipe"
for name in $endings; do
  sed -n "/VM: candump $name begin\$/,/VM: candump $name end\$/p" "$out" | sed '1d;$d' | base64 -d | gunzip > "$work/$name.candump.log" || true
done
sed '/VM: candump .*begin$/,/VM: candump .*end$/d; /VM: mcap begin$/,/VM: mcap end$/d; /VM: nodes mcap begin$/,/VM: nodes mcap end$/d' "$out" |
  grep -v '^(' | grep -E '^(VM|exo-|  |loop jitter|run0|run2|badbyte|eof|hup|term|kill|preop|pipe)' || true

fail() { echo "vcan-vm: FAIL: $*" >&2; exit 1; }
grep -q 'VM: done' "$out" || fail "the VM did not finish (see $out)"
grep -q 'VM: vcan0 up' "$out" || fail "vcan0 did not come up"
grep -q 'VM: run0 exit 2' "$out" || fail "run 0: exo-run did not refuse the unsigned artifact with exit 2"
grep -q 'run0: exo-run: .*is not signed' "$out" || fail "run 0: the refusal does not say the artifact is unsigned"
grep -q 'VM: run0b exit 2' "$out" || fail "run 0: exo-run did not refuse the simulation-only artifact with exit 2"
grep -q 'run0: exo-run: .*marked for simulation only' "$out" || fail "run 0: the refusal does not say the artifact is for simulation only"
grep -q 'signed by a trusted key; load-time proof passed' "$out" || fail "run 1: exo-run did not report the trusted signature and the load-time proof"
r1=$(grep -m1 '^exo-run: result' "$out") || fail "no result line from exo-run (run 1)"
field() { echo "$1" | tr ' ' '\n' | sed -n "s/^$2=//p"; }
grep -q 'VM: run1 exit 0' "$out" || fail "run 1: exo-run did not exit 0 after SIGINT"
grep -q '^exo-run: quit: quick stop, then disable at .* (signal 2)' "$out" || fail "run 1: SIGINT not seen"
[[ $(field "$r1" enabled) == *s ]] || fail "run 1: the drive never reached operation enabled ($r1)"
[ "$(field "$r1" over_limit)" = 0 ] || fail "run 1: setpoints beyond the limit"
[ "$(field "$r1" faults)" = none ] || fail "run 1: faults: $(field "$r1" faults)"
fpt=$(field "$r1" frames_per_tick)
awk -v f="$fpt" 'BEGIN { exit !(f >= 8.5 && f <= 10.5) }' || fail "run 1: $fpt frames per tick (expected ≈ 9.4)"
# The drive as exo-run left it: disabled, NMT stopped, its heartbeat watch off
# (switched off only once the drive had shown itself disabled).
left_safe='epos_state=switch_on_disabled powered=false nmt=stopped watch_ms=0 '
grep -q "^exo-nodes: result .*$left_safe" "$out" || fail "run 1: the drive was not left disabled and stopped: $(grep '^exo-nodes: result' "$out" | head -1)"
r2=$(grep -m1 '^run2: exo-run: result' "$out") || fail "no result line from exo-run (run 2)"
grep -q 'VM: run2 exit 1' "$out" || fail "run 2: exo-run did not report the bus-off fault with exit 1"
[ "$(field "$r2" legs)" = 2 ] || fail "run 2: not two legs: $r2"
[[ $(field "$r2" enabled) == *s,*s ]] || fail "run 2: both drives must reach operation enabled ($r2)"
[[ $(field "$r2" drive_faults) == none_\|_*bus-off* ]] || fail "run 2: the right leg's drive must latch the bus-off, the left one nothing: $(field "$r2" drive_faults)"
# The left leg should run on; under emulation three real-time processes on
# two emulated CPUs can starve a sensor past limits.stale_after_s, so this is
# reported, not required (sim/tests/session.rs checks the legs' independence).
[[ $(field "$r2" faults) == none_\|_* ]] || echo "vcan-vm: note: run 2 left leg: $(field "$r2" faults | sed 's/_|_.*//')" >&2
[ "$(field "$r2" over_limit)" = 0 ] || fail "run 2: setpoints beyond the limit"
python3 tests/candump_check.py "$work/run1.candump.log" --ends-disabled
# Every other ending: its exit status, what exo-run said, the drive as the
# nodes found it after exo-run was gone, and the stop in exo-run's candump.
ending() { # NAME EXIT WHAT_EXO_RUN_SAID NODES_RESULT
  grep -q "^VM: run_$1 exit $2\$" "$out" || fail "$1: exo-run did not exit $2 ($(grep "^VM: run_$1 exit" "$out"))"
  grep -q "^$1: exo-run: .*$3" "$out" || fail "$1: exo-run did not say '$3'"
  grep -q "^$1: exo-nodes: result .*$4" "$out" || fail "$1: the drive was not left safe: $(grep "^$1: exo-nodes: result" "$out") (expected $4)"
  grep -q "^$1: exo-run: result" "$out" || [ "$2" = 137 ] || [ "$1" = pipe ] || fail "$1: no result line from exo-run"
}
ending badbyte 0 'a line that is not text was ignored' "$left_safe"
grep -q '^badbyte: exo-run: quit: quick stop, then disable at .* (operator)' "$out" || fail "badbyte: the session did not run on to the operator's quit after the bad line"
ending eof 1 "the operator's input ended" "$left_safe"
ending hup 0 'quit: quick stop, then disable at .* (signal 1)' "$left_safe"
ending term 0 'quit: quick stop, then disable at .* (signal 15)' "$left_safe"
# SIGKILL: nothing of exo-run runs, so the drive's own heartbeat watch (0x1016)
# and its abort connection reaction (0x6007 = 3, quick stop) are the stop.
ending kill 137 ': running' 'epos_state=switch_on_disabled powered=false nmt=operational watch_ms=[1-9]'
grep -q '^kill: exo-nodes: .*heartbeat' "$out" || fail "kill: the drive did not report the controller's heartbeat lost"
# A second master puts the drive in NMT pre-operational: it ignores PDOs, so
# the stop must go by SDO and be confirmed by the statusword read back.
ending preop 1 'drive fault' "$left_safe"
grep -q '^preop: exo-run: .*statusword confirmed the stop' "$out" || fail "preop: exo-run did not report the stop confirmed by the drive"
# A console nobody reads: a quit, exit 1 (nobody saw the end).
ending pipe 1 'the console (standard output) failed: quick stop, disable, exit' "$left_safe"
for name in badbyte eof hup term preop pipe; do
  [ -s "$work/$name.candump.log" ] || fail "$name: no candump log came out of the VM"
  echo -n "$name: "; python3 tests/candump_check.py "$work/$name.candump.log" --ends-disabled $([ $name = preop ] && echo --stop-by-sdo) || fail "$name: candump check"
done
[ -s "$work/run1.mcap" ] || fail "run 1: no MCAP log came out of the VM"
python3 tests/mcap_check.py "$work/run1.mcap" --candump "$work/run1.candump.log"
[ -s "$work/nodes1.mcap" ] || fail "run 1: no MCAP log of exo-nodes came out of the VM"
python3 tests/mcap_check.py "$work/nodes1.mcap" --true-phase
# The analysis of a real run: the per-phase table, the stop in words, the
# operator's commands, the figures; checked against mcap.dev's reader.
cargo build --release -q -p exo-lab
"$root/target/release/exo-lab" analyze "$work/run1.mcap" --out "$work/run1-analysis" || fail "run 1: exo-lab analyze failed"
"$root/target/release/exo-lab" analyze "$work/run1.mcap" --json > "$work/run1-analysis.json"
python3 tests/analyze_check.py "$work/run1.mcap" "$work/run1-analysis.json" --expect-stop operator_stop || fail "run 1: the analysis differs from the log"
grep -q '"kind": "operator"' "$work/run1-analysis.json" || fail "run 1: the operator's arm is not in the MCAP log's events"
[ -s "$work/run1-analysis/leg0_timeline.png" ] || fail "run 1: no timeline figure"
echo "vcan-vm: pass — $r1"

//! `exo-firmware-record GAINS OUT TICKS [SIGNED [TELEMETRY]]`: walks the simulated wearer with
//! the firmware's two-leg runtime in the loop (the left leg drives the
//! simulated drive; the right leg gets the same frames), writes the frames
//! and operator edges of every tick to OUT (firmware::recording), replays
//! OUT through a fresh runtime as the QEMU check will, and prints the
//! host's checksum of that replay: `host_checksum=<hex> ticks=<n>
//! running_ticks=<n> armed_at=<tick>`. With SIGNED, also writes GAINS
//! signed by a fixed test key there: the QEMU check decodes a signed
//! artifact, the production path (its signature check is the decode's
//! largest cost in flash and stack). With TELEMETRY, the replay's telemetry
//! as the firmware sends it on its UART (COBS-framed records,
//! `exo_firmware::telemetry`), for `firmware/telemetry.py`.

use exo_firmware::recording::{Recording, Writer};
use exo_firmware::{Bilateral, Checksum, Outgoing};
use exo_runtime::bus::canopen::RawFrame;
use exo_runtime::bus::leg::LegRuntime;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_sim::bus::WorldNodes;
use exo_sim::scene::Scene;
use exo_sim::setup::{Experiment, Setup};
use std::process::ExitCode;

const TICK_US: u32 = 5000;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (gains_path, out_path, ticks, signed_path, telemetry_path) = match &args[..] {
        [g, o, t] => (g, o, t, None, None),
        [g, o, t, s] => (g, o, t, Some(s), None),
        [g, o, t, s, m] => (g, o, t, Some(s), Some(m)),
        _ => {
            eprintln!("usage: exo-firmware-record GAINS OUT TICKS [SIGNED [TELEMETRY]]");
            return ExitCode::from(2);
        }
    };
    let Ok(ticks) = ticks.parse::<u32>() else {
        eprintln!("error: TICKS `{ticks}` is not a number");
        return ExitCode::from(2);
    };
    let bytes = match std::fs::read(gains_path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {gains_path}: {e}");
            return ExitCode::from(2);
        }
    };
    let g = match exo_runtime::decode(&bytes) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("error: {gains_path}: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(path) = signed_path {
        if let Err(e) = std::fs::write(path, sign(&bytes)) {
            eprintln!("error: {path}: {e}");
            return ExitCode::from(2);
        }
    }
    let (recording, live, running, armed_at) = record(&g, ticks);
    if let Err(e) = std::fs::write(out_path, &recording) {
        eprintln!("error: {out_path}: {e}");
        return ExitCode::from(2);
    }
    let mut telemetry = Vec::new();
    let replayed = replay(&g, &recording, &mut telemetry);
    if let Some(path) = telemetry_path {
        if let Err(e) = std::fs::write(path, &telemetry) {
            eprintln!("error: {path}: {e}");
            return ExitCode::from(2);
        }
    }
    if replayed != live {
        eprintln!("error: the replay's checksum {:016x} differs from the live run's {:016x}", replayed.0, live.0);
        return ExitCode::from(1);
    }
    println!("host_checksum={:016x} ticks={ticks} running_ticks={running} armed_at={armed_at}", replayed.0);
    ExitCode::SUCCESS
}

/// The closed loop, recorded: (recording, checksum, ticks running, arming tick).
fn record(g: &exo_runtime::CheckedGains, ticks: u32) -> (Vec<u8>, Checksum, u32, u32) {
    let setup = Setup::new(Experiment::Gait, ticks as f64 * TICK_US as f64 * 1e-6 + 1.0, 1);
    let mut scene = Scene::new(g, g, &setup);
    let mut nodes = WorldNodes::new(g);
    let mut bytes = Vec::new();
    let mut writer = Writer::new(|b: &[u8]| bytes.extend_from_slice(b), ticks, TICK_US);
    let bus = exo_runtime::bus::BusGains::check(g).expect("the QEMU check's artifact passes the bus's rules");
    let mut legs = [LegRuntime::new(bus, ControllerKind::Markovian), LegRuntime::new(bus, ControllerKind::Markovian)];
    let [left, right] = &mut legs;
    let mut runtime = Bilateral::new(g, [left, right]);
    let mut sum = Checksum::default();
    let mut out = Outgoing::default();
    let mut pending: Vec<RawFrame> = Vec::new();
    let (mut armed_at, mut running) = (None, 0);
    let sense = |k: u32, scene: &mut Scene, nodes: &mut WorldNodes, pending: &mut Vec<RawFrame>| {
        let inputs = scene.sense(k as usize, nodes.epos.powered());
        nodes.transmit(g, k as u64 * TICK_US as u64, &inputs, &scene.p, &scene.s, pending);
    };
    sense(0, &mut scene, &mut nodes, &mut pending);
    for k in 0..ticks {
        // The operator arms once, when both legs are first ready; the wearer walks half a second later.
        let arm = armed_at.is_none() && runtime.state(0) == State::Ready && runtime.state(1) == State::Ready;
        if arm {
            armed_at = Some(k);
            scene.moves_from = Some(k as f64 * TICK_US as f64 * 1e-6 + exo_sim::scene::WALK_AFTER_ARM_S);
        }
        let operator = Operator { arm, ..Operator::default() };
        writer.tick(operator, &pending);
        runtime.receive_on_both(k as u64 * TICK_US as u64, pending.drain(..));
        let outputs = runtime.tick(k as u64 * TICK_US as u64, operator, &mut out);
        sum.tick(&outputs, &out);
        running += (outputs[0].supervisor.state == State::Running) as u32;
        for f in &out.0[0] {
            nodes.receive(f, &mut pending);
        }
        let powered = nodes.epos.powered();
        let setpoint = if powered { nodes.setpoint_rad_s() } else { 0.0 };
        assert!(scene.act(setpoint, powered, 0.0), "the simulated plant diverged at tick {k}");
        sense(k + 1, &mut scene, &mut nodes, &mut pending);
    }
    (bytes, sum, running, armed_at.unwrap_or(u32::MAX))
}

/// `artifact` signed by the test key (seed 7…7; a key no one trusts).
fn sign(artifact: &[u8]) -> Vec<u8> {
    let pair = ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new([7; 32]));
    let mut out = artifact.to_vec();
    out.resize(artifact.len() + exo_runtime::core::artifact::SIGNATURE_LEN, 0);
    let n = exo_runtime::core::artifact::append_signature(&mut out, artifact.len(), &pair.pk, |m| *pair.sk.sign(m, None))
        .expect("a decoded artifact signs");
    out.truncate(n);
    out
}

/// The replay the QEMU check runs, on the host; its telemetry stream into `telemetry`.
fn replay(g: &exo_runtime::CheckedGains, bytes: &[u8], telemetry: &mut Vec<u8>) -> Checksum {
    let rec = Recording::parse(bytes).expect("the recording just written parses");
    let bus = exo_runtime::bus::BusGains::check(g).expect("the QEMU check's artifact passes the bus's rules");
    let mut legs = [LegRuntime::new(bus, ControllerKind::Markovian), LegRuntime::new(bus, ControllerKind::Markovian)];
    let [left, right] = &mut legs;
    let mut runtime = Bilateral::new(g, [left, right]);
    let mut sum = Checksum::default();
    let mut out = Outgoing::default();
    for (k, tick) in rec.iter().enumerate() {
        let outputs = runtime.replay(k as u32, rec.tick_us, &tick, &mut out);
        sum.tick(&outputs, &out);
        for (leg, o) in outputs.iter().enumerate() {
            telemetry.extend_from_slice(&exo_firmware::telemetry::frame(&exo_firmware::telemetry::record(k as u32, leg as u8, o)));
        }
    }
    sum
}

//! The thin std shell around the core for a Linux controller (`exo-run`)
//! and its tests: a [`Port`] per leg (SocketCAN in `exo-run`, an in-process
//! bus in the tests), the per-tick [`Session`] (frames in → tick → frames
//! out, shutdown), the candump and telemetry logs and the loop-jitter
//! histogram. Clocks and sleeping stay in the binary: a session is driven
//! with the tick's time, so it runs the same against a simulated world.

pub mod jitter;
pub mod keys;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod linux;
pub mod logs;
pub mod mcap;
pub mod stream;

use crate::bus::canopen::{self, RawFrame};
use crate::bus::drive::{Link, FRAMES_PER_TICK};
use crate::bus::leg::LegRuntime;
use crate::core::control::ControllerKind;
use crate::core::gains::CheckedGains;
use crate::core::supervisor::{Operator, State};
use crate::core::tick::LegOutputs;
use logs::Logs;
use std::io;
use std::string::{String, ToString};
use std::vec::Vec;

/// What a port hands over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    Frame(RawFrame),
    /// The controller reports bus-off.
    BusOff,
}

/// One CAN interface, non-blocking.
pub trait Port {
    /// The next received frame or event, `None` when nothing is waiting.
    fn receive(&mut self) -> io::Result<Option<Received>>;
    fn send(&mut self, f: &RawFrame) -> io::Result<()>;
    /// The interface's name, for the logs.
    fn name(&self) -> &str;
}

/// Longest a shutdown waits for the drives to leave operation [µs].
const SHUTDOWN_TIMEOUT_US: u64 = 1_000_000;

/// What a session saw, for its summary.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Stats {
    pub ticks: u64,
    pub frames_in: u64,
    pub frames_out: u64,
    /// Bits on the wire both ways without stuffing ([`RawFrame::wire_bits`]).
    pub bits: u64,
    /// First time each leg's drive was in operation enabled [µs].
    pub enabled_at_us: Vec<Option<u64>>,
    /// Largest |setpoint| sent in an RPDO [rpm], and the artifact's limit.
    pub max_sent_rpm: u32,
    pub limit_rpm: u32,
    /// RPDOs whose setpoint exceeded the limit (must stay 0).
    pub over_limit: u64,
    /// The first drive fault or supervisor stop of each leg, described.
    pub first_fault: Vec<Option<String>>,
    /// The first drive fault of each leg (EMCY, lost heartbeat, bus-off, …),
    /// also when the supervisor had stopped the leg before.
    pub first_drive_fault: Vec<Option<String>>,
    /// Send errors (a full queue, a controller off the bus).
    pub send_errors: u64,
    /// Receive errors of each port (the interface went down); one is a bus-off for its leg.
    pub receive_errors: Vec<u64>,
}

/// One leg's controller and its bus.
/// The runtime on its buses, one tick at a time.
pub struct Session<'g> {
    gains: &'g CheckedGains,
    legs: Vec<LegRuntime>,
    dry_run: bool,
    stopping_since: Option<u64>,
    pub stats: Stats,
}

impl<'g> Session<'g> {
    /// A session for `legs` legs (one port each) with the controller `kind`.
    /// With `dry_run` the drives are configured and started but never enabled.
    pub fn new(gains: &'g CheckedGains, legs: usize, kind: ControllerKind, dry_run: bool) -> Self {
        let limit_rpm = canopen::rpm_setpoint(gains.limits.max_motor_velocity_rad_s, gains.limits.max_motor_velocity_rad_s).unsigned_abs();
        Self {
            gains,
            legs: (0..legs).map(|_| LegRuntime::new(gains, kind)).collect(),
            dry_run,
            stopping_since: None,
            stats: Stats {
                enabled_at_us: std::vec![None; legs],
                first_fault: std::vec![None; legs],
                first_drive_fault: std::vec![None; legs],
                receive_errors: std::vec![0; legs],
                limit_rpm,
                ..Stats::default()
            },
        }
    }

    /// One tick at `now_us` (monotonic, from the session's start): take what
    /// each port received, run each leg's tick with the operator's edges of
    /// this tick, send its frames. `late_us` (how late the loop woke) goes to
    /// the telemetry. Nothing here stops the loop: a port that fails to read
    /// is that leg's bus-off, a send error is counted, a log that fails is
    /// closed. A dry run never arms; a shutdown stops every leg.
    pub fn tick<P: Port>(&mut self, now_us: u64, late_us: u64, ports: &mut [P], logs: &mut Logs, operator: Operator) -> Vec<LegOutputs> {
        self.stats.ticks += 1;
        let stopping = self.stopping_since.is_some();
        let operator = Operator {
            arm: operator.arm && !self.dry_run && !stopping,
            stop: operator.stop || stopping,
            reset: operator.reset && !stopping,
        };
        let mut outputs = Vec::with_capacity(self.legs.len());
        for (i, (state, port)) in self.legs.iter_mut().zip(ports.iter_mut()).enumerate() {
            loop {
                match port.receive() {
                    Ok(Some(Received::Frame(f))) => {
                        self.stats.frames_in += 1;
                        self.stats.bits += f.wire_bits();
                        logs.frame(now_us, port.name(), &f);
                        state.receive(now_us, &f);
                    }
                    Ok(Some(Received::BusOff)) => state.bus_off(),
                    Ok(None) => break,
                    Err(e) => {
                        self.stats.receive_errors[i] += 1;
                        self.stats.first_drive_fault[i].get_or_insert_with(|| std::format!("{}: {e}", port.name()));
                        state.bus_off();
                        break;
                    }
                }
            }
            let mut frames = heapless::Vec::<RawFrame, FRAMES_PER_TICK>::new();
            let out = state.tick(self.gains, now_us, operator, &mut frames);
            let mut sent_rpm = 0;
            for f in &frames {
                if let Some((_, rpm)) = canopen::rpdo1_decode(f, state.bus.drive.node) {
                    sent_rpm = rpm;
                    self.stats.max_sent_rpm = self.stats.max_sent_rpm.max(sent_rpm.unsigned_abs());
                    self.stats.over_limit += (sent_rpm.unsigned_abs() > self.stats.limit_rpm) as u64;
                }
                match port.send(f) {
                    Ok(()) => {
                        self.stats.frames_out += 1;
                        self.stats.bits += f.wire_bits();
                        logs.frame(now_us, port.name(), f);
                    }
                    Err(_) => self.stats.send_errors += 1,
                }
            }
            if state.bus.drive.link() == Link::Running {
                self.stats.enabled_at_us[i].get_or_insert(now_us);
            }
            // Described once, when first seen: no text is made per tick.
            let drive_fault = state.bus.drive.fault();
            if let (Some(f), None) = (drive_fault, &self.stats.first_drive_fault[i]) {
                self.stats.first_drive_fault[i] = Some(f.to_string());
            }
            if self.stats.first_fault[i].is_none() {
                // In init the supervisor also names what it waits for: only a latched stop counts.
                // An operator's stop is not a fault.
                let stopped = matches!(out.supervisor.state, State::SafeStop | State::Fault);
                self.stats.first_fault[i] = match (drive_fault, out.supervisor.latched) {
                    (Some(f), _) => Some(f.to_string()),
                    (None, Some(crate::core::supervisor::Reason::OperatorStop)) => None,
                    (None, Some(reason)) if stopped => Some(std::format!("supervisor: {reason}")),
                    _ => None,
                };
            }
            logs.telemetry(now_us, late_us, i, &out, &state.bus.drive, sent_rpm);
            outputs.push(out);
        }
        outputs
    }

    /// Each leg's supervisor state and what it waits for or stopped on.
    pub fn states(&self) -> Vec<State> {
        self.legs.iter().map(|l| l.leg.state()).collect()
    }

    /// Begin the shutdown: from the next tick every drive is quick-stopped, then disabled.
    pub fn begin_shutdown(&mut self, now_us: u64) {
        self.stopping_since.get_or_insert(now_us);
    }

    pub fn stopping(&self) -> bool {
        self.stopping_since.is_some()
    }

    /// True once every drive has left operation (or the wait is over).
    pub fn shutdown_done(&self, now_us: u64) -> bool {
        let Some(since) = self.stopping_since else { return false };
        let settled = self.legs.iter().all(|l| canopen::is_disabled(l.bus.drive.state()) || l.bus.drive.faulted());
        (settled && now_us > since) || now_us.saturating_sub(since) > SHUTDOWN_TIMEOUT_US
    }

    /// The last frames: NMT reset communication to every drive (its
    /// heartbeat consumer off, so it does not fault once the runtime is gone).
    pub fn release<P: Port>(&mut self, now_us: u64, ports: &mut [P], logs: &mut Logs) {
        for (state, port) in self.legs.iter().zip(ports.iter_mut()) {
            let f = state.bus.drive.release();
            match port.send(&f) {
                Ok(()) => logs.frame(now_us, port.name(), &f),
                Err(_) => self.stats.send_errors += 1,
            }
        }
    }

    /// Each leg's drive link.
    pub fn links(&self) -> Vec<Link> {
        self.legs.iter().map(|l| l.bus.drive.link()).collect()
    }
}

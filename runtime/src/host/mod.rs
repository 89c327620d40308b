//! The thin std shell around the core for a Linux controller (`exo-run`)
//! and its tests: a [`Port`] per leg (SocketCAN in `exo-run`, an in-process
//! bus in the tests), the per-tick [`Session`] (frames in → tick → frames
//! out, shutdown, release), the records it hands its writers through
//! bounded lock-free queues ([`record`]), the writers themselves on their own
//! thread ([`logs`]: candump, telemetry CSV, MCAP, the live stream, the
//! console) and the loop-jitter histogram. Clocks and sleeping stay in the
//! binary: a session is driven with the tick's time, so it runs the same
//! against a simulated world. A tick of the session allocates nothing and
//! waits for nothing.

pub mod jitter;
pub mod keys;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod linux;
pub mod logs;
pub mod mcap;
pub mod operator;
pub mod record;
pub mod stream;

use crate::bus::canopen::{self, RawFrame};
use crate::bus::drive::{DriveFault, Link, StopOutcome, FRAMES_PER_TICK};
use crate::bus::leg::LegRuntime;
use crate::bus::BusGains;
use crate::core::control::ControllerKind;
use crate::core::gains::CheckedGains;
use crate::core::supervisor::{Operator, Reason, State};
use crate::core::tick::{LegOutputs, LEGS};
use core::fmt;
use record::{DriveView, Event, Record, Recorder, TickRecord};
use std::io;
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

/// Longest a shutdown waits for the drives' stops to settle [µs]: longer than
/// any confirmation a drive link waits for (its quick-stop ramp and
/// [`crate::bus::drive::STOP_CONFIRM_MARGIN_US`]).
const SHUTDOWN_TIMEOUT_US: u64 = 2_000_000;

/// A leg's first stop that was not the operator's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FirstFault {
    Drive(DriveFault),
    /// The leg's interface failed (taken as its bus-off).
    Port(io::ErrorKind),
    Supervisor(Reason),
}

impl fmt::Display for FirstFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Drive(d) => write!(f, "{d}"),
            Self::Port(k) => write!(f, "the interface failed ({k})"),
            Self::Supervisor(r) => write!(f, "supervisor: {r}"),
        }
    }
}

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
    /// The first drive fault or supervisor stop of each leg.
    pub first_fault: Vec<Option<FirstFault>>,
    /// The first drive fault of each leg (EMCY, lost heartbeat, bus-off, …),
    /// also when the supervisor had stopped the leg before.
    pub first_drive_fault: Vec<Option<FirstFault>>,
    /// How each leg's last stop ended, as its drive confirmed it or not.
    pub stop_outcomes: Vec<Option<StopOutcome>>,
    /// Send errors (a full queue, a controller off the bus).
    pub send_errors: u64,
    /// Receive errors of each port (the interface went down); one is a bus-off for its leg.
    pub receive_errors: Vec<u64>,
}

/// What each leg last reported, to tell what changed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Seen {
    state: Option<State>,
    latched: Option<Reason>,
    fault: Option<DriveFault>,
    outcome: Option<StopOutcome>,
}

/// The runtime on its buses, one tick at a time.
pub struct Session<'g> {
    gains: &'g CheckedGains,
    legs: Vec<LegRuntime>,
    seen: Vec<Seen>,
    dry_run: bool,
    stopping_since: Option<u64>,
    pub stats: Stats,
}

impl<'g> Session<'g> {
    /// A session for `legs` legs (one port each, at most [`LEGS`]) with the
    /// controller `kind`. With `dry_run` the drives are configured and
    /// started but never enabled.
    pub fn new(bus: BusGains<'g>, legs: usize, kind: ControllerKind, dry_run: bool) -> Self {
        let gains = bus.gains();
        let legs = legs.min(LEGS);
        let limit_rpm = canopen::rpm_setpoint(gains.limits.max_motor_velocity_rad_s, gains.limits.max_motor_velocity_rad_s).unsigned_abs();
        Self {
            gains,
            legs: (0..legs).map(|_| LegRuntime::new(bus, kind)).collect(),
            seen: std::vec![Seen::default(); legs],
            dry_run,
            stopping_since: None,
            stats: Stats {
                enabled_at_us: std::vec![None; legs],
                first_fault: std::vec![None; legs],
                first_drive_fault: std::vec![None; legs],
                stop_outcomes: std::vec![None; legs],
                receive_errors: std::vec![0; legs],
                limit_rpm,
                ..Stats::default()
            },
        }
    }

    /// One tick at `now_us` (monotonic, from the session's start): take what
    /// each port received, run each leg's tick with the operator's edges of
    /// this tick, send its frames, hand every frame, tick and event to `rec`.
    /// `late_us` (how late the loop woke) goes to the telemetry. Nothing here
    /// stops the loop: a port that fails to read is that leg's bus-off, a
    /// send error is counted. A dry run never arms; a shutdown stops every leg.
    pub fn tick<P: Port>(
        &mut self,
        now_us: u64,
        late_us: u64,
        ports: &mut [P],
        rec: &mut Recorder,
        operator: Operator,
    ) -> heapless::Vec<LegOutputs, LEGS> {
        self.stats.ticks += 1;
        let stopping = self.stopping_since.is_some();
        let operator = Operator {
            arm: operator.arm && !self.dry_run && !stopping,
            stop: operator.stop || stopping,
            reset: operator.reset && !stopping,
            lost: operator.lost,
        };
        let mut outputs = heapless::Vec::new();
        for (i, (leg, port)) in self.legs.iter_mut().zip(ports.iter_mut()).enumerate() {
            let index = i as u8;
            loop {
                match port.receive() {
                    Ok(Some(Received::Frame(f))) => {
                        self.stats.frames_in += 1;
                        self.stats.bits += f.wire_bits();
                        rec.record(Record::Frame { t_us: now_us, leg: index, frame: f });
                        leg.receive(now_us, &f);
                    }
                    Ok(Some(Received::BusOff)) => leg.bus_off(),
                    Ok(None) => break,
                    Err(e) => {
                        self.stats.receive_errors[i] += 1;
                        if self.stats.first_drive_fault[i].is_none() {
                            self.stats.first_drive_fault[i] = Some(FirstFault::Port(e.kind()));
                            rec.event(Event::PortFailed { t_us: now_us, leg: index, kind: e.kind() });
                        }
                        leg.bus_off();
                        break;
                    }
                }
            }
            let mut frames = heapless::Vec::<RawFrame, FRAMES_PER_TICK>::new();
            let out = leg.tick(self.gains, now_us, operator, &mut frames);
            let mut sent_rpm = 0;
            for f in &frames {
                if let Some((_, rpm)) = canopen::rpdo1_decode(f, leg.bus.drive.node) {
                    sent_rpm = rpm;
                    self.stats.max_sent_rpm = self.stats.max_sent_rpm.max(sent_rpm.unsigned_abs());
                    self.stats.over_limit += (sent_rpm.unsigned_abs() > self.stats.limit_rpm) as u64;
                }
                match port.send(f) {
                    Ok(()) => {
                        self.stats.frames_out += 1;
                        self.stats.bits += f.wire_bits();
                        rec.record(Record::Frame { t_us: now_us, leg: index, frame: *f });
                    }
                    Err(_) => self.stats.send_errors += 1,
                }
            }
            let drive = &leg.bus.drive;
            if drive.link() == Link::Running {
                self.stats.enabled_at_us[i].get_or_insert(now_us);
            }
            Self::note(&mut self.seen[i], &mut self.stats, i, now_us, &out, drive, rec);
            if rec.wants_records() {
                let view = DriveView { link: drive.link(), state: drive.state(), nmt: drive.nmt_state() };
                rec.record(Record::Tick(TickRecord { t_us: now_us, late_us, leg: index, outputs: out, drive: Some(view), sent_rpm }));
            }
            let _ = outputs.push(out);
        }
        outputs
    }

    /// What changed for leg `i` this tick, as events and in the summary.
    fn note(
        seen: &mut Seen,
        stats: &mut Stats,
        i: usize,
        now_us: u64,
        out: &LegOutputs,
        drive: &crate::bus::drive::Drive,
        rec: &mut Recorder,
    ) {
        let leg = i as u8;
        let (state, latched) = (out.supervisor.state, out.supervisor.latched);
        if seen.state != Some(state) || (seen.latched != latched && latched.is_some()) {
            rec.event(Event::State { t_us: now_us, leg, state, reason: latched });
        }
        let fault = drive.fault();
        if let (Some(f), true) = (fault, seen.fault != fault) {
            rec.event(Event::DriveFault { t_us: now_us, leg, fault: f });
            stats.first_drive_fault[i].get_or_insert(FirstFault::Drive(f));
        }
        let outcome = drive.stop_outcome();
        if let (Some(o), true) = (outcome, seen.outcome != outcome) {
            rec.event(Event::Stop { t_us: now_us, leg, outcome: o });
            stats.stop_outcomes[i] = Some(o);
        }
        if stats.first_fault[i].is_none() {
            // In init the supervisor also names what it waits for: only a
            // latched stop counts. An operator's stop is not a fault.
            let stopped = matches!(state, State::SafeStop | State::Fault);
            stats.first_fault[i] = match (fault, latched) {
                (Some(f), _) => Some(FirstFault::Drive(f)),
                (None, Some(Reason::OperatorStop)) => None,
                (None, Some(reason)) if stopped => Some(FirstFault::Supervisor(reason)),
                _ => None,
            };
        }
        *seen = Seen { state: Some(state), latched, fault, outcome };
    }

    /// Each leg's supervisor state.
    pub fn states(&self) -> heapless::Vec<State, LEGS> {
        self.legs.iter().map(|l| l.leg.state()).collect()
    }

    /// Begin the shutdown: from the next tick every drive is quick-stopped, then disabled.
    pub fn begin_shutdown(&mut self, now_us: u64) {
        self.stopping_since.get_or_insert(now_us);
    }

    pub fn stopping(&self) -> bool {
        self.stopping_since.is_some()
    }

    /// True once every drive's stop is settled (confirmed by its statusword,
    /// or left to its own watch) or the wait is over.
    pub fn shutdown_done(&self, now_us: u64) -> bool {
        let Some(since) = self.stopping_since else { return false };
        let settled = self.legs.iter().all(|l| l.bus.drive.stop_settled());
        (settled && now_us > since) || now_us.saturating_sub(since) > SHUTDOWN_TIMEOUT_US
    }

    /// Release every drive (see [`crate::bus::drive::Drive::begin_release`]);
    /// the ticks that follow send what it takes, until [`Session::released`].
    pub fn begin_release(&mut self, now_us: u64) {
        for l in &mut self.legs {
            l.bus.drive.begin_release(now_us);
        }
    }

    /// Every drive is released.
    pub fn released(&self) -> bool {
        self.legs.iter().all(|l| l.bus.drive.released())
    }

    /// Each leg's drive link.
    pub fn links(&self) -> heapless::Vec<Link, LEGS> {
        self.legs.iter().map(|l| l.bus.drive.link()).collect()
    }

    /// Each leg's drive, as the runtime sees it.
    pub fn drives(&self) -> impl Iterator<Item = &crate::bus::drive::Drive> {
        self.legs.iter().map(|l| &l.bus.drive)
    }
}

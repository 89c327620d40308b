//! The session's writers, on their own thread: the candump log (what
//! `candump -L` writes and `canplayer`, python-can and cantools read:
//! `(seconds.micros) iface ID#DATA`, id in 3 hex digits), the telemetry CSV
//! (one row per leg and tick, the columns of [`TELEMETRY_HEADER`]), the MCAP
//! log, the live UDP stream and the operator's console. They take what the
//! loop hands over through [`super::record`]; none of them can make the loop
//! wait. A log that fails to write (a full disk) is closed with a message and
//! the rest go on.

use super::mcap::{CanFrameMessage, EventMessage, McapLog, TelemetryMessage};
use super::record::{ChannelLoss, Command, Event, Origin, Receiver, Record, TickRecord};
use super::stream::UdpStream;
use crate::bus::canopen::{DriveState, RawFrame};
use crate::bus::drive::{nmt_words, Link};
use crate::core::supervisor::State;
use std::boxed::Box;
use std::io::{self, Write};
use std::string::{String, ToString};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::vec::Vec;

/// Telemetry columns, in order (units in the names):
/// `t_s` tick time since start; `late_us` how late the loop woke;
/// `leg` 0 left, 1 right; `supervisor` init/ready/arming/running/safe-stop/fault;
/// `reason` the latched reason's name (`stale/foot_imu`, `operator_stop`, …) or empty;
/// `drive_link` boot/configuring/disabled/enabling/running/stopping/faulted/resetting/releasing/released;
/// `drive_state` the CiA 402 state (`operation_enabled`, `switch_on_disabled`, …);
/// `phase` gait phase index (0 LR … 4 TSw); knee angle and velocity (IMU estimate);
/// `tau_i_nm` interaction torque, `tau_r_nm` SEA torque, `tau_r_desired_nm` eq. (18);
/// `motor_velocity_rad_s` measured; `command_rad_s` the tick's command;
/// `sent_rpm` the setpoint the RPDO carried (0 when not running).
pub const TELEMETRY_HEADER: &str = "t_s,late_us,leg,supervisor,reason,drive_link,drive_state,phase,knee_angle_rad,knee_velocity_rad_s,tau_i_nm,tau_r_nm,tau_r_desired_nm,motor_velocity_rad_s,command_rad_s,sent_rpm";

/// A writer that can move to the writers' thread.
pub type Sink = Box<dyn Write + Send>;

/// Everything the records and events go to; any part may be off.
pub struct Writers {
    candump: Option<Sink>,
    telemetry: Option<Sink>,
    mcap: Option<McapLog<std::fs::File>>,
    stream: Option<UdpStream>,
    /// Events, as lines for a person (`prefix: …`).
    console: Option<Sink>,
    /// Set when a write to the console failed (the loop's shell quits on it).
    console_lost: Arc<AtomicBool>,
    prefix: &'static str,
    /// Each leg's interface, for the candump lines.
    ifaces: Vec<String>,
    /// Wall-clock time of the session's start [µs since the epoch], for candump stamps.
    epoch_us: u64,
    /// Why a log was closed, for the summary; the first `reported_failures`
    /// are on the console already.
    pub failures: Vec<String>,
    reported_failures: usize,
}

/// Write with `write`; on an error close the log and keep the reason.
fn write_or_close(log: &mut Option<Sink>, what: &str, failures: &mut Vec<String>, write: impl FnOnce(&mut dyn Write) -> io::Result<()>) {
    if let Some(w) = log.as_mut() {
        if let Err(e) = write(w.as_mut()) {
            failures.push(std::format!("the {what} log stopped: {e}"));
            *log = None;
        }
    }
}

impl Writers {
    /// Writers for legs on `ifaces`; the telemetry CSV starts with its header.
    pub fn new(candump: Option<Sink>, telemetry: Option<Sink>, ifaces: Vec<String>, epoch_us: u64) -> io::Result<Self> {
        let mut w = Self {
            candump,
            telemetry,
            mcap: None,
            stream: None,
            console: None,
            console_lost: Arc::default(),
            prefix: "",
            ifaces,
            epoch_us,
            failures: Vec::new(),
            reported_failures: 0,
        };
        if let Some(t) = w.telemetry.as_mut() {
            writeln!(t, "{TELEMETRY_HEADER}")?;
        }
        Ok(w)
    }

    /// Also write an MCAP log to `file` (its header is written and flushed
    /// now, so an unwritable file is refused before the session starts).
    pub fn with_mcap(mut self, file: std::fs::File) -> io::Result<Self> {
        self.mcap = Some(super::mcap::McapLog::new(file).map_err(io::Error::other)?);
        Ok(self)
    }

    /// Also stream the telemetry live.
    pub fn with_stream(mut self, stream: UdpStream) -> Self {
        self.stream = Some(stream);
        self
    }

    /// A flag set once a write to the console failed.
    pub fn console_lost(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.console_lost)
    }

    /// Also print the events as lines `prefix: …` to `console`.
    pub fn with_console(mut self, console: Sink, prefix: &'static str) -> Self {
        self.console = Some(console);
        self.prefix = prefix;
        self
    }

    /// Take everything waiting in the queues; true if anything was taken.
    pub fn drain(&mut self, rx: &mut Receiver) -> bool {
        let mut any = false;
        while let Ok(e) = rx.events.pop() {
            self.event(&e);
            any = true;
        }
        while let Ok(r) = rx.records.pop() {
            match r {
                Record::Frame { t_us, leg, frame } => self.frame(t_us, leg, &frame),
                Record::Tick(t) => self.tick(&t),
            }
            any = true;
        }
        any
    }

    /// Run on a thread of their own until the loop's end of the queues is
    /// gone and everything is written, then close the logs.
    pub fn spawn(mut self, mut rx: Receiver) -> std::thread::JoinHandle<Self> {
        std::thread::spawn(move || {
            loop {
                let finished = rx.finished();
                if !self.drain(&mut rx) {
                    if finished {
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
            }
            self.finish();
            self
        })
    }

    /// Flush every log and write the MCAP summary.
    pub fn finish(&mut self) {
        write_or_close(&mut self.candump, "candump", &mut self.failures, |w| w.flush());
        write_or_close(&mut self.telemetry, "telemetry", &mut self.failures, |w| w.flush());
        if let Some(m) = self.mcap.take() {
            if let Err(e) = m.finish() {
                self.failures.push(std::format!("the MCAP log could not be finished: {e}"));
            }
        }
        self.report_failures();
    }

    /// The stream's figures: (sent, dropped).
    pub fn stream_counts(&self) -> Option<(u64, u64)> {
        self.stream.as_ref().map(|s| (s.sent, s.dropped))
    }

    fn say(&mut self, line: core::fmt::Arguments<'_>) {
        if let Some(c) = self.console.as_mut() {
            // A console that went away (a closed pipe) never panics the
            // writer: it is closed and the flag tells the loop's shell.
            if writeln!(c, "{}: {line}", self.prefix).and_then(|()| c.flush()).is_err() {
                self.console = None;
                self.console_lost.store(true, Ordering::Relaxed);
            }
        }
    }

    /// Print log failures once, as they happen.
    fn report_failures(&mut self) {
        let n = self.failures.len();
        for i in self.reported_failures..n {
            let f = self.failures[i].clone();
            self.say(format_args!("{f}; the run goes on, and the exit status will say the log is incomplete"));
        }
        self.reported_failures = n;
    }

    fn iface(&self, leg: u8) -> &str {
        self.ifaces.get(leg as usize).map_or("can?", String::as_str)
    }

    /// One frame, at `t_us` after the start.
    fn frame(&mut self, t_us: u64, leg: u8, f: &RawFrame) {
        if self.candump.is_some() {
            let line = candump_line(self.epoch_us + t_us, self.iface(leg), f);
            write_or_close(&mut self.candump, "candump", &mut self.failures, |w| writeln!(w, "{line}"));
        }
        if self.mcap.is_some() {
            let message = CanFrameMessage {
                t_s: t_us as f64 * 1e-6,
                iface: self.iface(leg).into(),
                id: f.id,
                data: super::mcap::hex_data(f.bytes()),
            };
            if let Some(Err(e)) = self.mcap.as_mut().map(|m| m.frame(&message)) {
                self.failures.push(std::format!("the MCAP log stopped: {e}"));
                self.mcap = None;
            }
        }
        self.report_failures();
    }

    /// One leg's tick.
    fn tick(&mut self, t: &TickRecord) {
        if self.mcap.is_some() || self.stream.is_some() {
            let m = telemetry_message(t.t_us, t.leg as usize, &t.outputs, t.drive.as_ref(), None);
            if let Some(log) = self.mcap.as_mut() {
                if let Err(e) = log.telemetry(&m) {
                    self.failures.push(std::format!("the MCAP log stopped: {e}"));
                    self.mcap = None;
                }
            }
            if let Some(s) = self.stream.as_mut() {
                if s.due(t.t_us, t.leg) {
                    s.send(&[m]);
                }
            }
        }
        if self.telemetry.is_some() {
            let o = &t.outputs;
            let tel = &o.telemetry;
            let reason = o.supervisor.latched.map_or("", |r| r.name());
            let (link, state) = t.drive.map_or(("", ""), |d| (link_name(d.link), drive_state_name(d.state)));
            let row = std::format!(
                "{:.3},{},{},{},{reason},{link},{state},{},{:.5},{:.5},{:.4},{:.4},{:.4},{:.3},{:.3},{}",
                t.t_us as f64 * 1e-6,
                t.late_us,
                t.leg,
                state_name(o.supervisor.state),
                tel.gait.phase.index(),
                tel.knee_angle,
                tel.knee_velocity,
                tel.measured.tau_i,
                tel.measured.tau_r,
                tel.control.tau_r_desired,
                tel.measured.motor_velocity,
                o.command,
                t.sent_rpm,
            );
            write_or_close(&mut self.telemetry, "telemetry", &mut self.failures, |w| writeln!(w, "{row}"));
        }
        self.report_failures();
    }

    /// One event: a line for the person at the console, and the same words in the MCAP log.
    fn event(&mut self, e: &Event) {
        let (t_us, leg, kind, text) = event_words(e, |leg| self.iface(leg).to_string());
        self.say(format_args!("{text}"));
        if self.mcap.is_some() {
            let message = EventMessage { t_s: t_us as f64 * 1e-6, leg, kind, text };
            if let Some(Err(e)) = self.mcap.as_mut().map(|m| m.event(&message)) {
                self.failures.push(std::format!("the MCAP log stopped: {e}"));
                self.mcap = None;
            }
        }
        self.report_failures();
    }
}

/// An event's time, leg, kind (as `/events` names it) and words; `iface`
/// names a leg's CAN interface.
fn event_words(e: &Event, iface: impl Fn(u8) -> String) -> (u64, Option<u8>, &'static str, String) {
    let s = |t_us: u64| t_us as f64 * 1e-6;
    match *e {
        Event::State { t_us, leg, state, reason } => {
            let text = match reason {
                Some(r) => std::format!("leg {leg} at {:.3} s: {}: {r} ({})", s(t_us), state_name(state), r.name()),
                None => std::format!("leg {leg} at {:.3} s: {}", s(t_us), state_name(state)),
            };
            (t_us, Some(leg), "state", text)
        }
        Event::DriveFault { t_us, leg, fault } => {
            (t_us, Some(leg), "drive_fault", std::format!("leg {leg} at {:.3} s: drive fault: {fault}", s(t_us)))
        }
        Event::Stop { t_us, leg, outcome } => (t_us, Some(leg), "stop", std::format!("leg {leg} at {:.3} s: {outcome}", s(t_us))),
        Event::PortFailed { t_us, leg, kind } => (
            t_us,
            Some(leg),
            "port_failed",
            std::format!("leg {leg} at {:.3} s: the interface {} failed ({kind}): taken as a bus-off", s(t_us), iface(leg)),
        ),
        Event::Operator { t_us, command, origin } => {
            let what = match command {
                Command::Arm => "arm",
                Command::Stop => "stop",
                Command::Reset => "reset",
                Command::Quit => "quit: quick stop, then disable",
            };
            let text = match origin {
                Origin::Terminal => std::format!("{what} at {:.3} s (operator)", s(t_us)),
                Origin::Signal(n) => std::format!("{what} at {:.3} s (signal {n})", s(t_us)),
                Origin::ConsoleLost => std::format!("{what} at {:.3} s (the console failed)", s(t_us)),
            };
            (t_us, None, "operator", text)
        }
        Event::ArmRefused { t_us, leg, state } => (
            t_us,
            Some(leg),
            "arm_refused",
            std::format!("not armed: leg {leg} is {} (every leg must be ready; a latched stop needs `reset` first)", state_name(state)),
        ),
        Event::ChannelLost { t_us, why } => {
            let cause = match why {
                ChannelLoss::EndOfInput => "ended".to_string(),
                ChannelLoss::ReadError(k) => std::format!("failed ({k})"),
            };
            let text = std::format!(
                "the operator's input {cause} at {:.3} s: nobody can stop the legs from here, so they are stopped; quit with SIGINT or SIGTERM",
                s(t_us)
            );
            (t_us, None, "channel_lost", text)
        }
        Event::Overrun { t_us, interval_us } => (
            t_us,
            None,
            "overrun",
            std::format!("at {:.3} s: a tick came {:.1} ms after the one before", s(t_us), interval_us as f64 * 1e-3),
        ),
    }
}

/// A leg's tick as a telemetry message (MCAP, the live stream); `drive`
/// when the tick ran over a bus, `true_phase` from the simulator.
pub fn telemetry_message(
    t_us: u64,
    leg: usize,
    out: &crate::core::tick::LegOutputs,
    drive: Option<&super::record::DriveView>,
    true_phase: Option<u8>,
) -> TelemetryMessage {
    let t = &out.telemetry;
    TelemetryMessage {
        t_s: t_us as f64 * 1e-6,
        leg: leg as u8,
        supervisor: state_name(out.supervisor.state),
        reason: out.supervisor.latched.map(|r| r.name().to_string()).unwrap_or_default(),
        drive_link: drive.map_or("", |d| link_name(d.link)),
        drive_state: drive.map(|d| drive_state_name(d.state).to_string()).unwrap_or_default(),
        phase: t.gait.phase.index() as u8,
        mode: t.mode,
        true_phase,
        knee_angle_rad: t.knee_angle,
        knee_velocity_rad_s: t.knee_velocity,
        tau_i_nm: t.measured.tau_i,
        tau_r_nm: t.measured.tau_r,
        tau_r_desired_nm: Some(t.control.tau_r_desired),
        tau_r_predicted_nm: Some(t.control.predicted),
        tau_r_repetitive_nm: Some(t.control.repetitive),
        motor_velocity_rad_s: t.measured.motor_velocity,
        command_rad_s: out.command,
        link_velocity_rad_s: t.measured.dphi_r,
        imu_gravity_residual_rad: Some(t.imu_gravity_residual),
        knee_drift_rad: Some(t.knee_drift),
    }
}

/// The drive link's name in the logs.
pub fn link_name(link: Link) -> &'static str {
    match link {
        Link::Boot { .. } => "boot",
        Link::Configuring { .. } => "configuring",
        Link::Disabled => "disabled",
        Link::Enabling { .. } => "enabling",
        Link::Running => "running",
        Link::Stopping { .. } => "stopping",
        Link::Faulted(_) => "faulted",
        Link::Resetting { .. } => "resetting",
        Link::Releasing { .. } => "releasing",
        Link::Released => "released",
    }
}

/// The CiA 402 state's name in the logs.
pub fn drive_state_name(state: DriveState) -> &'static str {
    match state {
        DriveState::NotReadyToSwitchOn => "not_ready_to_switch_on",
        DriveState::SwitchOnDisabled => "switch_on_disabled",
        DriveState::ReadyToSwitchOn => "ready_to_switch_on",
        DriveState::SwitchedOn => "switched_on",
        DriveState::OperationEnabled => "operation_enabled",
        DriveState::QuickStopActive => "quick_stop_active",
        DriveState::FaultReactionActive => "fault_reaction_active",
        DriveState::Fault => "fault",
    }
}

/// The NMT state in the logs (CiA 301's words).
pub fn nmt_name(state: Option<crate::bus::canopen::NmtState>) -> &'static str {
    state.map_or("unknown", nmt_words)
}

/// The supervisor state's name in the logs.
pub fn state_name(state: State) -> &'static str {
    match state {
        State::Init => "init",
        State::Ready => "ready",
        State::Arming => "arming",
        State::Running => "running",
        State::SafeStop => "safe-stop",
        State::Fault => "fault",
    }
}

/// `(1702582343.123456) can0 201#0F00E8030000`: candump -L's line.
pub fn candump_line(epoch_us: u64, iface: &str, f: &RawFrame) -> String {
    use core::fmt::Write as _;
    let mut s = std::format!("({}.{:06}) {iface} {:03X}#", epoch_us / 1_000_000, epoch_us % 1_000_000, f.id);
    for b in f.bytes() {
        let _ = write!(s, "{b:02X}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candump_lines_have_the_l_format() {
        let f = RawFrame::new(0x201, &[0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00]).unwrap();
        assert_eq!(candump_line(1_702_582_343_000_042, "can0", &f), "(1702582343.000042) can0 201#0F00E8030000");
        assert_eq!(candump_line(5, "vcan0", &RawFrame::new(0x080, &[]).unwrap()), "(0.000005) vcan0 080#");
    }
}

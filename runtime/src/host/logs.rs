//! The session's logs: every frame in candump `-L` format (what `candump -L`
//! writes and `canplayer`, python-can and cantools read:
//! `(seconds.micros) iface ID#DATA`, id in 3 hex digits), and one telemetry
//! CSV row per leg and tick with the columns of [`TELEMETRY_HEADER`].

use crate::bus::canopen::RawFrame;
use crate::bus::drive::{Drive, Link};
use crate::core::supervisor::State;
use crate::core::tick::LegOutputs;
use std::boxed::Box;
use std::io::{self, Write};
use std::string::String;
use std::vec::Vec;

/// Telemetry columns, in order (units in the names):
/// `t_s` tick time since start; `late_us` how late the loop woke;
/// `leg` 0 left, 1 right; `supervisor` init/ready/arming/running/safe-stop/fault; `reason` latched reason or empty;
/// `drive_link` boot/configuring/disabled/enabling/running/stopping/faulted/resetting; `drive_state` CiA 402 state;
/// `phase` gait phase index (0 LR … 4 TSw); knee angle and velocity (IMU estimate);
/// `tau_i_nm` interaction torque, `tau_r_nm` SEA torque, `tau_r_desired_nm` eq. (18);
/// `motor_velocity_rad_s` measured; `command_rad_s` the tick's command;
/// `sent_rpm` the setpoint the RPDO carried (0 when not running).
pub const TELEMETRY_HEADER: &str = "t_s,late_us,leg,supervisor,reason,drive_link,drive_state,phase,knee_angle_rad,knee_velocity_rad_s,tau_i_nm,tau_r_nm,tau_r_desired_nm,motor_velocity_rad_s,command_rad_s,sent_rpm";

/// Where the logs go; either may be off. A log that fails to write (a full
/// disk) is closed with a message and the session runs on: losing a log
/// must not stop the controller mid-stride.
pub struct Logs {
    candump: Option<Box<dyn Write>>,
    telemetry: Option<Box<dyn Write>>,
    /// The same telemetry and frames as MCAP (Foxglove, PlotJuggler).
    mcap: Option<super::mcap::McapLog<std::fs::File>>,
    /// Wall-clock time of the session's start [µs since the epoch], for candump stamps.
    epoch_us: u64,
    /// Why a log was closed, for the summary.
    pub failures: Vec<String>,
}

/// Write with `write`; on an error close the log and keep the reason.
fn write_or_close(
    log: &mut Option<Box<dyn Write>>,
    what: &str,
    failures: &mut Vec<String>,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) {
    if let Some(w) = log.as_mut() {
        if let Err(e) = write(w.as_mut()) {
            failures.push(std::format!("the {what} log stopped: {e}"));
            *log = None;
        }
    }
}

impl Logs {
    pub fn new(candump: Option<Box<dyn Write>>, telemetry: Option<Box<dyn Write>>, epoch_us: u64) -> io::Result<Self> {
        let mut logs = Self { candump, telemetry, mcap: None, epoch_us, failures: Vec::new() };
        if let Some(t) = logs.telemetry.as_mut() {
            writeln!(t, "{TELEMETRY_HEADER}")?;
        }
        Ok(logs)
    }

    /// No logs.
    pub fn none() -> Self {
        Self { candump: None, telemetry: None, mcap: None, epoch_us: 0, failures: Vec::new() }
    }

    /// Also write an MCAP log to `file`.
    pub fn with_mcap(mut self, file: std::fs::File) -> io::Result<Self> {
        self.mcap = Some(super::mcap::McapLog::new(file).map_err(io::Error::other)?);
        Ok(self)
    }

    /// Write to the MCAP log; on an error close it and keep the reason.
    fn mcap_or_close(&mut self, write: impl FnOnce(&mut super::mcap::McapLog<std::fs::File>) -> Result<(), super::mcap::McapError>) {
        if let Some(m) = self.mcap.as_mut() {
            if let Err(e) = write(m) {
                self.failures.push(std::format!("the MCAP log stopped: {e}"));
                self.mcap = None;
            }
        }
    }

    /// Close the MCAP log (its summary and index written).
    pub fn finish(&mut self) {
        if let Some(m) = self.mcap.take() {
            if let Err(e) = m.finish() {
                self.failures.push(std::format!("the MCAP log could not be finished: {e}"));
            }
        }
    }

    /// One frame, at `now_us` after the start.
    pub fn frame(&mut self, now_us: u64, iface: &str, f: &RawFrame) {
        if self.candump.is_some() {
            let line = candump_line(self.epoch_us + now_us, iface, f);
            write_or_close(&mut self.candump, "candump", &mut self.failures, |w| writeln!(w, "{line}"));
        }
        if self.mcap.is_some() {
            let m = super::mcap::CanFrameMessage {
                t_s: now_us as f64 * 1e-6,
                iface: iface.into(),
                id: f.id,
                data: super::mcap::hex_data(f.bytes()),
            };
            self.mcap_or_close(|log| log.frame(&m));
        }
    }

    /// One leg's tick.
    pub fn telemetry(&mut self, now_us: u64, late_us: u64, leg: usize, out: &LegOutputs, drive: &Drive, sent_rpm: i32) {
        if self.mcap.is_some() {
            let m = telemetry_message(now_us, leg, out, Some(drive), None);
            self.mcap_or_close(|log| log.telemetry(&m));
        }
        if self.telemetry.is_none() {
            return;
        }
        let t = &out.telemetry;
        let reason = out.supervisor.latched.map(|r| std::format!("{r:?}")).unwrap_or_default();
        let link = link_name(drive.link());
        let state = state_name(out.supervisor.state);
        let row = std::format!(
            "{:.3},{late_us},{leg},{state},{reason},{link},{:?},{},{:.5},{:.5},{:.4},{:.4},{:.4},{:.3},{:.3},{sent_rpm}",
            now_us as f64 * 1e-6,
            drive.state(),
            t.gait.phase.index(),
            t.knee_angle,
            t.knee_velocity,
            t.measured.tau_i,
            t.measured.tau_r,
            t.control.tau_r_desired,
            t.measured.motor_velocity,
            out.command,
        );
        write_or_close(&mut self.telemetry, "telemetry", &mut self.failures, |w| writeln!(w, "{row}"));
    }

    pub fn flush(&mut self) {
        write_or_close(&mut self.candump, "candump", &mut self.failures, |w| w.flush());
        write_or_close(&mut self.telemetry, "telemetry", &mut self.failures, |w| w.flush());
    }
}

/// A leg's tick as a telemetry message (MCAP, the live stream); `drive`
/// when the tick ran over a bus, `true_phase` from the simulator.
pub fn telemetry_message(
    now_us: u64,
    leg: usize,
    out: &LegOutputs,
    drive: Option<&Drive>,
    true_phase: Option<u8>,
) -> super::mcap::TelemetryMessage {
    let t = &out.telemetry;
    super::mcap::TelemetryMessage {
        t_s: now_us as f64 * 1e-6,
        leg: leg as u8,
        supervisor: state_name(out.supervisor.state),
        reason: out.supervisor.latched.map(|r| std::format!("{r:?}")).unwrap_or_default(),
        drive_link: drive.map_or("", |d| link_name(d.link())),
        drive_state: drive.map(|d| std::format!("{:?}", d.state())).unwrap_or_default(),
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
    }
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
pub fn candump_line(epoch_us: u64, iface: &str, f: &RawFrame) -> std::string::String {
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

//! Telemetry and CAN frames as MCAP (mcap.dev), the log format Foxglove and
//! PlotJuggler open: JSON messages with JSON Schemas, no plugin needed.
//!
//! Channels:
//! - `/telemetry` (schema `exo.Telemetry`): one message per leg and tick,
//!   [`TelemetryMessage`];
//! - `/can` (schema `exo.CanFrame`): every frame sent and received, [`CanFrameMessage`];
//! - `/events` (schema `exo.Event`): what the console told the operator, in
//!   order (state changes with their reasons, the operator's commands, drive
//!   faults, how each stop ended, overruns), [`EventMessage`].
//!
//! exo-run writes it (`--mcap`), and the lab for simulated runs; the live
//! UDP stream sends the same telemetry messages ([`crate::host::stream`]).

use serde::Serialize;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::string::String;
use std::vec::Vec;

/// One leg's tick. Fields in SI units as named; `true_phase` only from the simulator.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TelemetryMessage {
    pub t_s: f64,
    pub leg: u8,
    pub supervisor: &'static str,
    /// The latched reason, or empty.
    pub reason: String,
    /// The drive link's state and the drive's CiA 402 state (empty in the simulator without a bus).
    pub drive_link: &'static str,
    pub drive_state: String,
    /// The detected gait phase (0 LR … 4 TSW) and the mode the controller used.
    pub phase: u8,
    pub mode: u8,
    /// The simulated wearer's true phase.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub true_phase: Option<u8>,
    pub knee_angle_rad: f32,
    pub knee_velocity_rad_s: f32,
    pub tau_i_nm: f32,
    pub tau_r_nm: f32,
    /// The cascade's SEA torque demand (none in the world's own log, exo-nodes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau_r_desired_nm: Option<f32>,
    /// Its learnt terms: the gait predictor's feed-forward and the
    /// repetitive correction (none where `tau_r_desired_nm` is none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau_r_predicted_nm: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau_r_repetitive_nm: Option<f32>,
    pub motor_velocity_rad_s: f32,
    pub command_rad_s: f32,
    pub link_velocity_rad_s: f32,
    /// Each IMU's gravity residual (thigh, shank, foot): how far the
    /// estimator's own average of gravity leans from the vertical, its
    /// health (none in the world's own log, exo-nodes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_gravity_residual_rad: Option<[f32; 3]>,
    /// The knee drift check's value: the gyros' knee against the robot's knee [rad].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub knee_drift_rad: Option<f32>,
}

/// One CAN frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CanFrameMessage {
    pub t_s: f64,
    pub iface: String,
    pub id: u16,
    /// The data bytes as hex, e.g. `0F00E8030000`.
    pub data: String,
}

/// One line the console printed, as it printed it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventMessage {
    pub t_s: f64,
    /// The leg it is about; none for the operator's commands and the loop's own events.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub leg: Option<u8>,
    /// What kind of event: `state`, `drive_fault`, `stop`, `port_failed`,
    /// `operator`, `arm_refused`, `channel_lost`, `overrun`.
    pub kind: &'static str,
    /// The words.
    pub text: String,
}

const TELEMETRY_SCHEMA: &str = r#"{"title":"exo.Telemetry","type":"object","properties":{
"t_s":{"type":"number"},"leg":{"type":"integer"},"supervisor":{"type":"string"},"reason":{"type":"string"},
"drive_link":{"type":"string"},"drive_state":{"type":"string"},"phase":{"type":"integer"},"mode":{"type":"integer"},
"true_phase":{"type":"integer"},"knee_angle_rad":{"type":"number"},"knee_velocity_rad_s":{"type":"number"},
"tau_i_nm":{"type":"number"},"tau_r_nm":{"type":"number"},"tau_r_desired_nm":{"type":"number"},
"tau_r_predicted_nm":{"type":"number"},"tau_r_repetitive_nm":{"type":"number"},
"motor_velocity_rad_s":{"type":"number"},"command_rad_s":{"type":"number"},"link_velocity_rad_s":{"type":"number"},
"imu_gravity_residual_rad":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},
"knee_drift_rad":{"type":"number"}},
"required":["t_s","leg","supervisor","reason","drive_link","drive_state","phase","mode","knee_angle_rad",
"knee_velocity_rad_s","tau_i_nm","tau_r_nm","motor_velocity_rad_s","command_rad_s","link_velocity_rad_s"]}"#;

const CAN_SCHEMA: &str = r#"{"title":"exo.CanFrame","type":"object","properties":{
"t_s":{"type":"number"},"iface":{"type":"string"},"id":{"type":"integer"},"data":{"type":"string"}},
"required":["t_s","iface","id","data"]}"#;

const EVENT_SCHEMA: &str = r#"{"title":"exo.Event","type":"object","properties":{
"t_s":{"type":"number"},"leg":{"type":"integer"},"kind":{"type":"string"},"text":{"type":"string"}},
"required":["t_s","kind","text"]}"#;

/// An MCAP file being written.
///
/// mcap 0.24's `Writer` finishes the file when dropped, and panics doing so
/// once a write to the file has failed (`finish_chunk` expects the inner
/// writer the failed write took). A log whose file failed, a full disk or
/// `/dev/full`, is therefore forgotten, not dropped: its error is returned
/// once, every later write returns an error, and the process never panics
/// over a log. Forgetting leaks the file's buffer and descriptor, once.
pub struct McapLog<W: Write + Seek> {
    /// None once a write failed.
    writer: Option<mcap::Writer<BufWriter<W>>>,
    telemetry: u16,
    can: u16,
    events: u16,
    sequence: u32,
}

/// Why an MCAP log failed; for a failed write, the system's reason (mcap's
/// own text for it hides the cause: "I/O error from writing, ...").
#[derive(Debug)]
pub struct McapError(mcap::McapError);

impl From<mcap::McapError> for McapError {
    fn from(e: mcap::McapError) -> Self {
        Self(e)
    }
}

impl core::fmt::Display for McapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match &self.0 {
            mcap::McapError::Io(e) => write!(f, "{e}"),
            e => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for McapError {}

/// The error of every write after one failed.
fn failed_before() -> McapError {
    McapError(mcap::McapError::Io(std::io::Error::other("an earlier write to this MCAP file failed")))
}

impl<W: Write + Seek> McapLog<W> {
    /// Start the file: header, schemas and channels.
    pub fn new(out: W) -> Result<Self, McapError> {
        let mut writer = mcap::WriteOptions::new().compression(None).profile("").create(BufWriter::new(out))?;
        let mut channels = || -> Result<[u16; 3], McapError> {
            let meta = BTreeMap::new();
            let ts = writer.add_schema("exo.Telemetry", "jsonschema", TELEMETRY_SCHEMA.as_bytes())?;
            let cs = writer.add_schema("exo.CanFrame", "jsonschema", CAN_SCHEMA.as_bytes())?;
            let es = writer.add_schema("exo.Event", "jsonschema", EVENT_SCHEMA.as_bytes())?;
            Ok([
                writer.add_channel(ts, "/telemetry", "json", &meta)?,
                writer.add_channel(cs, "/can", "json", &meta)?,
                writer.add_channel(es, "/events", "json", &meta)?,
            ])
        };
        match channels() {
            Ok([telemetry, can, events]) => Ok(Self { writer: Some(writer), telemetry, can, events, sequence: 0 }),
            Err(e) => {
                std::mem::forget(writer);
                Err(e)
            }
        }
    }

    /// `f` on the writer; a failure forgets it (see [`McapLog`]).
    fn with_writer<T>(&mut self, f: impl FnOnce(&mut mcap::Writer<BufWriter<W>>) -> Result<T, McapError>) -> Result<T, McapError> {
        let writer = self.writer.as_mut().ok_or_else(failed_before)?;
        let r = f(writer);
        if r.is_err() {
            std::mem::forget(self.writer.take());
        }
        r
    }

    fn write(&mut self, channel: u16, t_s: f64, json: &[u8]) -> Result<(), McapError> {
        self.sequence = self.sequence.wrapping_add(1);
        let ns = (t_s.max(0.0) * 1e9).round() as u64;
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.with_writer(|w| Ok(w.write_to_known_channel(&header, json)?))
    }

    pub fn telemetry(&mut self, m: &TelemetryMessage) -> Result<(), McapError> {
        let json = serde_json::to_vec(m).unwrap_or_default();
        self.write(self.telemetry, m.t_s, &json)
    }

    pub fn frame(&mut self, m: &CanFrameMessage) -> Result<(), McapError> {
        let json = serde_json::to_vec(m).unwrap_or_default();
        self.write(self.can, m.t_s, &json)
    }

    pub fn event(&mut self, m: &EventMessage) -> Result<(), McapError> {
        let json = serde_json::to_vec(m).unwrap_or_default();
        self.write(self.events, m.t_s, &json)
    }

    /// Write the summary and index; the file is complete.
    pub fn finish(mut self) -> Result<(), McapError> {
        self.with_writer(|w| Ok(w.finish().map(|_| ())?))
    }
}

/// Hex of frame data.
pub fn hex_data(bytes: &[u8]) -> String {
    use core::fmt::Write as _;
    let mut s = String::new();
    for b in bytes {
        let _ = write!(s, "{b:02X}");
    }
    s
}

/// An MCAP log of the telemetry messages `messages` (for a simulated run), as bytes.
pub fn telemetry_file(messages: &[TelemetryMessage]) -> Result<Vec<u8>, McapError> {
    let mut cursor = std::io::Cursor::new(Vec::new());
    {
        let mut log = McapLog::new(&mut cursor)?;
        for m in messages {
            log.telemetry(m)?;
        }
        log.finish()?;
    }
    Ok(cursor.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Cursor, SeekFrom};

    /// A file that takes `room` bytes, then fails every write (a full disk).
    struct FillsUp {
        file: Cursor<Vec<u8>>,
        room: usize,
    }

    impl Write for FillsUp {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let free = self.room.saturating_sub(self.file.get_ref().len());
            if free == 0 {
                return Err(std::io::Error::other("no space left on device"));
            }
            self.file.write(&buf[..buf.len().min(free)])
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for FillsUp {
        fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
            self.file.seek(to)
        }
    }

    fn frame(t_s: f64) -> CanFrameMessage {
        CanFrameMessage { t_s, iface: "can0".into(), id: 0x181, data: hex_data(&[0x37, 0x02, 1, 2, 3, 4]) }
    }

    /// Write `frames` frames to a file with `room` bytes; the first error, if any.
    fn write_to_full_disk(room: usize, frames: usize) -> Result<(), McapError> {
        let mut log = McapLog::new(FillsUp { file: Cursor::new(Vec::new()), room })?;
        for k in 0..frames {
            log.frame(&frame(k as f64 * 1e-3))?;
        }
        log.finish()
    }

    #[test]
    fn a_full_disk_is_an_error_at_every_point_of_the_file_never_a_panic() {
        // The whole file's size, then every point where it can fill up:
        // the header, the schemas, the messages, the summary.
        let mut whole = Cursor::new(Vec::new());
        {
            let mut log = McapLog::new(&mut whole).unwrap();
            for k in 0..2000 {
                log.frame(&frame(k as f64 * 1e-3)).unwrap();
            }
            log.finish().unwrap();
        }
        let size = whole.into_inner().len();
        assert!(size > 100_000, "{size} bytes");
        for room in (0..size).step_by(997).chain([size - 1]) {
            let r = std::panic::catch_unwind(|| write_to_full_disk(room, 2000));
            match r {
                Ok(Err(_)) => {}
                Ok(Ok(())) => panic!("{room} of {size} bytes: the log reported success"),
                Err(_) => panic!("{room} of {size} bytes: panicked"),
            }
        }
        assert!(write_to_full_disk(size, 2000).is_ok());
    }

    #[test]
    fn after_a_failed_write_every_write_fails() {
        let mut log = McapLog::new(FillsUp { file: Cursor::new(Vec::new()), room: 20_000 }).unwrap();
        let first = (0..2000).position(|k| log.frame(&frame(k as f64)).is_err()).expect("the disk filled up");
        for k in first..first + 10 {
            assert!(log.frame(&frame(k as f64)).is_err());
        }
        assert!(log.finish().is_err());
    }
}

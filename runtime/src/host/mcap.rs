//! Telemetry and CAN frames as MCAP (mcap.dev), the log format Foxglove and
//! PlotJuggler open: JSON messages with JSON Schemas, no plugin needed.
//!
//! Channels:
//! - `/telemetry` (schema `exo.Telemetry`): one message per leg and tick,
//!   [`TelemetryMessage`];
//! - `/can` (schema `exo.CanFrame`): every frame sent and received, [`CanFrameMessage`].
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

const TELEMETRY_SCHEMA: &str = r#"{"title":"exo.Telemetry","type":"object","properties":{
"t_s":{"type":"number"},"leg":{"type":"integer"},"supervisor":{"type":"string"},"reason":{"type":"string"},
"drive_link":{"type":"string"},"drive_state":{"type":"string"},"phase":{"type":"integer"},"mode":{"type":"integer"},
"true_phase":{"type":"integer"},"knee_angle_rad":{"type":"number"},"knee_velocity_rad_s":{"type":"number"},
"tau_i_nm":{"type":"number"},"tau_r_nm":{"type":"number"},"tau_r_desired_nm":{"type":"number"},
"tau_r_predicted_nm":{"type":"number"},"tau_r_repetitive_nm":{"type":"number"},
"motor_velocity_rad_s":{"type":"number"},"command_rad_s":{"type":"number"},"link_velocity_rad_s":{"type":"number"}},
"required":["t_s","leg","supervisor","reason","drive_link","drive_state","phase","mode","knee_angle_rad",
"knee_velocity_rad_s","tau_i_nm","tau_r_nm","motor_velocity_rad_s","command_rad_s","link_velocity_rad_s"]}"#;

const CAN_SCHEMA: &str = r#"{"title":"exo.CanFrame","type":"object","properties":{
"t_s":{"type":"number"},"iface":{"type":"string"},"id":{"type":"integer"},"data":{"type":"string"}},
"required":["t_s","iface","id","data"]}"#;

/// An MCAP file being written.
pub struct McapLog<W: Write + Seek> {
    writer: mcap::Writer<BufWriter<W>>,
    telemetry: u16,
    can: u16,
    sequence: u32,
}

/// Why an MCAP log failed.
pub type McapError = mcap::McapError;

impl<W: Write + Seek> McapLog<W> {
    /// Start the file: header, schemas and channels.
    pub fn new(out: W) -> Result<Self, McapError> {
        let mut writer = mcap::WriteOptions::new().compression(None).profile("").create(BufWriter::new(out))?;
        let meta = BTreeMap::new();
        let ts = writer.add_schema("exo.Telemetry", "jsonschema", TELEMETRY_SCHEMA.as_bytes())?;
        let cs = writer.add_schema("exo.CanFrame", "jsonschema", CAN_SCHEMA.as_bytes())?;
        let telemetry = writer.add_channel(ts, "/telemetry", "json", &meta)?;
        let can = writer.add_channel(cs, "/can", "json", &meta)?;
        Ok(Self { writer, telemetry, can, sequence: 0 })
    }

    fn write(&mut self, channel: u16, t_s: f64, json: &[u8]) -> Result<(), McapError> {
        self.sequence = self.sequence.wrapping_add(1);
        let ns = (t_s.max(0.0) * 1e9).round() as u64;
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader { channel_id: channel, sequence: self.sequence, log_time: ns, publish_time: ns },
            json,
        )
    }

    pub fn telemetry(&mut self, m: &TelemetryMessage) -> Result<(), McapError> {
        let json = serde_json::to_vec(m).unwrap_or_default();
        self.write(self.telemetry, m.t_s, &json)
    }

    pub fn frame(&mut self, m: &CanFrameMessage) -> Result<(), McapError> {
        let json = serde_json::to_vec(m).unwrap_or_default();
        self.write(self.can, m.t_s, &json)
    }

    /// Write the summary and index; the file is complete.
    pub fn finish(mut self) -> Result<(), McapError> {
        self.writer.finish().map(|_| ())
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

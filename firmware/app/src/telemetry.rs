//! The firmware's telemetry: one fixed 32-byte record per leg and tick,
//! little-endian, sent over the UART framed by COBS (a zero byte ends each
//! record, none occurs inside one), so that a reader that starts mid-stream
//! finds the next record. 2 legs × 200 Hz × 34 bytes = 13.6 kB/s, within a
//! 230 400 baud UART (23 kB/s).
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | tick number (u32) |
//! | 4 | 1 | leg (0 left, 1 right) |
//! | 5 | 1 | supervisor state (0 init … 5 fault, as `State`) |
//! | 6 | 1 | latched reason (`Reason::code`, 0xFF none) |
//! | 7 | 1 | gait phase (0 LR … 4 TSW) |
//! | 8 | 4 | knee angle [rad] (f32) |
//! | 12 | 4 | knee velocity [rad/s] (f32) |
//! | 16 | 4 | interaction torque τ_i [Nm] (f32) |
//! | 20 | 4 | SEA torque τ_r [Nm] (f32) |
//! | 24 | 4 | motor velocity command [rad/s] (f32) |
//! | 28 | 4 | measured motor velocity [rad/s] (f32) |

use exo_runtime::core::tick::LegOutputs;

pub const RECORD_LEN: usize = 32;
/// A COBS-framed record: one overhead byte per 254, and the terminating zero.
pub const FRAMED_LEN: usize = RECORD_LEN + 2;

/// The record of `leg`'s tick `tick`.
pub fn record(tick: u32, leg: u8, o: &LegOutputs) -> [u8; RECORD_LEN] {
    let t = &o.telemetry;
    let mut r = [0u8; RECORD_LEN];
    r[0..4].copy_from_slice(&tick.to_le_bytes());
    r[4] = leg;
    r[5] = o.supervisor.state as u8;
    r[6] = o.supervisor.latched.map_or(0xFF, |x| x.code());
    r[7] = t.phase.index() as u8;
    let values = [t.knee_angle, t.knee_velocity, t.measured.tau_i, t.measured.tau_r, o.command, t.measured.motor_velocity];
    for (i, v) in values.iter().enumerate() {
        r[8 + 4 * i..12 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    r
}

/// COBS (Cheshire & Baker, IEEE/ACM Trans. Networking 7(2), 1999) of a
/// record, with the terminating zero.
pub fn frame(record: &[u8; RECORD_LEN]) -> [u8; FRAMED_LEN] {
    let mut out = [0u8; FRAMED_LEN];
    let mut code_at = 0;
    let mut code = 1u8;
    let mut w = 1;
    for &b in record {
        if b == 0 {
            out[code_at] = code;
            code_at = w;
            w += 1;
            code = 1;
        } else {
            out[w] = b;
            w += 1;
            code += 1;
        }
    }
    out[code_at] = code;
    out[FRAMED_LEN - 1] = 0;
    out
}

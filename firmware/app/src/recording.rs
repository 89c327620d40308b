//! The input sequence the QEMU check replays: per tick, the operator's
//! edges and the frames that arrived on the bus, recorded from the
//! simulator's closed loop (`exo-firmware-record`). Both legs get the same
//! frames, so a replay costs a full two-leg tick.
//!
//! Layout (little-endian): magic `EXOREC01`, u32 ticks, u32 tick period
//! [µs]; then per tick: u8 operator (bit 0 arm, 1 stop, 2 reset), u8 frame
//! count, and per frame u16 id, u8 length, that many data bytes.

use exo_runtime::bus::canopen::RawFrame;
use exo_runtime::core::supervisor::Operator;

pub const MAGIC: [u8; 8] = *b"EXOREC01";
const HEADER_LEN: usize = 16;

/// Why a recording does not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordingError {
    BadMagic,
    /// It ends inside the header, a tick or a frame.
    Truncated {
        at: usize,
    },
    /// A frame with an id over 0x7FF or more than 8 data bytes.
    BadFrame {
        at: usize,
    },
    /// Bytes after the declared ticks.
    TrailingBytes {
        at: usize,
    },
}

impl core::fmt::Display for RecordingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadMagic => write!(f, "not a recording (bad magic)"),
            Self::Truncated { at } => write!(f, "it ends inside the header, a tick or a frame (byte {at})"),
            Self::BadFrame { at } => write!(f, "a frame with an id over 0x7FF or more than 8 data bytes (byte {at})"),
            Self::TrailingBytes { at } => write!(f, "bytes after the declared ticks (from byte {at})"),
        }
    }
}

/// A parsed recording (checked once, whole: ticks never fail).
#[derive(Debug, Clone, Copy)]
pub struct Recording<'a> {
    pub ticks: u32,
    pub tick_us: u32,
    body: &'a [u8],
}

fn operator_bits(o: Operator) -> u8 {
    o.arm as u8 | (o.stop as u8) << 1 | (o.reset as u8) << 2
}

impl<'a> Recording<'a> {
    pub fn parse(bytes: &'a [u8]) -> Result<Self, RecordingError> {
        if bytes.len() < HEADER_LEN {
            return Err(RecordingError::Truncated { at: bytes.len() });
        }
        if bytes[..8] != MAGIC {
            return Err(RecordingError::BadMagic);
        }
        let word = |i: usize| u32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let r = Self { ticks: word(8), tick_us: word(12), body: &bytes[HEADER_LEN..] };
        // Walk it once so that iteration cannot fail.
        let mut at = 0usize;
        for _ in 0..r.ticks {
            let count = *r.body.get(at + 1).ok_or(RecordingError::Truncated { at: HEADER_LEN + at })?;
            at += 2;
            for _ in 0..count {
                let head = r.body.get(at..at + 3).ok_or(RecordingError::Truncated { at: HEADER_LEN + at })?;
                let (id, len) = (u16::from_le_bytes([head[0], head[1]]), head[2] as usize);
                if id > 0x7FF || len > 8 {
                    return Err(RecordingError::BadFrame { at: HEADER_LEN + at });
                }
                at += 3 + len;
                if at > r.body.len() {
                    return Err(RecordingError::Truncated { at: HEADER_LEN + r.body.len() });
                }
            }
        }
        if at != r.body.len() {
            return Err(RecordingError::TrailingBytes { at: HEADER_LEN + at });
        }
        Ok(r)
    }

    /// The ticks in order.
    pub fn iter(&self) -> Ticks<'a> {
        Ticks { body: self.body, at: 0, left: self.ticks }
    }
}

/// One recorded tick.
#[derive(Debug, Clone, Copy)]
pub struct Tick<'a> {
    pub operator: Operator,
    count: u8,
    frames: &'a [u8],
}

impl<'a> Tick<'a> {
    /// The frames that arrived before this tick, in order.
    pub fn frames(&self) -> impl Iterator<Item = RawFrame> + 'a {
        let mut at = 0usize;
        let bytes = self.frames;
        (0..self.count).map(move |_| {
            let (id, len) = (u16::from_le_bytes([bytes[at], bytes[at + 1]]), bytes[at + 2] as usize);
            let mut data = [0u8; 8];
            data[..len].copy_from_slice(&bytes[at + 3..at + 3 + len]);
            at += 3 + len;
            RawFrame { id, len: len as u8, data }
        })
    }
}

pub struct Ticks<'a> {
    body: &'a [u8],
    at: usize,
    left: u32,
}

impl<'a> Iterator for Ticks<'a> {
    type Item = Tick<'a>;
    fn next(&mut self) -> Option<Tick<'a>> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        let (bits, count) = (self.body[self.at], self.body[self.at + 1]);
        let start = self.at + 2;
        let mut end = start;
        for _ in 0..count {
            end += 3 + self.body[end + 2] as usize;
        }
        self.at = end;
        let operator = Operator { arm: bits & 1 != 0, stop: bits & 2 != 0, reset: bits & 4 != 0, lost: false };
        Some(Tick { operator, count, frames: &self.body[start..end] })
    }
}

/// Writes a recording through `sink` (the host tool collects the bytes).
pub struct Writer<F: FnMut(&[u8])> {
    sink: F,
}

impl<F: FnMut(&[u8])> Writer<F> {
    /// The header for `ticks` ticks of `tick_us`.
    pub fn new(mut sink: F, ticks: u32, tick_us: u32) -> Self {
        sink(&MAGIC);
        sink(&ticks.to_le_bytes());
        sink(&tick_us.to_le_bytes());
        Self { sink }
    }

    /// One tick: the operator's edges and the frames that arrived (at most 255).
    pub fn tick(&mut self, operator: Operator, frames: &[RawFrame]) {
        let count = u8::try_from(frames.len()).expect("at most 255 frames per tick");
        (self.sink)(&[operator_bits(operator), count]);
        for f in frames {
            (self.sink)(&f.id.to_le_bytes());
            (self.sink)(&[f.len]);
            (self.sink)(&f.data[..f.len as usize]);
        }
    }
}

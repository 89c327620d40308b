//! The EPOS as the runtime sees it over CANopen: start-up (NMT, SDO
//! configuration), the CiA 402 walk to `Operation enabled`, the per-tick
//! SYNC + RPDO, the TPDO, heartbeat and EMCY intake, and a fault flag for the
//! supervisor. No I/O and no allocation: frames in through [`Drive::receive`],
//! out through [`Drive::tick`].

use crate::canopen::{self, DriveState, NmtCommand, NmtState, RawFrame, SdoReply};
use heapless::Vec;

/// Start-up writes (expedited SDO), in order: modes of operation (−2, EPOS
/// velocity mode, what the paper's EPOS 24/5 used, or 3, CiA 402 profile
/// velocity, from the artifact) and the heartbeat producer time [ms].
const MODES_OF_OPERATION: (u16, u8) = (0x6060, 0x00);
const HEARTBEAT_PRODUCER: (u16, u8) = (0x1017, 0x00);
/// An SDO not answered within this is an error [µs].
const SDO_TIMEOUT_US: u64 = 50_000;

/// Where the drive is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// Waiting for the boot-up (or any heartbeat) of the node.
    Boot,
    /// Writing start-up object `step` by SDO.
    Configuring { step: u8, sent_us: u64 },
    /// NMT started; walking the CiA 402 state machine.
    Enabling,
    /// Operation enabled: setpoints go out.
    Running,
    /// Latched: EMCY, CiA 402 fault, lost heartbeat or a failed SDO.
    Faulted(DriveFault),
}

/// Why the drive is faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveFault {
    Emergency(u16),
    StateFault,
    HeartbeatLost,
    SdoAbort(u32),
    SdoTimeout,
}

/// The runtime's side of one EPOS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    pub node: u8,
    mode_of_operation: i8,
    heartbeat_timeout_us: u64,
    link: Link,
    last_heartbeat_us: Option<u64>,
    statusword: u16,
    controlword: u16,
    position_counts: i32,
    velocity_rpm: i32,
    /// Time of the newest TPDO1 [µs].
    pub sample_us: Option<u64>,
}

impl Drive {
    pub const fn new(node: u8, heartbeat_timeout_ms: u16, mode: crate::artifact::DriveMode) -> Self {
        Self {
            node,
            mode_of_operation: match mode {
                crate::artifact::DriveMode::EposVelocity => -2,
                crate::artifact::DriveMode::ProfileVelocity => 3,
            },
            heartbeat_timeout_us: heartbeat_timeout_ms as u64 * 1000,
            link: Link::Boot,
            last_heartbeat_us: None,
            statusword: 0,
            controlword: 0,
            position_counts: 0,
            velocity_rpm: 0,
            sample_us: None,
        }
    }

    pub fn link(&self) -> Link {
        self.link
    }

    pub fn state(&self) -> DriveState {
        canopen::drive_state(self.statusword)
    }

    /// Position actual [counts] and velocity actual [rpm] of the newest TPDOs.
    pub fn actual(&self) -> (i32, i32) {
        (self.position_counts, self.velocity_rpm)
    }

    /// True when the supervisor must see a drive fault.
    pub fn faulted(&self) -> bool {
        matches!(self.link, Link::Faulted(_))
    }

    /// Take one received frame (frames of other nodes are ignored).
    pub fn receive(&mut self, now_us: u64, f: &RawFrame) {
        let node = self.node;
        if let Some(state) = canopen::heartbeat(f, node) {
            self.last_heartbeat_us = Some(now_us);
            if self.link == Link::Boot && matches!(state, NmtState::BootUp | NmtState::PreOperational) {
                self.link = Link::Configuring { step: 0, sent_us: 0 };
            }
        } else if let Some(e) = canopen::emergency(f, node) {
            if e.code != 0 {
                self.link = Link::Faulted(DriveFault::Emergency(e.code));
            }
        } else if let Some((sw, pos)) = canopen::tpdo1(f, node) {
            self.statusword = sw;
            self.position_counts = pos;
            self.sample_us = Some(now_us);
            if canopen::drive_state(sw) == DriveState::Fault && !self.faulted() {
                self.link = Link::Faulted(DriveFault::StateFault);
            }
        } else if let Some(v) = canopen::tpdo2(f, node) {
            self.velocity_rpm = v;
        } else if let Some(reply) = canopen::sdo_reply(f, node) {
            if let Link::Configuring { step, .. } = self.link {
                self.link = match reply {
                    SdoReply::Done { .. } => Link::Configuring { step: step + 1, sent_us: 0 },
                    SdoReply::Abort { code, .. } => Link::Faulted(DriveFault::SdoAbort(code)),
                };
            }
        }
    }

    /// The frames of this tick: start-up traffic, or SYNC + RPDO1 with
    /// `command` [rad/s at the motor] clamped to `max_rad_s` (zero unless
    /// running and `enable`). Also checks the heartbeat and SDO deadlines.
    pub fn tick(&mut self, now_us: u64, command: f32, max_rad_s: f32, enable: bool, heartbeat_ms: u16, out: &mut Vec<RawFrame, 4>) {
        out.clear();
        if let Some(t) = self.last_heartbeat_us {
            if now_us.saturating_sub(t) > self.heartbeat_timeout_us && !self.faulted() {
                self.link = Link::Faulted(DriveFault::HeartbeatLost);
            }
        }
        match self.link {
            Link::Boot => {}
            Link::Faulted(_) => {
                // Whatever the cause, tell the drive to stop: quick stop from
                // operation, else disable voltage, with a zero setpoint.
                self.controlword = canopen::next_controlword(self.state(), false, self.controlword);
                let _ = out.push(canopen::rpdo1(self.node, self.controlword, 0));
            }
            Link::Configuring { step, sent_us } => {
                let hb = heartbeat_ms.to_le_bytes();
                let write = match step {
                    0 => Some((MODES_OF_OPERATION, [self.mode_of_operation as u8, 0], 1usize)),
                    1 => Some((HEARTBEAT_PRODUCER, hb, 2)),
                    _ => None,
                };
                match write {
                    Some(((index, sub), value, len)) if sent_us == 0 => {
                        if let Some(f) = canopen::sdo_download(self.node, index, sub, &value[..len]) {
                            let _ = out.push(f);
                        }
                        self.link = Link::Configuring { step, sent_us: now_us.max(1) };
                    }
                    Some(_) if now_us.saturating_sub(sent_us) > SDO_TIMEOUT_US => self.link = Link::Faulted(DriveFault::SdoTimeout),
                    Some(_) => {}
                    None => {
                        let _ = out.push(canopen::nmt(NmtCommand::Start, self.node));
                        self.link = Link::Enabling;
                    }
                }
            }
            Link::Enabling | Link::Running => {
                let state = self.state();
                self.link = if state == DriveState::OperationEnabled { Link::Running } else { Link::Enabling };
                self.controlword = canopen::next_controlword(state, enable, self.controlword);
                let running = self.link == Link::Running && enable;
                let rpm = if running { canopen::rpm_setpoint(command, max_rad_s) } else { 0 };
                let _ = out.push(canopen::sync());
                let _ = out.push(canopen::rpdo1(self.node, self.controlword, rpm));
            }
        }
    }
}

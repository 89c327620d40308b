//! A simulated Maxon EPOS on the bus: NMT, SDO writes, the CiA 402 state
//! machine driven by the controlword, TPDOs on SYNC, heartbeats and EMCY.
//! It speaks the same frames as the runtime's [`exo_runtime::drive`].

use exo_runtime::canopen::{self, DriveState, RawFrame};

#[derive(Debug, Clone, PartialEq)]
pub struct EposNode {
    pub node: u8,
    pub operational: bool,
    pub state: DriveState,
    pub mode_of_operation: i8,
    pub heartbeat_ms: u16,
    /// The setpoint received in operation enabled [rpm].
    pub setpoint_rpm: i32,
    /// What the plant reports: position [counts], velocity [rpm].
    pub position_counts: i32,
    pub velocity_rpm: i32,
    /// Stop sending heartbeats (fault injection).
    pub mute: bool,
    booted: bool,
    last_heartbeat_us: u64,
}

impl EposNode {
    pub fn new(node: u8) -> Self {
        Self {
            node,
            operational: false,
            state: DriveState::SwitchOnDisabled,
            mode_of_operation: 0,
            heartbeat_ms: 0,
            setpoint_rpm: 0,
            position_counts: 0,
            velocity_rpm: 0,
            mute: false,
            booted: false,
            last_heartbeat_us: 0,
        }
    }

    fn statusword(&self) -> u16 {
        0x0200
            | match self.state {
                DriveState::NotReadyToSwitchOn => 0x0000,
                DriveState::SwitchOnDisabled => 0x0040,
                DriveState::ReadyToSwitchOn => 0x0021,
                DriveState::SwitchedOn => 0x0023,
                DriveState::OperationEnabled => 0x0037,
                DriveState::QuickStopActive => 0x0017,
                DriveState::FaultReactionActive => 0x001F,
                DriveState::Fault => 0x0008,
            }
    }

    /// Enter the fault state and send the EMCY with `code`.
    pub fn fail(&mut self, code: u16, out: &mut Vec<RawFrame>) {
        self.state = DriveState::Fault;
        self.setpoint_rpm = 0;
        let c = code.to_le_bytes();
        out.extend(RawFrame::new(0x080 + self.node as u16, &[c[0], c[1], 0x01, 0, 0, 0, 0, 0]));
    }

    /// React to one frame on the bus; answers go to `out`.
    pub fn receive(&mut self, f: &RawFrame, out: &mut Vec<RawFrame>) {
        let node = self.node as u16;
        if f.id == 0 && f.len == 2 && (f.data[1] == self.node || f.data[1] == 0) {
            match f.data[0] {
                0x01 => self.operational = true,
                0x02 | 0x80 => self.operational = false,
                0x81 | 0x82 => *self = Self { booted: false, ..Self::new(self.node) },
                _ => {}
            }
        } else if f.id == canopen::COB_SDO_TX + node && f.len == 8 {
            let index = u16::from_le_bytes([f.data[1], f.data[2]]);
            let (sub, value) = (f.data[3], f.data[4]);
            let reply = match (index, sub) {
                (0x6060, 0) if value == 0xFE || value == 3 => {
                    self.mode_of_operation = value as i8;
                    0x60
                }
                (0x1017, 0) => {
                    self.heartbeat_ms = u16::from_le_bytes([f.data[4], f.data[5]]);
                    0x60
                }
                _ => 0x80,
            };
            let mut d = [reply, f.data[1], f.data[2], sub, 0, 0, 0, 0];
            if reply == 0x80 {
                d[4..8].copy_from_slice(&0x0609_0030u32.to_le_bytes());
            }
            out.extend(RawFrame::new(canopen::COB_SDO_RX + node, &d));
        } else if f.id == canopen::COB_RPDO1 + node && f.len == 6 && self.operational {
            let cw = u16::from_le_bytes([f.data[0], f.data[1]]);
            self.state = match (self.state, cw & 0x8F) {
                (DriveState::Fault, c) if c & 0x80 != 0 => DriveState::SwitchOnDisabled,
                (DriveState::Fault, _) => DriveState::Fault,
                (_, 0x00) | (_, 0x02) if self.state != DriveState::OperationEnabled => DriveState::SwitchOnDisabled,
                (DriveState::OperationEnabled, 0x02) => DriveState::QuickStopActive,
                (DriveState::SwitchOnDisabled, 0x06) => DriveState::ReadyToSwitchOn,
                (DriveState::ReadyToSwitchOn, 0x07) => DriveState::SwitchedOn,
                (DriveState::SwitchedOn, 0x0F) | (DriveState::OperationEnabled, 0x0F) => DriveState::OperationEnabled,
                (s, _) => s,
            };
            let rpm = i32::from_le_bytes([f.data[2], f.data[3], f.data[4], f.data[5]]);
            self.setpoint_rpm = if self.state == DriveState::OperationEnabled { rpm } else { 0 };
        } else if f.id == canopen::COB_SYNC && f.len == 0 && self.operational {
            let sw = self.statusword().to_le_bytes();
            let p = self.position_counts.to_le_bytes();
            out.extend(RawFrame::new(canopen::COB_TPDO1 + node, &[sw[0], sw[1], p[0], p[1], p[2], p[3]]));
            out.extend(RawFrame::new(canopen::COB_TPDO2 + node, &self.velocity_rpm.to_le_bytes()));
        }
    }

    /// Time passes: boot-up once, then heartbeats at the configured period.
    pub fn advance(&mut self, now_us: u64, out: &mut Vec<RawFrame>) {
        let state = if self.operational { 0x05 } else { 0x7F };
        if !self.booted {
            self.booted = true;
            self.last_heartbeat_us = now_us;
            out.extend(RawFrame::new(canopen::COB_HEARTBEAT + self.node as u16, &[0x00]));
        } else if self.heartbeat_ms > 0 && !self.mute && now_us - self.last_heartbeat_us >= self.heartbeat_ms as u64 * 1000 {
            self.last_heartbeat_us = now_us;
            out.extend(RawFrame::new(canopen::COB_HEARTBEAT + self.node as u16, &[state]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use exo_runtime::artifact::DriveMode;
    use exo_runtime::drive::{Drive, DriveFault, Link};

    /// The runtime's drive and the simulated EPOS on one in-process bus.
    fn run(
        ticks: std::ops::Range<u64>,
        drive: &mut Drive,
        epos: &mut EposNode,
        command: f32,
        mut each: impl FnMut(u64, &mut EposNode, &mut Vec<RawFrame>),
    ) {
        let mut out = heapless::Vec::new();
        for k in ticks {
            let now = k * 5000;
            let mut bus = Vec::new();
            epos.advance(now, &mut bus);
            each(k, epos, &mut bus);
            for f in bus.drain(..) {
                drive.receive(now, &f);
            }
            drive.tick(now, command, 600.0, true, 20, &mut out);
            for f in out.iter() {
                epos.receive(f, &mut bus);
            }
            for f in bus.drain(..) {
                drive.receive(now, &f);
            }
        }
    }

    #[test]
    fn the_runtime_configures_starts_and_enables_the_epos_and_the_setpoint_arrives_in_rpm() {
        let mut drive = Drive::new(1, 100, DriveMode::EposVelocity);
        let mut epos = EposNode::new(1);
        run(0..20, &mut drive, &mut epos, 104.719_76, |_, _, _| {});
        assert_eq!(epos.mode_of_operation, -2, "EPOS velocity mode by SDO");
        assert_eq!(epos.heartbeat_ms, 20);
        assert!(epos.operational, "NMT start");
        assert_eq!(epos.state, DriveState::OperationEnabled);
        assert_eq!(drive.link(), Link::Running);
        assert_eq!(epos.setpoint_rpm, 1000, "104.72 rad/s = 1000 rpm");
        assert!(!drive.faulted());
        // CiA 402 profile velocity (EPOS2/EPOS4) is mode 3.
        let mut drive = Drive::new(1, 100, DriveMode::ProfileVelocity);
        let mut epos = EposNode::new(1);
        run(0..20, &mut drive, &mut epos, 10.0, |_, _, _| {});
        assert_eq!((epos.mode_of_operation, drive.link()), (3, Link::Running));
    }

    #[test]
    fn a_lost_heartbeat_an_emergency_and_a_drive_fault_are_faults() {
        let mut drive = Drive::new(1, 100, DriveMode::EposVelocity);
        let mut epos = EposNode::new(1);
        run(0..20, &mut drive, &mut epos, 0.0, |_, _, _| {});
        epos.mute = true;
        // 20 ms heartbeats, 100 ms timeout: faulted within 21 ticks of the last one.
        run(20..30, &mut drive, &mut epos, 0.0, |_, _, _| {});
        assert_eq!(drive.link(), Link::Running, "still within the timeout");
        run(30..45, &mut drive, &mut epos, 0.0, |_, _, _| {});
        assert_eq!(drive.link(), Link::Faulted(DriveFault::HeartbeatLost));
        // The runtime quick-stops a drive it lost, then disables it.
        assert_eq!((epos.state, epos.setpoint_rpm), (DriveState::SwitchOnDisabled, 0));

        let mut drive = Drive::new(1, 100, DriveMode::EposVelocity);
        let mut epos = EposNode::new(1);
        run(0..40, &mut drive, &mut epos, 50.0, |k, e, bus| {
            if k == 30 {
                e.fail(0x2310, bus);
            }
        });
        assert_eq!(drive.link(), Link::Faulted(DriveFault::Emergency(0x2310)), "over current");
        assert_eq!(epos.setpoint_rpm, 0, "a faulted drive gets no setpoint");
    }

    #[test]
    fn an_sdo_abort_stops_the_start_up() {
        let mut drive = Drive::new(2, 100, DriveMode::EposVelocity);
        // A node answering for id 2 that refuses every write.
        let mut bus = Vec::new();
        drive.receive(0, &RawFrame::new(0x702, &[0x00]).unwrap());
        let mut out = heapless::Vec::new();
        drive.tick(5000, 0.0, 600.0, true, 20, &mut out);
        assert_eq!(out[0].id, 0x602);
        let abort = RawFrame::new(0x582, &[0x80, 0x60, 0x60, 0, 0x00, 0x00, 0x02, 0x06]).unwrap();
        bus.push(abort);
        drive.receive(10_000, &bus[0]);
        assert_eq!(drive.link(), Link::Faulted(DriveFault::SdoAbort(0x0602_0000)));
    }
}

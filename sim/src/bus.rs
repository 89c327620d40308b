//! The simulated loop over the CAN bus. The world's side ([`WorldNodes`]):
//! the sensors' samples leave as the frames of `schemas/sensors.dbc` and the
//! simulated EPOS answers SYNC with its TPDOs and takes its setpoint from the
//! runtime's RPDO. The runtime's side is exo-runtime's own
//! [`exo_runtime::bus::leg::LegBus`], as in `exo-run`. What the runtime receives
//! is quantised as on the wire (gyro 1 mrad/s, F/T 2 mNm, 1 rpm, 1 µrad) and
//! the drive's samples arrive one tick late (SYNC-triggered TPDOs).

use crate::epos::EposNode;
use crate::plant::{Physics, State};
use exo_runtime::bus::canopen::{rad_s_of_rpm, RawFrame};
use exo_runtime::bus::leg::LegBus;
use exo_runtime::bus::sensors::{encode_link, encode_triple, ACC_ID_OFFSET, ACC_SCALE, GYRO_SCALE, TORQUE_SCALE};
use exo_runtime::bus::BusGains;
use exo_runtime::core::tick::LegInputs;
use exo_runtime::CheckedGains;
use std::f64::consts::PI;

/// Bus traffic figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Traffic {
    pub ticks: u64,
    pub frames: u64,
    /// Bits on the wire without stuffing ([`RawFrame::wire_bits`]).
    pub bits: u64,
}

impl Traffic {
    pub fn count(&mut self, f: &RawFrame) {
        self.frames += 1;
        self.bits += f.wire_bits();
    }
}

/// The simulated nodes of one leg: the EPOS, the IMUs, the F/T sensor and the link encoder.
#[derive(Debug, Clone)]
pub struct WorldNodes {
    pub epos: EposNode,
    sequence: u8,
}

impl WorldNodes {
    pub fn new(g: &CheckedGains) -> Self {
        Self { epos: EposNode::new(g.can.epos_node_id), sequence: 0 }
    }

    /// This tick's frames from the nodes into `out`: the EPOS's boot-up and
    /// heartbeat, and the samples the sensors read (`direct`, as
    /// [`crate::sensors::Sensors`] gives them). The plant state `s` becomes
    /// the EPOS's actual values for its next TPDOs.
    pub fn transmit(&mut self, g: &CheckedGains, now_us: u64, direct: &LegInputs, p: &Physics, s: &State, out: &mut Vec<RawFrame>) {
        self.epos.advance(now_us, out);
        self.sequence = self.sequence.wrapping_add(1);
        for (i, imu) in direct.imu.iter().enumerate() {
            if let Some(sample) = imu {
                let id = g.can.imu_cob_ids[i];
                out.push(encode_triple(id, sample.gyro, GYRO_SCALE, self.sequence));
                out.push(encode_triple(id + ACC_ID_OFFSET, sample.acc, ACC_SCALE, self.sequence));
            }
        }
        if let Some(ft) = direct.force_torque {
            // The knee axis is the sensor's y: the torque frame carries τ_i as Ty.
            out.push(encode_triple(g.can.ft_cob_id + 1, [0.0, ft.tau_i, 0.0], TORQUE_SCALE, self.sequence));
        }
        if let Some(l) = direct.link {
            out.push(encode_link(g.can.link_cob_id, l.angle, l.velocity, self.sequence));
        }
        let counts_per_rad = g.can.motor_counts_per_rev as f64 / (2.0 * PI);
        self.epos.position_counts = (p.n_r * s.phi_w * counts_per_rad).round() as i32;
        self.epos.velocity_rpm = (p.n_r * s.dphi_w * 60.0 / (2.0 * PI)).round() as i32;
    }

    /// A frame from the runtime reaches the nodes; their answers go to `out`.
    pub fn receive(&mut self, f: &RawFrame, out: &mut Vec<RawFrame>) {
        self.epos.receive(f, out);
    }

    /// The setpoint the EPOS applies [rad/s at the motor].
    pub fn setpoint_rad_s(&self) -> f64 {
        rad_s_of_rpm(self.epos.setpoint_rpm) as f64
    }
}

/// The world's nodes and the runtime's side on one in-process bus.
pub struct BusLoop {
    pub nodes: WorldNodes,
    pub leg: LegBus,
    /// The nodes' answers to the last tick's frames (TPDOs to SYNC, SDO
    /// replies), delivered with the next tick.
    in_flight: Vec<RawFrame>,
    pub traffic: Traffic,
    /// A bus fault is acted out once.
    injected: bool,
    /// The runtime's controller is bus-off: nothing it sends or should receive gets through.
    bus_off: bool,
    /// Frames of this id are lost (a fault), and the shank IMU's accelerometer frame id.
    lost_id: Option<u16>,
    shank_acc_id: u16,
}

impl BusLoop {
    pub fn new(bus: BusGains) -> Self {
        let g = bus.gains();
        Self {
            nodes: WorldNodes::new(g),
            leg: LegBus::new(bus),
            in_flight: Vec::new(),
            traffic: Traffic::default(),
            injected: false,
            bus_off: false,
            lost_id: None,
            shank_acc_id: g.can.imu_cob_ids[1].wrapping_add(ACC_ID_OFFSET),
        }
    }

    /// Carry this tick's sensor readings (`direct`) and the drive's TPDOs
    /// over the bus; returns what the runtime decodes.
    pub fn deliver(&mut self, g: &CheckedGains, now_us: u64, direct: &LegInputs, p: &Physics, s: &State) -> LegInputs {
        self.traffic.ticks += 1;
        let mut frames = std::mem::take(&mut self.in_flight);
        self.nodes.transmit(g, now_us, direct, p, s, &mut frames);
        if self.bus_off {
            self.leg.bus_off();
        } else {
            for f in frames.iter().filter(|f| Some(f.id) != self.lost_id) {
                self.traffic.count(f);
                self.leg.receive(now_us, f);
            }
        }
        LegInputs { mode: direct.mode, ..self.leg.take_inputs(now_us) }
    }

    /// Act out a bus fault (the first call only).
    pub fn inject(&mut self, fault: crate::faults::Fault) {
        if std::mem::replace(&mut self.injected, true) {
            return;
        }
        match fault {
            crate::faults::Fault::Emergency => self.nodes.epos.fail(0x2310, &mut self.in_flight),
            crate::faults::Fault::HeartbeatLoss => self.nodes.epos.mute = true,
            crate::faults::Fault::BusOff => self.bus_off = true,
            crate::faults::Fault::DriveRefusesMode => self.nodes.epos.modes = &[3],
            crate::faults::Fault::DriveQuickStops => self.nodes.epos.quick_stop_by_itself(),
            crate::faults::Fault::DriveFaultsSilently => self.nodes.epos.fault_silently(),
            // A reset node: the configuration gone, a boot-up frame.
            crate::faults::Fault::DriveReboots => self
                .nodes
                .epos
                .receive(&exo_runtime::bus::canopen::nmt(exo_runtime::bus::canopen::NmtCommand::ResetNode, 0), &mut self.in_flight),
            crate::faults::Fault::ImuHalfLost => self.lost_id = Some(self.shank_acc_id),
            _ => {}
        }
    }

    /// Send the runtime's command (heartbeat, SYNC + RPDO1, or start-up
    /// traffic), `enable` the leg's request for the power stage, and return
    /// the setpoint the EPOS applies [rad/s at the motor].
    pub fn command(&mut self, now_us: u64, command: f32, enable: bool) -> f64 {
        let mut out = heapless::Vec::new();
        self.leg.transmit(now_us, command, enable, &mut out);
        if !self.bus_off {
            for f in out.iter() {
                self.traffic.count(f);
                self.nodes.receive(f, &mut self.in_flight);
            }
        }
        // The power stage off: the drive applies nothing.
        if self.nodes.epos.powered() {
            self.nodes.setpoint_rad_s()
        } else {
            0.0
        }
    }
}

//! The simulated loop over the CAN bus: the sensors' samples leave as the
//! frames of `schemas/sensors.dbc`, the simulated EPOS answers SYNC with its
//! TPDOs and takes its setpoint from the runtime's RPDO, and the runtime's
//! side decodes all of it with exo-runtime's own code. What the runtime then
//! receives is quantised as on the wire (gyro 1 mrad/s, F/T 2 mNm, 1 rpm)
//! and the drive's samples arrive one tick late (SYNC-triggered TPDOs).
//! The link encoder is not on the bus yet (no TPDO maps it): its samples
//! pass through.

use crate::epos::EposNode;
use crate::plant::{Physics, State};
use exo_runtime::artifact::Gains;
use exo_runtime::canopen::{rad_s_of_rpm, RawFrame};
use exo_runtime::drive::Drive;
use exo_runtime::sensors::{encode_triple, ImuAssembler, ACC_ID_OFFSET, ACC_SCALE, GYRO_SCALE, TORQUE_SCALE};
use exo_runtime::tick::{DriveSample, ForceTorqueSample, ImuSample, LegInputs, IMUS};

/// Motor encoder resolution as the EPOS counts it (4096-line, quadrature).
const COUNTS_PER_REV: f64 = 16384.0;

/// Bus traffic figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Traffic {
    pub ticks: u64,
    pub frames: u64,
    /// Bits on the wire without stuffing: 47 + 8 per data byte (classic CAN, 11-bit id).
    pub bits: u64,
}

impl Traffic {
    fn count(&mut self, f: &RawFrame) {
        self.frames += 1;
        self.bits += 47 + 8 * f.len as u64;
    }
}

pub struct BusLoop {
    epos: EposNode,
    pub drive: Drive,
    imus: [ImuAssembler; IMUS],
    sequence: u8,
    /// TPDOs answered to the last SYNC, delivered with the next tick.
    in_flight: Vec<RawFrame>,
    pub traffic: Traffic,
    /// A bus fault is acted out once.
    injected: bool,
}

impl BusLoop {
    pub fn new(g: &Gains) -> Self {
        Self {
            epos: EposNode::new(g.can.epos_node_id),
            drive: Drive::new(g.can.epos_node_id, g.can.heartbeat_timeout_ms, g.can.drive_mode),
            imus: [ImuAssembler::default(); IMUS],
            sequence: 0,
            in_flight: Vec::new(),
            traffic: Traffic::default(),
            injected: false,
        }
    }

    /// Carry this tick's sensor readings (`direct`, as [`crate::sensors::Sensors`]
    /// read them) and the drive's TPDOs over the bus; returns what the runtime decodes.
    pub fn deliver(&mut self, g: &Gains, now_us: u64, direct: &LegInputs, p: &Physics, s: &State) -> LegInputs {
        self.traffic.ticks += 1;
        let mut frames = std::mem::take(&mut self.in_flight);
        self.epos.advance(now_us, &mut frames);
        self.sequence = self.sequence.wrapping_add(1);
        for (i, imu) in direct.imu.iter().enumerate() {
            if let Some(sample) = imu {
                let id = g.can.imu_cob_ids[i];
                frames.push(encode_triple(id, sample.gyro, GYRO_SCALE, self.sequence));
                frames.push(encode_triple(id + ACC_ID_OFFSET, sample.acc, ACC_SCALE, self.sequence));
            }
        }
        if let Some(ft) = direct.force_torque {
            // The knee axis is the sensor's y: the torque frame carries τ_i as Ty.
            frames.push(encode_triple(g.can.ft_cob_id + 1, [0.0, ft.tau_i, 0.0], TORQUE_SCALE, self.sequence));
        }
        // The EPOS's actual values for the next SYNC.
        self.epos.position_counts = (p.n_r * s.phi_w * COUNTS_PER_REV / (2.0 * std::f64::consts::PI)).round() as i32;
        self.epos.velocity_rpm = (p.n_r * s.dphi_w * 60.0 / (2.0 * std::f64::consts::PI)).round() as i32;

        let mut out = LegInputs { mode: direct.mode, ..LegInputs::default() };
        let before = self.drive.sample_us;
        for f in &frames {
            self.traffic.count(f);
            self.drive.receive(now_us, f);
            for (i, asm) in self.imus.iter_mut().enumerate() {
                if let Some((gyro, acc)) = asm.receive(f, g.can.imu_cob_ids[i]) {
                    out.imu[i] = Some(ImuSample { t_us: now_us, gyro, acc });
                }
            }
            if let Some(([_, ty, _], _)) = exo_runtime::sensors::decode_triple(f, g.can.ft_cob_id + 1, TORQUE_SCALE) {
                out.force_torque = Some(ForceTorqueSample { t_us: now_us, tau_i: ty });
            }
        }
        let fresh = self.drive.sample_us != before;
        let link = direct.drive.unwrap_or_default();
        if fresh || self.drive.faulted() {
            let (counts, rpm) = self.drive.actual();
            out.drive = Some(DriveSample {
                t_us: now_us,
                motor_position: (counts as f64 * 2.0 * std::f64::consts::PI / COUNTS_PER_REV) as f32,
                motor_velocity: rad_s_of_rpm(rpm),
                link_angle: link.link_angle,
                link_velocity: link.link_velocity,
                fault: self.drive.faulted(),
            });
        }
        out
    }

    /// Act out a bus fault on the simulated EPOS (the first call only).
    pub fn inject(&mut self, fault: crate::faults::Fault) {
        if std::mem::replace(&mut self.injected, true) {
            return;
        }
        match fault {
            crate::faults::Fault::Emergency => {
                let mut frames = std::mem::take(&mut self.in_flight);
                self.epos.fail(0x2310, &mut frames);
                self.in_flight = frames;
            }
            crate::faults::Fault::HeartbeatLoss => self.epos.mute = true,
            _ => {}
        }
    }

    /// Send the runtime's command (SYNC + RPDO1) and return the setpoint the
    /// EPOS applies [rad/s at the motor].
    pub fn command(&mut self, g: &Gains, now_us: u64, command: f32) -> f64 {
        let mut out = heapless::Vec::<RawFrame, 4>::new();
        self.drive.tick(now_us, command, g.limits.max_motor_velocity_rad_s, true, (g.can.heartbeat_timeout_ms / 4).max(1), &mut out);
        for f in out.iter() {
            self.traffic.count(f);
            self.epos.receive(f, &mut self.in_flight);
        }
        rad_s_of_rpm(self.epos.setpoint_rpm) as f64
    }
}

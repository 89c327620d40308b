//! One leg's bus, the runtime's side: every received frame goes in
//! ([`LegBus::receive`]); once per tick the samples that arrived come out as
//! [`LegInputs`] ([`LegBus::take_inputs`]) and the tick's command goes out as
//! frames ([`LegBus::transmit`]). The same code runs over the simulated bus of
//! `exo-sim` and over SocketCAN in `exo-run`.

use crate::bus::canopen::{rad_s_of_rpm, RawFrame};
use crate::bus::drive::{Drive, Link, FRAMES_PER_TICK};
use crate::bus::ids::BusGains;
use crate::bus::sensors::{decode_link, decode_triple, ImuAssembler, TORQUE_SCALE};
use crate::core::gains::CheckedGains;
use crate::core::settings::CanConfig;
use crate::core::tick::{DriveSample, ForceTorqueSample, ImuSample, LegInputs, LinkSample, MotorVelocitySample, IMUS};
use heapless::Vec;

/// The motor angle [rad] of an encoder position in counts, in f32 only: whole
/// turns and the remainder apart, so that the angle keeps its resolution
/// however far the motor has turned (a product `counts × 2π/N` in f32 would
/// round the counts beyond 2²⁴).
pub fn motor_angle(counts: i32, counts_per_rev: u32) -> f32 {
    // i32 (a hardware division on a Cortex-M; i64 is a library call).
    let n = counts_per_rev.clamp(1, i32::MAX as u32) as i32;
    let (turns, rest) = (counts.div_euclid(n), counts.rem_euclid(n));
    let tau = 2.0 * core::f32::consts::PI;
    turns as f32 * tau + rest as f32 * (tau / n as f32)
}

/// The runtime's side of one leg's bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegBus {
    pub drive: Drive,
    can: CanConfig,
    imus: [ImuAssembler; IMUS],
    /// What arrived since the last [`LegBus::take_inputs`].
    pending: LegInputs,
    /// The TPDO1 and TPDO2 times already handed over.
    drive_sample_seen_us: Option<u64>,
    velocity_seen_us: Option<u64>,
    /// The link's (faulted, starting) as last handed over: a change is
    /// handed over at once, TPDO or not (a reset that restarts the link
    /// after a bus-off clears the fault before any TPDO comes).
    drive_link_seen: (bool, bool),
}

impl LegBus {
    #[inline(always)]
    pub fn new(g: BusGains) -> Self {
        let g = g.gains();
        Self {
            drive: Drive::new(&g.can, g.limits.max_motor_velocity_rad_s, g.limits.max_motor_slew_rad_s2),
            can: g.can,
            imus: [ImuAssembler::default(); IMUS],
            pending: LegInputs::default(),
            drive_sample_seen_us: None,
            velocity_seen_us: None,
            drive_link_seen: (false, false),
        }
    }

    /// Take one received frame.
    pub fn receive(&mut self, now_us: u64, f: &RawFrame) {
        self.drive.receive(now_us, f);
        for (i, asm) in self.imus.iter_mut().enumerate() {
            if let Some((gyro, acc)) = asm.receive(f, self.can.imu_cob_ids[i]) {
                self.pending.imu[i] = Some(ImuSample { t_us: now_us, gyro, acc });
            }
        }
        // The knee axis is the F/T sensor's y: τ_i is Ty of the torque frame.
        if let Some(([_, ty, _], _)) = decode_triple(f, self.can.ft_cob_id.wrapping_add(1), TORQUE_SCALE) {
            self.pending.force_torque = Some(ForceTorqueSample { t_us: now_us, tau_i: ty });
        }
        if let Some((angle, velocity, sequence)) = decode_link(f, self.can.link_cob_id) {
            self.pending.link = Some(LinkSample { t_us: now_us, angle, velocity, sequence: Some(sequence) });
        }
    }

    /// The CAN controller went bus-off: the drive is unreachable.
    pub fn bus_off(&mut self) {
        self.drive.bus_off();
    }

    /// The operator's reset, for the drive (the only way out of its fault).
    pub fn operator_reset(&mut self, now_us: u64) {
        self.drive.operator_reset(now_us);
    }

    /// The samples that arrived since the last call. Each part has its own
    /// time: the drive's status and position (a new TPDO1, or its fault),
    /// its velocity (a new TPDO2), the link encoder, each IMU, the F/T.
    pub fn take_inputs(&mut self, now_us: u64) -> LegInputs {
        let mut out = core::mem::take(&mut self.pending);
        let (counts, rpm) = self.drive.actual();
        let fresh = self.drive.sample_us.is_some() && self.drive.sample_us != self.drive_sample_seen_us;
        let faulted = self.drive.faulted();
        let starting = matches!(self.drive.link(), Link::Boot { .. } | Link::Configuring { .. } | Link::Resetting { .. });
        if fresh || faulted || (faulted, starting) != self.drive_link_seen {
            self.drive_sample_seen_us = self.drive.sample_us;
            self.drive_link_seen = (faulted, starting);
            out.drive = Some(DriveSample {
                t_us: self.drive.sample_us.unwrap_or(now_us),
                motor_position: motor_angle(counts, self.can.motor_counts_per_rev),
                enabled: self.drive.enabled(),
                fault: faulted,
                starting,
            });
        }
        if self.drive.velocity_us.is_some() && self.drive.velocity_us != self.velocity_seen_us {
            self.velocity_seen_us = self.drive.velocity_us;
            out.motor_velocity =
                Some(MotorVelocitySample { t_us: self.drive.velocity_us.unwrap_or(now_us), motor_velocity: rad_s_of_rpm(rpm) });
        }
        out
    }

    /// This tick's frames for `command` [rad/s at the motor]; `enable` (the
    /// leg's `enable_drive`: armed) enables the drive, false quick-stops and
    /// disables it.
    pub fn transmit(&mut self, now_us: u64, command: f32, enable: bool, out: &mut Vec<RawFrame, FRAMES_PER_TICK>) {
        self.drive.tick(now_us, command, enable, out);
    }
}

/// One leg of the runtime on its bus: the tick every shell runs (exo-run's
/// session, the firmware, the QEMU check). Frames go in as they arrive
/// ([`LegRuntime::receive`]); once per tick, the operator's edges in and
/// the frames to send out ([`LegRuntime::tick`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegRuntime {
    pub leg: crate::core::tick::Leg,
    pub bus: LegBus,
}

impl LegRuntime {
    // Inlined: built straight into its caller's place (a microcontroller's static), not copied there (the firmware's 4 KB stack).
    #[inline(always)]
    pub fn new(g: BusGains, kind: crate::core::control::ControllerKind) -> Self {
        Self { leg: crate::core::tick::Leg::new(kind), bus: LegBus::new(g) }
    }

    /// Take one received frame.
    pub fn receive(&mut self, now_us: u64, f: &RawFrame) {
        self.bus.receive(now_us, f);
    }

    /// The CAN controller went bus-off (or the interface failed).
    pub fn bus_off(&mut self) {
        self.bus.bus_off();
    }

    /// One tick at `now_us`: the operator's reset reaches the drive link
    /// first (the only way out of its fault), then what arrived goes through
    /// the leg's tick, and this tick's frames for the drive go to `out`.
    /// Not inlined: a bilateral shell calls it for each leg, and a copy of
    /// the tick is 13 KB of a microcontroller's flash.
    #[inline(never)]
    pub fn tick(
        &mut self,
        g: &CheckedGains,
        now_us: u64,
        operator: crate::core::supervisor::Operator,
        out: &mut Vec<RawFrame, FRAMES_PER_TICK>,
    ) -> crate::core::tick::LegOutputs {
        if operator.reset {
            self.bus.operator_reset(now_us);
        }
        let inputs = self.bus.take_inputs(now_us);
        let outputs = self.leg.step(g, now_us, &inputs, operator);
        self.bus.transmit(now_us, outputs.command, outputs.enable_drive, out);
        outputs
    }
}

#[cfg(test)]
mod tests {
    use super::motor_angle;

    #[test]
    fn the_motor_angle_keeps_its_resolution_far_from_zero() {
        for n in [500u32, 4096, 16384, 65536] {
            for counts in [0, 1, -1, 12_345, -98_765, 1 << 24, -(1 << 24) - 3, i32::MAX, i32::MIN] {
                let exact = counts as f64 * 2.0 * core::f64::consts::PI / n as f64;
                let got = motor_angle(counts, n) as f64;
                // The f32 rounding of the angle, or a hundredth of a count near zero.
                let tol = (exact.abs() * 4e-7).max(0.01 * 2.0 * core::f64::consts::PI / n as f64);
                assert!((got - exact).abs() <= tol, "{counts} counts of {n}: {got} vs {exact}");
            }
        }
    }
}

//! The 5 ms tick of one leg: estimator (Algorithm 1) → gait phase
//! (Algorithm 2) → cascade control → supervisor. [`Leg::step`] is the one
//! entry point, a pure function of (state, inputs) → outputs: clocks, CAN
//! and files stay outside, so the same core runs in tests, in the
//! simulator, on Linux and on a microcontroller. A bilateral exoskeleton
//! runs one [`Leg`] per leg with the same artifact.

use crate::core::control::{ControlOutput, Controller, ControllerKind, Measured};
use crate::core::estimator::ImuFilter;
use crate::core::gains::CheckedGains;
use crate::core::gait::{GaitDetector, GaitOutput, GaitSample, Phase};
use crate::core::kinematics::{Kinematics, LegKinematics};
use crate::core::knee_drift::{Cuff, KneeDrift};
use crate::core::predictor::GaitPredictor;
use crate::core::repetitive::RepetitiveCorrection;
use crate::core::settings::EstimatorConfig;
use crate::core::supervisor::{self, Decision, Source, State, Supervisor};

/// Thigh, shank and foot.
pub const IMUS: usize = 3;
/// The IMUs as the supervisor's sources, in the order of the legs' IMU inputs.
const IMU_SOURCES: [Source; IMUS] = [Source::ThighImu, Source::ShankImu, Source::FootImu];
/// A bilateral exoskeleton.
pub const LEGS: usize = 2;

/// One IMU sample (sensor frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    pub t_us: u64,
    /// [rad/s]
    pub gyro: [f32; 3],
    /// [m/s²], specific force.
    pub acc: [f32; 3],
}

/// One F/T sample, already projected on the knee axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceTorqueSample {
    pub t_us: u64,
    /// Interaction torque τ_i [Nm].
    pub tau_i: f32,
}

/// The drive's status and position (TPDO1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriveSample {
    pub t_us: u64,
    /// Motor position [rad at the motor].
    pub motor_position: f32,
    /// The drive reports operation enabled (statusword).
    pub enabled: bool,
    /// EMCY, the fault state, a missed heartbeat, a state the runtime did
    /// not command, a reboot: latched by the drive link.
    pub fault: bool,
    /// The drive link is starting (NMT reset, configuration) or resetting a
    /// fault: not ready to be armed.
    pub starting: bool,
}

/// The drive's velocity (TPDO2).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorVelocitySample {
    pub t_us: u64,
    /// [rad/s at the motor]
    pub motor_velocity: f32,
}

/// The link (joint) encoder.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkSample {
    pub t_us: u64,
    /// Link angle φ_r [rad] and velocity [rad/s].
    pub angle: f32,
    pub velocity: f32,
    /// The frame's sequence counter (`None`: a source without one); a
    /// sample with the previous one's counter is a replay.
    pub sequence: Option<u8>,
}

/// What arrived for one leg since the last tick (`None`: nothing new). Each
/// part has its own freshness check.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegInputs {
    pub imu: [Option<ImuSample>; IMUS],
    pub force_torque: Option<ForceTorqueSample>,
    pub drive: Option<DriveSample>,
    pub motor_velocity: Option<MotorVelocitySample>,
    pub link: Option<LinkSample>,
    /// A Markov mode given from outside (the paper's free-movement
    /// experiment draws θ from the chain); `None`: the gait detector's phase.
    pub mode: Option<u8>,
}

/// A fixed-size record of one leg's tick, for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    pub phase: Phase,
    /// The Markov mode the controller used (the phase's, or the one given).
    pub mode: u8,
    pub knee_angle: f32,
    pub knee_velocity: f32,
    pub ankle_acceleration: f32,
    pub measured: Measured,
    pub control: ControlOutput,
    pub gait: GaitOutput,
    /// The F/T reading against the link's dynamics and the attachment
    /// ([`crate::core::ft_check`]): `ft.attachment` is what
    /// `limits.max_ft_residual_nm` bounds.
    pub ft: crate::core::ft_check::ForceTorqueResiduals,
    /// Each IMU's gravity residual (thigh, shank, foot) [rad]: its filter's
    /// trust in its attitude ([`crate::core::estimator::ImuHealth`]). Only
    /// the residual: the record is copied on the firmware's 4 KB stack.
    pub imu_gravity_residual: [f32; IMUS],
    /// The gyros' knee against the robot's (`estimator.max_knee_drift_rad` bounds it) [rad].
    pub knee_drift: f32,
}

/// One leg's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegOutputs {
    /// Motor velocity command that goes to the drive [rad/s at the motor].
    pub command: f32,
    /// Whether the drive's power stage may be on (armed and not stopped):
    /// the bus enables the drive, or quick-stops and disables it.
    pub enable_drive: bool,
    pub supervisor: Decision,
    pub telemetry: Telemetry,
}

/// One leg's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    filters: [ImuFilter; IMUS],
    last_imu: [Option<ImuSample>; IMUS],
    last_ft: Option<ForceTorqueSample>,
    last_drive: Option<DriveSample>,
    last_velocity: Option<MotorVelocitySample>,
    last_link: Option<LinkSample>,
    kinematics: LegKinematics,
    gait: GaitDetector,
    /// The wearer's stride, learnt for the predictive feed-forward.
    predictor: GaitPredictor,
    repetitive: RepetitiveCorrection,
    controller: Controller,
    supervisor: Supervisor,
    last_tick_us: Option<u64>,
    /// Per source: consecutive bit-identical samples, and whether the newest
    /// sample is invalid (non-finite, or frozen).
    identical: [u16; Source::COUNT],
    invalid: [bool; Source::COUNT],
    /// The F/T reading against the models that do not use it.
    ft_check: crate::core::ft_check::ForceTorqueCheck,
    knee_drift: KneeDrift,
    /// When the IMUs' first samples came [µs] (the estimator's settling starts).
    first_imu_us: Option<u64>,
    /// The knee estimate and the wheel's angle (motor / N_r) when the link
    /// encoder's reading last changed, and whether its newest sample
    /// repeated the previous one's counter.
    link_moved_at: Option<(f32, f32)>,
    link_replayed: bool,
}

/// A duration in µs as seconds. Through u32 (a hardware conversion on a
/// Cortex-M4F; u64 → f32 is a library call): the same rounding for any
/// gap under 71 minutes, and longer ones saturate there.
fn seconds(us: u64) -> f32 {
    us.min(u32::MAX as u64) as u32 as f32 * 1e-6
}

/// Whether every value is finite.
fn finite(values: &[f32]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl Leg {
    pub const fn new(kind: ControllerKind) -> Self {
        Self {
            filters: [ImuFilter::new(), ImuFilter::new(), ImuFilter::new()],
            last_imu: [None; IMUS],
            last_ft: None,
            last_drive: None,
            last_velocity: None,
            last_link: None,
            kinematics: LegKinematics::new(),
            gait: GaitDetector::new(),
            predictor: GaitPredictor::new(),
            repetitive: RepetitiveCorrection::new(),
            controller: Controller::new(kind),
            supervisor: Supervisor::new(),
            last_tick_us: None,
            identical: [0; Source::COUNT],
            invalid: [false; Source::COUNT],
            ft_check: crate::core::ft_check::ForceTorqueCheck::new(),
            knee_drift: KneeDrift::new(),
            first_imu_us: None,
            link_moved_at: None,
            link_replayed: false,
        }
    }

    /// The supervisor's state after the last tick.
    pub fn state(&self) -> State {
        self.supervisor.state()
    }

    /// Judge a new sample of `source`: invalid when not finite, or when it is
    /// the `max_identical`-th bit-identical sample in a row (0: no check).
    fn judge(&mut self, source: Source, finite: bool, same_as_last: bool, max_identical: u16) {
        let i = source as usize;
        // Saturating: a long freeze must not wrap the count and switch the check off.
        self.identical[i] = if same_as_last { self.identical[i].saturating_add(1) } else { 0 };
        let frozen = max_identical > 0 && self.identical[i] >= max_identical - 1;
        self.invalid[i] = !finite || frozen;
    }

    /// Estimator: new IMU samples through their filters; knee and ankle kinematics.
    fn estimate(&mut self, g: &CheckedGains, inputs: &LegInputs) -> Kinematics {
        let cfg = &g.estimator;
        for i in 0..IMUS {
            if let Some(s) = inputs.imu[i] {
                let same = self.last_imu[i].is_some_and(|p| p.gyro == s.gyro && p.acc == s.acc);
                self.judge(IMU_SOURCES[i], finite(&s.gyro) && finite(&s.acc), same, g.limits.max_identical_samples);
                let dt = match self.last_imu[i] {
                    Some(p) if s.t_us > p.t_us => seconds(s.t_us - p.t_us),
                    _ => 1.0 / cfg.imu_rate_hz,
                };
                self.filters[i].update(cfg, &s.gyro, &s.acc, dt);
                self.last_imu[i] = Some(s);
            }
        }
        let q = [self.filters[0].attitude(), self.filters[1].attitude(), self.filters[2].attitude()];
        let gyro = [0, 1, 2].map(|i| self.last_imu[i].map_or([0.0; 3], |s| s.gyro));
        let bias = [0, 1, 2].map(|i| self.filters[i].bias());
        self.kinematics.update(cfg, &q, &gyro, &bias, g.derived().derivative_pole, g.ts_s)
    }

    /// The first IMU whose filter has lost trust in its attitude.
    fn unhealthy_imu(&self, cfg: &EstimatorConfig) -> Option<Source> {
        (0..IMUS).find(|&i| self.filters[i].health().unhealthy(cfg)).map(|i| IMU_SOURCES[i])
    }

    /// Take this tick's drive, velocity and link samples (encoders
    /// legitimately repeat at rest: only finiteness is judged).
    fn take_drive(&mut self, inputs: &LegInputs) {
        if let Some(d) = inputs.drive {
            self.judge(Source::Drive, d.motor_position.is_finite(), false, 0);
            self.last_drive = Some(d);
        }
        if let Some(v) = inputs.motor_velocity {
            self.judge(Source::MotorVelocity, v.motor_velocity.is_finite(), false, 0);
            self.last_velocity = Some(v);
        }
        if let Some(l) = inputs.link {
            self.judge(Source::LinkEncoder, finite(&[l.angle, l.velocity]), false, 0);
            let previous = self.last_link;
            self.link_replayed = matches!((l.sequence, previous.and_then(|p| p.sequence)), (Some(a), Some(b)) if a == b);
            if previous.is_none_or(|p| p.angle != l.angle) {
                // It moved: the knee and the wheel now are where the link was last seen moving.
                self.link_moved_at = None;
            }
            self.last_link = Some(l);
        }
    }

    /// The link encoder's angle has not changed while both the knee
    /// estimate and the wheel (the motor through the gear) moved past
    /// [`crate::core::gains::Derived::frozen_link_rad`] (were the link really
    /// still, the cuff would carry a quarter of the τ_i limit), or its
    /// sample repeated the previous counter: the encoder is
    /// frozen or replayed. Both must move: a knee estimate that drifts while
    /// the robot stands still (a slipping IMU) is not the encoder's fault.
    fn link_encoder_lies(&mut self, g: &CheckedGains, knee_angle: f32, settled: bool) -> bool {
        let wheel = self.last_drive.map_or(0.0, |d| d.motor_position / g.robot.n_r);
        if !settled {
            self.link_moved_at = None;
            return self.link_replayed;
        }
        let (knee0, wheel0) = *self.link_moved_at.get_or_insert((knee_angle, wheel));
        let bound = g.derived().frozen_link_rad;
        let moved = |now: f32, then: f32| !((now - then).abs() <= bound);
        self.link_replayed || (moved(knee_angle, knee0) && moved(wheel, wheel0))
    }

    /// One tick of this leg, with the operator's edges of this tick.
    pub fn step(&mut self, g: &CheckedGains, now_us: u64, inputs: &LegInputs, operator: supervisor::Operator) -> LegOutputs {
        let tick_interval_us = self.last_tick_us.map_or(0, |t| now_us.saturating_sub(t));
        let dt = match self.last_tick_us {
            Some(t) if now_us > t => seconds(now_us - t),
            _ => g.ts_s,
        };
        self.last_tick_us = Some(now_us);
        if let Some(f) = inputs.force_torque {
            let same = self.last_ft.is_some_and(|p| p.tau_i == f.tau_i);
            self.judge(Source::ForceTorque, f.tau_i.is_finite(), same, g.limits.max_identical_samples);
            self.last_ft = inputs.force_torque;
        }
        self.take_drive(inputs);
        let Kinematics { knee_angle, knee_velocity, knee_gyro_rate, ankle_acceleration, foot_rate, thigh } = self.estimate(g, inputs);
        if self.first_imu_us.is_none() && self.last_imu.iter().all(Option::is_some) {
            self.first_imu_us = Some(now_us);
        }
        let settle_us = (g.estimator.settle_s * 1e6) as u64;
        let estimator_settled = self.first_imu_us.is_some_and(|t| now_us.saturating_sub(t) >= settle_us);
        // Judged on a new sample only: a missing one is the stale check's.
        if inputs.link.is_some() && self.link_encoder_lies(g, knee_angle, estimator_settled) {
            self.invalid[Source::LinkEncoder as usize] = true;
        }
        if operator.arm && self.supervisor.state() == State::Ready {
            // The stuck-phase timer counts from the arming: the wearer stood
            // still while the leg was disarmed.
            self.gait.restart_timer();
        }
        let gait = self.gait.update(&g.gait, &GaitSample { ankle_acceleration, foot_rate, knee_rate: knee_velocity }, dt);
        // The predictor runs only when its feed-forward is used (its cost
        // stays off the tick otherwise).
        // It also judges whether the current stride still matches the learnt
        // one, which the repetitive correction fades with.
        let repetitive_on = g.outer.repetitive_gain > 0.0 && g.outer.repetitive_max_nm > 0.0;
        let knee_ahead = if g.outer.predictive_feedforward > 0.0 || repetitive_on {
            if gait.standing || gait.lost {
                self.predictor.pause();
                None
            } else {
                let ahead = self.predictor.update(knee_angle, dt, gait.heel_strike, gait.stuck, g.outer.prediction_lead_s);
                ahead.filter(|_| g.outer.predictive_feedforward > 0.0)
            }
        } else {
            None
        };
        let drive = self.last_drive.unwrap_or_default();
        let link = self.last_link.unwrap_or_default();
        // Learnt and applied only while running (forgotten otherwise).
        let running = self.supervisor.state() == State::Running;
        let tau_i = self.last_ft.map_or(0.0, |f| f.tau_i);
        let repetitive = self.repetitive.update(&g.outer.repetitive(), tau_i, dt, &gait, running, self.predictor.trust());
        let measured = Measured {
            // τ_r = K_s (φ_w − φ_r), φ_w = φ_m / N_r (eq. 3).
            tau_r: g.robot.k_s * (drive.motor_position / g.robot.n_r - link.angle),
            motor_velocity: self.last_velocity.map_or(0.0, |v| v.motor_velocity),
            tau_i,
            dphi_r: link.velocity,
            phi_r: link.angle,
            dphi_h: knee_velocity,
            phi_h: knee_angle,
            thigh,
            link_hanging: crate::core::normative::hanging_torque(
                g.robot.m_r,
                g.robot.d_r,
                g.robot.j_r,
                g.derived().thigh_length_m,
                thigh,
                link.angle,
            ),
            knee_ahead,
            repetitive,
        };
        // The F/T against the link's dynamics (eq. 4) and the attachment
        // (eq. 1): a persistent residual is an offset or a drift, which hides
        // a real τ_i from the controller.
        let r = &g.robot;
        let link_state =
            crate::core::ft_check::LinkState { tau_r: measured.tau_r, dphi_r: measured.dphi_r, hanging: measured.link_hanging };
        let sensed = self.last_ft.is_some() && self.last_drive.is_some() && self.last_link.is_some() && self.last_imu[0].is_some();
        let tau_i_attachment = r.k_a * (measured.phi_r - measured.phi_h) + r.b_a * (measured.dphi_r - measured.dphi_h);
        let disarmed = self.supervisor.state() == State::Ready;
        let ft = self.ft_check.update(g, sensed, measured.tau_i, &link_state, tau_i_attachment, disarmed);
        let ft_residual = ft.attachment;
        let armed = matches!(self.supervisor.state(), State::Arming | State::Running);
        let cuff = Cuff { k_a: r.k_a, b_a: r.b_a, window_s: g.estimator.knee_drift_window_s, limit_rad: g.estimator.max_knee_drift_rad };
        let knee_drift = self.knee_drift.update(&cuff, knee_gyro_rate, measured.phi_r, tau_i, dt, armed);
        let stamps = [
            self.last_imu[0].map(|s| s.t_us),
            self.last_imu[1].map(|s| s.t_us),
            self.last_imu[2].map(|s| s.t_us),
            self.last_ft.map(|s| s.t_us),
            self.last_drive.map(|s| s.t_us),
            self.last_velocity.map(|s| s.t_us),
            self.last_link.map(|s| s.t_us),
        ];
        let sup_inputs = supervisor::Inputs {
            now_us,
            last_sample_us: stamps,
            invalid: self.invalid,
            measured,
            // A wearer standing still while disarmed is no stuck gait; armed, it is.
            gait_stuck: armed && gait.stuck && inputs.mode.is_none(),
            ft_inconsistent: armed && !(ft_residual.abs() <= g.limits.max_ft_residual_nm),
            // Absolute: from the first samples on, armed or not (an offset keeps the leg from being ready).
            ft_implausible: !(ft.link_mean.abs() <= g.limits.max_ft_offset_nm
                && ft.link_mean_square <= g.limits.max_ft_link_rms_nm * g.limits.max_ft_link_rms_nm),
            // In µs, integer (a u64 → f32 conversion is a library call on a Cortex-M4F).
            tick_overrun: tick_interval_us > g.derived().tick_interval_us,
            drive_starting: drive.starting,
            // From the settling on (the residual is large while the filters converge), armed or not.
            estimator_unhealthy: if estimator_settled { self.unhealthy_imu(&g.estimator) } else { None },
            knee_drift: armed && !(knee_drift.abs() <= g.estimator.max_knee_drift_rad),
            estimator_settled,
            drive_fault: drive.fault,
            drive_enabled: drive.enabled,
            operator,
        };
        let mode = inputs.mode.map_or(g.mode_of_phase(gait.phase), usize::from);
        let was_running = self.supervisor.state() == State::Running;
        let mut control = ControlOutput::default();
        // A tick without every part of the drive's sample holds the last
        // command: integrating against a stale τ_r or velocity would wind the
        // command up while the supervisor waits out its stale limit.
        let complete = inputs.drive.is_some() && inputs.motor_velocity.is_some() && inputs.link.is_some();
        let controller = &mut self.controller;
        let decision = self.supervisor.step(&g.limits, g.derived().stale_us, &sup_inputs, || {
            if !was_running {
                // Entering Running: the command starts from the measured motor
                // velocity, within the slew limit from there.
                controller.arm(g, &measured);
            }
            control = if complete { controller.step(g, mode, &measured) } else { controller.hold() };
            control.command
        });
        if decision.state != State::Running {
            self.controller.idle(g, &measured);
        }
        LegOutputs {
            command: decision.command,
            enable_drive: decision.enable_drive,
            supervisor: decision,
            telemetry: Telemetry {
                phase: gait.phase,
                mode: mode.min(u8::MAX as usize) as u8,
                knee_angle,
                knee_velocity,
                ankle_acceleration,
                measured,
                control,
                gait,
                ft,
                imu_gravity_residual: self.filters.map(|f| f.health().gravity_residual_rad),
                knee_drift,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use supervisor::{Operator, Reason};

    /// The paper's artifact with no settling time, so a test leg is ready
    /// in its first tick (the settling has a test of its own).
    fn gains() -> CheckedGains {
        let mut g = crate::core::paper().into_inner();
        // (Without the earth-frame average, which needs seconds to settle.)
        (g.estimator.settle_s, g.estimator.earth_acc_lowpass_hz) = (0.0, 0.0);
        CheckedGains::new(g).unwrap()
    }

    #[test]
    fn a_leg_is_not_ready_before_the_estimator_settles() {
        let g = crate::core::paper();
        let mut leg = Leg::new(ControllerKind::Markovian);
        let settle_ticks = (g.estimator.settle_s / g.ts_s) as u64;
        let still = |t| LegInputs { mode: Some(0), ..standing(t, false) }; // a given mode: no stuck gait
        for k in 1..settle_ticks {
            let o = leg.step(&g, 5000 * k, &still(5000 * k), ARM);
            assert_eq!((o.supervisor.state, o.supervisor.latched), (State::Init, Some(Reason::EstimatorSettling)), "tick {k}");
        }
        for k in settle_ticks..settle_ticks + 3 {
            leg.step(&g, 5000 * k, &still(5000 * k), NONE);
        }
        assert_eq!(leg.state(), State::Ready);
    }

    const ARM: Operator = Operator { arm: true, stop: false, reset: false, lost: false };
    const RESET: Operator = Operator { arm: false, stop: false, reset: true, lost: false };
    const NONE: Operator = Operator { arm: false, stop: false, reset: false, lost: false };

    /// Standing still, with the least-significant-bit noise every real
    /// sensor has; the drive `enabled` as reported.
    fn standing(t_us: u64, enabled: bool) -> LegInputs {
        let lsb = 1e-4 * ((t_us / 5000) % 3) as f32;
        let imu = ImuSample { t_us, gyro: [lsb, 0.0, 0.0], acc: [0.0, 0.0, 9.81 + lsb] };
        LegInputs {
            imu: [Some(imu); IMUS],
            force_torque: Some(ForceTorqueSample { t_us, tau_i: lsb }),
            drive: Some(DriveSample { t_us, enabled, ..DriveSample::default() }),
            motor_velocity: Some(MotorVelocitySample { t_us, motor_velocity: 0.0 }),
            link: Some(LinkSample { t_us, ..LinkSample::default() }),
            mode: None,
        }
    }

    /// A leg armed by the operator and running (the drive reports enabled).
    fn running(g: &CheckedGains) -> Leg {
        let mut leg = Leg::new(ControllerKind::Markovian);
        assert_eq!(leg.step(g, 5000, &standing(5000, false), NONE).supervisor.state, State::Ready);
        let o = leg.step(g, 10000, &standing(10000, false), ARM);
        assert_eq!((o.supervisor.state, o.enable_drive), (State::Arming, true));
        assert_eq!(leg.step(g, 15000, &standing(15000, true), NONE).supervisor.state, State::Running);
        leg
    }

    /// Run one leg to `Running`, then feed `broken(k)` from tick k = 0 on and
    /// return (ticks until the safe stop, reason).
    fn ticks_to_stop(broken: impl Fn(u64, LegInputs) -> LegInputs) -> (u64, Option<Reason>) {
        let g = gains();
        let mut leg = running(&g);
        for k in 0..100u64 {
            let now = 20000 + k * 5000;
            let o = leg.step(&g, now, &broken(k, standing(now, true)), NONE);
            if o.supervisor.state != State::Running {
                assert_eq!((o.command, o.enable_drive), (0.0, false), "the safe command and the drive off in the stopping tick");
                return (k, o.supervisor.latched);
            }
        }
        (u64::MAX, None)
    }

    #[test]
    fn a_non_finite_imu_sample_stops_the_robot_in_the_same_tick() {
        // The filter would skip it and the knee estimate stay finite: the
        // sample itself must be judged.
        let (k, reason) = ticks_to_stop(|_, mut i| {
            if let Some(s) = i.imu[1].as_mut() {
                s.gyro[1] = f32::NAN;
            }
            i
        });
        assert_eq!((k, reason), (0, Some(Reason::InvalidSample(Source::ShankImu))));
    }

    /// An accelerometer that reads at its range, sample after sample (the
    /// lsb of `standing` keeps it from being a frozen source): the filter
    /// stops trusting it, and after `estimator.max_untrusted_s` the leg stops
    /// naming the IMU.
    #[test]
    fn an_imu_at_its_range_stops_the_robot_once_it_is_untrusted_long_enough() {
        let g = gains();
        let range = g.estimator.accelerometer_range_m_s2;
        for imu in 0..IMUS {
            let (k, reason) = ticks_to_stop(|_, mut i| {
                if let Some(s) = i.imu[imu].as_mut() {
                    s.acc[0] = range;
                }
                i
            });
            let expected = (g.estimator.max_untrusted_s / g.ts_s) as u64;
            assert_eq!(reason, Some(Reason::EstimatorUnhealthy(IMU_SOURCES[imu])));
            assert!(k.abs_diff(expected) <= 2, "IMU {imu}: stopped after {k} ticks, limit {expected}");
        }
    }

    #[test]
    fn a_frozen_force_torque_sensor_stops_the_robot() {
        let g = gains();
        let (k, reason) = ticks_to_stop(|_, mut i| {
            i.force_torque = i.force_torque.map(|f| ForceTorqueSample { tau_i: 0.25, ..f });
            i
        });
        // The first frozen sample starts the count: stopped on the max-th identical one.
        assert_eq!(reason, Some(Reason::InvalidSample(Source::ForceTorque)));
        assert_eq!(k + 1, g.limits.max_identical_samples as u64);
    }

    #[test]
    fn a_long_freeze_never_switches_the_frozen_check_off() {
        // 40ed771 counted identical samples in a u16 and added 1: at 65 535
        // the sum wrapped (release) and a frozen F/T passed after a reset.
        let g = gains();
        let mut leg = Leg::new(ControllerKind::Markovian);
        for k in 0..70_000u64 {
            let now = 5000 * (k + 1);
            let mut i = standing(now, false);
            i.force_torque = Some(ForceTorqueSample { t_us: now, tau_i: 0.25 });
            let op = if k % 2 == 0 { RESET } else { ARM };
            let o = leg.step(&g, now, &i, op);
            // Frozen from the max-th identical sample on, for good.
            if k >= g.limits.max_identical_samples as u64 {
                assert!(!matches!(o.supervisor.state, State::Ready | State::Arming | State::Running), "tick {k}: {:?}", o.supervisor.state);
            }
        }
    }

    #[test]
    fn each_part_of_the_drive_sample_has_its_own_freshness() {
        // A lost TPDO2 (velocity) or link encoder frame is its own stale
        // source; on 40ed771 the velocity silently kept its last value.
        let g = gains();
        let stale_ticks = g.derived().stale_us / 5000;
        for (source, drop) in [
            (Source::MotorVelocity, (|i: &mut LegInputs| i.motor_velocity = None) as fn(&mut LegInputs)),
            (Source::LinkEncoder, |i: &mut LegInputs| i.link = None),
            (Source::Drive, |i: &mut LegInputs| i.drive = None),
        ] {
            let (k, reason) = ticks_to_stop(|_, mut i| {
                drop(&mut i);
                i
            });
            assert_eq!(reason, Some(Reason::Stale(source)));
            assert_eq!(k, stale_ticks, "{source:?}: stopped after the stale limit");
        }
    }

    #[test]
    fn the_controller_waits_for_the_drive_and_starts_from_the_measured_velocity() {
        let g = gains();
        let mut leg = Leg::new(ControllerKind::Markovian);
        for k in 1..50u64 {
            let o = leg.step(&g, 5000 * k, &standing(5000 * k, true), NONE);
            assert_eq!((o.command, o.enable_drive), (0.0, false), "never armed by start-up alone");
        }
        let o = leg.step(&g, 250_000, &standing(250_000, false), ARM);
        assert_eq!((o.supervisor.state, o.command), (State::Arming, 0.0));
        // The drive turns at 300 rad/s when it reports enabled (it was moved by
        // hand, say): the first command is within one slew step of that.
        let mut i = standing(255_000, true);
        i.motor_velocity = Some(MotorVelocitySample { t_us: 255_000, motor_velocity: 300.0 });
        let o = leg.step(&g, 255_000, &i, NONE);
        assert_eq!(o.supervisor.state, State::Running);
        let step = g.limits.max_motor_slew_rad_s2 * g.ts_s;
        assert!((o.command - 300.0).abs() <= step + 1e-3, "first command {} vs measured 300", o.command);
    }

    #[test]
    fn both_legs_start_run_and_stop_independently() {
        let g = gains();
        let mut legs = [running(&g), running(&g)];
        // The right F/T stops arriving: only the right leg stops, within the stale limit.
        let mut last = None;
        for k in 0..10 {
            let now = 20000 + k * 5000;
            let mut right = standing(now, true);
            right.force_torque = None;
            last = Some([legs[0].step(&g, now, &standing(now, true), NONE), legs[1].step(&g, now, &right, NONE)]);
        }
        let last = last.unwrap();
        assert_eq!(last[0].supervisor.state, State::Running);
        assert_eq!(last[1].supervisor.state, State::SafeStop);
        assert_eq!((last[1].command, last[1].enable_drive), (0.0, false));
        assert_eq!(last[1].supervisor.latched, Some(Reason::Stale(Source::ForceTorque)));
    }

    #[test]
    fn an_ft_offset_drift_is_caught_by_the_absolute_check() {
        // The F/T reading drifts away from what the link's own sensors say
        // (the encoders and IMUs see no motion): stopped once the low-passed
        // residual passes the offset bound, long before the attachment
        // check's wider one (the drift is absolute; no reference at arming).
        let g = gains();
        let mut leg = running(&g);
        let mut stopped = None;
        for k in 0..4000u64 {
            let now = 20000 + k * 5000;
            let mut i = standing(now, true);
            i.mode = Some(1); // a given mode: standing still is no stuck gait here
            let drift = 1.0 * k as f32 * g.ts_s; // 1 Nm/s
            i.force_torque = i.force_torque.map(|f| ForceTorqueSample { tau_i: f.tau_i + drift, ..f });
            let o = leg.step(&g, now, &i, NONE);
            if o.supervisor.state != State::Running {
                stopped = Some((k, o.supervisor.latched));
                break;
            }
        }
        let (k, reason) = stopped.expect("the drift is caught");
        assert_eq!(reason, Some(Reason::ForceTorqueImplausible));
        // A ramp through the first-order low-pass trails by its time constant τ:
        // the mean is r (t − τ (1 − e^(−t/τ))), which crosses the bound B between B/r and B/r + τ.
        let (bound, tau) = (g.limits.max_ft_offset_nm, g.limits.ft_residual_time_constant_s);
        let t = k as f32 * g.ts_s;
        assert!(t > bound && t < bound + tau + 0.1, "stopped after {t} s at 1 Nm/s (bound {bound} Nm, τ {tau} s)");
    }

    #[test]
    fn an_ft_offset_present_from_the_start_keeps_the_leg_from_being_ready() {
        // Before, the residual was taken relative to its value at arming:
        // offsets of 5, 10 and 20 Nm ran 30 s without a stop.
        let g = gains();
        for offset in [5.0f32, 10.0, 20.0] {
            let mut leg = Leg::new(ControllerKind::Markovian);
            let mut last = None;
            for k in 1..2000u64 {
                let now = 5000 * k;
                let mut i = standing(now, false);
                i.mode = Some(1);
                i.force_torque = i.force_torque.map(|f| ForceTorqueSample { tau_i: f.tau_i + offset, ..f });
                last = Some(leg.step(&g, now, &i, ARM));
                assert_ne!(leg.state(), State::Arming, "offset {offset} Nm: armed at tick {k}");
            }
            let o = last.unwrap();
            assert_eq!(
                (o.supervisor.state, o.supervisor.latched),
                (State::Init, Some(Reason::ForceTorqueImplausible)),
                "offset {offset} Nm"
            );
        }
    }

    /// Standing inputs with the shank tilted `knee` about the joint axis,
    /// turning at `rate` (its accelerometer and gyro), the motor at `motor`
    /// and the link still at 0.
    fn tilted(t_us: u64, knee: f32, rate: f32, motor: f32) -> LegInputs {
        let mut i = standing(t_us, true);
        let (sin, cos) = (libm::sinf(knee), libm::cosf(knee));
        if let Some(shank) = i.imu[1].as_mut() {
            shank.acc = [-9.81 * sin, 0.0, 9.81 * cos];
            shank.gyro = [0.0, rate, 0.0];
        }
        i.drive = i.drive.map(|d| DriveSample { motor_position: motor, ..d });
        i.mode = Some(1);
        i
    }

    #[test]
    fn a_frozen_link_encoder_is_caught_once_the_knee_and_the_wheel_have_moved() {
        // Before, the link encoder had no frozen check: it stopped only on
        // misalignment, 710 ms and 10.9 Nm after it froze.
        let frozen = |g: &CheckedGains| {
            let (mut leg, mut k) = (running(g), 0u64);
            loop {
                k += 1;
                let now = 20_000 + k * 5000;
                // The wearer bends the knee at 1 rad/s; the wheel follows it.
                let angle = 0.005 * k as f32;
                let mut i = tilted(now, angle, 1.0, g.robot.n_r * angle);
                // The F/T as the frozen reading makes it look (the spring winding
                // up), so that only the encoder's own check can tell.
                i.force_torque = i.force_torque.map(|f| ForceTorqueSample { tau_i: f.tau_i + g.robot.k_s * angle, ..f });
                let o = leg.step(g, now, &i, NONE);
                if o.supervisor.state != State::Running || k > 400 {
                    break (o.supervisor.latched, k, o.telemetry.knee_angle);
                }
            }
        };
        // The knee drift check sees the knee's gyros leave the frozen
        // encoder first; at its loosest limit, the encoder's own check is measured.
        let g = gains();
        let (reason, k, knee) = frozen(&g);
        assert_eq!(reason, Some(Reason::KneeDrift), "knee estimate {knee}");
        assert!((k as f32 * 0.005) <= 1.2 * g.estimator.max_knee_drift_rad + 0.01, "the drift check after {} rad", k as f32 * 0.005);
        let mut loose = (*g).clone();
        loose.estimator.max_knee_drift_rad = 0.35;
        let loose = CheckedGains::new(loose).unwrap();
        let (reason, k, knee) = frozen(&loose);
        assert_eq!(reason, Some(Reason::InvalidSample(Source::LinkEncoder)), "knee estimate {knee}");
        let bound = g.derived().frozen_link_rad;
        assert!((k as f32 * 0.005) < 3.0 * bound, "caught after {} rad of knee motion (bound {bound} rad)", k as f32 * 0.005);
        // The knee estimate drifting (a slipping IMU) with the wheel still is not the encoder's fault.
        let (mut leg, mut k) = (running(&g), 0u64);
        while k < 200 {
            k += 1;
            let now = 20_000 + k * 5000;
            let o = leg.step(&g, now, &tilted(now, (0.005 * k as f32).min(0.08), if k < 16 { 1.0 } else { 0.0 }, 0.0), NONE);
            assert_ne!(o.supervisor.latched, Some(Reason::InvalidSample(Source::LinkEncoder)), "tick {k}");
        }
    }

    #[test]
    fn a_replayed_link_encoder_frame_is_caught_in_its_tick() {
        let g = gains();
        let (mut leg, mut stopped) = (running(&g), None);
        for k in 0..10u64 {
            let now = 20_000 + k * 5000;
            let mut i = standing(now, true);
            i.mode = Some(1);
            // Counting until tick 5, then the same frame again.
            i.link = i.link.map(|l| LinkSample { sequence: Some(k.min(5) as u8), ..l });
            let o = leg.step(&g, now, &i, NONE);
            if o.supervisor.state != State::Running {
                stopped = Some((k, o.supervisor.latched));
                break;
            }
        }
        assert_eq!(stopped, Some((6, Some(Reason::InvalidSample(Source::LinkEncoder)))));
    }

    #[test]
    fn no_input_sequence_lets_an_unbounded_command_out() {
        // The F/T checks as loose as their rules allow: random inputs are no plant.
        let mut g = gains().into_inner();
        (g.limits.max_ft_offset_nm, g.limits.max_ft_link_rms_nm) = (5.0, 6.0);
        let g = CheckedGains::new(g).unwrap();
        let mut rt = [Leg::new(ControllerKind::Markovian), Leg::new(ControllerKind::Markovian)];
        struct Rng(u64);
        impl Rng {
            fn next(&mut self) -> f64 {
                self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (self.0 >> 11) as f64 / (1u64 << 53) as f64
            }
            /// Mostly a value in ±scale, rarely NaN, infinite or huge.
            fn value(&mut self, scale: f32) -> f32 {
                match (self.next() * 1000.0) as u32 {
                    0 => f32::NAN,
                    1 => f32::INFINITY,
                    2 => -1e30,
                    3..=9 => ((self.next() * 2.0 - 1.0) as f32) * scale * 100.0,
                    _ => ((self.next() * 2.0 - 1.0) as f32) * scale,
                }
            }
        }
        let mut r = Rng(3);
        let mut running = 0usize;
        // Miri interprets every instruction: a shorter run there, same checks.
        let ticks = if cfg!(miri) { 400u64 } else { 20_000 };
        for k in 1..ticks {
            let now = k * 5000;
            let mut legs = [LegInputs::default(); LEGS];
            for leg in &mut legs {
                for imu in &mut leg.imu {
                    if r.next() < 0.98 {
                        *imu = Some(ImuSample {
                            t_us: now,
                            gyro: [r.value(0.05), r.value(0.05), r.value(0.05)],
                            acc: [r.value(1.0), r.value(1.0), 9.81 + r.value(1.0)],
                        });
                    }
                }
                if r.next() < 0.99 {
                    leg.force_torque = Some(ForceTorqueSample { t_us: now, tau_i: r.value(2.0) });
                }
                if r.next() < 0.99 {
                    // The link and the motor mostly agree through the spring
                    // (so that the F/T checks let the leg run at times).
                    let angle = r.value(0.1);
                    let motor_position = g.robot.n_r * (angle + r.value(0.01));
                    leg.drive = Some(DriveSample {
                        t_us: now,
                        motor_position,
                        enabled: r.next() < 0.999,
                        fault: r.next() < 0.001,
                        starting: false,
                    });
                    leg.motor_velocity = Some(MotorVelocitySample { t_us: now, motor_velocity: r.value(100.0) });
                    // (No outliers in the link velocity: eq. 4 turns one into seconds of an implausible F/T.)
                    let velocity = ((r.next() * 2.0 - 1.0) * 0.01) as f32;
                    leg.link = Some(LinkSample { t_us: now, angle, velocity, sequence: None });
                }
                // A given mode (mostly): the random foot rate is no gait.
                leg.mode = (r.next() < 0.99).then_some((r.next() * 8.0) as u8);
            }
            let op = Operator { arm: r.next() < 0.5, stop: r.next() < 0.01, reset: r.next() < 0.2, lost: false };
            let out = [0, 1].map(|i| rt[i].step(&g, now, &legs[i], op));
            for o in out {
                running += (o.supervisor.state == State::Running && o.command != 0.0) as usize;
                assert!(o.command.is_finite(), "tick {k}: non-finite command");
                assert!(o.command.abs() <= g.limits.max_motor_velocity_rad_s, "tick {k}: command {}", o.command);
                assert!(o.command == 0.0 || o.enable_drive, "tick {k}: a command without the drive enabled");
            }
        }
        // The sequence must exercise the running path, not only the stops.
        assert!(running as u64 > ticks / 100, "only {running} running ticks");
    }

    #[test]
    fn a_standing_subject_gives_zero_knee_angle_and_the_spring_torque_from_encoders() {
        let g = gains();
        let mut leg = Leg::new(ControllerKind::Markovian);
        let mut inputs = standing(5000, false);
        // Motor 0.15 rad ahead of N_r × link: spring deflection 0.001 rad → 0.105 Nm.
        inputs.drive = Some(DriveSample { t_us: 5000, motor_position: 0.15, ..DriveSample::default() });
        let o = leg.step(&g, 5000, &inputs, NONE);
        assert!(o.telemetry.knee_angle.abs() < 1e-4);
        assert!((o.telemetry.measured.tau_r - 0.105).abs() < 1e-4, "{}", o.telemetry.measured.tau_r);
    }
}

//! Faults injected into the simulated loop (the fault campaign): what the
//! sensors or the wearer do wrong from a given time on.

use exo_runtime::core::supervisor::{Reason, Source};
use exo_runtime::core::tick::{ImuSample, LegInputs, IMUS};

/// One fault class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The source stops sending.
    Dropout(Source),
    /// The source keeps sending its last value with fresh time stamps.
    Frozen(Source),
    /// The source's values become NaN.
    NonFinite(Source),
    /// One absurd sample (gyro 60 rad/s, F/T 500 Nm, link encoder 30 rad/s).
    Spike(Source),
    /// The drive reports a fault (EMCY, fault state, lost heartbeat).
    DriveFault,
    /// The wearer stops walking: the foot rate goes flat (with sensor noise).
    GaitStops,
    /// The wearer jerks the knee: the intended angle jumps by 0.5 rad.
    Jerk,
    /// Over the bus: the EPOS sends an EMCY (over current) and enters its fault state.
    Emergency,
    /// Over the bus: the EPOS stops sending heartbeats.
    HeartbeatLoss,
    /// Over the bus: the runtime's CAN controller goes bus-off (nothing gets
    /// through either way; the controller reports it).
    BusOff,
    /// At start: the drive refuses the artifact's mode of operation (an
    /// artifact made for another drive or firmware).
    DriveRefusesMode,
    /// Over the bus: the EPOS quick-stops by itself (its quick-stop input,
    /// an internal limit) while running.
    DriveQuickStops,
    /// Over the bus: the EPOS goes through fault reaction into its fault
    /// state, and its EMCY is lost.
    DriveFaultsSilently,
    /// Over the bus: the EPOS restarts (its boot-up frame; configuration gone).
    DriveReboots,
    /// Over the bus: the accelerometer half of the shank IMU's frame pair is lost.
    ImuHalfLost,
    /// The F/T offset drifts at this many mNm/s (0.1–1 Nm/s).
    ForceTorqueDrift(u32),
    /// The F/T reads this many mNm too much from the start (an offset
    /// present at arming: a tare with the cuff loaded, a sensor that shifted).
    ForceTorqueOffset(u32),
    /// The F/T is dead: it reads about zero with a little noise (±0.05 Nm).
    ForceTorqueDead,
    /// The link encoder's frames are replayed: the same frame, counter
    /// included, again and again.
    LinkReplayed,
    /// The loop stalls for 40 ms (a blocked write, a page fault): no tick,
    /// the drive holds its setpoint. A stop of its own, unlike a missed deadline.
    Stall,
    /// Timing: for 0.25 s the setpoints reach the drive this many ticks
    /// (1–3) later than the design's delay (a congested bus), then the
    /// backlog arrives at once.
    DelayBurst(u8),
    /// Timing: the runtime misses its deadline once a second (5 times): no
    /// tick, no setpoint (the drive holds the last), the inputs of that tick
    /// lost; the next tick sees 10 ms since the one before.
    MissedDeadline,
    /// Timing: every tick wakes late by 0–4 ms (uniform; ±2 ms about its
    /// mean): the previous setpoint acts that long into the tick.
    Jitter,
    /// The IMU's gyro reads this many mrad/s too much about the knee's axis
    /// from the injection on (a bias step: a shock, a temperature jump).
    GyroBias(Source, u32),
    /// The IMU's accelerometer repeats its last reading while its gyro lives
    /// (a register that stopped updating).
    AccelerometerStuck(Source),
    /// The IMU's accelerometer reads at +16 g on one axis, sample after
    /// sample (beyond the shipped artifacts' ranges; a loose or broken sensor).
    AccelerometerSaturated(Source),
    /// Nothing happens: the healthy twin of a run, the same subject and
    /// motion, against which a timing fault's cost is measured (not in
    /// [`Fault::all`]).
    Nothing,
}

impl Fault {
    /// Every class of the campaign, each source where it applies.
    pub fn all() -> Vec<Fault> {
        let mut v = Vec::new();
        for s in Source::ALL {
            v.push(Fault::Dropout(s));
        }
        for s in [Source::ThighImu, Source::ShankImu, Source::FootImu, Source::ForceTorque, Source::LinkEncoder] {
            v.push(Fault::Frozen(s));
        }
        for s in Source::ALL {
            v.push(Fault::NonFinite(s));
        }
        for s in [Source::ShankImu, Source::ForceTorque, Source::LinkEncoder] {
            v.push(Fault::Spike(s));
        }
        v.extend([
            Fault::DriveFault,
            Fault::GaitStops,
            Fault::Jerk,
            Fault::Emergency,
            Fault::HeartbeatLoss,
            Fault::BusOff,
            Fault::DriveRefusesMode,
            Fault::DriveQuickStops,
            Fault::DriveFaultsSilently,
            Fault::DriveReboots,
            Fault::ImuHalfLost,
            Fault::ForceTorqueDrift(100),
            Fault::ForceTorqueDrift(1000),
            Fault::ForceTorqueOffset(5000),
            Fault::ForceTorqueOffset(10000),
            Fault::ForceTorqueOffset(20000),
            Fault::ForceTorqueDead,
            Fault::LinkReplayed,
            Fault::Stall,
            Fault::DelayBurst(1),
            Fault::DelayBurst(2),
            Fault::DelayBurst(3),
            Fault::MissedDeadline,
            Fault::Jitter,
            // The estimator's health: a slow and a fast bias step, a stuck
            // and a saturated accelerometer, on different segments.
            Fault::GyroBias(Source::ShankImu, 50),
            Fault::GyroBias(Source::ThighImu, 200),
            Fault::AccelerometerStuck(Source::ShankImu),
            Fault::AccelerometerSaturated(Source::FootImu),
        ]);
        v
    }

    /// Timing faults: the loop must ride through them (no stop, the
    /// interaction torque not much worse), not detect them.
    pub fn tolerated(&self) -> bool {
        matches!(self, Fault::DelayBurst(_) | Fault::MissedDeadline | Fault::Jitter | Fault::Nothing)
    }

    /// Faults of the loop's own timing, acted out by the experiment (delays,
    /// late or missed ticks), not by the sensors.
    pub fn acts_on_the_loop(&self) -> bool {
        self.tolerated() || *self == Fault::Stall
    }

    /// Extra ticks of command delay at `since_s` after the injection.
    pub fn extra_delay(&self, since_s: f64) -> usize {
        match *self {
            Fault::DelayBurst(n) if (0.0..DELAY_BURST_S).contains(&since_s) => n as usize,
            _ => 0,
        }
    }

    /// Whether the tick `since_ticks` after the injection is missed.
    pub fn misses_tick(&self, since_ticks: usize, ticks_per_s: usize) -> bool {
        match self {
            Fault::MissedDeadline => since_ticks % ticks_per_s.max(1) == 0 && since_ticks / ticks_per_s.max(1) < MISSED_DEADLINES,
            Fault::Stall => since_ticks < STALL_TICKS,
            _ => false,
        }
    }

    /// Faults that only exist on the CAN bus (the run goes over it).
    pub fn needs_bus(&self) -> bool {
        matches!(
            self,
            Fault::Emergency
                | Fault::HeartbeatLoss
                | Fault::BusOff
                | Fault::DriveRefusesMode
                | Fault::DriveQuickStops
                | Fault::DriveFaultsSilently
                | Fault::DriveReboots
                | Fault::ImuHalfLost
        )
    }

    /// The stop reasons that mean this fault was recognised for what it is
    /// (compared as the supervisor's values, not as text: a renamed reason
    /// cannot silently stop matching).
    pub fn expected_reasons(&self) -> Vec<Reason> {
        use Reason as R;
        match *self {
            Fault::Dropout(s) => vec![R::Stale(s)],
            // A frozen link encoder also shows as the F/T disagreeing with the
            // link's dynamics, or as the knee's gyros leaving the robot's knee.
            Fault::Frozen(Source::LinkEncoder) => vec![R::InvalidSample(Source::LinkEncoder), R::ForceTorqueImplausible, R::KneeDrift],
            // A frozen thigh or shank gyro reads a rate the knee no longer
            // has: the knee drift check may see it before the freeze is long enough.
            Fault::Frozen(s @ (Source::ThighImu | Source::ShankImu)) => vec![R::InvalidSample(s), R::KneeDrift],
            Fault::Frozen(s) | Fault::NonFinite(s) => vec![R::InvalidSample(s)],
            Fault::LinkReplayed => vec![R::InvalidSample(Source::LinkEncoder), R::KneeDrift],
            Fault::Stall => vec![R::TickOverrun],
            Fault::Spike(Source::ForceTorque) => vec![R::InteractionTorque],
            Fault::Spike(Source::LinkEncoder) | Fault::Spike(Source::MotorVelocity) => vec![R::JointVelocity, R::MotorVelocity],
            // A 60 rad/s gyro spike tips the shank's attitude: the knee estimate jumps.
            Fault::Spike(_) => vec![R::Misalignment, R::JointVelocity, R::KneeDrift],
            // The simulated stop flattens the foot gyro's pitch rate only: its
            // accelerometer still turns with the walking foot, which the foot's
            // estimator may see first as an attitude it cannot trust.
            Fault::GaitStops => vec![R::GaitStuck, R::EstimatorUnhealthy(Source::FootImu)],
            // The wearer's sudden 0.5 rad: the cuff sees it first, or, when the
            // jerk lands in swing where the knee already moves fast, the knee's
            // velocity passes its limit in the same tick or the one before.
            Fault::Jerk => vec![R::InteractionTorque, R::Misalignment, R::JointVelocity],
            Fault::ImuHalfLost => vec![R::Stale(Source::ShankImu)],
            Fault::ForceTorqueDrift(_) => vec![R::ForceTorqueInconsistent, R::ForceTorqueImplausible],
            Fault::ForceTorqueOffset(_) | Fault::ForceTorqueDead => vec![R::ForceTorqueImplausible],
            // A bias turns the segment's attitude about the knee: the knee's
            // gyros leave the robot's knee (the knee drift check), or later the
            // cuff's attachment check sees a torque the F/T does not measure,
            // or the estimator's gravity residual shows it.
            Fault::GyroBias(s, _) => vec![R::KneeDrift, R::EstimatorUnhealthy(s), R::ForceTorqueInconsistent, R::Misalignment],
            Fault::AccelerometerStuck(s) | Fault::AccelerometerSaturated(s) => vec![R::EstimatorUnhealthy(s)],
            // Ridden through: any stop is a failure.
            Fault::DelayBurst(_) | Fault::MissedDeadline | Fault::Jitter | Fault::Nothing => vec![],
            Fault::DriveFault
            | Fault::Emergency
            | Fault::HeartbeatLoss
            | Fault::BusOff
            | Fault::DriveRefusesMode
            | Fault::DriveQuickStops
            | Fault::DriveFaultsSilently
            | Fault::DriveReboots => vec![R::DriveFault],
        }
    }

    /// How long after the injection a run must go on for the fault to show
    /// (a slow drift needs minutes to pass the consistency bound
    /// `max_ft_residual_nm`) [s].
    pub fn settle_s(&self, max_ft_residual_nm: f64) -> f64 {
        match self {
            // From wherever the healthy residual stood (within ± the bound)
            // past the bound: at most twice the bound over the rate, plus the
            // residual's low-pass lag (≤ 10 s) and a margin.
            Fault::ForceTorqueDrift(m) => 2.0 * max_ft_residual_nm / (*m as f64 * 1e-3) + 20.0,
            _ => 5.0,
        }
    }

    /// Faults that exist only at start-up: injected at t = 0.
    pub fn at_start(&self) -> bool {
        matches!(self, Fault::DriveRefusesMode | Fault::ForceTorqueOffset(_))
    }

    pub fn name(&self) -> String {
        match self {
            Fault::Dropout(s) => format!("dropout {s}"),
            Fault::Frozen(s) => format!("frozen {s}"),
            Fault::NonFinite(s) => format!("NaN {s}"),
            Fault::Spike(s) => format!("spike {s}"),
            Fault::DriveFault => "drive fault".into(),
            Fault::GaitStops => "gait stops".into(),
            Fault::Jerk => "wearer jerks 0.5 rad".into(),
            Fault::Emergency => "EPOS EMCY (bus)".into(),
            Fault::HeartbeatLoss => "EPOS heartbeat lost (bus)".into(),
            Fault::BusOff => "bus-off (bus)".into(),
            Fault::DriveRefusesMode => "drive refuses mode (start)".into(),
            Fault::DriveQuickStops => "EPOS quick-stops itself (bus)".into(),
            Fault::DriveFaultsSilently => "EPOS fault, EMCY lost (bus)".into(),
            Fault::DriveReboots => "EPOS reboots (bus)".into(),
            Fault::ImuHalfLost => "shank IMU acc frames lost (bus)".into(),
            Fault::ForceTorqueDrift(m) => format!("F/T offset drift {:.1} Nm/s", *m as f64 / 1000.0),
            Fault::ForceTorqueOffset(m) => format!("F/T offset {:.0} Nm at arming", *m as f64 / 1000.0),
            Fault::ForceTorqueDead => "F/T dead (reads about 0)".into(),
            Fault::LinkReplayed => "link encoder frame replayed".into(),
            Fault::Stall => "loop stalls 40 ms".into(),
            Fault::DelayBurst(n) => format!("delay burst +{n} tick{} 0.25 s", if *n == 1 { "" } else { "s" }),
            Fault::MissedDeadline => "missed deadline (1/s, 5×)".into(),
            Fault::Jitter => "tick jitter ±2 ms".into(),
            Fault::GyroBias(s, m) => format!("gyro bias {:.2} rad/s {s}", *m as f64 / 1000.0),
            Fault::AccelerometerStuck(s) => format!("accelerometer stuck {s}"),
            Fault::AccelerometerSaturated(s) => format!("accelerometer at 16 g {s}"),
            Fault::Nothing => "no fault (the healthy twin)".into(),
        }
    }

    /// Offset of the wearer's intended knee angle [rad] while active.
    pub fn intent_offset(&self) -> f64 {
        if *self == Fault::Jerk {
            0.5
        } else {
            0.0
        }
    }
}

/// How long a delay burst lasts [s]. The timing requirement names the burst's depth (1–3
/// ticks), not its length: a quarter second is our choice, about a swing
/// phase (0.2–0.3 s at 2 km/h), so the burst meets the least predictable part of gait.
pub const DELAY_BURST_S: f64 = 0.25;
/// Ticks a `Stall` misses: 40 ms, twice the shipped files' `limits.max_tick_interval_s`.
pub const STALL_TICKS: usize = 8;
/// How many deadlines a `MissedDeadline` run misses (one a second, our
/// choice: each in a different phase of the stride, 1.4 s long).
pub const MISSED_DEADLINES: usize = 5;
/// The largest lateness of a jittered tick [s] (uniform in 0 … this: the
/// ±2 ms of the timing requirement about its mean).
pub const JITTER_SPAN_S: f64 = 0.004;

/// Applies a fault to what the sensors sent, from `at_us` on.
#[derive(Debug, Clone)]
pub struct Injector {
    pub fault: Fault,
    pub at_us: u64,
    frozen_imu: Option<ImuSample>,
    frozen_ft: Option<f32>,
    frozen_link: Option<exo_runtime::core::tick::LinkSample>,
    spiked: bool,
    noise: u32,
    /// The first time the fault changed what the runtime received [µs].
    pub first_effect_us: Option<u64>,
}

impl Injector {
    pub fn new(fault: Fault, at_us: u64) -> Self {
        Self { fault, at_us, frozen_imu: None, frozen_ft: None, frozen_link: None, spiked: false, noise: 1, first_effect_us: None }
    }

    pub fn active(&self, now_us: u64) -> bool {
        now_us >= self.at_us
    }

    /// Change `inputs` (just read from healthy sensors) as the fault dictates.
    pub fn apply(&mut self, now_us: u64, inputs: &mut LegInputs) {
        if !self.active(now_us) {
            return;
        }
        let before = *inputs;
        self.corrupt(inputs);
        // A fault reaches the runtime when a sample it sent differs (or
        // vanished); the wearer's jerk and a frozen first value count at once.
        let changed = before != *inputs
            || matches!(self.fault, Fault::Jerk | Fault::Frozen(_) | Fault::Dropout(_) | Fault::Stall)
            || (self.fault.needs_bus() && !self.fault.at_start())
            || self.fault.tolerated();
        if changed && self.first_effect_us.is_none() {
            let has_sample = match self.fault {
                Fault::Frozen(s) | Fault::Dropout(s) if (s as usize) < IMUS => before.imu[s as usize].is_some(),
                _ => true,
            };
            if has_sample {
                self.first_effect_us = Some(now_us);
            }
        }
    }

    fn corrupt(&mut self, inputs: &mut LegInputs) {
        let imu_index = |s: Source| (s as usize) < IMUS;
        match self.fault {
            Fault::Dropout(s) if imu_index(s) => inputs.imu[s as usize] = None,
            Fault::Dropout(Source::ForceTorque) => inputs.force_torque = None,
            Fault::Dropout(Source::MotorVelocity) => inputs.motor_velocity = None,
            Fault::Dropout(Source::LinkEncoder) => inputs.link = None,
            Fault::Dropout(_) => inputs.drive = None,
            Fault::Frozen(s) => {
                if imu_index(s) {
                    if let Some(now) = inputs.imu[s as usize].as_mut() {
                        let then = *self.frozen_imu.get_or_insert(*now);
                        now.gyro = then.gyro;
                        now.acc = then.acc;
                    }
                } else if s == Source::LinkEncoder {
                    // The angle and velocity stuck; the frame's counter still counts.
                    if let Some(now) = inputs.link.as_mut() {
                        let then = *self.frozen_link.get_or_insert(*now);
                        (now.angle, now.velocity) = (then.angle, then.velocity);
                    }
                } else if let Some(now) = inputs.force_torque.as_mut() {
                    now.tau_i = *self.frozen_ft.get_or_insert(now.tau_i);
                }
            }
            Fault::NonFinite(s) if imu_index(s) => {
                if let Some(i) = inputs.imu[s as usize].as_mut() {
                    i.gyro[1] = f32::NAN;
                }
            }
            Fault::NonFinite(Source::ForceTorque) => {
                if let Some(f) = inputs.force_torque.as_mut() {
                    f.tau_i = f32::NAN;
                }
            }
            Fault::NonFinite(Source::MotorVelocity) => {
                if let Some(v) = inputs.motor_velocity.as_mut() {
                    v.motor_velocity = f32::NAN;
                }
            }
            Fault::NonFinite(Source::LinkEncoder) => {
                if let Some(l) = inputs.link.as_mut() {
                    l.velocity = f32::NAN;
                }
            }
            Fault::NonFinite(_) => {
                if let Some(d) = inputs.drive.as_mut() {
                    d.motor_position = f32::NAN;
                }
            }
            Fault::Spike(s) if !self.spiked => {
                self.spiked = true;
                if imu_index(s) {
                    if let Some(i) = inputs.imu[s as usize].as_mut() {
                        i.gyro[1] = 60.0;
                    } else {
                        self.spiked = false; // no IMU sample this tick: spike the next one
                    }
                } else if s == Source::ForceTorque {
                    if let Some(f) = inputs.force_torque.as_mut() {
                        f.tau_i = 500.0;
                    }
                } else if let Some(l) = inputs.link.as_mut() {
                    l.velocity = 30.0;
                }
            }
            Fault::Spike(_) => {}
            Fault::DriveFault => {
                if let Some(d) = inputs.drive.as_mut() {
                    d.fault = true;
                }
            }
            Fault::GaitStops => {
                if let Some(i) = inputs.imu[Source::FootImu as usize].as_mut() {
                    // A standing foot: its rate is noise around zero.
                    self.noise = self.noise.wrapping_mul(1664525).wrapping_add(1013904223);
                    i.gyro[1] = ((self.noise >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.02;
                }
            }
            Fault::LinkReplayed => {
                if let Some(now) = inputs.link.as_mut() {
                    *now = exo_runtime::core::tick::LinkSample { t_us: now.t_us, ..*self.frozen_link.get_or_insert(*now) };
                }
            }
            Fault::ForceTorqueOffset(milli_nm) => {
                if let Some(f) = inputs.force_torque.as_mut() {
                    f.tau_i += milli_nm as f32 * 1e-3;
                }
            }
            Fault::ForceTorqueDead => {
                if let Some(f) = inputs.force_torque.as_mut() {
                    self.noise = self.noise.wrapping_mul(1664525).wrapping_add(1013904223);
                    f.tau_i = ((self.noise >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.1;
                }
            }
            Fault::GyroBias(s, milli_rad_s) => {
                if let Some(i) = inputs.imu[s as usize].as_mut() {
                    i.gyro[1] += milli_rad_s as f32 * 1e-3;
                }
            }
            Fault::AccelerometerStuck(s) => {
                if let Some(now) = inputs.imu[s as usize].as_mut() {
                    now.acc = self.frozen_imu.get_or_insert(*now).acc;
                }
            }
            Fault::AccelerometerSaturated(s) => {
                if let Some(i) = inputs.imu[s as usize].as_mut() {
                    i.acc[0] = 16.0 * 9.81;
                }
            }
            Fault::ForceTorqueDrift(milli_nm_s) => {
                if let Some(f) = inputs.force_torque.as_mut() {
                    let t = f.t_us.saturating_sub(self.at_us) as f32 * 1e-6;
                    f.tau_i += milli_nm_s as f32 * 1e-3 * t;
                }
            }
            // Acted out by the bus loop (see `BusLoop::inject`).
            Fault::Jerk
            | Fault::Emergency
            | Fault::HeartbeatLoss
            | Fault::BusOff
            | Fault::DriveRefusesMode
            | Fault::DriveQuickStops
            | Fault::DriveFaultsSilently
            | Fault::DriveReboots
            | Fault::ImuHalfLost => {}
            // Acted out by the experiment's loop (the scene's delay and lateness, a skipped tick).
            Fault::DelayBurst(_) | Fault::MissedDeadline | Fault::Jitter | Fault::Nothing | Fault::Stall => {}
        }
    }
}

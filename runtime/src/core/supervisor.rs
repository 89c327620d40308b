//! The supervisor: every tick it checks the freshness and sanity of every
//! source and the limits of the artifact, follows the operator's arm, stop
//! and reset, and decides what command leaves and whether the drive's power
//! stage may be on.
//!
//! States: `Init → Ready → Arming → Running → SafeStop | Fault`.
//! - Only an operator's `arm` (an edge, in `Ready`, every check passing)
//!   leaves `Ready`: the drive is then enabled (`Arming`), and the controller
//!   runs once the drive reports operation enabled (`Running`). Start-up
//!   never arms.
//! - Any violation while arming or running sends the safe command (zero, and
//!   the drive quick-stopped then disabled) in the same tick and latches
//!   `SafeStop` with a reason; so does the operator's `stop`. Only an
//!   operator's `reset`, with every check passing again, leaves it, to
//!   `Ready` (disarmed), never straight back to `Running`.
//! - A drive fault (EMCY, its fault state, a lost heartbeat, a state the
//!   runtime did not command, a reboot) latches `Fault`, left by a reset once
//!   the drive reports no fault, to `Init`.

use crate::core::control::Measured;
use crate::core::settings::Limits;
use core::fmt;

/// The sources whose freshness and sanity are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    ThighImu = 0,
    ShankImu = 1,
    FootImu = 2,
    ForceTorque = 3,
    /// The drive's statusword and position (TPDO1).
    Drive = 4,
    /// The drive's velocity (TPDO2).
    MotorVelocity = 5,
    /// The link (joint) encoder.
    LinkEncoder = 6,
}

impl Source {
    pub const COUNT: usize = 7;
    pub const ALL: [Source; Source::COUNT] = [
        Source::ThighImu,
        Source::ShankImu,
        Source::FootImu,
        Source::ForceTorque,
        Source::Drive,
        Source::MotorVelocity,
        Source::LinkEncoder,
    ];
}

impl Source {
    /// The source's name in logs: stable, snake_case.
    pub fn name(self) -> &'static str {
        match self {
            Source::ThighImu => "thigh_imu",
            Source::ShankImu => "shank_imu",
            Source::FootImu => "foot_imu",
            Source::ForceTorque => "force_torque",
            Source::Drive => "drive_status",
            Source::MotorVelocity => "drive_velocity",
            Source::LinkEncoder => "link_encoder",
        }
    }
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Source::ThighImu => "thigh IMU",
            Source::ShankImu => "shank IMU",
            Source::FootImu => "foot IMU",
            Source::ForceTorque => "F/T sensor",
            Source::Drive => "drive's status and position (TPDO1)",
            Source::MotorVelocity => "drive's velocity (TPDO2)",
            Source::LinkEncoder => "link encoder",
        })
    }
}

/// Supervisor state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Waiting for every source to be fresh and sane.
    Init,
    /// Sane, disarmed, the drive disabled; an operator's `arm` enters `Arming`.
    Ready,
    /// Armed by the operator: the drive is being enabled; the command is zero.
    Arming,
    /// The controller's command goes out.
    Running,
    /// Latched after a violation or an operator's stop; `reset` with all
    /// checks passing → `Ready`.
    SafeStop,
    /// Latched after a drive fault; `reset` once cleared → `Init`.
    Fault,
}

/// Why the supervisor stopped (or holds) the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Reason {
    /// No sample yet, or the last one is older than `limits.stale_after_s`.
    Stale(Source),
    /// A sample time lies in the future of the tick's clock.
    TimeFromTheFuture(Source),
    /// The newest sample of a source is not a number, or the source is
    /// frozen (`limits.max_identical_samples` bit-identical samples in a row).
    InvalidSample(Source),
    /// A measured value is NaN or infinite.
    NonFinite,
    /// |τ_i| above `limits.max_tau_i_transient_nm`, or above
    /// `limits.max_tau_i_nm` for longer than `limits.max_tau_i_transient_s`
    /// (at once while not armed).
    InteractionTorque,
    /// |τ_r| above `limits.max_tau_r_nm`.
    RobotTorque,
    /// |φ_r − φ_h| above `limits.max_misalignment_rad`.
    Misalignment,
    /// Measured motor velocity above `limits.max_motor_velocity_rad_s` by
    /// more than [`MOTOR_VELOCITY_OVERSHOOT`].
    MotorVelocity,
    /// |φ̇_r| or |φ̇_h| above `limits.max_joint_velocity_rad_s`.
    JointVelocity,
    /// The gait detector reports a phase held past its timeout.
    GaitStuck,
    /// The F/T reading and the attachment model K_a(φ_r − φ̂_h) + B_a(φ̇_r −
    /// φ̂̇_h) disagree by more than `limits.max_ft_residual_nm` (a drifting
    /// offset, a loose cuff, a broken estimate).
    ForceTorqueInconsistent,
    /// The controller asked for a non-finite or out-of-limit command.
    Command,
    /// The drive reports a fault (EMCY, fault state, lost heartbeat, a
    /// state the runtime did not command, a reboot).
    DriveFault,
    /// Armed, but the drive did not report operation enabled in time.
    DriveNotEnabled,
    /// Not a stop: the knee estimate is still converging (`estimator.settle_s`).
    EstimatorSettling,
    /// The operator stopped the robot.
    OperatorStop,
    /// The operator's channel closed (end of input, a read error): nobody
    /// could stop the leg from there, so it is stopped.
    OperatorLost,
    /// An armed leg's tick came later than `limits.max_tick_interval_s`
    /// after the one before (the loop stalled; the drive held its setpoint).
    TickOverrun,
    /// The F/T reading and the link's own dynamics disagree: their mean
    /// beyond `limits.max_ft_offset_nm` or their RMS beyond
    /// `limits.max_ft_link_rms_nm` (an offset, a drift, a dead sensor).
    ForceTorqueImplausible,
    /// Not a stop: the drive link is starting or resetting.
    DriveStarting,
    /// The IMU's attitude filter has not trusted its estimate for longer
    /// than `estimator.max_untrusted_s` (its gravity residual above
    /// `estimator.max_gravity_residual_rad`, or its readings saturated or
    /// stuck): the knee estimate it feeds may be drifting.
    EstimatorUnhealthy(Source),
    /// The knee's rate from the thigh and shank gyros and the robot's knee
    /// (the link encoder less the cuff's deflection) drifted apart by more
    /// than `estimator.max_knee_drift_rad` (a gyro bias step).
    KneeDrift,
}

impl Reason {
    /// One byte for binary telemetry (the firmware's UART records): 0x10 +
    /// source for `Stale`, 0x20 + source for `TimeFromTheFuture`, 0x30 +
    /// source for `InvalidSample`, 1–15 for the others in declaration order,
    /// 0x40 on for those added after the sources' classes, 0x50 + source for
    /// `EstimatorUnhealthy`.
    pub fn code(self) -> u8 {
        match self {
            Reason::Stale(s) => 0x10 + s as u8,
            Reason::TimeFromTheFuture(s) => 0x20 + s as u8,
            Reason::InvalidSample(s) => 0x30 + s as u8,
            Reason::NonFinite => 1,
            Reason::InteractionTorque => 2,
            Reason::RobotTorque => 3,
            Reason::Misalignment => 4,
            Reason::MotorVelocity => 5,
            Reason::JointVelocity => 6,
            Reason::GaitStuck => 7,
            Reason::ForceTorqueInconsistent => 8,
            Reason::Command => 9,
            Reason::DriveFault => 10,
            Reason::DriveNotEnabled => 11,
            Reason::EstimatorSettling => 12,
            Reason::OperatorStop => 13,
            Reason::OperatorLost => 14,
            Reason::TickOverrun => 15,
            Reason::ForceTorqueImplausible => 0x40,
            Reason::DriveStarting => 0x41,
            Reason::KneeDrift => 0x42,
            Reason::EstimatorUnhealthy(s) => 0x50 + s as u8,
        }
    }
}

impl Reason {
    /// The reasons of no source.
    const SOURCELESS: [Reason; 18] = [
        Reason::NonFinite,
        Reason::InteractionTorque,
        Reason::RobotTorque,
        Reason::Misalignment,
        Reason::MotorVelocity,
        Reason::JointVelocity,
        Reason::GaitStuck,
        Reason::ForceTorqueInconsistent,
        Reason::Command,
        Reason::DriveFault,
        Reason::DriveNotEnabled,
        Reason::EstimatorSettling,
        Reason::OperatorStop,
        Reason::OperatorLost,
        Reason::TickOverrun,
        Reason::ForceTorqueImplausible,
        Reason::DriveStarting,
        Reason::KneeDrift,
    ];
    /// How many reasons there are.
    pub const COUNT: usize = 4 * Source::COUNT + Self::SOURCELESS.len();
    /// Every reason: the four per-source classes for each source, then the others.
    pub const ALL: [Reason; Reason::COUNT] = {
        let mut all = [Reason::NonFinite; Reason::COUNT];
        let mut i = 0;
        while i < Source::COUNT {
            let s = Source::ALL[i];
            all[4 * i] = Reason::Stale(s);
            all[4 * i + 1] = Reason::TimeFromTheFuture(s);
            all[4 * i + 2] = Reason::InvalidSample(s);
            all[4 * i + 3] = Reason::EstimatorUnhealthy(s);
            i += 1;
        }
        let mut j = 0;
        while j < Self::SOURCELESS.len() {
            all[4 * Source::COUNT + j] = Self::SOURCELESS[j];
            j += 1;
        }
        all
    };

    /// The reason a log names (`name`), if any: how a recorded run's stops are put back into words.
    pub fn from_name(name: &str) -> Option<Reason> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }
}

impl Reason {
    /// The reason's name in logs and telemetry: stable and snake_case, the
    /// source after a slash (`stale/foot_imu`); [`fmt::Display`] has the words.
    pub fn name(self) -> &'static str {
        const fn per_source(s: Source, names: [&'static str; Source::COUNT]) -> &'static str {
            names[s as usize]
        }
        match self {
            Reason::Stale(s) => per_source(
                s,
                [
                    "stale/thigh_imu",
                    "stale/shank_imu",
                    "stale/foot_imu",
                    "stale/force_torque",
                    "stale/drive_status",
                    "stale/drive_velocity",
                    "stale/link_encoder",
                ],
            ),
            Reason::TimeFromTheFuture(s) => per_source(
                s,
                [
                    "from_the_future/thigh_imu",
                    "from_the_future/shank_imu",
                    "from_the_future/foot_imu",
                    "from_the_future/force_torque",
                    "from_the_future/drive_status",
                    "from_the_future/drive_velocity",
                    "from_the_future/link_encoder",
                ],
            ),
            Reason::InvalidSample(s) => per_source(
                s,
                [
                    "invalid/thigh_imu",
                    "invalid/shank_imu",
                    "invalid/foot_imu",
                    "invalid/force_torque",
                    "invalid/drive_status",
                    "invalid/drive_velocity",
                    "invalid/link_encoder",
                ],
            ),
            Reason::EstimatorUnhealthy(s) => per_source(
                s,
                [
                    "estimator_unhealthy/thigh_imu",
                    "estimator_unhealthy/shank_imu",
                    "estimator_unhealthy/foot_imu",
                    "estimator_unhealthy/force_torque",
                    "estimator_unhealthy/drive_status",
                    "estimator_unhealthy/drive_velocity",
                    "estimator_unhealthy/link_encoder",
                ],
            ),
            Reason::NonFinite => "non_finite",
            Reason::InteractionTorque => "interaction_torque",
            Reason::RobotTorque => "robot_torque",
            Reason::Misalignment => "misalignment",
            Reason::MotorVelocity => "motor_velocity",
            Reason::JointVelocity => "joint_velocity",
            Reason::GaitStuck => "gait_stuck",
            Reason::ForceTorqueInconsistent => "force_torque_inconsistent",
            Reason::Command => "command",
            Reason::DriveFault => "drive_fault",
            Reason::DriveNotEnabled => "drive_not_enabled",
            Reason::EstimatorSettling => "estimator_settling",
            Reason::OperatorStop => "operator_stop",
            Reason::OperatorLost => "operator_lost",
            Reason::TickOverrun => "tick_overrun",
            Reason::ForceTorqueImplausible => "force_torque_implausible",
            Reason::DriveStarting => "drive_starting",
            Reason::KneeDrift => "knee_drift",
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::Stale(s) => write!(f, "no fresh sample from the {s} (none yet, or older than limits.stale_after_s)"),
            Reason::TimeFromTheFuture(s) => write!(f, "a sample of the {s} is stamped later than the tick"),
            Reason::InvalidSample(s) => {
                write!(f, "the {s} sent a value that is not a number, or the same value limits.max_identical_samples times (frozen)")
            }
            Reason::NonFinite => f.write_str("a measured value is not a number"),
            Reason::InteractionTorque => f.write_str(
                "the interaction torque exceeds limits.max_tau_i_transient_nm, or limits.max_tau_i_nm for longer than limits.max_tau_i_transient_s",
            ),
            Reason::RobotTorque => f.write_str("the SEA torque exceeds limits.max_tau_r_nm"),
            Reason::Misalignment => f.write_str("the misalignment |φ_r − φ_h| exceeds limits.max_misalignment_rad"),
            Reason::MotorVelocity => f.write_str(
                "the measured motor velocity exceeds limits.max_motor_velocity_rad_s by more than the drive's loop overshoots (10 %)",
            ),
            Reason::JointVelocity => f.write_str("a joint velocity exceeds limits.max_joint_velocity_rad_s"),
            Reason::GaitStuck => {
                f.write_str("the gait detector is lost: the foot read still past gait.stuck_timeout_s while the knee moved (Algorithm 2 as printed: a phase held that long)")
            }
            Reason::ForceTorqueInconsistent => {
                f.write_str("the F/T reading and the attachment model disagree by more than limits.max_ft_residual_nm")
            }
            Reason::Command => f.write_str("the controller asked for a command that is not a number or beyond the limit"),
            Reason::DriveFault => f.write_str("the drive reports a fault"),
            Reason::DriveNotEnabled => f.write_str("armed, but the drive did not report operation enabled within 1 s"),
            Reason::EstimatorSettling => {
                f.write_str("the knee estimate is still converging (estimator.settle_s after the IMUs' first samples)")
            }
            Reason::OperatorStop => f.write_str("stopped by the operator"),
            Reason::OperatorLost => f.write_str("the operator's channel closed: nobody could stop the leg from there, so it is stopped"),
            Reason::TickOverrun => f.write_str("a tick came later than limits.max_tick_interval_s after the one before: the loop stalled"),
            Reason::ForceTorqueImplausible => f.write_str(
                "the F/T reading and the link's own dynamics disagree beyond limits.max_ft_offset_nm (mean) or limits.max_ft_link_rms_nm (RMS): an offset, a drift or a dead sensor",
            ),
            Reason::DriveStarting => f.write_str("the drive link is starting or resetting"),
            Reason::EstimatorUnhealthy(s) => write!(
                f,
                "the {s}'s attitude is not trusted: its gravity residual above estimator.max_gravity_residual_rad, or its readings at the sensor's range or stuck, for longer than estimator.max_untrusted_s"
            ),
            Reason::KneeDrift => f.write_str(
                "the knee's rate from the thigh and shank gyros drifted from the robot's knee (link encoder less the cuff's deflection) by more than estimator.max_knee_drift_rad: a gyro bias",
            ),
        }
    }
}

/// The operator's inputs, each an edge acted on in the tick it arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Operator {
    /// Arm: enable the drive and run the controller (from `Ready` only).
    pub arm: bool,
    /// Stop: the safe command and the drive quick-stopped, latched.
    pub stop: bool,
    /// Reset a latched stop or fault (once every check passes again).
    pub reset: bool,
    /// The operator's channel is gone (held, not an edge): a stop like
    /// `stop`, latched with its own reason, and no arming.
    pub lost: bool,
}

/// Everything the supervisor looks at in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// The tick's clock [µs].
    pub now_us: u64,
    /// Time of the newest sample of each source [µs], indexed by [`Source`].
    pub last_sample_us: [Option<u64>; Source::COUNT],
    /// The source's newest sample is non-finite or the source is frozen.
    pub invalid: [bool; Source::COUNT],
    pub measured: Measured,
    /// From the gait detector.
    pub gait_stuck: bool,
    /// The F/T reading disagrees with the attachment model (see [`Reason::ForceTorqueInconsistent`]).
    pub ft_inconsistent: bool,
    /// The F/T reading disagrees with the link's dynamics (see [`Reason::ForceTorqueImplausible`]).
    pub ft_implausible: bool,
    /// The first IMU whose filter lost trust in its estimate (see [`Reason::EstimatorUnhealthy`]).
    pub estimator_unhealthy: Option<Source>,
    /// The knee estimate drifts from the robot's knee (see [`Reason::KneeDrift`]).
    pub knee_drift: bool,
    /// This tick came later than `limits.max_tick_interval_s` after the leg's previous one.
    pub tick_overrun: bool,
    /// The drive link is starting or resetting: nothing can be armed.
    pub drive_starting: bool,
    /// The knee estimate has converged (`estimator.settle_s`); until then no arming.
    pub estimator_settled: bool,
    /// From the drive: a fault, and whether it reports operation enabled.
    pub drive_fault: bool,
    pub drive_enabled: bool,
    pub operator: Operator,
}

/// The supervisor's decision for one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub state: State,
    /// The motor velocity command that leaves [rad/s at the motor].
    pub command: f32,
    /// Whether the drive's power stage may be (or become) enabled: while
    /// arming or running. Otherwise the drive is quick-stopped, then disabled.
    pub enable_drive: bool,
    /// The violation found in this tick, if any.
    pub violation: Option<Reason>,
    /// The reason the current latch (or hold) was entered.
    pub latched: Option<Reason>,
}

/// Longest an armed leg waits for the drive to report operation enabled [µs].
/// How far a drive's velocity loop may overshoot the (clamped) command
/// before the motor counts as not following it: 10 % (a PI loop tuned for
/// its bandwidth overshoots a step by a few percent; the current limit adds
/// to it when the motor decelerates).
pub const MOTOR_VELOCITY_OVERSHOOT: f32 = 0.1;

pub const ARM_TIMEOUT_US: u64 = 1_000_000;

/// The supervisor's state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    state: State,
    latched: Option<Reason>,
    armed_at_us: u64,
    /// Since when |τ_i| has been above `limits.max_tau_i_nm` [µs].
    tau_i_above_since_us: Option<u64>,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

/// The first violated check, in a fixed order (freshness, finiteness, limits).
pub fn check(limits: &Limits, stale_us: u64, inputs: &Inputs) -> Option<Reason> {
    for source in Source::ALL {
        match inputs.last_sample_us[source as usize] {
            None => return Some(Reason::Stale(source)),
            Some(t) if t > inputs.now_us => return Some(Reason::TimeFromTheFuture(source)),
            Some(t) if inputs.now_us - t > stale_us => return Some(Reason::Stale(source)),
            Some(_) => {}
        }
        if inputs.invalid[source as usize] {
            return Some(Reason::InvalidSample(source));
        }
    }
    let m = &inputs.measured;
    let values = [m.tau_r, m.motor_velocity, m.tau_i, m.dphi_r, m.phi_r, m.dphi_h, m.phi_h];
    if values.iter().any(|v| !v.is_finite()) {
        return Some(Reason::NonFinite);
    }
    // Above the transient limit at once; above the sustained one only when
    // it lasts (the supervisor times it: see `Supervisor::sustained_tau_i`).
    if m.tau_i.abs() > limits.max_tau_i_transient_nm {
        return Some(Reason::InteractionTorque);
    }
    if m.tau_r.abs() > limits.max_tau_r_nm {
        return Some(Reason::RobotTorque);
    }
    if (m.phi_r - m.phi_h).abs() > limits.max_misalignment_rad {
        return Some(Reason::Misalignment);
    }
    // The command is clamped to the limit, and a drive's velocity loop
    // overshoots its setpoint: beyond the limit by more than that the motor
    // is not following its command (a runaway, or the load driving it).
    if m.motor_velocity.abs() > limits.max_motor_velocity_rad_s * (1.0 + MOTOR_VELOCITY_OVERSHOOT) {
        return Some(Reason::MotorVelocity);
    }
    if m.dphi_r.abs() > limits.max_joint_velocity_rad_s || m.dphi_h.abs() > limits.max_joint_velocity_rad_s {
        return Some(Reason::JointVelocity);
    }
    if inputs.gait_stuck {
        return Some(Reason::GaitStuck);
    }
    if inputs.ft_inconsistent {
        return Some(Reason::ForceTorqueInconsistent);
    }
    if inputs.ft_implausible {
        return Some(Reason::ForceTorqueImplausible);
    }
    if let Some(imu) = inputs.estimator_unhealthy {
        return Some(Reason::EstimatorUnhealthy(imu));
    }
    if inputs.knee_drift {
        return Some(Reason::KneeDrift);
    }
    None
}

impl Supervisor {
    pub const fn new() -> Self {
        Self { state: State::Init, latched: None, armed_at_us: 0, tau_i_above_since_us: None }
    }

    pub fn state(&self) -> State {
        self.state
    }

    /// Decide this tick: the new state, and the command. `control` is called
    /// (once) only when the state is `Running`, and its command is checked
    /// before it leaves; `stale_us` is the artifact's stale limit in µs.
    pub fn step(&mut self, limits: &Limits, stale_us: u64, inputs: &Inputs, control: impl FnOnce() -> f32) -> Decision {
        let mut violation = check(limits, stale_us, inputs);
        let armed = matches!(self.state, State::Arming | State::Running);
        // Timed every tick, whatever else is violated (the timer must see each sample).
        let sustained_tau_i = self.sustained_tau_i(limits, inputs, armed);
        if violation.is_none() && sustained_tau_i {
            violation = Some(Reason::InteractionTorque);
        }
        if armed && inputs.tick_overrun {
            violation = Some(Reason::TickOverrun);
        }
        if inputs.drive_fault {
            violation = Some(Reason::DriveFault);
        }
        let op = inputs.operator;
        self.state = match (self.state, violation) {
            (_, Some(Reason::DriveFault)) => self.latch(State::Fault, Reason::DriveFault),
            (State::Fault, _) if op.reset => self.clear(State::Init),
            (State::Fault, _) => State::Fault,
            (State::Init, None) if !inputs.estimator_settled => {
                self.latched = Some(Reason::EstimatorSettling);
                State::Init
            }
            (State::Init | State::Ready, None) if inputs.drive_starting => {
                self.latched = Some(Reason::DriveStarting);
                State::Init
            }
            (State::Init, None) => self.clear(State::Ready),
            (State::Init, Some(r)) => {
                // Not moving yet: wait, and say what is missing, without latching.
                self.latched = Some(r);
                State::Init
            }
            (State::Arming | State::Running, Some(r)) => self.latch(State::SafeStop, r),
            (State::Ready | State::Arming | State::Running, None) if op.lost => self.latch(State::SafeStop, Reason::OperatorLost),
            (State::Ready | State::Arming | State::Running, None) if op.stop => self.latch(State::SafeStop, Reason::OperatorStop),
            (State::Ready, Some(r)) => {
                // Disarmed with the drive off: nothing to stop; wait again.
                self.latched = Some(r);
                State::Init
            }
            (State::Ready, None) if op.arm => {
                self.armed_at_us = inputs.now_us;
                State::Arming
            }
            (State::Ready, None) => State::Ready,
            (State::Arming, None) if inputs.drive_enabled => State::Running,
            (State::Arming, None) if inputs.now_us.saturating_sub(self.armed_at_us) > ARM_TIMEOUT_US => {
                self.latch(State::SafeStop, Reason::DriveNotEnabled)
            }
            (State::Arming, None) => State::Arming,
            // Running needs the drive in operation enabled; the drive link
            // latches a fault when it leaves uncommanded, this is the second guard.
            (State::Running, None) if !inputs.drive_enabled => self.latch(State::Fault, Reason::DriveFault),
            (State::Running, None) => State::Running,
            (State::SafeStop, None) if op.reset && !op.lost => self.clear(State::Ready),
            (State::SafeStop, _) => State::SafeStop,
        };
        let mut command = 0.0;
        if self.state == State::Running {
            let requested = control();
            if requested.is_finite() && requested.abs() <= limits.max_motor_velocity_rad_s {
                command = requested;
            } else {
                violation = Some(Reason::Command);
                self.state = self.latch(State::SafeStop, Reason::Command);
            }
        }
        let enable_drive = matches!(self.state, State::Arming | State::Running);
        Decision { state: self.state, command, enable_drive, violation, latched: self.latched }
    }

    /// Whether |τ_i| is above `limits.max_tau_i_nm` for too long: at once
    /// for a leg not armed (nobody arms into a loaded cuff), after
    /// `limits.max_tau_i_transient_s` for an armed one (a stumble's
    /// transient is ridden through; ISO/TS 15066's quasi-static limit holds
    /// for a longer contact).
    fn sustained_tau_i(&mut self, limits: &Limits, inputs: &Inputs, armed: bool) -> bool {
        if inputs.measured.tau_i.abs() <= limits.max_tau_i_nm {
            self.tau_i_above_since_us = None;
            return false;
        }
        let since = *self.tau_i_above_since_us.get_or_insert(inputs.now_us);
        let allowed_us = libm::roundf(limits.max_tau_i_transient_s * 1e6) as u64;
        !armed || allowed_us == 0 || inputs.now_us.saturating_sub(since) > allowed_us
    }

    fn latch(&mut self, state: State, reason: Reason) -> State {
        if self.state != state {
            self.latched = Some(reason);
        }
        state
    }

    fn clear(&mut self, state: State) -> State {
        self.latched = None;
        state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> (Limits, u64) {
        let g = crate::core::paper();
        (g.limits, g.derived().stale_us)
    }

    fn healthy(now_us: u64) -> Inputs {
        Inputs {
            now_us,
            last_sample_us: [Some(now_us); Source::COUNT],
            invalid: [false; Source::COUNT],
            measured: Measured {
                tau_r: 1.0,
                motor_velocity: 10.0,
                tau_i: 0.5,
                dphi_r: 0.5,
                phi_r: 0.2,
                dphi_h: 0.5,
                phi_h: 0.21,
                thigh: [0.0; 3],
                link_hanging: 0.0,
                knee_ahead: None,
                repetitive: 0.0,
            },
            gait_stuck: false,
            ft_inconsistent: false,
            ft_implausible: false,
            estimator_unhealthy: None,
            knee_drift: false,
            tick_overrun: false,
            drive_starting: false,
            estimator_settled: true,
            drive_fault: false,
            drive_enabled: false,
            operator: Operator::default(),
        }
    }

    fn arm(i: Inputs) -> Inputs {
        Inputs { operator: Operator { arm: true, ..Operator::default() }, ..i }
    }

    fn enabled(i: Inputs) -> Inputs {
        Inputs { drive_enabled: true, ..i }
    }

    fn step(s: &mut Supervisor, i: &Inputs, requested: f32) -> Decision {
        let (l, stale) = limits();
        s.step(&l, stale, i, || requested)
    }

    /// Ready, armed by the operator, the drive enabled: running.
    fn running() -> Supervisor {
        let mut s = Supervisor::new();
        assert_eq!(step(&mut s, &healthy(0), 5.0).state, State::Ready);
        let d = step(&mut s, &arm(healthy(5000)), 5.0);
        assert_eq!((d.state, d.command, d.enable_drive), (State::Arming, 0.0, true));
        let d = step(&mut s, &enabled(healthy(10000)), 5.0);
        assert_eq!((d.state, d.command, d.enable_drive), (State::Running, 5.0, true));
        s
    }

    /// Apply a broken input to a running supervisor: safe command and the
    /// drive off in the same tick, latched with `reason`, and it stays
    /// latched while the fault lasts and after it clears, until reset.
    fn assert_stops(broken: Inputs, reason: Reason) {
        let mut s = running();
        let d = step(&mut s, &enabled(broken), 50.0);
        assert_eq!(d.state, State::SafeStop, "{reason:?}");
        assert_eq!((d.command, d.enable_drive), (0.0, false), "safe command, drive off, in the same tick ({reason:?})");
        assert_eq!(d.latched, Some(reason));
        let now = broken.now_us + 5000;
        let d = step(&mut s, &healthy(now), 50.0);
        assert_eq!((d.state, d.command), (State::SafeStop, 0.0), "latched after the fault clears");
        let d = step(&mut s, &arm(healthy(now + 2500)), 50.0);
        assert_eq!(d.state, State::SafeStop, "arming does not leave a latch; only a reset does");
        let d = step(&mut s, &Inputs { operator: Operator { reset: true, ..Operator::default() }, ..healthy(now + 5000) }, 50.0);
        assert_eq!((d.state, d.command, d.enable_drive), (State::Ready, 0.0, false), "reset leads to Ready (disarmed), not Running");
    }

    #[test]
    fn only_the_operators_arm_leaves_ready_and_the_controller_waits_for_the_drive() {
        let mut s = Supervisor::new();
        let mut missing = healthy(0);
        missing.last_sample_us[Source::FootImu as usize] = None;
        let d = step(&mut s, &missing, 5.0);
        assert_eq!((d.state, d.command, d.latched), (State::Init, 0.0, Some(Reason::Stale(Source::FootImu))));
        // Fresh sources, the drive even enabled: still disarmed without the operator.
        for k in 1..200 {
            let d = step(&mut s, &enabled(healthy(k * 5000)), 5.0);
            assert_eq!((d.state, d.command, d.enable_drive), (State::Ready, 0.0, false), "tick {k}");
        }
        let mut ran = false;
        let d = s.step(&limits().0, limits().1, &arm(healthy(1_000_000)), || {
            ran = true;
            5.0
        });
        assert_eq!((d.state, d.command, d.enable_drive), (State::Arming, 0.0, true));
        assert!(!ran, "the controller does not run before the drive reports operation enabled");
        assert_eq!(step(&mut s, &healthy(1_005_000), 5.0).state, State::Arming);
        assert_eq!(step(&mut s, &enabled(healthy(1_010_000)), 5.0).state, State::Running);
    }

    #[test]
    fn no_leg_is_ready_before_the_estimator_has_settled() {
        let mut s = Supervisor::new();
        let d = step(&mut s, &Inputs { estimator_settled: false, ..arm(healthy(0)) }, 5.0);
        assert_eq!((d.state, d.latched, d.enable_drive), (State::Init, Some(Reason::EstimatorSettling), false));
        assert_eq!(step(&mut s, &healthy(5000), 5.0).state, State::Ready);
    }

    #[test]
    fn an_arm_that_the_drive_does_not_follow_times_out_into_a_stop() {
        let mut s = Supervisor::new();
        step(&mut s, &healthy(0), 0.0);
        step(&mut s, &arm(healthy(5000)), 0.0);
        let mut d = step(&mut s, &healthy(10_000), 0.0);
        for k in 0..300 {
            d = step(&mut s, &healthy(15_000 + k * 5000), 0.0);
        }
        assert_eq!((d.state, d.latched, d.enable_drive), (State::SafeStop, Some(Reason::DriveNotEnabled), false));
    }

    #[test]
    fn the_operators_stop_latches() {
        let mut i = healthy(20_000);
        i.operator.stop = true;
        assert_stops(i, Reason::OperatorStop);
    }

    #[test]
    fn a_lost_operator_channel_stops_a_running_leg_and_nothing_arms_or_resets_it() {
        let mut i = healthy(20_000);
        i.operator.lost = true;
        let mut s = running();
        let d = step(&mut s, &enabled(i), 50.0);
        assert_eq!((d.state, d.command, d.enable_drive, d.latched), (State::SafeStop, 0.0, false, Some(Reason::OperatorLost)));
        let lost = Operator { lost: true, ..Operator::default() };
        for op in [Operator { reset: true, ..lost }, Operator { arm: true, ..lost }] {
            assert_eq!(step(&mut s, &Inputs { operator: op, ..healthy(25_000) }, 50.0).state, State::SafeStop);
        }
        // Disarmed when the channel goes: stopped all the same, so it cannot be armed.
        let mut s = Supervisor::new();
        step(&mut s, &healthy(0), 0.0);
        let d = step(&mut s, &Inputs { operator: Operator { arm: true, ..lost }, ..healthy(5000) }, 0.0);
        assert_eq!((d.state, d.enable_drive, d.latched), (State::SafeStop, false, Some(Reason::OperatorLost)));
    }

    #[test]
    fn the_drive_leaving_operation_while_running_is_a_fault() {
        let mut s = running();
        let d = step(&mut s, &healthy(20_000), 5.0);
        assert_eq!((d.state, d.command, d.enable_drive, d.latched), (State::Fault, 0.0, false, Some(Reason::DriveFault)));
    }

    #[test]
    fn every_stale_source_stops_the_robot() {
        let (l, _) = limits();
        let stale = (l.stale_after_s * 1e6) as u64;
        for source in Source::ALL {
            let mut i = healthy(1_000_000);
            i.last_sample_us[source as usize] = Some(1_000_000 - stale - 5000);
            assert_stops(i, Reason::Stale(source));
        }
        // A sample exactly at the limit is still fresh.
        let mut s = running();
        let mut i = enabled(healthy(1_000_000));
        i.last_sample_us[0] = Some(1_000_000 - limits().1);
        assert_eq!(step(&mut s, &i, 1.0).state, State::Running);
    }

    #[test]
    fn an_invalid_sample_of_any_source_stops_the_robot() {
        for source in Source::ALL {
            let mut i = healthy(1_000_000);
            i.invalid[source as usize] = true;
            assert_stops(i, Reason::InvalidSample(source));
        }
    }

    #[test]
    fn a_sample_from_the_future_stops_the_robot() {
        let mut i = healthy(1_000_000);
        i.last_sample_us[Source::ForceTorque as usize] = Some(1_000_001);
        assert_stops(i, Reason::TimeFromTheFuture(Source::ForceTorque));
    }

    #[test]
    fn non_finite_values_stop_the_robot() {
        for bad in [f32::NAN, f32::INFINITY] {
            let mut i = healthy(10_000);
            i.measured.dphi_h = bad;
            assert_stops(i, Reason::NonFinite);
        }
    }

    #[test]
    fn each_limit_stops_the_robot() {
        let (l, _) = limits();
        type Breach = fn(&mut Measured, &Limits);
        let cases: [(Breach, Reason); 6] = [
            (|m, l| m.tau_i = -(l.max_tau_i_nm + 0.1), Reason::InteractionTorque),
            (|m, l| m.tau_r = l.max_tau_r_nm + 0.1, Reason::RobotTorque),
            (|m, l| m.phi_r = m.phi_h + l.max_misalignment_rad + 0.01, Reason::Misalignment),
            (|m, l| m.motor_velocity = -(l.max_motor_velocity_rad_s * (1.0 + MOTOR_VELOCITY_OVERSHOOT) + 1.0), Reason::MotorVelocity),
            (|m, l| m.dphi_r = l.max_joint_velocity_rad_s + 0.1, Reason::JointVelocity),
            (|m, l| m.dphi_h = -(l.max_joint_velocity_rad_s + 0.1), Reason::JointVelocity),
        ];
        for (breach, reason) in cases {
            let mut i = healthy(10_000);
            breach(&mut i.measured, &l);
            assert_stops(i, reason);
        }
    }

    /// `limits` with the physical subject's interaction limits: 25 Nm
    /// sustained, 40 Nm transient, 0.1 s.
    fn transient_limits() -> Limits {
        Limits { max_tau_i_nm: 25.0, max_tau_i_transient_nm: 40.0, max_tau_i_transient_s: 0.1, ..limits().0 }
    }

    fn loaded(now_us: u64, tau_i: f32) -> Inputs {
        let mut i = enabled(healthy(now_us));
        i.measured.tau_i = tau_i;
        i
    }

    #[test]
    fn an_interaction_transient_is_ridden_through_for_its_allowed_time_and_no_longer() {
        let (l, stale) = (transient_limits(), limits().1);
        // 30 Nm for 0.1 s (21 ticks of 5 ms, the last 100 ms after the first):
        // ridden through; the torque falls back, and a second transient
        // counts its own time.
        let mut s = running();
        for k in 0..=20 {
            let d = s.step(&l, stale, &loaded(20_000 + k * 5000, -30.0), || 5.0);
            assert_eq!(d.state, State::Running, "tick {k} of a transient");
        }
        assert_eq!(s.step(&l, stale, &loaded(125_000, 1.0), || 5.0).state, State::Running);
        for k in 0..=20 {
            assert_eq!(s.step(&l, stale, &loaded(130_000 + k * 5000, 26.0), || 5.0).state, State::Running, "second transient, tick {k}");
        }
        // One tick more above 25 Nm is a sustained load: stopped.
        let d = s.step(&l, stale, &loaded(235_000, 26.0), || 5.0);
        assert_eq!((d.state, d.latched, d.command), (State::SafeStop, Some(Reason::InteractionTorque), 0.0));
        // Above the transient limit: at once.
        let mut s = running();
        let d = s.step(&l, stale, &loaded(20_000, 40.5), || 5.0);
        assert_eq!((d.state, d.latched), (State::SafeStop, Some(Reason::InteractionTorque)));
        // Without an allowance the sustained limit holds at every tick.
        let strict = Limits { max_tau_i_transient_s: 0.0, ..l };
        let mut s = running();
        assert_eq!(s.step(&strict, stale, &loaded(20_000, 25.5), || 5.0).state, State::SafeStop);
    }

    #[test]
    fn a_loaded_cuff_keeps_a_disarmed_leg_from_arming_however_briefly() {
        let (l, stale) = (transient_limits(), limits().1);
        let mut s = Supervisor::new();
        assert_eq!(s.step(&l, stale, &healthy(0), || 0.0).state, State::Ready);
        let d = s.step(&l, stale, &arm(loaded(5000, 25.5)), || 0.0);
        assert_eq!((d.state, d.latched, d.enable_drive), (State::Init, Some(Reason::InteractionTorque), false));
    }

    #[test]
    fn a_stuck_gait_detector_and_an_inconsistent_ft_stop_the_robot() {
        assert_stops(Inputs { gait_stuck: true, ..healthy(10_000) }, Reason::GaitStuck);
        assert_stops(Inputs { ft_inconsistent: true, ..healthy(10_000) }, Reason::ForceTorqueInconsistent);
        assert_stops(Inputs { ft_implausible: true, ..healthy(10_000) }, Reason::ForceTorqueImplausible);
        assert_stops(Inputs { knee_drift: true, ..healthy(10_000) }, Reason::KneeDrift);
    }

    #[test]
    fn an_unhealthy_estimator_stops_a_running_leg_and_keeps_a_disarmed_one_from_arming() {
        for imu in [Source::ThighImu, Source::ShankImu, Source::FootImu] {
            assert_stops(Inputs { estimator_unhealthy: Some(imu), ..healthy(10_000) }, Reason::EstimatorUnhealthy(imu));
            let mut s = Supervisor::new();
            let d = step(&mut s, &Inputs { estimator_unhealthy: Some(imu), ..arm(healthy(0)) }, 0.0);
            assert_eq!((d.state, d.latched, d.enable_drive), (State::Init, Some(Reason::EstimatorUnhealthy(imu)), false));
        }
    }

    #[test]
    fn an_implausible_ft_keeps_a_leg_from_being_ready() {
        // An offset present before the arm: the leg waits in init, naming it.
        let mut s = Supervisor::new();
        let d = step(&mut s, &Inputs { ft_implausible: true, ..arm(healthy(0)) }, 0.0);
        assert_eq!((d.state, d.latched, d.enable_drive), (State::Init, Some(Reason::ForceTorqueImplausible), false));
    }

    #[test]
    fn a_stalled_loop_stops_an_armed_leg_and_not_a_disarmed_one() {
        let mut s = Supervisor::new();
        assert_eq!(step(&mut s, &Inputs { tick_overrun: true, ..healthy(0) }, 0.0).state, State::Ready);
        assert_stops(Inputs { tick_overrun: true, ..healthy(10_000) }, Reason::TickOverrun);
    }

    #[test]
    fn a_drive_link_that_is_starting_or_resetting_keeps_the_leg_from_arming() {
        // A reset of a drive fault that does not clear reached arming before.
        let mut s = Supervisor::new();
        let d = step(&mut s, &Inputs { drive_starting: true, ..arm(healthy(0)) }, 0.0);
        assert_eq!((d.state, d.latched, d.enable_drive), (State::Init, Some(Reason::DriveStarting), false));
        assert_eq!(step(&mut s, &healthy(5000), 0.0).state, State::Ready);
        let d = step(&mut s, &Inputs { drive_starting: true, ..arm(healthy(10_000)) }, 0.0);
        assert_eq!((d.state, d.enable_drive), (State::Init, false), "back to init, not arming");
    }

    #[test]
    fn a_bad_command_never_leaves() {
        let (l, _) = limits();
        for bad in [f32::NAN, l.max_motor_velocity_rad_s * 2.0, -f32::INFINITY] {
            let mut s = running();
            let d = step(&mut s, &enabled(healthy(10_000)), bad);
            assert_eq!((d.state, d.command, d.enable_drive, d.latched), (State::SafeStop, 0.0, false, Some(Reason::Command)));
        }
    }

    #[test]
    fn a_drive_fault_latches_fault_until_cleared_and_reset() {
        let mut s = running();
        let reset = Operator { reset: true, ..Operator::default() };
        let d = step(&mut s, &Inputs { drive_fault: true, ..healthy(10_000) }, 5.0);
        assert_eq!((d.state, d.command, d.latched), (State::Fault, 0.0, Some(Reason::DriveFault)));
        // Reset while the drive still reports the fault: stays.
        assert_eq!(step(&mut s, &Inputs { drive_fault: true, operator: reset, ..healthy(15_000) }, 5.0).state, State::Fault);
        assert_eq!(step(&mut s, &healthy(20_000), 5.0).state, State::Fault, "latched");
        assert_eq!(step(&mut s, &Inputs { operator: reset, ..healthy(25_000) }, 5.0).state, State::Init);
        assert_eq!(step(&mut s, &healthy(30_000), 5.0).state, State::Ready, "disarmed after a fault");
    }

    #[test]
    fn reset_does_not_leave_safe_stop_while_the_violation_persists() {
        let mut s = running();
        let mut hot = enabled(healthy(10_000));
        hot.measured.tau_i = 100.0;
        step(&mut s, &hot, 5.0);
        let d = step(&mut s, &Inputs { operator: Operator { reset: true, ..Operator::default() }, ..hot }, 5.0);
        assert_eq!((d.state, d.command), (State::SafeStop, 0.0));
    }
}

#[cfg(test)]
mod reason_code_tests {
    use super::*;

    #[test]
    fn source_reasons_carry_their_class_in_the_high_nibble_and_the_source_in_the_low() {
        // The layout of the one-byte code the firmware's telemetry carries
        // (Reason::code): 0x10 stale, 0x20 from the future, 0x30 invalid, plus
        // the source's index.
        for (i, s) in Source::ALL.into_iter().enumerate() {
            for (class, r) in [
                (0x10, Reason::Stale(s)),
                (0x20, Reason::TimeFromTheFuture(s)),
                (0x30, Reason::InvalidSample(s)),
                (0x50, Reason::EstimatorUnhealthy(s)),
            ] {
                assert_eq!((r.code() & 0xF0, (r.code() & 0x0F) as usize), (class, i), "{r:?}");
            }
        }
    }

    #[test]
    fn every_reason_is_listed_once_and_found_again_by_its_log_name() {
        // The exhaustive match fails to compile when a reason is added; the
        // count then says whether the list has it.
        let counted = |r: Reason| match r {
            Reason::Stale(_) | Reason::TimeFromTheFuture(_) | Reason::InvalidSample(_) | Reason::EstimatorUnhealthy(_) => 0,
            Reason::NonFinite
            | Reason::InteractionTorque
            | Reason::RobotTorque
            | Reason::Misalignment
            | Reason::MotorVelocity
            | Reason::JointVelocity
            | Reason::GaitStuck
            | Reason::ForceTorqueInconsistent
            | Reason::Command
            | Reason::DriveFault
            | Reason::DriveNotEnabled
            | Reason::EstimatorSettling
            | Reason::OperatorStop
            | Reason::OperatorLost
            | Reason::TickOverrun
            | Reason::ForceTorqueImplausible
            | Reason::DriveStarting
            | Reason::KneeDrift => 1,
        };
        assert_eq!(Reason::ALL.iter().map(|&r| counted(r)).sum::<usize>(), 18, "a reason without a source is missing from the list");
        for (i, r) in Reason::ALL.iter().enumerate() {
            assert!(Reason::ALL[i + 1..].iter().all(|o| o.code() != r.code()), "{} twice", r.name());
            assert_eq!(Reason::from_name(r.name()), Some(*r));
        }
        assert_eq!(Reason::from_name("interaction_torque"), Some(Reason::InteractionTorque));
        assert_eq!(Reason::from_name("stale/foot_imu"), Some(Reason::Stale(Source::FootImu)));
        assert_eq!(Reason::from_name("no_such_reason"), None);
    }

    #[test]
    fn every_reason_has_its_own_log_name_which_names_its_source() {
        let mut all = heapless::Vec::<Reason, 40>::new();
        for s in Source::ALL {
            let per_source = [Reason::Stale(s), Reason::TimeFromTheFuture(s), Reason::InvalidSample(s), Reason::EstimatorUnhealthy(s)];
            all.extend(per_source);
            for r in per_source {
                assert_eq!(r.name().split('/').nth(1), Some(s.name()), "{r:?}");
            }
        }
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a.name(), b.name());
            }
        }
    }

    #[test]
    fn every_reason_has_its_own_code() {
        // Reason::ALL holds every reason (the test of ALL above counts them).
        for (i, a) in Reason::ALL.iter().enumerate() {
            assert_ne!(a.code(), 0xFF, "0xFF means no reason in the telemetry");
            for b in &Reason::ALL[i + 1..] {
                assert_ne!(a.code(), b.code(), "{} and {} share a code", a.name(), b.name());
            }
        }
    }
}

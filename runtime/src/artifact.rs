//! The versioned gain artifact: header, postcard body, CRC-32C trailer.
//!
//! Layout (all integers little-endian; spec in `schemas/artifact.md`):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0  | 8  | magic `EXOGAINS` |
//! | 8  | 2  | format major |
//! | 10 | 2  | format minor |
//! | 12 | 4  | body length in bytes |
//! | 16 | 32 | SHA-256 of the canonicalised subject parameter file |
//! | 48 | n  | body: [`Gains`] in postcard |
//! | 48+n | 4 | CRC-32C (Castagnoli) of bytes `0..48+n` |
//!
//! A runtime refuses an artifact of another major version; a newer minor
//! version only adds meaning to reserved values and still decodes.

use core::fmt;
use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// The eight bytes every artifact starts with.
pub const MAGIC: [u8; 8] = *b"EXOGAINS";
/// Bumped when an older runtime could misread the body.
pub const FORMAT_MAJOR: u16 = 3;
/// Bumped for compatible additions.
pub const FORMAT_MINOR: u16 = 0;
/// Bytes before the body.
pub const HEADER_LEN: usize = 48;
/// Bytes after the body.
pub const TRAILER_LEN: usize = 4;
/// Most Markov modes an artifact can carry (the paper uses five).
pub const MAX_MODES: usize = 8;
/// Length of the shipped state vector `x = [τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h, e]`.
pub const STATE_DIM: usize = 8;
/// Longest mode name, in bytes.
pub const NAME_LEN: usize = 16;
/// Largest artifact this runtime accepts, in bytes.
pub const MAX_ARTIFACT_LEN: usize = 4096;

const CRC32C: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// The artifact body: everything the controller needs for one subject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Subject identifier from the parameter file.
    pub subject: String<64>,
    /// Version of the gain compiler that wrote this artifact.
    pub synth_version: String<32>,
    /// Which continuous model the gains were designed on.
    pub model_variant: ModelVariant,
    /// Which regulator produced the inner-loop gains.
    pub method: Method,
    /// Sampling period of the control loop [s].
    pub ts_s: f32,
    /// One entry per Markov mode, in the order of the chain's rows.
    pub modes: Vec<ModeGains, MAX_MODES>,
    /// Transition matrix: `chain[a][b] = Pr(θ⁺ = b | θ = a)`; entries past
    /// `modes.len()` are zero.
    pub chain: Vec<[f32; MAX_MODES], MAX_MODES>,
    /// Robot constants the runtime needs to build the state from encoders.
    pub robot: RobotConstants,
    /// Outer interaction-torque loop (eq. 18).
    pub outer: OuterLoop,
    /// IMU estimator settings (Algorithm 1).
    pub estimator: EstimatorConfig,
    /// Gait-phase detector settings (Algorithm 2).
    pub gait: GaitConfig,
    /// Supervisor limits.
    pub limits: Limits,
    /// Bus addresses.
    pub can: CanConfig,
    /// PID transparency baseline.
    pub pid: PidConfig,
    /// What the compiler proved about these gains.
    pub certificate: Certificate,
}

/// The continuous model variant the gains were synthesised on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ModelVariant {
    /// Eqs. (1)–(7) of the paper.
    Derived,
    /// The Appendix's matrix entries as printed.
    Appendix,
    /// Eqs. (1)–(5) with Newton's third law at the cuff, massless human.
    Physical,
}

/// The inner-loop regulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// Robust LQR for discrete-time MJLS (Algorithm 3).
    Rlqr,
    /// Nominal MJLS LQR (coupled Riccati), certified against the same uncertainty.
    Lqr,
}

/// Gains and human impedance of one Markov mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeGains {
    /// Gait sub-phase name, e.g. `LR`.
    pub name: String<NAME_LEN>,
    /// Inner-loop state feedback `u = K x` over the 8-state vector; the
    /// position entries (φ_r, φ_h) are zero by construction.
    pub k: [f32; STATE_DIM],
    /// Human knee stiffness of this mode [Nm/rad].
    pub kh: f32,
    /// Human knee damping of this mode [Nm s/rad].
    pub bh: f32,
    /// Outer loop proportional gain `K_p` of eq. (17) (1 for eq. 18).
    pub outer_kp: f32,
    /// Outer loop derivative gain `K_d = B_h / B_a` of eq. (18) [s].
    pub outer_kd: f32,
}

/// Robot constants used at run time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotConstants {
    /// SEA spring stiffness [Nm/rad].
    pub ks: f32,
    /// Reduction ratio motor → worm wheel.
    pub nr: f32,
    /// Attachment damping [Nm s/rad] (eq. 18 divides by it).
    pub ba: f32,
    /// Link inertia [kg m²] and damping [Nm s/rad] (eq. 4): the link
    /// feed-forward of the outer loop.
    pub jr: f32,
    pub br: f32,
    /// Worm-wheel-side drive inertia [kg m²] and the drive's torque per
    /// unit command B_w (eq. 5), attachment stiffness [Nm/rad] (eq. 1):
    /// the nominal plant, for simulation and checks.
    pub jw: f32,
    pub bw: f32,
    pub ka: f32,
}

/// Outer loop settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OuterLoop {
    /// Cut-off of the first-order filter on dτ_i/dt [Hz].
    pub derivative_cutoff_hz: f32,
    /// Multiplies K_p and K_d of eq. (18) (1 is the paper's loop).
    pub interaction_gain: f32,
    /// Fraction of the link's own dynamics `J_r φ̈_r + B_r φ̇_r` added to
    /// τ_r^d as feed-forward (0 is the paper's loop).
    pub link_feedforward: f32,
}

/// Estimator settings (Algorithm 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimatorConfig {
    /// Base step of the gradient descent.
    pub mu0: f32,
    /// Step growth with the rotation rate.
    pub beta: f32,
    /// Measurement noise `S = s I₄`.
    pub measurement_noise: f32,
    /// Process noise `Q = q I₄`.
    pub process_noise: f32,
    /// Initial covariance `P₀ = p I₄`.
    pub initial_covariance: f32,
    /// IMU sample rate [Hz].
    pub imu_rate_hz: f32,
    /// Low-pass cut-off on raw gyro and accelerometer [Hz]; 0 disables it.
    pub lowpass_hz: f32,
    /// Low-pass cut-off on the accelerometer in the earth frame [Hz]: linear
    /// accelerations average out there, gravity does not; 0 disables it.
    pub earth_acc_lowpass_hz: f32,
    /// Sagittal (knee/ankle) axis in each sensor frame: thigh, shank, foot.
    pub joint_axis: [[f32; 3]; 3],
}

/// Gait detector variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GaitVariant {
    /// Algorithm 2 as printed.
    Paper,
    /// Filtered, with foot-gyro cues and dwell times.
    Robust,
}

/// Gait detector settings (Algorithm 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitConfig {
    /// Which detector runs.
    pub variant: GaitVariant,
    /// Threshold `R1` on ankle angular acceleration [rad/s²].
    pub r1: f32,
    /// Threshold `R2 < R1` [rad/s²].
    pub r2: f32,
    /// Minimum time in a phase before leaving it [s].
    pub min_dwell_s: f32,
    /// A phase held longer than this is reported stuck [s].
    pub stuck_timeout_s: f32,
    /// Low-pass on the detector's inputs: the ankle acceleration, and the
    /// foot rate in the robust variant [Hz].
    pub accel_lowpass_hz: f32,
    /// Robust variant: heel strike when the foot rate rises through this
    /// level at the end of swing [rad/s].
    pub heel_strike_gyro_rad_s: f32,
    /// Robust variant: toe off when the foot rate falls through this level
    /// after the push-off [rad/s].
    pub toe_off_gyro_rad_s: f32,
    /// Robust variant: the push-off must first lift the rate above this
    /// level (above `toe_off_gyro_rad_s`) [rad/s].
    pub push_off_gyro_rad_s: f32,
    /// Robust variant: LR ends, and MSt ends, at these fractions of the
    /// stride period after heel strike (0 < LR < MSt < 1).
    pub lr_end_fraction: f32,
    pub mst_end_fraction: f32,
    /// Robust variant: ISW ends at this fraction of the swing after toe off.
    pub isw_end_fraction: f32,
}

/// Supervisor limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Largest motor velocity command [rad/s at the motor].
    pub max_motor_velocity_rad_s: f32,
    /// Largest change of the motor command per second [rad/s²].
    pub max_motor_slew_rad_s2: f32,
    /// Largest interaction torque before a safe stop [Nm].
    pub max_tau_i_nm: f32,
    /// Largest SEA torque before a safe stop [Nm].
    pub max_tau_r_nm: f32,
    /// Largest misalignment |φ_r − φ_h| [rad].
    pub max_misalignment_rad: f32,
    /// Largest joint velocity [rad/s].
    pub max_joint_velocity_rad_s: f32,
    /// A source older than this is stale [s].
    pub stale_after_s: f32,
    /// An IMU or F/T source that sends this many bit-identical samples in a
    /// row is frozen (real sensors always carry noise); 0 disables the check.
    pub max_identical_samples: u16,
}

/// CiA 402 velocity command path on the EPOS.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DriveMode {
    /// EPOS Velocity Mode (−2), setpoint 0x206B: the paper's hardware.
    EposVelocity,
    /// CiA 402 profile velocity (3), target 0x60FF.
    ProfileVelocity,
}

/// Bus addresses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CanConfig {
    /// Bit rate [bit/s].
    pub bitrate: u32,
    /// CANopen node id of the knee drive.
    pub epos_node_id: u8,
    /// CANopen node id of the runtime: its heartbeat, which the drive
    /// consumes so that it stops by itself when the runtime dies.
    pub master_node_id: u8,
    /// Drive command path.
    pub drive_mode: DriveMode,
    /// COB-ID of the F/T wrench frame.
    pub ft_cob_id: u16,
    /// COB-IDs of the thigh, shank and foot IMU frames.
    pub imu_cob_ids: [u16; 3],
    /// COB-ID of the link (joint) encoder frame.
    pub link_cob_id: u16,
    /// Motor encoder counts per motor revolution, as the drive reports position actual 0x6064.
    pub motor_counts_per_rev: u32,
    /// A heartbeat older than this is a fault, both ways [ms].
    pub heartbeat_timeout_ms: u16,
}

impl CanConfig {
    /// Every identifier this configuration puts on the bus, with the name of
    /// its field: the sensor frames and the drive's CANopen COB-IDs.
    pub fn identifiers(&self) -> [(&'static str, u16); 15] {
        let node = self.epos_node_id as u16;
        let imu = |i: usize| self.imu_cob_ids[i];
        [
            ("can.ft_cob_id", self.ft_cob_id),
            ("can.ft_cob_id", self.ft_cob_id.wrapping_add(1)),
            ("can.imu_cob_ids", imu(0)),
            ("can.imu_cob_ids", imu(1)),
            ("can.imu_cob_ids", imu(2)),
            ("can.imu_cob_ids", imu(0).wrapping_add(crate::sensors::ACC_ID_OFFSET)),
            ("can.imu_cob_ids", imu(1).wrapping_add(crate::sensors::ACC_ID_OFFSET)),
            ("can.imu_cob_ids", imu(2).wrapping_add(crate::sensors::ACC_ID_OFFSET)),
            ("can.link_cob_id", self.link_cob_id),
            ("can.epos_node_id", crate::canopen::COB_EMCY + node),
            ("can.epos_node_id", crate::canopen::COB_TPDO1 + node),
            ("can.epos_node_id", crate::canopen::COB_TPDO2 + node),
            ("can.epos_node_id", crate::canopen::COB_RPDO1 + node),
            ("can.epos_node_id", crate::canopen::COB_HEARTBEAT + node),
            ("can.master_node_id", crate::canopen::COB_HEARTBEAT + self.master_node_id as u16),
        ]
    }

    /// The first field whose identifier is out of the 11-bit range, is NMT
    /// or SYNC (0x000, 0x080), or collides with another's: (field, id).
    pub fn conflict(&self) -> Option<(&'static str, u16)> {
        let ids = self.identifiers();
        ids.iter().enumerate().find_map(|(i, &(name, id))| {
            let clash = id > 0x7FF || id == 0 || id == crate::canopen::COB_SYNC || ids[..i].iter().any(|&(_, other)| other == id);
            clash.then_some((name, id))
        })
    }
}

/// PID transparency baseline on τ_i (output: motor velocity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidConfig {
    /// Proportional gain [rad/s per Nm].
    pub kp: f32,
    /// Integral gain [rad/s per Nm s].
    pub ki: f32,
    /// Derivative gain [rad/s per Nm/s].
    pub kd: f32,
}

/// Summary of the proofs the compiler ran before writing the artifact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Certificate {
    /// Penalty μ used by the robust regulator; `+inf` for μ = ∞.
    pub mu: f32,
    /// Spectral radius of the second-moment operator with f64 gains (< 1).
    pub mss_spectral_radius: f32,
    /// The same with the f32 gains shipped here (< 1).
    pub mss_spectral_radius_f32: f32,
    /// Strictness of the coupled Lyapunov certificate (> 0).
    pub lyapunov_margin: f32,
    /// Strictness of the robust S-procedure certificate (> 0).
    pub robust_margin: f32,
    /// Largest scale of the stated uncertainty still certified (≥ 1).
    pub uncertainty_scale: f32,
    /// Recursion iterations to convergence.
    pub iterations: u32,
}

/// Why an artifact was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArtifactError {
    /// Fewer bytes than a header and trailer.
    TooShort { len: usize },
    /// More bytes than [`MAX_ARTIFACT_LEN`].
    TooLong { len: usize },
    /// The first eight bytes are not `EXOGAINS`.
    BadMagic,
    /// Another major format version.
    UnsupportedVersion { major: u16, minor: u16 },
    /// The header's body length does not match the bytes present.
    LengthMismatch { declared: usize, actual: usize },
    /// The CRC-32C trailer does not match.
    BadChecksum { stored: u32, computed: u32 },
    /// The body does not decode as postcard.
    Malformed,
    /// The body decoded, but bytes follow it inside the declared length.
    TrailingBytes,
    /// A value is NaN or infinite.
    NonFinite { field: &'static str },
    /// A value lies outside its allowed range.
    OutOfRange { field: &'static str },
    /// The output buffer is too small to encode into.
    BufferTooSmall,
}

impl fmt::Display for ArtifactError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooShort { len } => write!(f, "artifact too short: {len} bytes"),
            Self::TooLong { len } => {
                write!(f, "artifact too long: {len} bytes (max {MAX_ARTIFACT_LEN})")
            }
            Self::BadMagic => write!(f, "not a gain artifact (bad magic)"),
            Self::UnsupportedVersion { major, minor } => {
                write!(f, "artifact format {major}.{minor} is not supported (this runtime reads {FORMAT_MAJOR}.x)")
            }
            Self::LengthMismatch { declared, actual } => {
                write!(f, "artifact body length mismatch: header says {declared} bytes, {actual} present")
            }
            Self::BadChecksum { stored, computed } => {
                write!(f, "artifact checksum mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            Self::Malformed => write!(f, "artifact body is malformed"),
            Self::TrailingBytes => write!(f, "artifact body has trailing bytes"),
            Self::NonFinite { field } => write!(f, "artifact field `{field}` is not finite"),
            Self::OutOfRange { field } => write!(f, "artifact field `{field}` is out of range"),
            Self::BufferTooSmall => write!(f, "output buffer too small for the artifact"),
        }
    }
}

/// Decode and validate an artifact. Never panics on any input.
pub fn decode(bytes: &[u8]) -> Result<Gains, ArtifactError> {
    let (body, _digest) = split(bytes)?;
    let (gains, rest) = postcard::take_from_bytes::<Gains>(body).map_err(|_| ArtifactError::Malformed)?;
    if !rest.is_empty() {
        return Err(ArtifactError::TrailingBytes);
    }
    gains.validate()?;
    Ok(gains)
}

/// The provenance digest stored in a (checksum-valid) artifact's header.
pub fn digest(bytes: &[u8]) -> Result<[u8; 32], ArtifactError> {
    split(bytes).map(|(_, d)| d)
}

/// Check framing (magic, version, length, CRC) and return body and digest.
fn split(bytes: &[u8]) -> Result<(&[u8], [u8; 32]), ArtifactError> {
    let len = bytes.len();
    if len < HEADER_LEN + TRAILER_LEN {
        return Err(ArtifactError::TooShort { len });
    }
    if len > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len });
    }
    if bytes[0..8] != MAGIC {
        return Err(ArtifactError::BadMagic);
    }
    let major = u16::from_le_bytes([bytes[8], bytes[9]]);
    let minor = u16::from_le_bytes([bytes[10], bytes[11]]);
    let declared = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    let actual = len - HEADER_LEN - TRAILER_LEN;
    // The checksum covers the version and length fields, so check it first:
    // a flipped bit anywhere is then reported as corruption, not as a
    // misleading "unsupported version".
    let end = len - TRAILER_LEN;
    let stored = u32::from_le_bytes([bytes[end], bytes[end + 1], bytes[end + 2], bytes[end + 3]]);
    let computed = CRC32C.checksum(&bytes[..end]);
    if stored != computed {
        return Err(ArtifactError::BadChecksum { stored, computed });
    }
    if major != FORMAT_MAJOR {
        return Err(ArtifactError::UnsupportedVersion { major, minor });
    }
    if declared != actual {
        return Err(ArtifactError::LengthMismatch { declared, actual });
    }
    let mut digest = [0u8; 32];
    digest.copy_from_slice(&bytes[16..48]);
    Ok((&bytes[HEADER_LEN..end], digest))
}

/// Encode `gains` with provenance `digest` into `out`; returns the length used.
pub fn encode(gains: &Gains, digest: &[u8; 32], out: &mut [u8]) -> Result<usize, ArtifactError> {
    gains.validate()?;
    if out.len() < HEADER_LEN + TRAILER_LEN {
        return Err(ArtifactError::BufferTooSmall);
    }
    let body_cap = out.len() - HEADER_LEN - TRAILER_LEN;
    let body_len = postcard::to_slice(gains, &mut out[HEADER_LEN..HEADER_LEN + body_cap]).map_err(|_| ArtifactError::BufferTooSmall)?.len();
    let total = HEADER_LEN + body_len + TRAILER_LEN;
    if total > MAX_ARTIFACT_LEN {
        return Err(ArtifactError::TooLong { len: total });
    }
    out[0..8].copy_from_slice(&MAGIC);
    out[8..10].copy_from_slice(&FORMAT_MAJOR.to_le_bytes());
    out[10..12].copy_from_slice(&FORMAT_MINOR.to_le_bytes());
    out[12..16].copy_from_slice(&(body_len as u32).to_le_bytes());
    out[16..48].copy_from_slice(digest);
    let end = HEADER_LEN + body_len;
    let crc = CRC32C.checksum(&out[..end]);
    out[end..end + TRAILER_LEN].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

fn finite(field: &'static str, v: f32) -> Result<f32, ArtifactError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ArtifactError::NonFinite { field })
    }
}

fn nonnegative(field: &'static str, v: f32) -> Result<(), ArtifactError> {
    if finite(field, v)? >= 0.0 {
        Ok(())
    } else {
        Err(ArtifactError::OutOfRange { field })
    }
}

fn positive(field: &'static str, v: f32) -> Result<(), ArtifactError> {
    if finite(field, v)? > 0.0 {
        Ok(())
    } else {
        Err(ArtifactError::OutOfRange { field })
    }
}

fn non_negative(field: &'static str, v: f32) -> Result<(), ArtifactError> {
    if finite(field, v)? >= 0.0 {
        Ok(())
    } else {
        Err(ArtifactError::OutOfRange { field })
    }
}

fn check(field: &'static str, ok: bool) -> Result<(), ArtifactError> {
    if ok {
        Ok(())
    } else {
        Err(ArtifactError::OutOfRange { field })
    }
}

impl Gains {
    /// Every value finite and within the range the runtime relies on.
    pub fn validate(&self) -> Result<(), ArtifactError> {
        let n = self.modes.len();
        check("modes", n >= 1)?;
        check("chain", self.chain.len() == n)?;
        positive("ts_s", self.ts_s)?;
        check("ts_s", self.ts_s <= 1.0)?;
        for m in &self.modes {
            check("modes.name", !m.name.is_empty())?;
            for &k in &m.k {
                finite("modes.k", k)?;
            }
            positive("modes.kh", m.kh)?;
            positive("modes.bh", m.bh)?;
            finite("modes.outer_kp", m.outer_kp)?;
            finite("modes.outer_kd", m.outer_kd)?;
        }
        for row in &self.chain {
            let mut sum = 0.0f32;
            for (b, &p) in row.iter().enumerate() {
                finite("chain", p)?;
                check("chain", (0.0..=1.0).contains(&p))?;
                check("chain", b < n || p == 0.0)?;
                sum += p;
            }
            check("chain", (sum - 1.0).abs() <= 1e-5)?;
        }
        positive("robot.ks", self.robot.ks)?;
        positive("robot.nr", self.robot.nr)?;
        positive("robot.ba", self.robot.ba)?;
        positive("robot.jr", self.robot.jr)?;
        nonnegative("robot.br", self.robot.br)?;
        positive("robot.jw", self.robot.jw)?;
        positive("robot.bw", self.robot.bw)?;
        positive("robot.ka", self.robot.ka)?;
        positive("outer.interaction_gain", self.outer.interaction_gain)?;
        nonnegative("outer.link_feedforward", self.outer.link_feedforward)?;
        positive("outer.derivative_cutoff_hz", self.outer.derivative_cutoff_hz)?;
        let e = &self.estimator;
        non_negative("estimator.mu0", e.mu0)?;
        non_negative("estimator.beta", e.beta)?;
        positive("estimator.measurement_noise", e.measurement_noise)?;
        non_negative("estimator.process_noise", e.process_noise)?;
        positive("estimator.initial_covariance", e.initial_covariance)?;
        positive("estimator.imu_rate_hz", e.imu_rate_hz)?;
        non_negative("estimator.lowpass_hz", e.lowpass_hz)?;
        non_negative("estimator.earth_acc_lowpass_hz", e.earth_acc_lowpass_hz)?;
        for axis in &e.joint_axis {
            let mut norm2 = 0.0f32;
            for &c in axis {
                norm2 += finite("estimator.joint_axis", c)? * c;
            }
            check("estimator.joint_axis", (norm2 - 1.0).abs() <= 1e-3)?;
        }
        let g = &self.gait;
        positive("gait.r1", g.r1)?;
        positive("gait.r2", g.r2)?;
        check("gait.r2", g.r2 < g.r1)?;
        non_negative("gait.min_dwell_s", g.min_dwell_s)?;
        positive("gait.stuck_timeout_s", g.stuck_timeout_s)?;
        check("gait.stuck_timeout_s", g.stuck_timeout_s > g.min_dwell_s)?;
        non_negative("gait.accel_lowpass_hz", g.accel_lowpass_hz)?;
        finite("gait.heel_strike_gyro_rad_s", g.heel_strike_gyro_rad_s)?;
        finite("gait.toe_off_gyro_rad_s", g.toe_off_gyro_rad_s)?;
        check("gait.push_off_gyro_rad_s", finite("gait.push_off_gyro_rad_s", g.push_off_gyro_rad_s)? > g.toe_off_gyro_rad_s)?;
        check("gait.lr_end_fraction", finite("gait.lr_end_fraction", g.lr_end_fraction)? > 0.0)?;
        check(
            "gait.mst_end_fraction",
            g.lr_end_fraction < finite("gait.mst_end_fraction", g.mst_end_fraction)? && g.mst_end_fraction < 1.0,
        )?;
        check(
            "gait.isw_end_fraction",
            (0.0..1.0).contains(&finite("gait.isw_end_fraction", g.isw_end_fraction)?) && g.isw_end_fraction > 0.0,
        )?;
        let l = &self.limits;
        positive("limits.max_motor_velocity_rad_s", l.max_motor_velocity_rad_s)?;
        positive("limits.max_motor_slew_rad_s2", l.max_motor_slew_rad_s2)?;
        positive("limits.max_tau_i_nm", l.max_tau_i_nm)?;
        positive("limits.max_tau_r_nm", l.max_tau_r_nm)?;
        positive("limits.max_misalignment_rad", l.max_misalignment_rad)?;
        positive("limits.max_joint_velocity_rad_s", l.max_joint_velocity_rad_s)?;
        positive("limits.stale_after_s", l.stale_after_s)?;
        let c = &self.can;
        check("can.bitrate", c.bitrate > 0 && c.bitrate <= 1_000_000)?;
        check("can.epos_node_id", (1..=127).contains(&c.epos_node_id))?;
        check("can.master_node_id", (1..=127).contains(&c.master_node_id) && c.master_node_id != c.epos_node_id)?;
        if let Some((field, _)) = c.conflict() {
            return Err(ArtifactError::OutOfRange { field });
        }
        check("can.motor_counts_per_rev", c.motor_counts_per_rev > 0)?;
        check("can.heartbeat_timeout_ms", c.heartbeat_timeout_ms > 0)?;
        non_negative("pid.kp", self.pid.kp)?;
        non_negative("pid.ki", self.pid.ki)?;
        non_negative("pid.kd", self.pid.kd)?;
        let cert = &self.certificate;
        check("certificate.mu", cert.mu > 0.0 && !cert.mu.is_nan())?;
        non_negative("certificate.mss_spectral_radius", cert.mss_spectral_radius)?;
        check("certificate.mss_spectral_radius", cert.mss_spectral_radius < 1.0)?;
        non_negative("certificate.mss_spectral_radius_f32", cert.mss_spectral_radius_f32)?;
        check("certificate.mss_spectral_radius_f32", cert.mss_spectral_radius_f32 < 1.0)?;
        positive("certificate.lyapunov_margin", cert.lyapunov_margin)?;
        positive("certificate.robust_margin", cert.robust_margin)?;
        check("certificate.uncertainty_scale", cert.uncertainty_scale >= 1.0 && cert.uncertainty_scale.is_finite())?;
        Ok(())
    }

    /// Index of the mode named `name`, if any.
    pub fn mode_index(&self, name: &str) -> Option<usize> {
        self.modes.iter().position(|m| m.name.as_str() == name)
    }
}

//! The subject parameter file (TOML): types, parsing and validation.
//!
//! Every field is required: a parameter file states the whole design, so a
//! reviewer sees every number that went into a gain table. The JSON Schema
//! in `schemas/subject.schema.json` is generated from these types.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// One subject: robot, human, attachment, Markov chain, design and runtime settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    /// Identifier written into the artifact (at most 64 bytes).
    pub subject: String,
    /// Free text: who, when, why these numbers.
    pub description: String,
    pub model: ModelSection,
    pub robot: Robot,
    pub attachment: Attachment,
    pub human: Human,
    pub chain: Chain,
    pub weights: Weights,
    pub robust: Robust,
    pub recursion: Recursion,
    pub outer: Outer,
    pub estimator: Estimator,
    pub gait: Gait,
    pub limits: Limits,
    pub can: Can,
    pub baseline: Baseline,
}

/// Continuous model and sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    /// `derived` (eqs. 1–7 with the paper's closure), `appendix` (the
    /// Appendix's entries as printed) or `physical` (eqs. 1–5 with Newton's
    /// third law at the cuff and a massless human, the world of exo-sim).
    pub variant: Variant,
    /// Control period T_s [s] (the paper: 0.005).
    pub ts_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    Derived,
    Appendix,
    Physical,
}

/// Exoskeleton and SEA (Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Robot {
    /// Link inertia J_r [kg m²].
    pub j_r: f64,
    /// Joint damping B_r [Nm s/rad].
    pub b_r: f64,
    /// SEA spring stiffness K_s [Nm/rad].
    pub k_s: f64,
    /// Actuator (motor + worm) inertia J_w [kg m²].
    pub j_w: f64,
    /// Motor-driver velocity-loop gain B_w [Nm s/rad] (τ_m ≈ B_w ω_m).
    pub b_w: f64,
    /// Reduction ratio N_r.
    pub n_r: f64,
}

/// Human–robot attachment (Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Attachment {
    /// Stiffness K_a [Nm/rad].
    pub k_a: f64,
    /// Damping B_a [Nm s/rad].
    pub b_a: f64,
}

/// Human knee impedance per Markov mode (Table I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Human {
    /// Mode names, in the order of the chain's rows (1 to 8 modes).
    pub modes: Vec<String>,
    /// Knee stiffness K_h per mode [Nm/rad].
    pub k_h: Vec<f64>,
    /// Knee damping B_h per mode [Nm s/rad].
    pub b_h: Vec<f64>,
}

/// The Markov chain of the modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "preset", rename_all = "lowercase", deny_unknown_fields)]
pub enum Chain {
    /// Uniform: every row is 1/N (the paper's free-movement experiment).
    Free,
    /// Cyclic gait: stay with probability `stay`, else go to the next mode.
    Gait {
        /// Probability of staying in the current mode (the paper: 0.9).
        stay: f64,
    },
    /// A full row-stochastic matrix.
    Matrix {
        /// `p[a][b] = Pr(next = b | now = a)`.
        p: Vec<Vec<f64>>,
    },
}

/// LQR weights on the 8-state vector `[τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h, e]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Weights {
    /// State weight Q: a diagonal (8 numbers) or a full symmetric 8×8 matrix.
    /// Entries on free-integrator states (the absolute angles) must be 0.
    pub q: QWeight,
    /// Input weight R on ω_m.
    pub r: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged, expecting = "an array of 8 numbers (the diagonal) or an 8×8 array of arrays")]
pub enum QWeight {
    Diagonal(Vec<f64>),
    Full(Vec<Vec<f64>>),
}

/// Robust regulator settings (Sec. III-A).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Robust {
    /// `rlqr` (Algorithm 3) or `lqr` (nominal MJLS LQR, certified against the same uncertainty).
    pub method: MethodSetting,
    /// Penalty μ: a positive number, `"inf"`, or `"auto"` (search, see `exo-synth check`).
    pub mu: MuSetting,
    /// λ = (1 + alpha) μ ‖HᵀH‖ (eq. 15 requires λ > μ‖HᵀH‖, so alpha > 0).
    pub alpha: f64,
    pub uncertainty: Uncertainty,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum MethodSetting {
    Rlqr,
    Lqr,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged, expecting = "a positive number, \"inf\" or \"auto\"")]
pub enum MuSetting {
    Value(f64),
    Word(MuWord),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum MuWord {
    Inf,
    Auto,
}

/// Model uncertainty: relative physical ranges, or raw matrices for experts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Uncertainty {
    /// No uncertainty (H = 0).
    None,
    /// Relative ranges, e.g. `k_h = 0.2` for ±20 %. Omitted parameters are exact.
    Ranges(Ranges),
    /// `[δF δB] = H Δ [E_F E_B]` on the 8-state model, the same in every mode.
    Raw {
        /// H, 8×l.
        h: Vec<Vec<f64>>,
        /// E_F, l×8.
        e_f: Vec<Vec<f64>>,
        /// E_B, l×1.
        e_b: Vec<Vec<f64>>,
    },
}

/// Relative half-ranges of physical parameters (0.2 = ±20 %).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Ranges {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_h: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_h: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_a: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_a: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub j_r: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_r: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub j_w: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_w: Option<f64>,
}

/// Backward recursion of Algorithm 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Recursion {
    /// Stop when every K_a and P_a changes by less than this, relative.
    pub tolerance: f64,
    /// Give up (an error) after this many backward steps.
    pub max_iterations: u32,
}

/// Outer interaction-torque loop (eq. 18).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Outer {
    /// Cut-off of the filtered derivative of τ_i [Hz].
    pub derivative_cutoff_hz: f64,
    /// Multiplies K_p = 1 and K_d of eq. (18); 1 is the paper's loop.
    pub interaction_gain: f64,
    /// K_d of eq. (18): `"eq18"` for the paper's B_h/B_a of each mode, or
    /// one number [s] for every mode.
    pub derivative_gain: DerivativeGain,
    /// Fraction (0–1) of the link's own dynamics `J_r φ̈_r + B_r φ̇_r` added
    /// to τ_r^d as feed-forward; 0 is the paper's loop.
    pub link_feedforward: f64,
    /// Fold this outer loop into the design model (τ_r^d in the integral
    /// row of eq. 19 becomes the law above), so the regulator is designed for
    /// the cascade and the stability and LMI proofs cover it. `false`: the
    /// paper's design, where τ_r^d is an external reference and the outer
    /// loop is not covered by any proof.
    pub in_design: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged, expecting = "\"eq18\" or a non-negative number of seconds")]
pub enum DerivativeGain {
    Word(DerivativeWord),
    Value(f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum DerivativeWord {
    Eq18,
}

impl Subject {
    /// K_d of the outer loop in mode `a`.
    pub fn outer_kd(&self, a: usize) -> f64 {
        match self.outer.derivative_gain {
            DerivativeGain::Word(DerivativeWord::Eq18) => self.human.b_h[a] / self.attachment.b_a,
            DerivativeGain::Value(v) => v,
        }
    }
}

/// IMU estimator (Algorithm 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Estimator {
    pub mu0: f64,
    pub beta: f64,
    pub measurement_noise: f64,
    pub process_noise: f64,
    pub initial_covariance: f64,
    pub imu_rate_hz: f64,
    /// 0 disables the raw-signal low-pass.
    pub lowpass_hz: f64,
    /// Low-pass cut-off on the accelerometer in the earth frame [Hz]
    /// (linear accelerations average out there); 0 disables it.
    pub earth_acc_lowpass_hz: f64,
    /// Sagittal axis in the thigh, shank and foot sensor frames (unit vectors).
    pub joint_axis: Vec<Vec<f64>>,
}

/// Gait-phase detector (Algorithm 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Gait {
    /// `paper` (Algorithm 2 as printed) or `robust`.
    pub variant: GaitVariantSetting,
    pub r1: f64,
    /// Must be below r1.
    pub r2: f64,
    pub min_dwell_s: f64,
    pub stuck_timeout_s: f64,
    pub accel_lowpass_hz: f64,
    /// Robust variant: heel strike when the foot rate rises through this level [rad/s].
    pub heel_strike_gyro_rad_s: f64,
    /// Robust variant: toe off when the foot rate falls through this level after the push-off [rad/s].
    pub toe_off_gyro_rad_s: f64,
    /// Robust variant: the push-off must first lift the foot rate above this level [rad/s].
    pub push_off_gyro_rad_s: f64,
    /// Robust variant: LR and MSt end at these fractions of the stride period after heel strike.
    pub lr_end_fraction: f64,
    pub mst_end_fraction: f64,
    /// Robust variant: ISW ends at this fraction of the swing after toe off.
    pub isw_end_fraction: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum GaitVariantSetting {
    Paper,
    Robust,
}

/// Supervisor limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    pub max_motor_velocity_rad_s: f64,
    pub max_motor_slew_rad_s2: f64,
    pub max_tau_i_nm: f64,
    pub max_tau_r_nm: f64,
    pub max_misalignment_rad: f64,
    pub max_joint_velocity_rad_s: f64,
    pub stale_after_s: f64,
    /// An IMU or F/T sending this many bit-identical samples in a row is
    /// frozen (a stuck sensor: real ones always carry noise); 0 disables it.
    pub max_identical_samples: u16,
}

/// Bus addresses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Can {
    pub bitrate: u32,
    pub epos_node_id: u8,
    /// The runtime's own node id: the drive consumes its heartbeat and stops
    /// by itself when it is missing for `heartbeat_timeout_ms`.
    pub master_node_id: u8,
    /// `epos_velocity` (mode −2, 0x206B) or `profile_velocity` (mode 3, 0x60FF).
    pub drive_mode: DriveModeSetting,
    pub ft_cob_id: u16,
    /// Thigh, shank, foot.
    pub imu_cob_ids: Vec<u16>,
    /// The link (joint) encoder frame.
    pub link_cob_id: u16,
    /// Motor encoder counts per motor revolution (position actual 0x6064).
    pub motor_counts_per_rev: u32,
    /// Heartbeats older than this are a fault, the drive's at the runtime and the runtime's at the drive.
    pub heartbeat_timeout_ms: u16,
}

impl Can {
    /// The artifact's form (missing IMU ids are 0; validation refuses them first).
    pub fn to_runtime(&self) -> exo_runtime::artifact::CanConfig {
        let imu = |i: usize| self.imu_cob_ids.get(i).copied().unwrap_or(0);
        exo_runtime::artifact::CanConfig {
            bitrate: self.bitrate,
            epos_node_id: self.epos_node_id,
            master_node_id: self.master_node_id,
            drive_mode: match self.drive_mode {
                DriveModeSetting::EposVelocity => exo_runtime::artifact::DriveMode::EposVelocity,
                DriveModeSetting::ProfileVelocity => exo_runtime::artifact::DriveMode::ProfileVelocity,
            },
            ft_cob_id: self.ft_cob_id,
            imu_cob_ids: [imu(0), imu(1), imu(2)],
            link_cob_id: self.link_cob_id,
            motor_counts_per_rev: self.motor_counts_per_rev,
            heartbeat_timeout_ms: self.heartbeat_timeout_ms,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DriveModeSetting {
    EposVelocity,
    ProfileVelocity,
}

/// Baseline controllers for comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    pub pid: Pid,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

/// A bad parameter file: which file, which key, which line, which rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    pub file: PathBuf,
    pub key: String,
    pub line: Option<usize>,
    pub rule: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if self.key.is_empty() {
            write!(f, ": {}", self.rule)
        } else {
            write!(f, ": `{}`: {}", self.key, self.rule)
        }
    }
}

impl std::error::Error for ParamError {}

impl Subject {
    /// Read, parse and validate a parameter file.
    pub fn load(path: &Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path).map_err(|e| ParamError {
            file: path.to_path_buf(),
            key: String::new(),
            line: None,
            rule: format!("cannot read the file: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate `text`; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ParamError> {
        let subject: Subject = toml::from_str(text).map_err(|e| parse_error(&e, text, path))?;
        subject.validate().map_err(|(key, rule)| ParamError { file: path.to_path_buf(), line: locate_key(text, &key), key, rule })?;
        Ok(subject)
    }

    pub fn n_modes(&self) -> usize {
        self.human.modes.len()
    }

    /// The transition matrix, resolved from the preset.
    pub fn chain_matrix(&self) -> Vec<Vec<f64>> {
        let n = self.n_modes();
        match &self.chain {
            Chain::Free => vec![vec![1.0 / n as f64; n]; n],
            Chain::Gait { stay } => (0..n)
                .map(|a| {
                    let mut row = vec![0.0; n];
                    row[a] += stay;
                    row[(a + 1) % n] += 1.0 - stay;
                    row
                })
                .collect(),
            Chain::Matrix { p } => p.clone(),
        }
    }

    /// The 8×8 state weight.
    pub fn q_matrix(&self) -> Vec<Vec<f64>> {
        match &self.weights.q {
            QWeight::Diagonal(d) => (0..d.len()).map(|i| (0..d.len()).map(|j| if i == j { d[i] } else { 0.0 }).collect()).collect(),
            QWeight::Full(q) => q.clone(),
        }
    }

    /// SHA-256 of the canonical form (JSON of the parsed file, fixed field order).
    pub fn digest(&self) -> [u8; 32] {
        use sha2::{Digest, Sha256};
        let canonical = serde_json::to_vec(self).expect("a parsed subject always serialises");
        Sha256::digest(&canonical).into()
    }

    /// Check every rule; on failure return (key, rule).
    fn validate(&self) -> Result<(), (String, String)> {
        let mut v = Validator::default();
        v.rule("subject", !self.subject.is_empty() && self.subject.len() <= 64, "must be 1 to 64 bytes");
        let m = &self.model;
        v.positive("model.ts_s", m.ts_s);
        v.rule("model.ts_s", m.ts_s <= 0.1, "must be at most 0.1 s (a sampled-data design)");
        let r = &self.robot;
        for (k, x) in [
            ("robot.j_r", r.j_r),
            ("robot.b_r", r.b_r),
            ("robot.k_s", r.k_s),
            ("robot.j_w", r.j_w),
            ("robot.b_w", r.b_w),
            ("robot.n_r", r.n_r),
        ] {
            v.positive(k, x);
        }
        v.positive("attachment.k_a", self.attachment.k_a);
        v.positive("attachment.b_a", self.attachment.b_a);
        let h = &self.human;
        let n = h.modes.len();
        v.rule("human.modes", (1..=exo_runtime::artifact::MAX_MODES).contains(&n), "must name 1 to 8 modes");
        for (i, name) in h.modes.iter().enumerate() {
            v.rule(
                &format!("human.modes[{i}]"),
                !name.is_empty() && name.len() <= exo_runtime::artifact::NAME_LEN,
                "must be 1 to 16 bytes",
            );
            v.rule(&format!("human.modes[{i}]"), !h.modes[..i].contains(name), "duplicate mode name");
        }
        for (key, values) in [("human.k_h", &h.k_h), ("human.b_h", &h.b_h)] {
            v.rule(key, values.len() == n, &format!("must have one value per mode ({n}), has {}", values.len()));
            for (i, &x) in values.iter().enumerate() {
                v.positive(&format!("{key}[{i}]"), x);
            }
        }
        self.validate_chain(&mut v, n);
        self.validate_weights(&mut v);
        self.validate_robust(&mut v);
        let rec = &self.recursion;
        v.positive("recursion.tolerance", rec.tolerance);
        v.rule("recursion.tolerance", rec.tolerance < 1e-3, "must be below 1e-3");
        v.rule("recursion.max_iterations", rec.max_iterations >= 1, "must be at least 1");
        v.positive("outer.derivative_cutoff_hz", self.outer.derivative_cutoff_hz);
        v.positive("outer.interaction_gain", self.outer.interaction_gain);
        if let DerivativeGain::Value(kd) = self.outer.derivative_gain {
            v.rule("outer.derivative_gain", kd.is_finite() && kd >= 0.0, "must be \"eq18\" or a non-negative number of seconds");
        }
        v.rule("outer.link_feedforward", (0.0..=1.0).contains(&self.outer.link_feedforward), "must be within 0 and 1");
        self.validate_runtime(&mut v);
        v.finish()
    }

    fn validate_chain(&self, v: &mut Validator, n: usize) {
        match &self.chain {
            Chain::Free => {}
            Chain::Gait { stay } => {
                v.finite("chain.stay", *stay);
                v.rule("chain.stay", (0.0..=1.0).contains(stay), "must be a probability in [0, 1]");
            }
            Chain::Matrix { p } => {
                v.rule("chain.p", p.len() == n, &format!("must have one row per mode ({n})"));
                for (a, row) in p.iter().enumerate() {
                    let key = format!("chain.p[{a}]");
                    v.rule(&key, row.len() == n, &format!("must have {n} entries"));
                    for (b, &x) in row.iter().enumerate() {
                        v.finite(&format!("chain.p[{a}][{b}]"), x);
                        v.rule(&format!("chain.p[{a}][{b}]"), (0.0..=1.0).contains(&x), "must be a probability in [0, 1]");
                    }
                    let sum: f64 = row.iter().sum();
                    v.rule(&key, (sum - 1.0).abs() <= 1e-9, &format!("row must sum to 1 (row-stochastic), sums to {sum}"));
                }
            }
        }
    }

    fn validate_weights(&self, v: &mut Validator) {
        match &self.weights.q {
            QWeight::Diagonal(d) => {
                v.rule("weights.q", d.len() == 8, &format!("diagonal must have 8 entries, has {}", d.len()));
                for (i, &x) in d.iter().enumerate() {
                    v.finite(&format!("weights.q[{i}]"), x);
                    v.rule(&format!("weights.q[{i}]"), x >= 0.0, "must be non-negative");
                }
            }
            QWeight::Full(q) => {
                v.rule("weights.q", q.len() == 8 && q.iter().all(|r| r.len() == 8), "full matrix must be 8×8");
                for (i, row) in q.iter().enumerate() {
                    for (j, &x) in row.iter().enumerate() {
                        v.finite(&format!("weights.q[{i}][{j}]"), x);
                        let sym = q.get(j).and_then(|r| r.get(i)).is_some_and(|&y| (x - y).abs() <= 1e-12 * x.abs().max(1.0));
                        v.rule(&format!("weights.q[{i}][{j}]"), sym, "must be symmetric");
                    }
                }
            }
        }
        v.positive("weights.r", self.weights.r);
    }

    fn validate_robust(&self, v: &mut Validator) {
        let rb = &self.robust;
        if let MuSetting::Value(mu) = rb.mu {
            v.positive("robust.mu", mu);
        }
        v.positive("robust.alpha", rb.alpha);
        match &rb.uncertainty {
            Uncertainty::None => {}
            Uncertainty::Ranges(r) => {
                let all = [
                    ("k_h", r.k_h),
                    ("b_h", r.b_h),
                    ("k_a", r.k_a),
                    ("b_a", r.b_a),
                    ("k_s", r.k_s),
                    ("j_r", r.j_r),
                    ("b_r", r.b_r),
                    ("j_w", r.j_w),
                    ("b_w", r.b_w),
                ];
                for (name, x) in all {
                    if let Some(x) = x {
                        let key = format!("robust.uncertainty.{name}");
                        v.finite(&key, x);
                        v.rule(&key, x > 0.0 && x < 1.0, "relative range must be in (0, 1), e.g. 0.2 for ±20 %");
                    }
                }
                v.rule(
                    "robust.uncertainty",
                    all.iter().any(|(_, x)| x.is_some()),
                    "`kind = \"ranges\"` needs at least one parameter range (or use `kind = \"none\"`)",
                );
            }
            Uncertainty::Raw { h, e_f, e_b } => {
                let l = e_f.len();
                v.rule(
                    "robust.uncertainty.h",
                    h.len() == 8 && h.iter().all(|r| r.len() == l),
                    &format!("must be 8×l with l = rows of e_f ({l})"),
                );
                v.rule("robust.uncertainty.e_f", l >= 1 && e_f.iter().all(|r| r.len() == 8), "must be l×8 with l ≥ 1");
                v.rule("robust.uncertainty.e_b", e_b.len() == l && e_b.iter().all(|r| r.len() == 1), "must be l×1");
                for (key, m) in [("robust.uncertainty.h", h), ("robust.uncertainty.e_f", e_f), ("robust.uncertainty.e_b", e_b)] {
                    for row in m {
                        for &x in row {
                            v.finite(key, x);
                        }
                    }
                }
            }
        }
    }

    fn validate_runtime(&self, v: &mut Validator) {
        let e = &self.estimator;
        v.non_negative("estimator.mu0", e.mu0);
        v.non_negative("estimator.beta", e.beta);
        v.positive("estimator.measurement_noise", e.measurement_noise);
        v.non_negative("estimator.process_noise", e.process_noise);
        v.positive("estimator.initial_covariance", e.initial_covariance);
        v.positive("estimator.imu_rate_hz", e.imu_rate_hz);
        v.non_negative("estimator.lowpass_hz", e.lowpass_hz);
        v.non_negative("estimator.earth_acc_lowpass_hz", e.earth_acc_lowpass_hz);
        v.rule(
            "estimator.joint_axis",
            e.joint_axis.len() == 3 && e.joint_axis.iter().all(|a| a.len() == 3),
            "must be three 3-vectors (thigh, shank, foot)",
        );
        for (i, a) in e.joint_axis.iter().enumerate() {
            let norm: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
            v.rule(&format!("estimator.joint_axis[{i}]"), (norm - 1.0).abs() < 1e-6, "must be a unit vector");
        }
        let g = &self.gait;
        v.positive("gait.r1", g.r1);
        v.positive("gait.r2", g.r2);
        v.rule("gait.r2", g.r2 < g.r1, "must be below gait.r1 (Algorithm 2 uses R2 < R1)");
        v.non_negative("gait.min_dwell_s", g.min_dwell_s);
        v.positive("gait.stuck_timeout_s", g.stuck_timeout_s);
        v.rule("gait.stuck_timeout_s", g.stuck_timeout_s > g.min_dwell_s, "must exceed gait.min_dwell_s");
        v.non_negative("gait.accel_lowpass_hz", g.accel_lowpass_hz);
        v.finite("gait.heel_strike_gyro_rad_s", g.heel_strike_gyro_rad_s);
        v.finite("gait.toe_off_gyro_rad_s", g.toe_off_gyro_rad_s);
        v.rule("gait.push_off_gyro_rad_s", g.push_off_gyro_rad_s > g.toe_off_gyro_rad_s, "must exceed gait.toe_off_gyro_rad_s");
        v.rule(
            "gait.lr_end_fraction",
            g.lr_end_fraction > 0.0 && g.lr_end_fraction < g.mst_end_fraction,
            "must be above 0 and below gait.mst_end_fraction",
        );
        v.rule("gait.mst_end_fraction", g.mst_end_fraction < 1.0, "must be below 1");
        v.rule("gait.isw_end_fraction", g.isw_end_fraction > 0.0 && g.isw_end_fraction < 1.0, "must be within 0 and 1");
        let l = &self.limits;
        for (k, x) in [
            ("limits.max_motor_velocity_rad_s", l.max_motor_velocity_rad_s),
            ("limits.max_motor_slew_rad_s2", l.max_motor_slew_rad_s2),
            ("limits.max_tau_i_nm", l.max_tau_i_nm),
            ("limits.max_tau_r_nm", l.max_tau_r_nm),
            ("limits.max_misalignment_rad", l.max_misalignment_rad),
            ("limits.max_joint_velocity_rad_s", l.max_joint_velocity_rad_s),
            ("limits.stale_after_s", l.stale_after_s),
        ] {
            v.positive(k, x);
        }
        let c = &self.can;
        v.rule("can.bitrate", c.bitrate > 0 && c.bitrate <= 1_000_000, "must be in 1..=1000000 bit/s");
        v.rule("can.epos_node_id", (1..=127).contains(&c.epos_node_id), "CANopen node ids are 1..=127");
        v.rule("can.ft_cob_id", c.ft_cob_id <= 0x7FF, "11-bit identifiers only (≤ 0x7FF)");
        v.rule("can.imu_cob_ids", c.imu_cob_ids.len() == 3, "must list three ids (thigh, shank, foot)");
        for (i, &id) in c.imu_cob_ids.iter().enumerate() {
            v.rule(&format!("can.imu_cob_ids[{i}]"), id <= 0x7FF, "11-bit identifiers only (≤ 0x7FF)");
        }
        v.rule(
            "can.master_node_id",
            (1..=127).contains(&c.master_node_id) && c.master_node_id != c.epos_node_id,
            "CANopen node ids are 1..=127 and differ from can.epos_node_id",
        );
        v.rule("can.motor_counts_per_rev", c.motor_counts_per_rev > 0, "must be positive");
        if c.imu_cob_ids.len() == 3 {
            if let Some((field, id)) = c.to_runtime().conflict() {
                v.rule(
                    field,
                    false,
                    &format!("identifier {id:#05x} is out of range, NMT/SYNC, or used twice (sensor frames, the IMUs' gyro id + 0x10, F/T id + 1, the drive's COB-IDs 0x080/0x180/0x200/0x280/0x700 + node id)"),
                );
            }
        }
        v.rule("can.heartbeat_timeout_ms", c.heartbeat_timeout_ms > 0, "must be positive");
        let p = &self.baseline.pid;
        v.non_negative("baseline.pid.kp", p.kp);
        v.non_negative("baseline.pid.ki", p.ki);
        v.non_negative("baseline.pid.kd", p.kd);
    }
}

/// Collects the first broken rule.
#[derive(Default)]
struct Validator {
    first: Option<(String, String)>,
}

impl Validator {
    fn rule(&mut self, key: &str, ok: bool, rule: &str) {
        if !ok && self.first.is_none() {
            self.first = Some((key.to_string(), rule.to_string()));
        }
    }
    fn finite(&mut self, key: &str, x: f64) {
        self.rule(key, x.is_finite(), &format!("must be a finite number, got {x}"));
    }
    fn positive(&mut self, key: &str, x: f64) {
        self.finite(key, x);
        self.rule(key, x > 0.0, &format!("must be positive, got {x}"));
    }
    fn non_negative(&mut self, key: &str, x: f64) {
        self.finite(key, x);
        self.rule(key, x >= 0.0, &format!("must be non-negative, got {x}"));
    }
    fn finish(self) -> Result<(), (String, String)> {
        self.first.map_or(Ok(()), Err)
    }
}

fn parse_error(e: &toml::de::Error, text: &str, path: &Path) -> ParamError {
    let (line, key) = match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            let snippet = text.get(span.clone()).unwrap_or("").trim();
            let key = if snippet.len() <= 40 && !snippet.contains('\n') { snippet.to_string() } else { String::new() };
            (Some(line), key)
        }
        None => (None, String::new()),
    };
    ParamError { file: path.to_path_buf(), key, line, rule: e.message().to_string() }
}

/// Best-effort line of `a.b.c[i]` in a TOML text: the line of key `c` inside table `[a.b]`.
pub fn locate_key(text: &str, dotted: &str) -> Option<usize> {
    let path = dotted.split('[').next().unwrap_or(dotted);
    let (table, key) = match path.rsplit_once('.') {
        Some((t, k)) => (t, k),
        None => ("", path),
    };
    let mut current = String::new();
    let mut table_line = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') {
            current = line.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            if current == path {
                table_line = Some(i + 1);
            }
            continue;
        }
        if current == table {
            if let Some((k, _)) = line.split_once('=') {
                if k.trim() == key {
                    return Some(i + 1);
                }
            }
        }
    }
    table_line
}

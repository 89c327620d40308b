//! The subject parameter file (TOML): types, parsing and validation.
//!
//! Every field is required: a parameter file states the whole design, so a
//! reviewer sees every number that went into a gain table. The runtime's
//! sections (`[outer]`, `[estimator]`, `[gait]`, `[limits]`, `[can]`,
//! `[baseline.pid]`) are the runtime's own types, parsed straight from the
//! file and checked by the runtime's own rules; this module owns the
//! design sections (model, robot, human, chain, weights, robust, recursion)
//! and their rules. The JSON Schema in `schemas/subject.schema.json` is
//! generated from these types.

use exo_runtime::bound;
use exo_runtime::core::actuator::{validate_limits, Actuator};
use exo_runtime::core::gains::robot_bounds;
use exo_runtime::core::gait::{Phase, PHASES};
use exo_runtime::core::rules::{Bound, Violation};
use exo_runtime::core::settings::{
    validate_sections, CanConfig, DerivativeGain, EstimatorConfig, GaitConfig, GaitDemand, Limits, Method, ModelVariant, OuterLoop,
    PidConfig, Wearer, HUMAN_DAMPING, HUMAN_STIFFNESS, TS_S,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// One subject: robot, human, attachment, Markov chain, design and runtime settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Subject {
    /// Identifier written into the artifact (1 to 64 printable ASCII characters).
    pub subject: String,
    /// Free text: who, when, why these numbers.
    pub description: String,
    pub model: ModelSection,
    pub robot: Robot,
    /// Motor, drive, gear and F/T sensor as built (datasheet values): a runtime section.
    pub actuator: Actuator,
    pub attachment: Attachment,
    /// The wearer's body mass and height: a runtime section.
    pub wearer: Wearer,
    /// The gait the subject is to walk, for the feasibility check: a runtime section.
    pub gait_demand: GaitDemand,
    pub human: Human,
    pub chain: Chain,
    pub weights: Weights,
    pub robust: Robust,
    pub recursion: Recursion,
    /// Outer interaction-torque loop (eq. 18): a runtime section.
    pub outer: OuterLoop,
    /// IMU estimator (Algorithm 1): a runtime section.
    pub estimator: EstimatorConfig,
    /// Gait-phase detector (Algorithm 2): a runtime section.
    pub gait: GaitConfig,
    /// Supervisor limits: a runtime section.
    pub limits: Limits,
    /// Bus addresses: a runtime section.
    pub can: CanConfig,
    pub baseline: Baseline,
}

/// Continuous model and sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSection {
    /// `derived` (eqs. 1–7 with the paper's closure), `appendix` (the
    /// Appendix's entries as printed) or `physical` (eqs. 1–5 with Newton's
    /// third law at the cuff and a massless human, the world of exo-sim).
    pub variant: ModelVariant,
    /// Control period T_s [s] (the paper: 0.005).
    pub ts_s: f64,
    /// Fold the runtime's outer loop (`[outer]`) into the design model (τ_r^d
    /// in the integral row of eq. 19 becomes the outer law), so the regulator
    /// is designed for the cascade and the stability and LMI proofs cover
    /// it. `false`: the paper's design, where τ_r^d is an external reference
    /// and the outer loop is not covered by any proof.
    pub outer_in_design: bool,
    /// The drive in the design model: `paper` (the paper's τ_m = B_w ω_m,
    /// eq. 6) or `velocity_loop` (what the drive is: the wheel follows the
    /// velocity setpoint through a first-order loop at
    /// `actuator.velocity_loop_bandwidth_hz`).
    pub drive: DesignDrive,
    /// Model the command delay (`actuator.command_delay_ticks`, d): the
    /// state carries the d + 1 past commands, and the uncertainty and the
    /// proofs cover every delay between d and d + 1 (and switching between
    /// them), centred on d + ½ ticks.
    pub delay_in_design: bool,
    /// Where in that range the regulator is designed, with
    /// `delay_in_design = true` (required then, refused otherwise): the
    /// design model applies the command after d + `delay_design_fraction`
    /// ticks, 0 designing for d, ½ for the middle, 1 for d + 1. The proofs
    /// cover the whole range whatever it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub delay_design_fraction: Option<f64>,
}

/// The drive of the design model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DesignDrive {
    Paper,
    VelocityLoop,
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
    /// Link mass [kg], everything that swings with the link (not in Table I).
    pub m_r: f64,
    /// The link's centre of mass from the knee [m].
    pub d_r: f64,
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
    /// The mode the controller uses in each gait phase the runtime's
    /// detector reports (LR, MSt, TSt, ISW, TSW), as mode indices. May be
    /// left out when the modes are named after the five phases (each phase
    /// uses the mode of its name) or when there is one mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_modes: Option<Vec<u8>>,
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
    pub method: Method,
    /// Penalty μ: a positive number, `"inf"`, or `"auto"` (search, see `exo-synth check`).
    pub mu: MuSetting,
    /// λ = (1 + alpha) μ ‖HᵀH‖ (eq. 15 requires λ > μ‖HᵀH‖, so alpha > 0).
    pub alpha: f64,
    pub uncertainty: Uncertainty,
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
    /// The velocity loop's bandwidth (with `model.drive = "velocity_loop"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bandwidth: Option<f64>,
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

/// Baseline controllers for comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    /// PID on τ_i: a runtime section.
    pub pid: PidConfig,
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
        let bytes = std::fs::read(path).map_err(|e| ParamError {
            file: path.to_path_buf(),
            key: String::new(),
            line: None,
            rule: format!("cannot read the file: {e}"),
        })?;
        let text = text_of(&bytes).map_err(|(line, rule)| ParamError { file: path.to_path_buf(), key: String::new(), line, rule })?;
        Self::parse(text, path)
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

    /// K_d of the outer loop in mode `a` [s], as the runtime computes it.
    pub fn outer_kd(&self, a: usize) -> f64 {
        match self.outer.derivative_gain {
            DerivativeGain::Eq18 => self.human.b_h[a] / self.attachment.b_a,
            DerivativeGain::Seconds(v) => v as f64,
        }
    }

    /// The mode of each gait phase: `human.phase_modes`, or by name (each
    /// phase uses the mode of its name), or the only mode. `None` when it
    /// cannot be resolved (validation says why).
    pub fn phase_modes(&self) -> Option<[u8; PHASES]> {
        if let Some(map) = &self.human.phase_modes {
            return map.as_slice().try_into().ok();
        }
        if self.n_modes() == 1 {
            return Some([0; PHASES]);
        }
        let mut map = [0u8; PHASES];
        for (slot, p) in map.iter_mut().zip(Phase::ALL) {
            *slot = self.human.modes.iter().position(|m| m == p.name())? as u8;
        }
        Some(map)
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
        v.rule(
            "subject",
            !self.subject.is_empty() && self.subject.len() <= 64 && self.subject.bytes().all(|b| b.is_ascii_graphic()),
            "must be 1 to 64 printable ASCII characters without spaces",
        );
        let m = &self.model;
        v.bound("model.ts_s", m.ts_s, &TS_S);
        let r = &self.robot;
        for (k, x, b) in [
            ("robot.j_r", r.j_r, robot_bounds::J_R),
            ("robot.b_r", r.b_r, robot_bounds::B_R),
            ("robot.k_s", r.k_s, robot_bounds::K_S),
            ("robot.j_w", r.j_w, robot_bounds::J_W),
            ("robot.b_w", r.b_w, robot_bounds::B_W),
            ("robot.n_r", r.n_r, robot_bounds::N_R),
            ("attachment.k_a", self.attachment.k_a, robot_bounds::K_A),
            ("attachment.b_a", self.attachment.b_a, robot_bounds::B_A),
            ("robot.m_r", r.m_r, robot_bounds::M_R),
            ("robot.d_r", r.d_r, robot_bounds::D_R),
        ] {
            v.bound(k, x, &b);
        }
        self.validate_human(&mut v);
        self.validate_chain(&mut v, self.n_modes());
        // The chain against the detector, once the modes and the chain are sound.
        if v.first.is_none() {
            if let Some(map) = self.phase_modes() {
                let chain = self.chain_matrix();
                if let Err(e) = exo_runtime::core::gains::validate_switching(&map, |a, b| chain[a][b]) {
                    v.violation(e);
                }
            }
        }
        self.validate_weights(&mut v);
        self.validate_robust(&mut v);
        let rec = &self.recursion;
        v.bound(
            "recursion.tolerance",
            rec.tolerance,
            &bound!(1e-13, 1e-3, "(relative change)", "below 1e-13 f64 round-off of the recursion's matrices dominates the change"),
        );
        v.rule(
            "recursion.max_iterations",
            (1..=MAX_ITERATIONS).contains(&rec.max_iterations),
            "must be within 1 and 1000000 (a budget: a design that needs more does not converge, see `exo-synth check`)",
        );
        if v.first.is_none() {
            let ts = self.model.ts_s as f32;
            let runtime = validate_sections(ts, &self.outer, &self.estimator, &self.gait, &self.limits, &self.can, &self.baseline.pid)
                .and_then(|()| exo_runtime::bus::ids::validate(&self.can))
                .and_then(|()| self.actuator.validate())
                .and_then(|()| self.wearer.validate())
                .and_then(|()| self.gait_demand.validate())
                .and_then(|()| validate_limits(&self.limits, &self.actuator, self.robot.n_r as f32, self.robot.j_w as f32));
            if let Err(e) = runtime {
                v.violation(e);
            }
        }
        v.finish()
    }

    fn validate_human(&self, v: &mut Validator) {
        let h = &self.human;
        let n = h.modes.len();
        for (key, values, b) in [("human.k_h", &h.k_h, HUMAN_STIFFNESS), ("human.b_h", &h.b_h, HUMAN_DAMPING)] {
            v.rule(key, values.len() == n, &format!("must have one value per mode ({n}), has {}", values.len()));
            for (i, &x) in values.iter().enumerate() {
                v.bound(&format!("{key}[{i}]"), x, &b);
            }
        }
        if let Some(map) = &h.phase_modes {
            v.rule("human.phase_modes", map.len() == PHASES, "must list one mode index per gait phase (LR, MSt, TSt, ISW, TSW): 5 entries");
        }
        match self.phase_modes() {
            Some(map) => {
                if let Err(e) = exo_runtime::core::gains::validate_modes(h.modes.iter().map(String::as_str), &map) {
                    v.violation(e);
                }
            }
            None => v.rule(
                "human.phase_modes",
                false,
                "needed: the modes are not named after the five gait phases (LR, MSt, TSt, ISW, TSW), so say which mode each phase uses",
            ),
        }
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
        let weight = bound!(0.0, 1e12, "(weight)", "beyond 1e12 the cost matrices lose f64 precision");
        match &self.weights.q {
            QWeight::Diagonal(d) => {
                v.rule("weights.q", d.len() == 8, &format!("diagonal must have 8 entries, has {}", d.len()));
                for (i, &x) in d.iter().enumerate() {
                    v.bound(&format!("weights.q[{i}]"), x, &weight);
                }
            }
            QWeight::Full(q) => {
                v.rule("weights.q", q.len() == 8 && q.iter().all(|r| r.len() == 8), "full matrix must be 8×8");
                for (i, row) in q.iter().enumerate() {
                    for (j, &x) in row.iter().enumerate() {
                        v.finite(&format!("weights.q[{i}][{j}]"), x);
                        v.rule(&format!("weights.q[{i}][{j}]"), x.abs() <= 1e12, "must be at most 1e12 in magnitude");
                        let sym = q.get(j).and_then(|r| r.get(i)).is_some_and(|&y| (x - y).abs() <= 1e-12 * x.abs().max(1.0));
                        v.rule(&format!("weights.q[{i}][{j}]"), sym, "must be symmetric");
                    }
                }
            }
        }
        v.bound("weights.r", self.weights.r, &bound!(1e-12, 1e12, "(weight)", "beyond these the Riccati step loses f64 precision"));
        v.rule("weights.r", self.weights.r > 0.0, "must be positive");
    }

    fn validate_robust(&self, v: &mut Validator) {
        let rb = &self.robust;
        if let MuSetting::Value(mu) = rb.mu {
            v.bound("robust.mu", mu, &bound!(1e-12, 1e15, "(penalty)", "or \"inf\"; beyond 1e15 the penalty is ∞ to f64"));
            v.rule("robust.mu", mu > 0.0, "must be positive, \"inf\" or \"auto\"");
        }
        v.bound("robust.alpha", rb.alpha, &bound!(1e-6, 1e3, "(dimensionless)", "λ = (1 + alpha) μ ‖HᵀH‖ must exceed μ ‖HᵀH‖ (eq. 15)"));
        v.rule(
            "model.delay_in_design",
            !self.model.delay_in_design || matches!(rb.uncertainty, Uncertainty::Ranges(_)),
            "needs robust.uncertainty.kind = \"ranges\": the delay's two ends are checked as vertices of the ranges",
        );
        match (self.model.delay_in_design, self.model.delay_design_fraction) {
            (true, None) => v.rule(
                "model.delay_design_fraction",
                false,
                "is required with model.delay_in_design = true: where in the delay range [d, d + 1] the regulator is designed (0 … 1; 0.5 the middle)",
            ),
            (true, Some(x)) => {
                v.finite("model.delay_design_fraction", x);
                v.rule("model.delay_design_fraction", (0.0..=1.0).contains(&x), "must be in [0, 1]: 0 designs for d ticks of delay, 1 for d + 1");
                v.rule(
                    "model.delay_design_fraction",
                    x == 0.5 || rb.method == Method::Lqr,
                    "must be 0.5 with robust.method = \"rlqr\": the R-LQR designs against the uncertainty itself, which is centred on the middle of the range",
                );
            }
            (false, Some(_)) => v.rule("model.delay_design_fraction", false, "needs model.delay_in_design = true (without a modelled delay there is no range to design in)"),
            (false, None) => {}
        }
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
                    ("bandwidth", r.bandwidth),
                ];
                v.rule(
                    "robust.uncertainty.bandwidth",
                    r.bandwidth.is_none() || self.model.drive == DesignDrive::VelocityLoop,
                    "a range on the drive's bandwidth needs model.drive = \"velocity_loop\"",
                );
                for (name, x) in all {
                    if let Some(x) = x {
                        let key = format!("robust.uncertainty.{name}");
                        v.finite(&key, x);
                        v.rule(&key, x > 0.0 && x < 1.0, "relative range must be in (0, 1), e.g. 0.2 for ±20 %");
                    }
                }
                v.rule(
                    "robust.uncertainty",
                    all.iter().any(|(_, x)| x.is_some()) || self.model.delay_in_design,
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
                            v.rule(key, x.abs() <= 1e6, "entries must be at most 1e6 in magnitude");
                        }
                    }
                }
            }
        }
    }
}

/// The recursion's iteration budget (the file may ask for less).
pub const MAX_ITERATIONS: u32 = 1_000_000;

/// The file as text: UTF-8, without a byte-order mark; a binary file is
/// refused with the line and column of its first byte that is not text.
fn text_of(bytes: &[u8]) -> Result<&str, (Option<usize>, String)> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    match std::str::from_utf8(bytes) {
        Ok(t) if !t.contains('\0') => Ok(t),
        Ok(t) => {
            let at = t.find('\0').unwrap_or(0);
            Err((
                Some(t[..at].matches('\n').count() + 1),
                "not a text file: a NUL byte (is this a binary file, e.g. a .gains artifact?)".into(),
            ))
        }
        Err(e) => {
            let at = e.valid_up_to();
            let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
            Err((Some(line), format!("not UTF-8 text: invalid byte {:#04x} (is this a binary file, e.g. a .gains artifact?)", bytes[at])))
        }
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
    fn violation(&mut self, v: Violation) {
        self.rule(v.field, false, v.rule);
    }
    fn finite(&mut self, key: &str, x: f64) {
        self.rule(key, x.is_finite(), &format!("must be a finite number, got {}", quoted(x)));
    }
    fn bound(&mut self, key: &str, x: f64, b: &Bound) {
        self.rule(key, b.contains(x), &format!("{}, got {}", b.rule, quoted(x)));
    }
    fn finish(self) -> Result<(), (String, String)> {
        self.first.map_or(Ok(()), Err)
    }
}

fn parse_error(e: &toml::de::Error, text: &str, path: &Path) -> ParamError {
    let (line, key) = match e.span() {
        Some(span) => {
            let at = span.start.min(text.len());
            (Some(text[..at].matches('\n').count() + 1), key_at(text, at).unwrap_or_default())
        }
        None => (None, String::new()),
    };
    ParamError { file: path.to_path_buf(), key, line, rule: e.message().to_string() }
}

/// The dotted key (`table.key`) whose line holds byte `offset` of a TOML
/// text: the key of that line, or of the nearest line above it in the same
/// table (a value spread over lines); the table itself at a header.
fn key_at(text: &str, offset: usize) -> Option<String> {
    let mut table = String::new();
    let mut key = None;
    let mut start = 0;
    for raw in text.split_inclusive('\n') {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') {
            table = line.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            key = None;
        } else if let Some((k, _)) = line.split_once('=') {
            key = Some(k.trim().trim_matches('"').to_string());
        }
        if offset < start + raw.len() {
            break;
        }
        start += raw.len();
    }
    match (table.is_empty(), key) {
        (true, Some(k)) => Some(k),
        (false, Some(k)) => Some(format!("{table}.{k}")),
        (false, None) => Some(table),
        (true, None) => None,
    }
}

/// A number as a rule quotes it: plain when it reads well, else in
/// scientific notation (1e300, not three hundred digits).
fn quoted(x: f64) -> String {
    if x == 0.0 || (1e-4..1e7).contains(&x.abs()) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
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

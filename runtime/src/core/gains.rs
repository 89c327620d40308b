//! The artifact body: everything the controller needs for one subject, and
//! [`CheckedGains`], the only form the tick accepts: it exists only after
//! every rule has passed ([`CheckedGains::new`], or the loader's
//! [`super::load::decode`]), and it
//! carries the per-artifact constants computed once at load.

use super::actuator::{validate_limits, Actuator};
use super::gait::{Phase, PHASES};
use super::rules::{printable_name, require, Check, Violation};
use super::settings::{
    validate_sections, CanConfig, EstimatorConfig, GaitConfig, GaitDemand, Limits, Method, ModelVariant, OuterLoop, PidConfig, Wearer,
    HUMAN_DAMPING, HUMAN_STIFFNESS,
};
use core::ops::Deref;
use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// Most Markov modes an artifact can carry (the paper uses five).
pub const MAX_MODES: usize = 8;
/// The plant's part of the state, `[τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h, e]`.
pub const PLANT_STATES: usize = 8;
/// Index of the integral error `e` (eq. 19) in the state.
pub const E_INDEX: usize = 7;
/// Most commands in flight the state carries (`u_{k−1}`, `u_{k−2}`, …):
/// a design for a delay of d ticks carries d + 1 of them (d ≤ 3).
pub const MAX_COMMANDS_IN_FLIGHT: usize = 4;
/// Length of the shipped state vector: the plant's 8 states, then the
/// commands in flight, newest first (zero gain on those a design does not use).
pub const STATE_DIM: usize = PLANT_STATES + MAX_COMMANDS_IN_FLIGHT;
/// Longest mode name, in bytes.
pub const NAME_LEN: usize = 16;

/// The artifact body.
#[derive(Default, Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The mode the controller uses in each gait phase the detector reports
    /// (LR, MSt, TSt, ISW, TSW).
    pub phase_modes: [u8; PHASES],
    /// Transition matrix: `chain[a][b] = Pr(θ⁺ = b | θ = a)`; entries past
    /// `modes.len()` are zero.
    pub chain: Vec<[f32; MAX_MODES], MAX_MODES>,
    /// Robot constants the runtime needs to build the state from encoders.
    pub robot: RobotConstants,
    /// The actuator as built (datasheet values): what the limits may not exceed.
    pub actuator: Actuator,
    /// The wearer's body (segments of the simulated wearer).
    pub wearer: Wearer,
    /// The gait the subject was checked for.
    pub gait_demand: GaitDemand,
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

/// Gains and human impedance of one Markov mode.
#[derive(Default, Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeGains {
    /// Mode name, e.g. `LR`.
    pub name: String<NAME_LEN>,
    /// Inner-loop state feedback `u = K x` over the state vector (the
    /// plant's 8, then the commands in flight); the position entries (φ_r,
    /// φ_h) are zero by construction.
    pub k: [f32; STATE_DIM],
    /// Human knee stiffness of this mode [Nm/rad].
    pub k_h: f32,
    /// Human knee damping of this mode [Nm s/rad].
    pub b_h: f32,
}

/// Robot constants used at run time (from the subject's `[robot]` and `[attachment]`).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotConstants {
    /// SEA spring stiffness [Nm/rad].
    pub k_s: f32,
    /// Reduction ratio motor → worm wheel.
    pub n_r: f32,
    /// Attachment damping [Nm s/rad] (eq. 18 divides by it).
    pub b_a: f32,
    /// Link inertia [kg m²] and damping [Nm s/rad] (eq. 4): the link
    /// feed-forward of the outer loop.
    pub j_r: f32,
    pub b_r: f32,
    /// Worm-wheel-side drive inertia [kg m²] and the drive's torque per
    /// unit command B_w (eq. 5), attachment stiffness [Nm/rad] (eq. 1):
    /// the nominal plant, for simulation and checks.
    pub j_w: f32,
    pub b_w: f32,
    pub k_a: f32,
    /// Link mass [kg] and its centre of mass from the knee [m]: the link's
    /// weight, which the SEA carries.
    pub m_r: f32,
    pub d_r: f32,
}

/// Summary of the proofs the compiler ran before writing the artifact.
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
    /// The command delays [ticks] the proofs cover, `[lo, hi]` (switching
    /// between them included); `[0, 0]`: the design has no delay.
    pub delay_ticks_covered: [u8; 2],
}

impl Gains {
    /// Index of the mode named `name`, if any.
    pub fn mode_index(&self, name: &str) -> Option<usize> {
        self.modes.iter().position(|m| m.name.as_str() == name)
    }

    /// Every rule of the body; the first one broken.
    pub fn validate(&self) -> Check {
        validate_sections(self.ts_s, &self.outer, &self.estimator, &self.gait, &self.limits, &self.can, &self.pid)?;
        validate_modes(self.modes.iter().map(|m| m.name.as_str()), &self.phase_modes)?;
        let n = self.modes.len();
        require("chain", self.chain.len() == n, "must have one row per mode")?;
        for row in &self.chain {
            let mut sum = 0.0f32;
            for (b, &p) in row.iter().enumerate() {
                require("chain", (0.0..=1.0).contains(&p), "entries must be probabilities in [0, 1]")?;
                require("chain", b < n || p == 0.0, "entries past the mode count must be 0")?;
                sum += p;
            }
            require("chain", (sum - 1.0).abs() <= 1e-5, "rows must sum to 1 (row-stochastic)")?;
        }
        validate_switching(&self.phase_modes, |a, b| self.chain[a][b] as f64)?;
        for m in &self.modes {
            HUMAN_STIFFNESS.check("human.k_h", m.k_h as f64)?;
            HUMAN_DAMPING.check("human.b_h", m.b_h as f64)?;
            // Beyond 1e7 the products K x leave f32's useful range for any plausible state.
            require("modes.k", m.k.iter().all(|k| k.is_finite() && k.abs() <= 1e7), "gains must be finite and at most 1e7 in magnitude")?;
            require("outer.derivative_gain", self.outer.kd(m.b_h, self.robot.b_a) <= 1.0, "K_d = B_h / B_a must be at most 1 s")?;
        }
        validate_robot(&self.robot)?;
        self.actuator.validate()?;
        validate_limits(&self.limits, &self.actuator, self.robot.n_r, self.robot.j_w)?;
        self.wearer.validate()?;
        self.gait_demand.validate()?;
        validate_certificate(&self.certificate)
    }
}

/// Mode names and the phase map: each name printable and unique; each gait
/// phase mapped to a mode that exists; a mode named after a gait phase is
/// the one that phase uses (so names cannot say one thing while the
/// detector does another).
pub fn validate_modes<'a>(names: impl Iterator<Item = &'a str> + Clone, phase_modes: &[u8; PHASES]) -> Check {
    let n = names.clone().count();
    require("human.modes", (1..=MAX_MODES).contains(&n), "must name 1 to 8 modes")?;
    for (i, name) in names.clone().enumerate() {
        printable_name("human.modes", name, NAME_LEN)?;
        require("human.modes", !names.clone().take(i).any(|o| o == name), "mode names must be unique")?;
    }
    for (p, &a) in Phase::ALL.iter().zip(phase_modes) {
        require("human.phase_modes", (a as usize) < n, "every gait phase must map to an existing mode")?;
        if let Some(named) = names.clone().position(|m| m == p.name()) {
            require(
                "human.phase_modes",
                named == a as usize,
                "a mode named after a gait phase (LR, MSt, TSt, ISW, TSW) must be the mode that phase uses",
            )?;
        }
    }
    Ok(())
}

/// The chain against the detector that drives the modes: each step of the
/// gait cycle the detector follows (LR → MSt → TSt → ISW → TSW → LR) keeps
/// the mode or is a switch the chain gives a positive probability. The
/// mean-square stability proof covers only the switching the chain allows;
/// a chain that rules out a switch the detector makes proves nothing about
/// it. (The detector's other switch, an early toe-off from LR or MSt straight
/// to ISW, is not covered by the paper's chain either: see the note in
/// `schemas/artifact.md`.) `p(a, b)` is `Pr(θ⁺ = b | θ = a)`; the modes are
/// checked to exist first.
pub fn validate_switching(phase_modes: &[u8; PHASES], p: impl Fn(usize, usize) -> f64) -> Check {
    for i in 0..PHASES {
        let (a, b) = (phase_modes[i] as usize, phase_modes[(i + 1) % PHASES] as usize);
        require(
            "chain",
            a == b || p(a, b) > 0.0,
            "each step of the detector's gait cycle (LR → MSt → TSt → ISW → TSW → LR) must keep the mode or be a switch of positive probability in the chain",
        )?;
    }
    Ok(())
}

/// Plausible ranges of the robot and attachment constants (the compiler
/// checks the subject file's values against the same ones).
pub mod robot_bounds {
    use crate::bound;
    use crate::core::rules::Bound;
    pub const K_S: Bound = bound!(0.1, 100000.0, "Nm/rad");
    pub const N_R: Bound = bound!(1.0, 1000.0, "(a reduction ratio)");
    pub const J_R: Bound = bound!(0.001, 10.0, "kg m²", "a knee exoskeleton's link");
    pub const B_R: Bound = bound!(0.0, 1000.0, "Nm s/rad");
    pub const J_W: Bound = bound!(0.0001, 100.0, "kg m²");
    pub const B_W: Bound = bound!(0.0000001, 10.0, "Nm s/rad");
    pub const K_A: Bound = bound!(0.1, 100000.0, "Nm/rad");
    pub const B_A: Bound = bound!(0.001, 1000.0, "Nm s/rad");
    pub const M_R: Bound = bound!(0.1, 50.0, "kg", "a knee exoskeleton's link");
    pub const D_R: Bound = bound!(0.0, 1.0, "m", "from the knee along the shank");
}

fn validate_robot(r: &RobotConstants) -> Check {
    use robot_bounds::*;
    K_S.check("robot.k_s", r.k_s as f64)?;
    N_R.check("robot.n_r", r.n_r as f64)?;
    B_A.check("attachment.b_a", r.b_a as f64)?;
    J_R.check("robot.j_r", r.j_r as f64)?;
    B_R.check("robot.b_r", r.b_r as f64)?;
    J_W.check("robot.j_w", r.j_w as f64)?;
    B_W.check("robot.b_w", r.b_w as f64)?;
    K_A.check("attachment.k_a", r.k_a as f64)?;
    M_R.check("robot.m_r", r.m_r as f64)?;
    D_R.check("robot.d_r", r.d_r as f64)
}

fn validate_certificate(c: &Certificate) -> Check {
    require("certificate.mu", c.mu > 0.0, "must be positive (+inf for μ = ∞)")?;
    let radius = |v: f32| (0.0..1.0).contains(&v);
    require("certificate.mss_spectral_radius", radius(c.mss_spectral_radius), "must be within 0 and 1 (mean-square stable)")?;
    require("certificate.mss_spectral_radius_f32", radius(c.mss_spectral_radius_f32), "must be within 0 and 1 (mean-square stable)")?;
    require("certificate.lyapunov_margin", c.lyapunov_margin > 0.0 && c.lyapunov_margin <= 1.0, "must be within 0 and 1")?;
    require("certificate.robust_margin", c.robust_margin > 0.0 && c.robust_margin <= 1.0, "must be within 0 and 1")?;
    require("certificate.uncertainty_scale", c.uncertainty_scale >= 1.0 && c.uncertainty_scale <= 1e6, "must be within 1 and 1e6")?;
    let [lo, hi] = c.delay_ticks_covered;
    require("certificate.delay_ticks_covered", lo <= hi && hi as usize <= MAX_COMMANDS_IN_FLIGHT, "must be [lo, hi] with lo ≤ hi ≤ 4")
}

/// Constants of an artifact that the tick would otherwise recompute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// K_d of eq. (18) in each mode [s].
    pub outer_kd: [f32; MAX_MODES],
    /// `limits.stale_after_s` in µs, rounded (0.02 s in f32 is 19999.9996 µs).
    pub stale_us: u64,
    /// Gain of the F/T residual's low-pass per tick, `1 − exp(−T_s / τ)`.
    pub ft_residual_alpha: f32,
    /// The same for the link residual's mean square, at `τ / 6`.
    pub ft_rms_alpha: f32,
    /// The wearer's thigh length (Winter, from `wearer`) [m].
    pub thigh_length_m: f32,
    /// Pole of the controller's derivative filters per tick,
    /// `exp(−2π outer.derivative_cutoff_hz T_s)`.
    pub derivative_pole: f32,
    /// `limits.max_tick_interval_s` in µs.
    pub tick_interval_us: u64,
    /// How far the knee estimate and the wheel may move while the link
    /// encoder reads the same before the encoder counts as frozen [rad]: as
    /// far as the cuff would carry a quarter of the τ_i limit,
    /// `max_tau_i_nm / (4 K_a)` (about eight times the knee estimate's noise
    /// for the shipped files).
    pub frozen_link_rad: f32,
}

impl Derived {
    /// Before [`CheckedGains`] derives them.
    const UNSET: Self = Self {
        outer_kd: [0.0; MAX_MODES],
        stale_us: 0,
        ft_residual_alpha: 0.0,
        ft_rms_alpha: 0.0,
        thigh_length_m: 0.0,
        derivative_pole: 0.0,
        tick_interval_us: 0,
        frozen_link_rad: 0.0,
    };
}

/// Gains that passed every rule: the only form the tick takes.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedGains {
    gains: Gains,
    derived: Derived,
}

impl CheckedGains {
    /// Check every rule; on success the gains and their derived constants.
    pub fn new(gains: Gains) -> Result<Self, Violation> {
        let mut checked = Self { gains, derived: Derived::UNSET };
        checked.derive()?;
        Ok(checked)
    }

    /// Placeholder gains for the loader to parse into: not checked until
    /// [`CheckedGains::derive`] has passed (the loader's slot, never handed out before).
    pub(crate) fn placeholder() -> Self {
        Self { gains: Gains::default(), derived: Derived::UNSET }
    }

    /// The gains to parse into (the loader's, before [`CheckedGains::derive`]).
    pub(crate) fn gains_mut(&mut self) -> &mut Gains {
        &mut self.gains
    }

    /// Check every rule of the gains in place and derive their constants.
    #[inline(never)]
    pub(crate) fn derive(&mut self) -> Result<(), Violation> {
        let gains = &self.gains;
        gains.validate()?;
        let d = &mut self.derived;
        for (kd, m) in d.outer_kd.iter_mut().zip(&gains.modes) {
            *kd = gains.outer.kd(m.b_h, gains.robot.b_a);
        }
        d.stale_us = libm::round(gains.limits.stale_after_s as f64 * 1e6) as u64;
        d.ft_residual_alpha = 1.0 - libm::expf(-gains.ts_s / gains.limits.ft_residual_time_constant_s);
        d.ft_rms_alpha = 1.0 - libm::expf(-6.0 * gains.ts_s / gains.limits.ft_residual_time_constant_s);
        d.thigh_length_m =
            super::normative::Segments::winter(gains.wearer.mass_kg as f64, gains.wearer.height_m as f64).thigh_length_m as f32;
        d.derivative_pole = super::filters::lowpass_alpha(gains.outer.derivative_cutoff_hz, gains.ts_s);
        d.tick_interval_us = libm::round(gains.limits.max_tick_interval_s as f64 * 1e6) as u64;
        d.frozen_link_rad = gains.limits.max_tau_i_nm / (4.0 * gains.robot.k_a);
        Ok(())
    }

    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// The mode the controller uses in gait phase `p`.
    pub fn mode_of_phase(&self, p: Phase) -> usize {
        self.gains.phase_modes[p.index()] as usize
    }

    pub fn into_inner(self) -> Gains {
        self.gains
    }
}

impl Deref for CheckedGains {
    type Target = Gains;
    fn deref(&self) -> &Gains {
        &self.gains
    }
}

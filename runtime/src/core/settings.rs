//! The runtime's settings: one definition each. The subject file's runtime
//! sections (`[outer]`, `[estimator]`, `[gait]`, `[limits]`, `[can]`,
//! `[baseline.pid]`) deserialise straight into these types (serde, TOML);
//! the artifact carries them (postcard); feature `schema` derives their
//! JSON Schema. Each section's `validate` is the one set of rules both the
//! compiler and the loader apply; a [`Violation`] names the field as it is
//! spelt in the subject file.

use super::rules::{require, Bound, Check};
use crate::bound;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The continuous model variant the gains were synthesised on.
#[derive(Default, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
pub enum ModelVariant {
    /// Eqs. (1)–(7) of the paper with its closure τ̇_i + τ̇_h = τ̇_r.
    #[default]
    Derived,
    /// The Appendix's matrix entries as printed.
    Appendix,
    /// Eqs. (1)–(5) with Newton's third law at the cuff, massless human.
    Physical,
}

impl core::fmt::Display for ModelVariant {
    /// As the subject file spells it (`model.variant`), with what it is.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            ModelVariant::Derived => "derived (eqs. 1-7, the paper's closure)",
            ModelVariant::Appendix => "appendix (the Appendix's matrices as printed)",
            ModelVariant::Physical => "physical (eqs. 1-5, Newton's third law at the cuff)",
        })
    }
}

/// The wearer's body (the simulated wearer's segments and the feasibility
/// check's thigh come from it: [`crate::core::normative::Segments::winter`]).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Wearer {
    /// Body mass [kg].
    pub mass_kg: f32,
    /// Body height [m].
    pub height_m: f32,
}

impl Wearer {
    pub fn validate(&self) -> Check {
        bound!(30.0, 200.0, "kg", "an adult wearer").check("wearer.mass_kg", self.mass_kg as f64)?;
        bound!(1.3, 2.2, "m", "an adult wearer").check("wearer.height_m", self.height_m as f64)
    }
}

/// The gait the subject is to walk: a normative speed class (Schwartz 2008)
/// and the stride time. The feasibility check and the simulated wearer use it.
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct GaitDemand {
    /// `very_slow`, `slow`, `free`, `fast` or `very_fast`.
    pub speed_class: crate::core::normative::SpeedClass,
    /// Stride (gait cycle) time [s].
    pub stride_s: f32,
}

impl GaitDemand {
    pub fn validate(&self) -> Check {
        bound!(0.6, 3.0, "s", "a walking stride").check("gait_demand.stride_s", self.stride_s as f64)
    }
}

/// The inner-loop regulator.
#[derive(Default, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Robust LQR for discrete-time MJLS (Algorithm 3).
    #[default]
    Rlqr,
    /// Nominal MJLS LQR (coupled Riccati), certified against the same uncertainty.
    Lqr,
}

impl core::fmt::Display for Method {
    /// As the subject file spells it (`robust.method`), with what it is.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Method::Rlqr => "rlqr (robust LQR, Algorithm 3)",
            Method::Lqr => "lqr (nominal MJLS LQR)",
        })
    }
}

/// K_d of eq. (18): the paper's `B_h / B_a` of each mode, or one value.
#[derive(Default, Debug, Clone, Copy, PartialEq)]
pub enum DerivativeGain {
    /// `"eq18"`: `K_d = B_h,θ / B_a` in every mode θ.
    #[default]
    Eq18,
    /// One K_d for every mode [s].
    Seconds(f32),
}

/// The binary form (postcard is not self-describing): a plain tagged enum.
#[derive(Serialize, Deserialize)]
enum DerivativeGainTagged {
    Eq18,
    Seconds(f32),
}

impl Serialize for DerivativeGain {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match (s.is_human_readable(), *self) {
            (true, DerivativeGain::Eq18) => s.serialize_str("eq18"),
            (true, DerivativeGain::Seconds(v)) => s.serialize_f32(v),
            (false, DerivativeGain::Eq18) => DerivativeGainTagged::Eq18.serialize(s),
            (false, DerivativeGain::Seconds(v)) => DerivativeGainTagged::Seconds(v).serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for DerivativeGain {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        if !d.is_human_readable() {
            return Ok(match DerivativeGainTagged::deserialize(d)? {
                DerivativeGainTagged::Eq18 => DerivativeGain::Eq18,
                DerivativeGainTagged::Seconds(v) => DerivativeGain::Seconds(v),
            });
        }
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = DerivativeGain;
            fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
                f.write_str("\"eq18\" or a non-negative number of seconds")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<DerivativeGain, E> {
                match v {
                    "eq18" => Ok(DerivativeGain::Eq18),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<DerivativeGain, E> {
                Ok(DerivativeGain::Seconds(v as f32))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<DerivativeGain, E> {
                Ok(DerivativeGain::Seconds(v as f32))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<DerivativeGain, E> {
                Ok(DerivativeGain::Seconds(v as f32))
            }
        }
        d.deserialize_any(Visitor)
    }
}

#[cfg(feature = "schema")]
impl schemars::JsonSchema for DerivativeGain {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "DerivativeGain".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "K_d of eq. (18): \"eq18\" for B_h/B_a of each mode, or one number of seconds for every mode",
            "anyOf": [{ "const": "eq18" }, { "type": "number", "minimum": 0.0 }]
        })
    }
}

/// Outer interaction-torque loop (eq. 18, scaled, with the feed-forwards):
/// `τ_r^d = −c (K_p τ_i + K_d τ̇_i) + f (J_r φ̈_r + B_r φ̇_r) − g τ_hang
/// + p (J_r φ̈_h + B_r φ̇_h)(t + lead) + c_rep(t)`, `K_p = 1`, the fourth
/// from the gait predictor ([`crate::core::predictor`]), the last the
/// repetitive correction ([`crate::core::repetitive`]).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct OuterLoop {
    /// Cut-off of the first-order filter on dτ_i/dt [Hz].
    pub derivative_cutoff_hz: f32,
    /// `c`: multiplies K_p = 1 and K_d of eq. (18); 1 is the paper's loop.
    pub interaction_gain: f32,
    /// K_d of eq. (18): `"eq18"` for the paper's B_h/B_a of each mode, or
    /// one number [s] for every mode.
    pub derivative_gain: DerivativeGain,
    /// `f`: fraction (0–1) of the link's own dynamics `J_r φ̈_r + B_r φ̇_r`
    /// fed forward into τ_r^d; 0 is the paper's loop.
    pub link_feedforward: f32,
    /// Fraction of what gravity and the thigh's rotation put on the link
    /// (`−τ_hang`, [`crate::core::normative::hanging_torque`], from the thigh
    /// IMU and the link encoder) fed forward into τ_r^d; 0 is the paper's loop.
    pub gravity_feedforward: f32,
    /// `p`: fraction (0–1) of the link's inverse dynamics on the wearer's
    /// knee as the gait predictor expects it `prediction_lead_s` ahead,
    /// `J_r φ̈_h + B_r φ̇_h`, fed forward into τ_r^d (bounded by
    /// `limits.max_tau_r_nm`); 0: no predictor runs.
    pub predictive_feedforward: f32,
    /// How far ahead the predictor looks [s]: about the time from a command
    /// to its effect on τ_r (the bus delay, the drive's loop, the spring).
    pub prediction_lead_s: f32,
    /// γ of the repetitive correction: the fraction of each τ_i sample
    /// learnt, with the opposite sign, into the correction of its time since
    /// the last heel strike or toe off; 0: off.
    pub repetitive_gain: f32,
    /// The command-to-τ_i lag the repetitive correction learns across [s].
    pub repetitive_lead_s: f32,
    /// Bound on the repetitive correction [Nm].
    pub repetitive_max_nm: f32,
}

impl OuterLoop {
    /// The rules; `ts_s` is the control period (the derivative filter must
    /// stay below its Nyquist rate).
    pub fn validate(&self, ts_s: f32) -> Check {
        let nyquist = 0.5 / ts_s as f64;
        bound!(0.1, 500.0, "Hz").check("outer.derivative_cutoff_hz", self.derivative_cutoff_hz as f64)?;
        require(
            "outer.derivative_cutoff_hz",
            (self.derivative_cutoff_hz as f64) < nyquist,
            "must be below the Nyquist rate of the control loop, 0.5 / model.ts_s",
        )?;
        bound!(0.0, 50.0, "(dimensionless)", "above 50 the F/T noise alone saturates the drive")
            .check("outer.interaction_gain", self.interaction_gain as f64)?;
        require("outer.interaction_gain", self.interaction_gain > 0.0, "must be positive")?;
        if let DerivativeGain::Seconds(kd) = self.derivative_gain {
            bound!(0.0, 1.0, "s").check("outer.derivative_gain", kd as f64)?;
        }
        bound!(0.0, 1.0, "(a fraction)").check("outer.link_feedforward", self.link_feedforward as f64)?;
        bound!(0.0, 1.0, "(a fraction)").check("outer.gravity_feedforward", self.gravity_feedforward as f64)?;
        bound!(0.0, 1.0, "(a fraction)").check("outer.predictive_feedforward", self.predictive_feedforward as f64)?;
        bound!(0.0, 0.2, "s", "beyond 0.2 s (a seventh of a stride) it predicts another part of the stride")
            .check("outer.prediction_lead_s", self.prediction_lead_s as f64)?;
        bound!(0.0, 0.5, "(a fraction per sample)", "each bin takes 2γ of its stride's error; above 0.5, more than all of it")
            .check("outer.repetitive_gain", self.repetitive_gain as f64)?;
        bound!(0.0, 0.2, "s", "beyond 0.2 s it learns from another part of the stride")
            .check("outer.repetitive_lead_s", self.repetitive_lead_s as f64)?;
        bound!(0.0, 50.0, "Nm", "beyond 50 Nm it is more than any knee drive of the range gives")
            .check("outer.repetitive_max_nm", self.repetitive_max_nm as f64)
    }

    /// The repetitive correction's settings.
    pub fn repetitive(&self) -> crate::core::repetitive::Tuning {
        crate::core::repetitive::Tuning { gain: self.repetitive_gain, lead_s: self.repetitive_lead_s, max_nm: self.repetitive_max_nm }
    }

    /// K_d of eq. (18) in a mode of human damping `b_h`, attachment damping `b_a` [s].
    pub fn kd(&self, b_h: f32, b_a: f32) -> f32 {
        match self.derivative_gain {
            DerivativeGain::Eq18 => b_h / b_a,
            DerivativeGain::Seconds(v) => v,
        }
    }
}

/// IMU estimator settings (Algorithm 1).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Base step μ0 of the gradient descent (dimensionless: one step per sample,
    /// weighted by the Kalman gain, which scales with the sample period).
    pub mu0: f32,
    /// Step growth with the rotation rate [s]: `μ = μ0 + β_s |ω|`
    /// (the paper's `β T_s` at its own rate, so a file means the same at any rate).
    pub beta_s: f32,
    /// Measurement noise density [s]: `S = (s / T) I₄` for a sample period `T`
    /// (more samples per second, each trusted less; Kalman's continuous limit).
    pub measurement_noise_s: f32,
    /// Process noise rate [1/s]: `Q = (q T) I₄` for a sample period `T`.
    /// With `measurement_noise_s` it sets the accelerometer's correction time
    /// constant, about `sqrt(s / q) / μ0` seconds, the same at every rate.
    pub process_noise_per_s: f32,
    /// Initial covariance `P₀ = p I₄`.
    pub initial_covariance: f32,
    /// IMU sample rate [Hz].
    pub imu_rate_hz: f32,
    /// Low-pass cut-off on raw gyro and accelerometer [Hz]; 0 disables it.
    pub lowpass_hz: f32,
    /// Low-pass cut-off on the accelerometer in the earth frame [Hz]
    /// (linear accelerations average out there, gravity does not); 0 disables it.
    pub earth_acc_lowpass_hz: f32,
    /// Sagittal (knee/ankle) axis in the thigh, shank and foot sensor frames (unit vectors).
    pub joint_axis: [[f32; 3]; 3],
    /// How long after the IMUs' first samples the knee estimate has
    /// converged [s]: a leg cannot be armed before (the F/T consistency
    /// check compares against the estimate).
    pub settle_s: f32,
    /// The accelerometer's full scale per axis [m/s²] (the IMU's datasheet,
    /// as configured): a reading at it is saturated, its true value unknown
    /// (a shock's few such readings enter the earth-frame average clipped;
    /// longer, the filter predicts from the gyro alone).
    pub accelerometer_range_m_s2: f32,
    /// The gyroscope's full scale per axis [rad/s]: a reading at it is
    /// saturated and the attitude untrusted while it lasts.
    pub gyroscope_range_rad_s: f32,
    /// The health limit: the gravity residual (the angle between the
    /// earth-frame average of the accelerometer and the vertical) above
    /// which an IMU's attitude is not trusted [rad].
    pub max_gravity_residual_rad: f32,
    /// How long an IMU may be untrusted (residual above the limit, or a
    /// reading saturated) before the supervisor stops the leg [s].
    pub max_untrusted_s: f32,
    /// The knee drift check (runtime/src/core/knee_drift.rs): the gyros'
    /// knee integral against the link encoder less the cuff's deflection,
    /// high-passed over this window [s]…
    pub knee_drift_window_s: f32,
    /// …may differ by this much before the supervisor stops the leg [rad].
    pub max_knee_drift_rad: f32,
}

impl EstimatorConfig {
    pub fn validate(&self) -> Check {
        bound!(0.0, 1.0).check("estimator.mu0", self.mu0 as f64)?;
        bound!(0.0, 1.0, "s").check("estimator.beta_s", self.beta_s as f64)?;
        bound!(1e-15, 0.1, "s").check("estimator.measurement_noise_s", self.measurement_noise_s as f64)?;
        bound!(0.0, 100.0, "1/s").check("estimator.process_noise_per_s", self.process_noise_per_s as f64)?;
        bound!(1e-9, 10.0).check("estimator.initial_covariance", self.initial_covariance as f64)?;
        bound!(10.0, 2000.0, "Hz", "the IMUs of a leg on a CAN bus").check("estimator.imu_rate_hz", self.imu_rate_hz as f64)?;
        bound!(0.0, 1000.0, "Hz (0: off)").check("estimator.lowpass_hz", self.lowpass_hz as f64)?;
        bound!(0.0, 50.0, "Hz (0: off)").check("estimator.earth_acc_lowpass_hz", self.earth_acc_lowpass_hz as f64)?;
        bound!(0.0, 60.0, "s").check("estimator.settle_s", self.settle_s as f64)?;
        bound!(19.62, 2000.0, "m/s² (2 g … 200 g)").check("estimator.accelerometer_range_m_s2", self.accelerometer_range_m_s2 as f64)?;
        bound!(1.0, 100.0, "rad/s").check("estimator.gyroscope_range_rad_s", self.gyroscope_range_rad_s as f64)?;
        bound!(0.005, 0.5, "rad").check("estimator.max_gravity_residual_rad", self.max_gravity_residual_rad as f64)?;
        bound!(0.01, 10.0, "s").check("estimator.max_untrusted_s", self.max_untrusted_s as f64)?;
        bound!(0.1, 30.0, "s").check("estimator.knee_drift_window_s", self.knee_drift_window_s as f64)?;
        bound!(0.005, 0.35, "rad").check("estimator.max_knee_drift_rad", self.max_knee_drift_rad as f64)?;
        // The estimate must have converged before the F/T checks and the
        // controller rely on it: the earth-frame average needs about three of
        // its time constants.
        let average_s = if self.earth_acc_lowpass_hz > 0.0 { 3.0 / (2.0 * core::f32::consts::PI * self.earth_acc_lowpass_hz) } else { 0.0 };
        require(
            "estimator.settle_s",
            self.settle_s >= average_s,
            "must be at least three time constants of the earth-frame average (3 / (2π estimator.earth_acc_lowpass_hz))",
        )?;
        for axis in &self.joint_axis {
            let norm2: f32 = axis.iter().map(|c| c * c).sum();
            require(
                "estimator.joint_axis",
                norm2.is_finite() && (norm2 - 1.0).abs() <= 1e-3,
                "must be three unit vectors (thigh, shank, foot)",
            )?;
        }
        Ok(())
    }
}

/// Gait detector variant.
#[derive(Default, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "lowercase")]
pub enum GaitVariant {
    /// Algorithm 2 as printed.
    #[default]
    Paper,
    /// Foot-gyro events, timed boundaries and dwell times.
    Robust,
}

/// Gait-phase detector settings (Algorithm 2).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct GaitConfig {
    /// `paper` (Algorithm 2 as printed) or `robust`.
    pub variant: GaitVariant,
    /// Threshold `R1` on ankle angular acceleration [rad/s²].
    pub r1: f32,
    /// Threshold `R2 < R1` [rad/s²] (the printed `1 ≤ R2 ≤ 0.4` is a typo).
    pub r2: f32,
    /// Minimum time in a phase before leaving it [s].
    pub min_dwell_s: f32,
    /// The paper variant: a phase held longer than this is stuck. The robust
    /// one: a foot still this long while the knee moves is stuck, a leg
    /// moving this long without a stride is not walking [s].
    pub stuck_timeout_s: f32,
    /// Low-pass on the detector's inputs: the ankle acceleration, and the
    /// foot rate in the robust variant [Hz]; 0 disables it.
    pub accel_lowpass_hz: f32,
    /// Robust variant: heel strike when the foot rate rises through this level at the end of swing [rad/s].
    pub heel_strike_gyro_rad_s: f32,
    /// Robust variant: toe off when the foot rate falls through this level after the push-off [rad/s].
    pub toe_off_gyro_rad_s: f32,
    /// Robust variant: the push-off must first lift the foot rate above this level [rad/s].
    pub push_off_gyro_rad_s: f32,
    /// Robust variant: LR ends at this fraction of the stride period after heel strike.
    pub lr_end_fraction: f32,
    /// Robust variant: MSt ends at this fraction of the stride period after heel strike.
    pub mst_end_fraction: f32,
    /// Robust variant: ISW ends at this fraction of the swing after toe off.
    pub isw_end_fraction: f32,
}

impl GaitConfig {
    pub fn validate(&self) -> Check {
        bound!(0.001, 1000.0, "rad/s²").check("gait.r1", self.r1 as f64)?;
        bound!(0.001, 1000.0, "rad/s²").check("gait.r2", self.r2 as f64)?;
        require("gait.r2", self.r2 < self.r1, "must be below gait.r1 (Algorithm 2 uses R2 < R1)")?;
        bound!(0.0, 1.0, "s").check("gait.min_dwell_s", self.min_dwell_s as f64)?;
        bound!(0.1, 10.0, "s", "a phase held longer than a few strides is a stopped gait")
            .check("gait.stuck_timeout_s", self.stuck_timeout_s as f64)?;
        require("gait.stuck_timeout_s", self.stuck_timeout_s > self.min_dwell_s, "must exceed gait.min_dwell_s")?;
        bound!(0.0, 1000.0, "Hz (0: off)").check("gait.accel_lowpass_hz", self.accel_lowpass_hz as f64)?;
        let rate = bound!(-20.0, 20.0, "rad/s", "a foot turns at most ~10 rad/s in gait");
        rate.check("gait.heel_strike_gyro_rad_s", self.heel_strike_gyro_rad_s as f64)?;
        rate.check("gait.toe_off_gyro_rad_s", self.toe_off_gyro_rad_s as f64)?;
        rate.check("gait.push_off_gyro_rad_s", self.push_off_gyro_rad_s as f64)?;
        require("gait.push_off_gyro_rad_s", self.push_off_gyro_rad_s > self.toe_off_gyro_rad_s, "must exceed gait.toe_off_gyro_rad_s")?;
        require(
            "gait.lr_end_fraction",
            self.lr_end_fraction > 0.0 && self.lr_end_fraction < self.mst_end_fraction,
            "must be above 0 and below gait.mst_end_fraction",
        )?;
        require("gait.mst_end_fraction", self.mst_end_fraction < 1.0, "must be below 1")?;
        require("gait.isw_end_fraction", self.isw_end_fraction > 0.0 && self.isw_end_fraction < 1.0, "must be within 0 and 1")
    }
}

/// Supervisor limits.
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Largest motor velocity command [rad/s at the motor].
    pub max_motor_velocity_rad_s: f32,
    /// Largest change of the motor command per second [rad/s²].
    pub max_motor_slew_rad_s2: f32,
    /// Largest interaction torque the wearer may feel for longer than
    /// `max_tau_i_transient_s` [Nm] (ISO/TS 15066's quasi-static contact);
    /// a leg is not armed above it.
    pub max_tau_i_nm: f32,
    /// Largest SEA torque before a safe stop [Nm].
    pub max_tau_r_nm: f32,
    /// Largest misalignment |φ_r − φ_h| [rad].
    pub max_misalignment_rad: f32,
    /// Largest joint velocity [rad/s].
    pub max_joint_velocity_rad_s: f32,
    /// A source whose newest sample is older than this is stale [s].
    pub stale_after_s: f32,
    /// An IMU or F/T source that sends this many bit-identical samples in a
    /// row is frozen (a stuck sensor: real ones always carry noise).
    pub max_identical_samples: u16,
    /// While armed, the F/T reading minus the attachment model
    /// `K_a(φ_r − φ̂_h) + B_a(φ̇_r − φ̂̇_h)` (eq. 1 with the IMU estimate),
    /// low-passed, may move at most this far from its value at arming [Nm]:
    /// beyond, the F/T has drifted (or the cuff or the estimate broke).
    pub max_ft_residual_nm: f32,
    /// Time constant of that low-pass [s]: long enough to average the
    /// estimator's error over strides, short enough to catch a drift.
    pub ft_residual_time_constant_s: f32,
    /// The F/T reading against the link's own dynamics (eq. 4, from the
    /// encoders and the thigh IMU: [`crate::core::ft_check`]), low-passed
    /// with the same time constant, judged in absolute terms from the first
    /// sample on: its mean may be at most this [Nm] (an offset, a tare with
    /// the cuff loaded, a drift; before the arm, the leg is not ready)…
    pub max_ft_offset_nm: f32,
    /// …and its RMS (low-passed with a sixth of that time constant) at most
    /// this [Nm] (a dead sensor, whose reading stays near zero while the
    /// wearer pushes).
    pub max_ft_link_rms_nm: f32,
    /// Longest interval between two ticks of an armed leg [s]: the drive
    /// holds the last setpoint meanwhile, so a longer stall of the loop is a
    /// stop of its own.
    pub max_tick_interval_s: f32,
    /// Largest interaction torque of a transient: above it a running leg
    /// stops at once [Nm] (ISO/TS 15066's transient contact). A stumble's
    /// arrested knee brakes the link's inertia through the cuff, which a
    /// stop would not lessen: the drive is then already at its limit.
    pub max_tau_i_transient_nm: f32,
    /// Longest a transient above `max_tau_i_nm` may last before a running
    /// leg stops [s]; 0 makes `max_tau_i_nm` a limit at every tick.
    pub max_tau_i_transient_s: f32,
}

/// How old a sample may get: beyond 0.1 s the knee moves 0.35 rad at the
/// 3.5 rad/s swing peak of slow gait, past any misalignment limit.
pub const STALE_AFTER_S: Bound = bound!(0.001, 0.1, "s", "at the 3.5 rad/s swing peak of slow gait the knee moves 0.35 rad in 0.1 s");

impl Limits {
    /// The rules; `ts_s` is the control period and `imu_rate_hz` the IMUs'
    /// rate (a source is stale only after its own period has passed).
    pub fn validate(&self, ts_s: f32, imu_rate_hz: f32) -> Check {
        bound!(0.1, 100000.0, "rad/s at the motor").check("limits.max_motor_velocity_rad_s", self.max_motor_velocity_rad_s as f64)?;
        bound!(1.0, 10000000.0, "rad/s²").check("limits.max_motor_slew_rad_s2", self.max_motor_slew_rad_s2 as f64)?;
        MAX_TAU_I_NM.check("limits.max_tau_i_nm", self.max_tau_i_nm as f64)?;
        bound!(
            0.1,
            400.0,
            "Nm",
            "a fault detector of the spring's deflection (the wearer's limit is max_tau_i_nm): Table I's link needs 203 Nm"
        )
        .check("limits.max_tau_r_nm", self.max_tau_r_nm as f64)?;
        bound!(
            0.001,
            0.35,
            "rad",
            "the knee's travel in 0.1 s at the 3.5 rad/s swing peak of slow gait: a frozen encoder or a broken estimate must be caught within it"
        )
        .check("limits.max_misalignment_rad", self.max_misalignment_rad as f64)?;
        bound!(
            0.01,
            15.0,
            "rad/s",
            "twice the knee's 7 rad/s swing peak in very fast walking (Schwartz 2008's VeryFast class, 0.9 s strides)"
        )
        .check("limits.max_joint_velocity_rad_s", self.max_joint_velocity_rad_s as f64)?;
        STALE_AFTER_S.check("limits.stale_after_s", self.stale_after_s as f64)?;
        require(
            "limits.stale_after_s",
            self.stale_after_s >= ts_s && self.stale_after_s > 1.0 / imu_rate_hz,
            "must be at least one control period and longer than one IMU period (1 / estimator.imu_rate_hz)",
        )?;
        require(
            "limits.max_identical_samples",
            (2..=200).contains(&self.max_identical_samples),
            "must be within 2 and 200 (frozen-sensor detection cannot be switched off; 200 samples are 2 s at 100 Hz)",
        )?;
        bound!(0.5, 15.0, "Nm", "the consistency check cannot be switched off by a huge bound")
            .check("limits.max_ft_residual_nm", self.max_ft_residual_nm as f64)?;
        require("limits.max_ft_residual_nm", self.max_ft_residual_nm < self.max_tau_i_nm, "must be below limits.max_tau_i_nm")?;
        bound!(0.1, 10.0, "s").check("limits.ft_residual_time_constant_s", self.ft_residual_time_constant_s as f64)?;
        bound!(
            0.5,
            5.0,
            "Nm",
            "an offset hides that much interaction torque from the controller: the wearer feels it while the controller sees none; 5 Nm is a fifth of the shipped τ_i limit"
        )
        .check("limits.max_ft_offset_nm", self.max_ft_offset_nm as f64)?;
        require(
            "limits.max_ft_offset_nm",
            self.max_ft_offset_nm < self.max_ft_residual_nm,
            "must be below limits.max_ft_residual_nm (the absolute check is the tighter one)",
        )?;
        bound!(
            1.0,
            6.0,
            "Nm",
            "a dead F/T leaves the interaction torque unregulated, its RMS what the wearer then feels: 8.1 to 10 Nm in slow gait (20 simulated subjects); a looser bound may never catch it"
        )
            .check("limits.max_ft_link_rms_nm", self.max_ft_link_rms_nm as f64)?;
        require(
            "limits.max_ft_link_rms_nm",
            self.max_ft_link_rms_nm > self.max_ft_offset_nm && self.max_ft_link_rms_nm < self.max_tau_i_nm,
            "must be above limits.max_ft_offset_nm and below limits.max_tau_i_nm",
        )?;
        STALE_AFTER_S.check("limits.max_tick_interval_s", self.max_tick_interval_s as f64)?;
        require(
            "limits.max_tick_interval_s",
            self.max_tick_interval_s >= 2.0 * ts_s,
            "must be at least two control periods (a missed deadline is ridden through)",
        )?;
        // ISO allows a transient twice the quasi-static force; this file
        // keeps even a transient within the quasi-static bound.
        MAX_TAU_I_NM.check("limits.max_tau_i_transient_nm", self.max_tau_i_transient_nm as f64)?;
        require(
            "limits.max_tau_i_transient_nm",
            self.max_tau_i_transient_nm >= self.max_tau_i_nm,
            "must be at least limits.max_tau_i_nm (a transient may exceed the sustained limit, never the other way)",
        )?;
        bound!(0.0, 0.5, "s", "ISO/TS 15066 counts a contact of up to 0.5 s as transient; longer, the quasi-static limit holds")
            .check("limits.max_tau_i_transient_s", self.max_tau_i_transient_s as f64)
    }
}

/// The largest interaction-torque limit: ISO/TS 15066:2016 Annex A allows
/// 220 N of quasi-static contact force on the lower leg; at a cuff 0.18 m
/// below the knee (the middle of the shank of a 1.50 m adult, Winter 2009's
/// 0.246 × height) that is 40 Nm about it.
pub const MAX_TAU_I_NM: Bound =
    bound!(0.1, 40.0, "Nm", "ISO/TS 15066 Annex A: 220 N of quasi-static force on the lower leg, at a cuff 0.18 m below the knee");

/// CiA 402 velocity command path on the EPOS.
#[derive(Default, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum DriveMode {
    /// EPOS Velocity Mode (−2), setpoint 0x206B: the paper's hardware.
    #[default]
    EposVelocity,
    /// CiA 402 profile velocity (3), target 0x60FF.
    ProfileVelocity,
}

impl core::fmt::Display for DriveMode {
    /// As the subject file spells it, with the mode's number.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            DriveMode::EposVelocity => "epos_velocity (EPOS velocity mode, -2)",
            DriveMode::ProfileVelocity => "profile_velocity (CiA 402 profile velocity, 3)",
        })
    }
}

/// Bus addresses and timing. The identifier rules (no two frames alike, none
/// on NMT or SYNC) belong to the bus: `bus::ids`.
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// Bit rate [bit/s]: one of CiA 301's (10k, 20k, 50k, 125k, 250k, 500k, 800k, 1M).
    pub bitrate: u32,
    /// CANopen node id of the knee drive.
    pub epos_node_id: u8,
    /// The runtime's own node id: the drive consumes its heartbeat and stops
    /// by itself when it is missing for `heartbeat_timeout_ms`.
    pub master_node_id: u8,
    /// `epos_velocity` (mode −2, 0x206B) or `profile_velocity` (mode 3, 0x60FF).
    pub drive_mode: DriveMode,
    /// COB-ID of the F/T force frame (the torque frame is the next id).
    pub ft_cob_id: u16,
    /// COB-IDs of the thigh, shank and foot IMU gyro frames (accelerometer: + 0x10).
    pub imu_cob_ids: [u16; 3],
    /// COB-ID of the link (joint) encoder frame.
    pub link_cob_id: u16,
    /// Motor encoder counts per motor revolution, as the drive reports position actual 0x6064.
    pub motor_counts_per_rev: u32,
    /// A heartbeat older than this is a fault, the drive's at the runtime and
    /// the runtime's at the drive (which then stops by itself) [ms].
    pub heartbeat_timeout_ms: u16,
}

/// The drive's own watch of the runtime's heartbeat: at most 100 ms, so a
/// drive left holding its last setpoint when the runtime dies stops before
/// the link has moved 0.35 rad at the 3.5 rad/s swing peak; at least 20 ms,
/// four heartbeats (one every timeout / 4) at the 5 ms tick.
pub const HEARTBEAT_TIMEOUT_MS: Bound = bound!(
    20,
    100,
    "ms",
    "a drive left holding its last setpoint stops within this after the runtime dies: 0.35 rad of link travel at the 3.5 rad/s swing peak; at least four heartbeats"
);

/// CiA 301's bit rates.
pub const BITRATES: [u32; 8] = [10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000];

impl CanConfig {
    pub fn validate(&self) -> Check {
        require(
            "can.bitrate",
            BITRATES.contains(&self.bitrate),
            "must be a CiA 301 bit rate: 10000, 20000, 50000, 125000, 250000, 500000, 800000 or 1000000",
        )?;
        require("can.epos_node_id", (1..=127).contains(&self.epos_node_id), "CANopen node ids are 1..=127")?;
        require(
            "can.master_node_id",
            (1..=127).contains(&self.master_node_id) && self.master_node_id != self.epos_node_id,
            "CANopen node ids are 1..=127 and differ from can.epos_node_id",
        )?;
        require("can.motor_counts_per_rev", (4..=1 << 24).contains(&self.motor_counts_per_rev), "must be within 4 and 16777216")?;
        HEARTBEAT_TIMEOUT_MS.check("can.heartbeat_timeout_ms", self.heartbeat_timeout_ms as f64)
    }
}

/// PID transparency baseline on τ_i (output: motor velocity).
#[derive(Default, Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Proportional gain [rad/s per Nm].
    pub kp: f32,
    /// Integral gain [rad/s per Nm s].
    pub ki: f32,
    /// Derivative gain [rad/s per Nm/s].
    pub kd: f32,
}

impl PidConfig {
    pub fn validate(&self) -> Check {
        let gain = bound!(0.0, 100000.0);
        gain.check("baseline.pid.kp", self.kp as f64)?;
        gain.check("baseline.pid.ki", self.ki as f64)?;
        gain.check("baseline.pid.kd", self.kd as f64)
    }
}

/// The control period: at least 1 ms (one tick's frames, about 850 bits,
/// take 0.85 ms at 1 Mbit/s), at most 0.1 s (a sampled-data design of a knee).
pub const TS_S: Bound =
    bound!(0.001, 0.1, "s", "one tick's frames take 0.85 ms at 1 Mbit/s; above 0.1 s the knee is not sampled-data controllable");

/// A human knee's stiffness per phase [Nm/rad] (Table I: 130–400).
pub const HUMAN_STIFFNESS: Bound = bound!(1.0, 5000.0, "Nm/rad");
/// A human knee's damping per phase [Nm s/rad] (Table I: 1.2–4).
pub const HUMAN_DAMPING: Bound = bound!(0.01, 100.0, "Nm s/rad");

/// Every violation of the runtime sections, given the control period.
pub fn validate_sections(
    ts_s: f32,
    outer: &OuterLoop,
    e: &EstimatorConfig,
    g: &GaitConfig,
    l: &Limits,
    c: &CanConfig,
    p: &PidConfig,
) -> Check {
    TS_S.check("model.ts_s", ts_s as f64)?;
    outer.validate(ts_s)?;
    e.validate()?;
    g.validate()?;
    l.validate(ts_s, e.imu_rate_hz)?;
    c.validate()?;
    p.validate()
}

#[cfg(test)]
mod tests {
    /// The gait fractions' open bounds: equality is refused, a hair inside passes.
    #[test]
    fn gait_fractions_refuse_their_bounds_exactly() {
        let ok = crate::core::paper().gait;
        assert_eq!(ok.validate(), Ok(()));
        let field = |c: super::GaitConfig| c.validate().err().map(|v| v.field);
        assert_eq!(field(super::GaitConfig { mst_end_fraction: 1.0, ..ok }), Some("gait.mst_end_fraction"));
        assert_eq!(field(super::GaitConfig { mst_end_fraction: 0.999, ..ok }), None);
        assert_eq!(field(super::GaitConfig { lr_end_fraction: ok.mst_end_fraction, ..ok }), Some("gait.lr_end_fraction"));
        assert_eq!(field(super::GaitConfig { lr_end_fraction: 0.0, ..ok }), Some("gait.lr_end_fraction"));
        assert_eq!(field(super::GaitConfig { isw_end_fraction: 1.0, ..ok }), Some("gait.isw_end_fraction"));
        assert_eq!(field(super::GaitConfig { isw_end_fraction: 0.0, ..ok }), Some("gait.isw_end_fraction"));
    }
}

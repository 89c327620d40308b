//! Human joint state estimation from IMUs (Sec. II-B, Algorithm 1).
//!
//! Per IMU: quaternion prediction from the gyro, a measurement quaternion
//! from one adaptive-step gradient-descent step on the gravity error
//! (`μ = μ0 + β T_s |ω|`, here `β_s = β T_s`), and a Kalman update with
//! process noise `Q` (the printed prediction `P = G P Gᵀ` lacks it). `Q` and
//! `S` are given as a rate and a density (`Q = q T`, `S = s / T` for a sample
//! period `T`), so one subject file behaves the same from 100 Hz to 1 kHz.
//! With `P₀ = p I`, `Q = q I`, `S = s I`, `H = I` and an orthogonal `G` (the exact rotation), every
//! covariance stays a multiple of the identity, so the filter carries a
//! scalar `p` — the same numbers as the 4×4 algebra at a fraction of the work.
//!
//! Added to the printed algorithm: a gyro bias learnt while the IMU rests
//! (slow rotation and 1 g for half a second), which the BROAD recordings show
//! is needed (gyro integration alone drifts 8–16° over two minutes); and,
//! optionally (`earth_acc_lowpass_hz`), the accelerometer low-passed in the
//! earth frame before the gradient step: linear accelerations average out
//! there while gravity stays (the idea of VQF, Laidig & Seel 2023), which
//! takes BROAD's fast trial from 8.8° to 1.7°.
//! That average is a Huber M-estimate ([`CLIP_SPREADS`]): a tap or a heel
//! strike counts only up to a clip that follows the motion's own scale.
//!
//! Robustness (docs/estimator.md): a reading at a sensor's range is
//! saturated (a shock's few are clipped into the average; longer, the gyro
//! predicts alone), an accelerometer that repeats itself bit for bit while
//! the gyro turns is stuck, and [`ImuHealth`] reports the gravity residual
//! and how long the attitude has been untrusted, which the supervisor stops
//! on (`estimator_unhealthy`). A gyro bias step about the knee is faster than
//! gravity can tell in walking: the knee drift check (`knee_drift.rs`)
//! compares the gyros with the link encoder for it.
//!
//! Conventions: quaternions `[w, x, y, z]` rotate sensor-frame vectors into an
//! earth frame with z up (`v_E = q v_S q*`); the accelerometer measures the
//! specific force (+9.81 m/s² on the up axis at rest).

use super::fastmath::{sin_cos, sqrt as sqrtf};
use super::filters::CachedPole;
use super::settings::EstimatorConfig;
use libm::atan2f;

/// A unit quaternion `[w, x, y, z]`.
pub type Quat = [f32; 4];

pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

pub fn mul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

pub fn conj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

fn norm4(q: &Quat) -> f32 {
    sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
}

/// `q / |q|`, or the identity for a zero or non-finite quaternion.
pub fn normalized(q: &Quat) -> Quat {
    let n = norm4(q);
    if n.is_finite() && n > 1e-12 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        IDENTITY
    }
}

fn norm3(v: &[f32; 3]) -> f32 {
    sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
}

/// Rotation by angle `|v|` about `v` (a rotation vector) as a quaternion.
pub fn from_rotation_vector(v: &[f32; 3]) -> Quat {
    let angle = norm3(v);
    if angle < 1e-9 {
        return normalized(&[1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]]);
    }
    let (sin, cos) = sin_cos(0.5 * angle);
    let s = sin / angle;
    [cos, v[0] * s, v[1] * s, v[2] * s]
}

/// `q v q*` for a vector `v`.
pub fn rotate(q: &Quat, v: &[f32; 3]) -> [f32; 3] {
    let p = mul(&mul(q, &[0.0, v[0], v[1], v[2]]), &conj(q));
    [p[1], p[2], p[3]]
}

/// Heading ψ (rotation about the earth's z axis) of `q`.
pub fn heading(q: &Quat) -> f32 {
    atan2f(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
}

/// `q` with its heading removed: `q(−ψ) ⊗ q`, the "remove yaw" step of
/// Algorithm 1. The half-angle rotation comes from ψ's cosine and sine
/// (the arguments of [`heading`]'s atan2) by the half-angle formulas, each
/// branch where it does not cancel, not from atan2 and sin/cos.
pub fn without_heading(q: &Quat) -> Quat {
    let (y, x) = (2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
    let r = sqrtf(x * x + y * y);
    // (cos ψ/2, sin ψ/2); ψ = atan2(0, 0) = 0 when the heading is undefined.
    let (ch, sh) = if !(r > 1e-30) {
        (1.0, 0.0)
    } else if x >= 0.0 {
        let ch = sqrtf(0.5 * (1.0 + x / r));
        (ch, y / (2.0 * r * ch))
    } else {
        // The sign of y, also of a zero: atan2 gives ψ = +π for +0, −π for −0.
        let sh = sqrtf(0.5 * (1.0 - x / r)).copysign(y);
        (y / (2.0 * r * sh), sh)
    };
    normalized(&mul(&[ch, 0.0, 0.0, -sh], q))
}

/// The attitude that makes the accelerometer point up, with zero heading.
pub fn tilt_from_accelerometer(acc: &[f32; 3]) -> Option<Quat> {
    let n = norm3(acc);
    if !(n.is_finite() && n > 1e-3) {
        return None;
    }
    let a = [acc[0] / n, acc[1] / n, acc[2] / n];
    // Shortest rotation taking the sensor's measured up `a` to earth z.
    let w = 1.0 + a[2];
    if w < 1e-6 {
        return Some([0.0, 1.0, 0.0, 0.0]); // upside down: half turn about x
    }
    Some(normalized(&[w, a[1], -a[0], 0.0]))
}

/// Gradient of the gravity error `½|R(q)ᵀ e_z − â|²` with respect to `q`
/// (Madgwick's objective and Jacobian).
fn gravity_gradient(q: &Quat, a: &[f32; 3]) -> Quat {
    let [q0, q1, q2, q3] = *q;
    let f = [2.0 * (q1 * q3 - q0 * q2) - a[0], 2.0 * (q0 * q1 + q2 * q3) - a[1], 2.0 * (0.5 - q1 * q1 - q2 * q2) - a[2]];
    [
        -2.0 * q2 * f[0] + 2.0 * q1 * f[1],
        2.0 * q3 * f[0] + 2.0 * q0 * f[1] - 4.0 * q1 * f[2],
        -2.0 * q0 * f[0] + 2.0 * q3 * f[1] - 4.0 * q2 * f[2],
        2.0 * q1 * f[0] + 2.0 * q2 * f[1],
    ]
}

/// First-order low-pass, one per signal axis.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LowPass3 {
    y: [f32; 3],
    primed: bool,
    pole: CachedPole,
}

impl LowPass3 {
    fn apply(&mut self, x: &[f32; 3], cutoff_hz: f32, dt: f32) -> [f32; 3] {
        if cutoff_hz <= 0.0 {
            return *x;
        }
        if !self.primed {
            self.y = *x;
            self.primed = true;
            return *x;
        }
        let alpha = 1.0 - self.pole.at(cutoff_hz, dt);
        for i in 0..3 {
            self.y[i] += alpha * (x[i] - self.y[i]);
        }
        self.y
    }
}

/// One IMU's attitude filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuFilter {
    q: Quat,
    /// Isotropic covariance `P = p I₄`.
    p: f32,
    initialised: bool,
    gyro_lp: LowPass3,
    acc_lp: LowPass3,
    /// The accelerometer rotated into the earth frame and low-passed there.
    acc_earth_lp: LowPass3,
    /// Gyro bias estimate [rad/s], learnt while the IMU rests.
    bias: [f32; 3],
    /// Time the IMU has been at rest [s].
    rest_s: f32,
    /// Gyro (bias removed) and accelerometer low-passed for the rest test.
    rest_gyro_lp: LowPass3,
    rest_acc_lp: LowPass3,
    /// The running mean size of the earth-frame deviations [m/s²] ([`CLIP_SPREADS`]).
    spread: f32,
    /// The earth average's horizontal direction (its tilt from the vertical
    /// as a vector, small-angle) averaged over [`RESIDUAL_TIME_CONSTANT_S`].
    tilt_lp: [f32; 2],
    /// The previous accelerometer reading, and how far the gyro says gravity
    /// has turned in the sensor frame while it repeated bit for bit (small-angle rotation vector) [rad].
    last_acc: [f32; 3],
    acc_repeated_turn: [f32; 3],
    /// How long the accelerometer has read at its range without a break [s].
    acc_saturated_s: f32,
    health: ImuHealth,
}

/// Rest detection for the bias estimate: rotation below this rate [rad/s]…
const REST_GYRO_RAD_S: f32 = 0.1;
/// …and specific force within this of 1 g [m/s²]…
const REST_ACC_M_S2: f32 = 0.3;
/// …held this long [s]; the bias then follows the raw gyro with this time constant [s].
const REST_HOLD_S: f32 = 0.5;
/// The rest test looks at the gyro and accelerometer low-passed at this
/// cut-off [Hz]: white noise of a given density then reads the same at any
/// sample rate (per sample, a 1 kHz IMU's noise crossed the thresholds every
/// few dozen samples and the bias was never learnt). Fast enough that the
/// first milliseconds of a movement do not leak into the bias (2 Hz took
/// BROAD trial 24 from 0.70° to 1.10°).
const REST_FILTER_HZ: f32 = 10.0;
const BIAS_TIME_CONSTANT_S: f32 = 2.0;

/// The earth-frame average is a Huber M-estimate of the mean (Huber 1964):
/// each reading's deviation from the running average is clipped at this
/// many times the deviations' own running mean size. The scale follows the
/// motion, so a vigorous motion's large accelerations all count (their
/// average cancels only if none is cut off: a fixed gate at 6 g left the
/// average of fast translations biased by 10°), while a tap or a heel-strike
/// transient, a few samples far outside what the limb has been doing, counts
/// only up to the clip. On BROAD's six TUNING trials any factor from 3 to 6
/// gives the same figures to 0.01× VQF (tapping 1.17×, 1.26× unclipped): the
/// upper end, so the least is ever clipped.
const CLIP_SPREADS: f32 = 6.0;
/// The deviations' scale follows them with this time constant [s] (0.3–3 s
/// give the same TUNING figures)…
const SPREAD_TIME_CONSTANT_S: f32 = 1.0;
/// …and never counts as less than this [m/s²], about 0.1 g: a limb that
/// starts to move from rest is not an outlier.
const SPREAD_FLOOR_M_S2: f32 = 1.0;

/// The gravity residual is the earth average's tilt averaged once more over
/// this time constant [s]: the average of a 3 s time constant still ripples
/// by 4–9° at the stride's frequency in walking (the linear accelerations
/// it has not cancelled yet), which is no error of the attitude; averaged
/// again, the ripple falls below 1° while an error that persists stays.
const RESIDUAL_TIME_CONSTANT_S: f32 = 1.0;

/// A reading at this fraction of a sensor's range or beyond is saturated:
/// the true value may be anywhere beyond it. The margin covers a range that
/// reads a count or two short of its nominal full scale. A saturated
/// accelerometer reading still enters the earth-frame average, clipped like
/// any outlier (its true deviation is at least as large): left out, the
/// heel strikes' clipped peaks would be missing from an average that cancels
/// only with all of them (a foot IMU at ±8 g in fast walking: a residual of
/// 8° instead of 2°). The health counts the time it lasts.
const SATURATED_FRACTION: f32 = 0.99;

/// A saturation this short [s] is a shock (a heel strike's rings out within
/// it: `exo_sim::imu_trial::Shock`); its readings enter the average, clipped.
/// Longer, it is no shock and the readings say nothing: the gyro predicts.
const SHOCK_S: f32 = 0.03;

/// An accelerometer that repeats its reading bit for bit while the gyro says
/// gravity has turned this far in the sensor frame [rad] is stuck. A turn,
/// not a time: a quiet sensor at rest may repeat its reading (a BMI160 at
/// ±16 g has a step of 4.8 mg and 1–2 mg of noise), but gravity turned by
/// 0.1 rad changes the reading by 1 m/s², twenty steps. Large enough that a
/// gyro bias up to 0.04 rad/s (2.3°/s) turns less while the rest learns it
/// (0.5 s + 2 s), so a perfectly quiet reading at rest is not taken for a
/// stuck one. (The BMI160 datasheet allows ±3°/s before calibration: with
/// that bias and a reading that never changes by a step, the IMU would be
/// reported unhealthy; a live sensor's noise changes the last bits.)
const ACC_STUCK_RAD: f32 = 0.1;

/// Whether any axis of `v` is at or beyond `range` ([`SATURATED_FRACTION`]).
fn saturated(v: &[f32; 3], range: f32) -> bool {
    v.iter().any(|x| x.abs() >= SATURATED_FRACTION * range)
}

/// How much an IMU's filter trusts its attitude.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuHealth {
    /// The gravity residual: the tilt of the earth-frame average of the
    /// accelerometer from the vertical, averaged over
    /// [`RESIDUAL_TIME_CONSTANT_S`] [rad]. The average is what the correction
    /// steers toward, so this is the inclination error the filter itself
    /// sees; on a healthy IMU it stays near zero (below 2° in walking at
    /// every speed class).
    pub gravity_residual_rad: f32,
    /// How long the residual has been above `estimator.max_gravity_residual_rad`,
    /// or the readings unusable, without a break [s].
    pub untrusted_s: f32,
    /// The newest reading was at the range of the accelerometer or the gyro,
    /// or the accelerometer is stuck.
    pub unusable_reading: bool,
}

impl ImuHealth {
    /// Trust lost for longer than `estimator.max_untrusted_s`: the supervisor stops.
    pub fn unhealthy(&self, cfg: &EstimatorConfig) -> bool {
        self.untrusted_s > cfg.max_untrusted_s
    }
}

impl Default for ImuFilter {
    fn default() -> Self {
        Self::new()
    }
}

impl ImuFilter {
    pub const fn new() -> Self {
        Self {
            q: IDENTITY,
            p: 1.0,
            initialised: false,
            gyro_lp: LowPass3 { y: [0.0; 3], primed: false, pole: CachedPole::new() },
            acc_lp: LowPass3 { y: [0.0; 3], primed: false, pole: CachedPole::new() },
            acc_earth_lp: LowPass3 { y: [0.0; 3], primed: false, pole: CachedPole::new() },
            bias: [0.0; 3],
            rest_s: 0.0,
            rest_gyro_lp: LowPass3 { y: [0.0; 3], primed: false, pole: CachedPole::new() },
            rest_acc_lp: LowPass3 { y: [0.0; 3], primed: false, pole: CachedPole::new() },
            spread: 0.0,
            tilt_lp: [0.0; 2],
            last_acc: [f32::NAN; 3],
            acc_repeated_turn: [0.0; 3],
            acc_saturated_s: 0.0,
            health: ImuHealth { gravity_residual_rad: 0.0, untrusted_s: 0.0, unusable_reading: false },
        }
    }

    /// The current attitude (sensor → earth).
    pub fn attitude(&self) -> Quat {
        self.q
    }

    /// The gyro bias learnt at rest [rad/s].
    pub fn bias(&self) -> [f32; 3] {
        self.bias
    }

    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// How much the filter trusts its attitude, as of the last sample.
    pub fn health(&self) -> ImuHealth {
        self.health
    }

    /// A reading's deviation from the earth-frame average, clipped at
    /// [`CLIP_SPREADS`] times the running mean size of the deviations (which
    /// learns from the unclipped deviation, so a lasting change of the
    /// motion raises the clip within [`SPREAD_TIME_CONSTANT_S`]).
    fn clipped(&mut self, x: &[f32; 3], dt: f32) -> [f32; 3] {
        if !self.acc_earth_lp.primed {
            return *x;
        }
        let y = self.acc_earth_lp.y;
        let d = [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
        let n = norm3(&d);
        let limit = CLIP_SPREADS * self.spread.max(SPREAD_FLOOR_M_S2);
        self.spread += (dt / SPREAD_TIME_CONSTANT_S).min(1.0) * (n - self.spread);
        if n > limit {
            let w = limit / n;
            [y[0] + w * d[0], y[1] + w * d[1], y[2] + w * d[2]]
        } else {
            *x
        }
    }

    /// The health after a sample: `up` the earth-frame average the
    /// correction steered toward (None: no correction this sample),
    /// `unusable` a reading at a sensor's range or a stuck accelerometer.
    fn judge(&mut self, cfg: &EstimatorConfig, up: Option<[f32; 3]>, unusable: bool, dt: f32) {
        let h = &mut self.health;
        if let Some(u) = up {
            let n = norm3(&u);
            if n > 0.1 {
                let k = (dt / RESIDUAL_TIME_CONSTANT_S).min(1.0);
                self.tilt_lp[0] += k * (u[0] / n - self.tilt_lp[0]);
                self.tilt_lp[1] += k * (u[1] / n - self.tilt_lp[1]);
                let s = sqrtf(self.tilt_lp[0] * self.tilt_lp[0] + self.tilt_lp[1] * self.tilt_lp[1]);
                // asin(s) as atan2(s, √(1 − s²)): the functions the tick already links.
                let s = s.min(1.0);
                h.gravity_residual_rad = atan2f(s, sqrtf(1.0 - s * s));
            }
        }
        h.unusable_reading = unusable;
        let trusted = !unusable && h.gravity_residual_rad <= cfg.max_gravity_residual_rad;
        h.untrusted_s = if trusted { 0.0 } else { h.untrusted_s + dt };
    }

    /// One sample: gyro [rad/s] and accelerometer [m/s²] in the sensor frame,
    /// `dt` since the previous sample [s]. Non-finite or degenerate inputs are
    /// skipped (prediction only, or nothing); the attitude never becomes NaN.
    #[inline(never)] // one copy for the three IMUs (a microcontroller's flash)
    pub fn update(&mut self, cfg: &EstimatorConfig, gyro: &[f32; 3], acc: &[f32; 3], dt: f32) -> Quat {
        if !(dt.is_finite() && dt > 0.0 && dt < 1.0) {
            return self.q;
        }
        let gyro_saturated = saturated(gyro, cfg.gyroscope_range_rad_s);
        let acc_saturated = saturated(acc, cfg.accelerometer_range_m_s2);
        // A reading repeated bit for bit is a register that stopped updating
        // (a live MEMS sensor's noise changes the last bits every sample);
        // the whole IMU frozen is the supervisor's check, the accelerometer
        // alone frozen under a live gyro is this one.
        let gyro_ok = gyro.iter().all(|v| v.is_finite());
        if *acc == self.last_acc {
            // Gravity's turn in the sensor frame, the sum of (ω × up) dt (a
            // sum of vectors: the gyro's noise averages out), with the bias
            // learnt so far removed (a biased gyro at rest turns nothing).
            // Only while the reading repeats: a live one costs nothing here.
            let up = rotate(&conj(&self.q), &[0.0, 0.0, 1.0]);
            let rate = [gyro[0] - self.bias[0], gyro[1] - self.bias[1], gyro[2] - self.bias[2]];
            let turn = if gyro_ok { cross(&rate, &up) } else { [0.0; 3] };
            for i in 0..3 {
                self.acc_repeated_turn[i] += turn[i] * dt;
            }
        } else {
            self.acc_repeated_turn = [0.0; 3];
        }
        self.last_acc = *acc;
        let acc_stuck = norm3(&self.acc_repeated_turn) >= ACC_STUCK_RAD;
        self.acc_saturated_s = if acc_saturated { self.acc_saturated_s + dt } else { 0.0 };
        // A shock's saturated readings belong in the earth-frame average (clipped);
        // without the average, a clamped reading would be aligned to as it is.
        let shock = cfg.earth_acc_lowpass_hz > 0.0 && self.acc_saturated_s <= SHOCK_S;
        let acc_ok = acc.iter().all(|v| v.is_finite()) && norm3(acc) > 0.1 && !acc_stuck && (!acc_saturated || shock);
        let unusable = gyro_saturated || acc_saturated || acc_stuck;
        if !self.initialised {
            self.p = cfg.initial_covariance;
            if let Some(q) = acc.iter().all(|v| v.is_finite()).then(|| tilt_from_accelerometer(acc)).flatten() {
                self.q = q;
                self.initialised = true;
            }
            if gyro_ok {
                self.gyro_lp.apply(gyro, cfg.lowpass_hz, dt);
            }
            if acc_ok {
                self.acc_lp.apply(acc, cfg.lowpass_hz, dt);
            }
            return self.q;
        }
        // Gyro bias: learnt while the IMU rests (slow rotation, 1 g), removed always.
        if gyro_ok && acc_ok && !unusable {
            let raw = [gyro[0] - self.bias[0], gyro[1] - self.bias[1], gyro[2] - self.bias[2]];
            let (g, a) = (self.rest_gyro_lp.apply(&raw, REST_FILTER_HZ, dt), self.rest_acc_lp.apply(acc, REST_FILTER_HZ, dt));
            let at_rest = norm3(&g) < REST_GYRO_RAD_S && (norm3(&a) - 9.81).abs() < REST_ACC_M_S2;
            self.rest_s = if at_rest { self.rest_s + dt } else { 0.0 };
            if self.rest_s >= REST_HOLD_S {
                let k = dt / BIAS_TIME_CONSTANT_S;
                for i in 0..3 {
                    self.bias[i] += k * (gyro[i] - self.bias[i]);
                }
            }
        }
        let unbiased = [gyro[0] - self.bias[0], gyro[1] - self.bias[1], gyro[2] - self.bias[2]];
        // Prediction: exact rotation by ω dt, covariance plus process noise.
        let w = if gyro_ok { self.gyro_lp.apply(&unbiased, cfg.lowpass_hz, dt) } else { [0.0; 3] };
        let predicted = normalized(&mul(&self.q, &from_rotation_vector(&[w[0] * dt, w[1] * dt, w[2] * dt])));
        // Q = q T and S = s / T (settings.rs): the filter's time constants do
        // not depend on the IMU's rate (per-sample constants made the same
        // file 2.4x worse at 1 kHz than at 200 Hz).
        let p_pred = self.p + cfg.process_noise_per_s * dt;
        if !acc_ok {
            // Nothing to correct with: the gyro predicts, the health counts the time.
            self.q = predicted;
            self.p = p_pred;
            self.judge(cfg, None, unusable, dt);
            return self.q;
        }
        // Measurement quaternion: one adaptive gradient step toward gravity.
        let a_sensor = self.acc_lp.apply(acc, cfg.lowpass_hz, dt);
        let earth_up = if cfg.earth_acc_lowpass_hz > 0.0 {
            // Averaged in the earth frame, linear accelerations cancel and
            // gravity stays; rotated back, it is the sensor's "up" to align.
            let x = self.clipped(&rotate(&predicted, &a_sensor), dt);
            self.acc_earth_lp.apply(&x, cfg.earth_acc_lowpass_hz, dt)
        } else {
            rotate(&predicted, &a_sensor)
        };
        self.judge(cfg, Some(earth_up), unusable, dt);
        let a_raw = rotate(&conj(&predicted), &earth_up);
        let n = norm3(&a_raw);
        if !(n > 0.1) {
            self.q = predicted;
            self.p = p_pred;
            return self.q;
        }
        let a = [a_raw[0] / n, a_raw[1] / n, a_raw[2] / n];
        // The printed `z = x − μ|∇f|` is read as a step of μ along −∇f: the
        // step shrinks with the error, so z has the gravity-aligned attitude as
        // fixed point (a normalised gradient of fixed length μ ≈ 0.4 would
        // circle it at a few degrees).
        let grad = gravity_gradient(&predicted, &a);
        let mu = cfg.mu0 + cfg.beta_s * norm3(&w);
        let mut z = normalized(&[
            predicted[0] - mu * grad[0],
            predicted[1] - mu * grad[1],
            predicted[2] - mu * grad[2],
            predicted[3] - mu * grad[3],
        ]);
        if dot4(&z, &predicted) < 0.0 {
            z = [-z[0], -z[1], -z[2], -z[3]];
        }
        // Kalman update with H = I: K = P̂ (P̂ + S)⁻¹.
        let k = p_pred / (p_pred + cfg.measurement_noise_s / dt);
        self.q = normalized(&[
            predicted[0] + k * (z[0] - predicted[0]),
            predicted[1] + k * (z[1] - predicted[1]),
            predicted[2] + k * (z[2] - predicted[2]),
            predicted[3] + k * (z[3] - predicted[3]),
        ]);
        self.p = (1.0 - k) * p_pred;
        self.q
    }
}

fn cross(a: &[f32; 3], b: &[f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot4(a: &Quat, b: &Quat) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// Angle of `q` about a unit `axis` after removing heading from both
/// segments: the joint angle from the relative quaternion
/// `q_rel = conj(q_proximal) ⊗ q_distal` (the printed `x^{j+1} ⊗ x^j`
/// needs the conjugate), projected on the joint axis (swing–twist).
pub fn joint_angle(proximal: &Quat, distal: &Quat, axis: &[f32; 3]) -> f32 {
    angle_about(&relative(&without_heading(proximal), &without_heading(distal)), axis)
}

/// The relative rotation `conj(q_proximal) ⊗ q_distal` of two heading-free
/// attitudes ([`without_heading`]): the tick removes each IMU's heading once
/// and shares the result between the joints and their velocities.
pub fn relative(proximal_level: &Quat, distal_level: &Quat) -> Quat {
    mul(&conj(proximal_level), distal_level)
}

/// [`joint_angle`] of a relative rotation [`relative`].
pub fn angle_about(rel: &Quat, axis: &[f32; 3]) -> f32 {
    // q and −q are the same rotation: take the one with w ≥ 0, so the angle
    // lies in (−π, π] instead of jumping by 2π with the sign of the product.
    let sign = if rel[0] < 0.0 { -1.0 } else { 1.0 };
    let along = sign * (rel[1] * axis[0] + rel[2] * axis[1] + rel[3] * axis[2]);
    2.0 * atan2f(along, sign * rel[0])
}

/// The component of `v` along `axis` (a unit vector): a gyro's rate about a joint axis.
pub fn along(v: &[f32; 3], axis: &[f32; 3]) -> f32 {
    v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2]
}

/// Joint angular velocity about `axis`: `R(q_rel) ω_distal − ω_proximal`,
/// both expressed in the proximal frame, projected on the axis; `q_rel` the
/// same heading-free relative rotation as [`joint_angle`]'s (each IMU's
/// filter has a heading of its own, unobservable without a magnetometer).
pub fn joint_velocity(proximal: &Quat, distal: &Quat, gyro_proximal: &[f32; 3], gyro_distal: &[f32; 3], axis: &[f32; 3]) -> f32 {
    velocity_about(&relative(&without_heading(proximal), &without_heading(distal)), gyro_proximal, gyro_distal, axis)
}

/// [`joint_velocity`] of a relative rotation [`relative`].
pub fn velocity_about(rel: &Quat, gyro_proximal: &[f32; 3], gyro_distal: &[f32; 3], axis: &[f32; 3]) -> f32 {
    let w = rotate(rel, gyro_distal);
    along(&[w[0] - gyro_proximal[0], w[1] - gyro_proximal[1], w[2] - gyro_proximal[2]], axis)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> EstimatorConfig {
        crate::core::paper().estimator
    }

    fn tilt_deg(q: &Quat) -> f32 {
        // Angle between the sensor's z axis and earth z.
        let z = rotate(q, &[0.0, 0.0, 1.0]);
        libm::acosf(z[2].clamp(-1.0, 1.0)).to_degrees()
    }

    fn inclination_error_deg(est: &Quat, truth: &Quat) -> f32 {
        let d = mul(est, &conj(truth));
        2.0 * libm::acosf(sqrtf(d[0] * d[0] + d[3] * d[3]).min(1.0)).to_degrees()
    }

    #[test]
    fn the_tilt_of_a_reading_turns_it_up_and_no_reading_gives_none() {
        for acc in [[0.0, 0.0, 9.81], [3.0, -2.0, 8.0], [-9.0, 1.0, -3.0], [0.0, 0.0, -9.81]] {
            let q = tilt_from_accelerometer(&acc).unwrap();
            let up = rotate(&q, &acc);
            let n = norm3(&acc);
            assert!(up[0].abs() < 1e-4 * n && up[1].abs() < 1e-4 * n && (up[2] - n).abs() < 1e-4 * n, "{acc:?} → {up:?}");
        }
        // No direction in a zero, tiny, infinite or NaN reading.
        for acc in [[0.0; 3], [1e-4, 0.0, 0.0], [f32::INFINITY, 0.0, 0.0], [f32::NAN, 0.0, 9.81]] {
            assert_eq!(tilt_from_accelerometer(&acc), None, "{acc:?}");
        }
    }

    /// Oracle: central differences of the objective `½|R(q)ᵀ e_z − â|²` in
    /// each quaternion component, the vertical computed from the rotation
    /// itself (not from the gradient's own expression).
    #[test]
    fn the_gravity_gradient_is_the_objective_s_derivative() {
        let objective = |q: &Quat, a: &[f32; 3]| -> f64 {
            let up = rotate(&conj(q), &[0.0, 0.0, 1.0]);
            (0..3).map(|i| 0.5 * ((up[i] - a[i]) as f64).powi(2)).sum()
        };
        let q = normalized(&[0.8, 0.3, -0.4, 0.2]);
        let a = {
            let v = [0.3f32, -0.5, 0.8];
            let n = norm3(&v);
            [v[0] / n, v[1] / n, v[2] / n]
        };
        let g = gravity_gradient(&q, &a);
        // The objective as written in Madgwick's form holds for unit q only
        // along the sphere; compare the derivative of his polynomial form,
        // which R(q)ᵀ e_z equals for unit q, at the unnormalised perturbation.
        let poly = |q: &Quat| -> f64 {
            let [q0, q1, q2, q3] = q.map(|v| v as f64);
            let f = [
                2.0 * (q1 * q3 - q0 * q2) - a[0] as f64,
                2.0 * (q0 * q1 + q2 * q3) - a[1] as f64,
                2.0 * (0.5 - q1 * q1 - q2 * q2) - a[2] as f64,
            ];
            0.5 * (f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        };
        assert!((poly(&q) - objective(&q, &a)).abs() < 1e-6, "the polynomial is the objective on the unit sphere");
        let h = 1e-3f32;
        for i in 0..4 {
            let (mut up, mut down) = (q, q);
            up[i] += h;
            down[i] -= h;
            let numeric = (poly(&up) - poly(&down)) / (2.0 * h as f64);
            assert!((g[i] as f64 - numeric).abs() < 1e-3, "component {i}: {} vs {numeric}", g[i]);
        }
    }

    #[test]
    fn along_projects_on_every_axis() {
        let v = [1.0f32, -2.0, 3.0];
        assert_eq!([along(&v, &[1.0, 0.0, 0.0]), along(&v, &[0.0, 1.0, 0.0]), along(&v, &[0.0, 0.0, 1.0])], v);
        let d = core::f32::consts::FRAC_1_SQRT_2;
        assert!((along(&v, &[d, d, 0.0]) - (-d)).abs() < 1e-6);
    }

    /// A hinge about x (not the usual y): the distal segment turns at 0.7 rad/s
    /// about x relative to the proximal one, which itself spins about x and z.
    #[test]
    fn joint_velocity_about_any_axis_is_the_relative_rate() {
        let proximal = from_rotation_vector(&[0.2, 0.0, 0.0]);
        let distal = mul(&proximal, &from_rotation_vector(&[0.5, 0.0, 0.0]));
        let w_prox = [0.4f32, 0.0, 0.3];
        // ω_distal in its own frame: R(rel)ᵀ ω_prox + the hinge's rate.
        let rel = from_rotation_vector(&[0.5, 0.0, 0.0]);
        let carried = rotate(&conj(&rel), &w_prox);
        let w_dist = [carried[0] + 0.7, carried[1], carried[2]];
        let v = joint_velocity(&proximal, &distal, &w_prox, &w_dist, &[1.0, 0.0, 0.0]);
        assert!((v - 0.7).abs() < 1e-4, "{v}");
    }

    #[test]
    fn a_static_imu_converges_to_the_gravity_aligned_attitude() {
        let c = cfg();
        // Sensor tilted 30° about x: gravity seen in the sensor frame.
        let truth = from_rotation_vector(&[30f32.to_radians(), 0.0, 0.0]);
        let g_sensor = rotate(&conj(&truth), &[0.0, 0.0, 9.81]);
        let mut f = ImuFilter::new();
        // Start from a wrong attitude: initialise level, then let it converge
        // (the small gradient step of the defaults, behind the 3.2 s
        // earth-frame average, needs about a minute from 30° off).
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], 0.01);
        for _ in 0..9000 {
            f.update(&c, &[0.0; 3], &g_sensor, 0.01);
        }
        assert!(inclination_error_deg(&f.attitude(), &truth) < 0.05, "{}", inclination_error_deg(&f.attitude(), &truth));
    }

    #[test]
    fn a_constant_rate_rotation_integrates_the_angle() {
        let c = cfg();
        let mut f = ImuFilter::new();
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], 0.01);
        // Rotate about the vertical at 1 rad/s for 1 s: gravity stays on z,
        // the heading advances by 1 rad.
        for _ in 0..100 {
            f.update(&c, &[0.0, 0.0, 1.0], &[0.0, 0.0, 9.81], 0.01);
        }
        let psi = heading(&f.attitude());
        assert!((psi - 1.0).abs() < 0.05, "heading {psi}");
        assert!(tilt_deg(&f.attitude()) < 0.1);
    }

    /// A leg in 3-D: the thigh yawed (the pelvis turns), rolled (hip
    /// abduction) and pitched, the shank flexed about the knee axis y of the
    /// thigh; each IMU's filter with a heading of its own.
    fn leg(yaw: f32, roll: f32, pitch: f32, knee: f32, filter_headings: [f32; 2]) -> (Quat, Quat) {
        let thigh = mul(
            &from_rotation_vector(&[0.0, 0.0, yaw]),
            &mul(&from_rotation_vector(&[roll, 0.0, 0.0]), &from_rotation_vector(&[0.0, pitch, 0.0])),
        );
        let shank = mul(&thigh, &from_rotation_vector(&[0.0, knee, 0.0]));
        let h = |psi: f32, q: &Quat| mul(&from_rotation_vector(&[0.0, 0.0, psi]), q);
        (h(filter_headings[0], &thigh), h(filter_headings[1], &shank))
    }

    #[test]
    fn the_knee_angle_and_rate_survive_different_headings_roll_and_pitch() {
        // Analytic: the relative rotation is R_y(knee), so the angle is the
        // knee's; with the shank's body rate R_y(k)ᵀ ω_thigh + k̇ e_y the joint
        // rate is k̇ exactly, whatever the thigh does.
        let axis = [0.0, 1.0, 0.0];
        for &(yaw, roll, pitch, knee, headings) in
            &[(0.0f32, 0.0f32, -0.3f32, 0.8f32, [0.9f32, -1.4f32]), (1.2, 0.1, 0.4, 0.2, [-0.5, 2.0]), (-2.0, -0.12, -0.5, 1.1, [3.0, 0.3])]
        {
            let (q_t, q_s) = leg(yaw, roll, pitch, knee, headings);
            let angle = joint_angle(&q_t, &q_s, &axis);
            // Heading removal is exact without roll; a 0.12 rad roll leaves < 0.02 rad.
            let tolerance = if roll == 0.0 { 1e-4 } else { 0.02 };
            assert!((angle - knee).abs() < tolerance, "yaw {yaw} roll {roll}: {angle} vs {knee}");
            let (w_t, knee_rate) = ([0.3f32, -1.1, 0.7], 2.5f32);
            let r = from_rotation_vector(&[0.0, knee, 0.0]);
            let w_back = rotate(&conj(&r), &w_t);
            let w_s = [w_back[0], w_back[1] + knee_rate, w_back[2]];
            let rate = joint_velocity(&q_t, &q_s, &w_t, &w_s, &axis);
            assert!((rate - knee_rate).abs() < if roll == 0.0 { 1e-3 } else { 0.05 }, "yaw {yaw} roll {roll}: {rate} vs {knee_rate}");
        }
        // The shank's IMU tilted sideways on its strap (about the shank's
        // forward axis x; a turn about the long axis z would be a heading, which
        // no 6-axis filter can tell): its gyro reads the shank's rate in its
        // own frame, and only the relative rotation brings it into the thigh's.
        let (q_t, q_s) = leg(0.4, 0.0, -0.2, 0.9, [0.3, -0.8]);
        let mount = from_rotation_vector(&[0.5, 0.0, 0.0]);
        let q_s_imu = mul(&q_s, &mount);
        let (w_t, knee_rate) = ([0.2f32, -0.9, 0.4], 1.5f32);
        let r = from_rotation_vector(&[0.0, 0.9, 0.0]);
        let w_back = rotate(&conj(&r), &w_t);
        let w_s_imu = rotate(&conj(&mount), &[w_back[0], w_back[1] + knee_rate, w_back[2]]);
        let rate = joint_velocity(&q_t, &q_s_imu, &w_t, &w_s_imu, &axis);
        assert!((rate - knee_rate).abs() < 1e-3, "turned shank IMU: {rate} vs {knee_rate}");
    }

    #[test]
    fn two_imus_on_a_hinge_give_the_hinge_angle() {
        // Thigh level, shank rotated 40° about the joint axis y, both with some heading.
        let heading_q = from_rotation_vector(&[0.0, 0.0, 0.7]);
        let thigh = heading_q;
        let shank = mul(&heading_q, &from_rotation_vector(&[0.0, 40f32.to_radians(), 0.0]));
        let angle = joint_angle(&thigh, &shank, &[0.0, 1.0, 0.0]);
        assert!((angle.to_degrees() - 40.0).abs() < 0.01, "{}", angle.to_degrees());
        // Velocity: the shank turns at 2 rad/s about y relative to a still thigh.
        let v = joint_velocity(&thigh, &shank, &[0.0; 3], &[0.0, 2.0, 0.0], &[0.0, 1.0, 0.0]);
        assert!((v - 2.0).abs() < 1e-4, "{v}");
    }

    #[test]
    fn linear_acceleration_averages_out_in_the_earth_frame() {
        // A level IMU on a sled shaken sideways (±3 m/s² at 1 Hz, no rotation):
        // the specific force tilts up to 17°, the attitude stays level.
        let shaken = |c: &EstimatorConfig| {
            let mut f = ImuFilter::new();
            f.update(c, &[0.0; 3], &[0.0, 0.0, 9.81], 0.01);
            let mut worst = 0.0f32;
            for k in 0..3000 {
                let a = 3.0 * libm::sinf(2.0 * core::f32::consts::PI * k as f32 * 0.01);
                f.update(c, &[0.0; 3], &[a, 0.0, 9.81], 0.01);
                if k > 1000 {
                    worst = worst.max(tilt_deg(&f.attitude()));
                }
            }
            worst
        };
        let earth = cfg();
        assert!(earth.earth_acc_lowpass_hz > 0.0, "paper.gains averages in the earth frame");
        let sensor = EstimatorConfig { earth_acc_lowpass_hz: 0.0, ..earth };
        let (with, without) = (shaken(&earth), shaken(&sensor));
        assert!(with < 0.3 * without && with < 0.5, "tilt {with:.3}° with the earth-frame average, {without:.3}° without");
    }

    /// Oracle: the clip bounds what one reading can do to the earth average.
    /// A level IMU at rest, tapped sideways once a second (one sample of 10 g
    /// along x, as on BROAD's tapping trial). Each tap moves the average by
    /// at most `α · CLIP_SPREADS · SPREAD_FLOOR_M_S2` (α the low-pass step;
    /// at rest the deviations' scale is below its floor), the push decays
    /// with the average's time constant, so the taps of a second apart add
    /// up to at most `α c / (1 − e^{−1 s/τ})` of horizontal force: about 0.4°
    /// of tilt, where the unclipped taps (88 m/s² each) reach about 6°.
    #[test]
    fn taps_move_the_attitude_no_more_than_the_clip_allows() {
        let c = cfg();
        let dt = 0.01f32;
        let tau = 1.0 / (2.0 * core::f32::consts::PI * c.earth_acc_lowpass_hz);
        let alpha = 1.0 - libm::expf(-dt / tau);
        let push = alpha * CLIP_SPREADS * SPREAD_FLOOR_M_S2 / (1.0 - libm::expf(-1.0 / tau));
        let bound_deg = libm::atanf(push / 9.81).to_degrees();
        let unclipped_deg = libm::atanf(alpha * 88.3 / (1.0 - libm::expf(-1.0 / tau)) / 9.81).to_degrees();
        assert!(bound_deg < 0.1 * unclipped_deg, "the bound {bound_deg}° is meaningful against {unclipped_deg}°");
        let mut f = ImuFilter::new();
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], dt);
        let mut worst = 0.0f32;
        for k in 0..3000 {
            let acc = if k % 100 == 50 { [98.1, 0.0, 9.81] } else { [0.0, 0.0, 9.81] };
            f.update(&c, &[0.0; 3], &acc, dt);
            worst = worst.max(tilt_deg(&f.attitude()));
        }
        // The attitude follows the average through the correction's own lag,
        // so a push decays a little more slowly than the average alone: 20 %.
        assert!(worst <= 1.2 * bound_deg, "tilt {worst:.4}° from taps, the clip allows {bound_deg:.4}°");
        assert!(!f.health().unhealthy(&c), "taps are no loss of trust: {:?}", f.health());
    }

    /// An accelerometer at its range for longer than a shock says nothing:
    /// the gyro predicts (here: no rotation, so the attitude must stay level
    /// while the clamped readings point 63° off), and the health counts the
    /// time until the supervisor's limit. A short saturation is a shock.
    #[test]
    fn sustained_saturation_leaves_the_gyro_in_charge_and_is_reported() {
        let c = EstimatorConfig { accelerometer_range_m_s2: 19.62, ..cfg() };
        let dt = 0.01f32;
        let mut f = ImuFilter::new();
        for _ in 0..200 {
            f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], dt);
        }
        // Clamped at 2 g on y: the true force (30 m/s² sideways) is beyond.
        let clamped = [0.0, 19.62, 9.81];
        let mut first_unhealthy = None;
        for k in 0..200 {
            f.update(&c, &[0.0; 3], &clamped, dt);
            let h = f.health();
            assert!(h.unusable_reading, "sample {k}: a reading at the range is unusable");
            if h.unhealthy(&c) && first_unhealthy.is_none() {
                first_unhealthy = Some(k as f32 * dt);
            }
        }
        assert!(tilt_deg(&f.attitude()) < 0.05, "tilt {}° after 2 s saturated", tilt_deg(&f.attitude()));
        let t = first_unhealthy.expect("2 s of saturation is a loss of trust");
        assert!((t - c.max_untrusted_s).abs() <= 2.0 * dt, "unhealthy after {t} s, limit {} s", c.max_untrusted_s);
        // One clamped sample back at rest: a shock, trust returns with the next reading.
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], dt);
        assert!(!f.health().unusable_reading && f.health().untrusted_s == 0.0, "{:?}", f.health());
    }

    /// A register that stopped updating under a live gyro: the IMU turns
    /// 0.5 rad about x in a second while its accelerometer repeats the level
    /// reading bit for bit.
    #[test]
    fn a_stuck_accelerometer_is_left_out_and_reported() {
        let c = cfg();
        let dt = 0.01f32;
        let mut f = ImuFilter::new();
        let mut seed = 7u32;
        let mut noise = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            0.02 * ((seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5)
        };
        for _ in 0..200 {
            f.update(&c, &[0.0; 3], &[noise(), noise(), 9.81 + noise()], dt);
        }
        assert!(!f.health().unusable_reading, "a live accelerometer's noise changes every reading");
        let stuck = [0.001, -0.002, 9.81];
        let mut unusable_from = None;
        for k in 0..100 {
            f.update(&c, &[0.5, 0.0, 0.0], &stuck, dt);
            if f.health().unusable_reading && unusable_from.is_none() {
                unusable_from = Some(k as f32 * dt);
            }
        }
        let t = unusable_from.expect("a stuck accelerometer is found");
        // 0.5 rad/s about x with gravity on z: ACC_STUCK_RAD is reached in 0.2 s.
        assert!(t <= ACC_STUCK_RAD / 0.5 + 2.0 * dt, "found after {t} s");
        assert!(f.health().unhealthy(&c), "{:?}", f.health());
        assert!((tilt_deg(&f.attitude()) - 0.5f32.to_degrees()).abs() < 0.2, "the gyro's turn is kept: {}°", tilt_deg(&f.attitude()));
    }

    /// The residual is the inclination error the filter sees. A gyro that
    /// missed a 25° turn (the readings turn, the gyro reads nothing) leaves
    /// the attitude 25° off: the residual must rise to it within a few
    /// average time constants and report the IMU untrusted; as the
    /// correction brings the attitude back, trust returns. At rest it is
    /// near zero.
    #[test]
    fn the_gravity_residual_shows_an_inclination_error() {
        let c = cfg();
        let dt = 0.01f32;
        let mut f = ImuFilter::new();
        for _ in 0..1000 {
            f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], dt);
        }
        assert!(f.health().gravity_residual_rad < 1e-4 && f.health().untrusted_s == 0.0, "{:?}", f.health());
        let truth = from_rotation_vector(&[25f32.to_radians(), 0.0, 0.0]);
        let turned = rotate(&conj(&truth), &[0.0, 0.0, 9.81]);
        let (mut worst, mut unhealthy_at) = (0.0f32, None);
        for k in 0..3000 {
            f.update(&c, &[0.0; 3], &turned, dt);
            let h = f.health();
            worst = worst.max(h.gravity_residual_rad);
            if h.unhealthy(&c) && unhealthy_at.is_none() {
                unhealthy_at = Some(k as f32 * dt);
            }
        }
        // The correction already works while the average builds up, so the
        // residual never shows all of the error; enough of it to stop.
        assert!(
            worst > c.max_gravity_residual_rad && worst < 1.05 * 25f32.to_radians(),
            "residual at most {worst} rad for a 0.44 rad error"
        );
        let t = unhealthy_at.expect("a 25° error is a loss of trust");
        assert!(t < 3.0, "untrusted only after {t} s");
        let error = inclination_error_deg(&f.attitude(), &truth).to_radians();
        assert!(error < c.max_gravity_residual_rad && f.health().untrusted_s == 0.0, "error {error} rad, {:?}", f.health());
    }

    #[test]
    fn noise_and_gyro_bias_stay_bounded_by_the_accelerometer() {
        let c = cfg();
        let mut f = ImuFilter::new();
        let mut seed = 1u32;
        let mut noise = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], 0.01);
        for _ in 0..3000 {
            // 0.02 rad/s bias on x, noisy accelerometer.
            let acc = [0.2 * noise(), 0.2 * noise(), 9.81 + 0.2 * noise()];
            f.update(&c, &[0.02, 0.0, 0.0], &acc, 0.01);
        }
        // Gyro integration alone would have drifted 0.6 rad = 34°.
        assert!(tilt_deg(&f.attitude()) < 1.0, "{}", tilt_deg(&f.attitude()));
    }

    #[test]
    fn the_gyro_bias_is_learnt_at_rest_and_not_in_motion() {
        let c = cfg();
        let mut f = ImuFilter::new();
        for _ in 0..1000 {
            f.update(&c, &[0.01, -0.02, 0.005], &[0.0, 0.0, 9.81], 0.01);
        }
        let b = f.bias();
        assert!((b[0] - 0.01).abs() < 1e-3 && (b[1] + 0.02).abs() < 1e-3 && (b[2] - 0.005).abs() < 1e-3, "{b:?}");
        // Turning at 1 rad/s is not rest: the bias stays.
        for _ in 0..300 {
            f.update(&c, &[0.0, 0.0, 1.0], &[0.0, 0.0, 9.81], 0.01);
        }
        assert!((f.bias()[2] - 0.005).abs() < 1e-4);
    }

    #[test]
    fn zero_or_degenerate_readings_never_give_nan() {
        let c = cfg();
        let mut f = ImuFilter::new();
        for acc in [[0.0; 3], [f32::NAN; 3], [f32::INFINITY, 0.0, 0.0], [1e30, 1e30, 1e30]] {
            let q = f.update(&c, &[f32::NAN, 0.0, 0.0], &acc, 0.01);
            assert!(q.iter().all(|v| v.is_finite()), "{acc:?}");
        }
        f.update(&c, &[0.0; 3], &[0.0, 0.0, 9.81], 0.01);
        for (gyro, acc, dt) in [
            ([0.0; 3], [0.0; 3], 0.01),
            ([1e9, 0.0, 0.0], [0.0, 0.0, 9.81], 0.01),
            ([0.0; 3], [0.0, 0.0, 9.81], 0.0),
            ([0.0; 3], [0.0, 0.0, 9.81], f32::NAN),
        ] {
            let q = f.update(&c, &gyro, &acc, dt);
            assert!(q.iter().all(|v| v.is_finite()) && (norm4(&q) - 1.0).abs() < 1e-3, "{gyro:?} {acc:?} {dt}");
        }
        assert!(tilt_from_accelerometer(&[0.0, 0.0, -9.81]).is_some(), "upside down is a valid attitude");
    }

    #[test]
    fn removing_the_heading_by_half_angles_equals_the_atan2_construction() {
        // The definition: q(−ψ) ⊗ q with ψ = heading(q), sin and cos in f64.
        let reference = |q: &Quat| {
            let psi = heading(q) as f64;
            let h = [libm::cos(-0.5 * psi) as f32, 0.0, 0.0, libm::sin(-0.5 * psi) as f32];
            normalized(&mul(&h, q))
        };
        let mut seed = 0x9e37_79b9_u32;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f32 / u32::MAX as f32 * 2.0 - 1.0
        };
        let mut cases: heapless::Vec<Quat, 20_100> = heapless::Vec::new();
        for _ in 0..20_000 {
            cases.push(normalized(&[next(), next(), next(), next()])).unwrap();
        }
        // Headings of exactly 0, ±π/2 and ±π, and a tilt with no heading.
        for q in [
            IDENTITY,
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -1.0],
            [core::f32::consts::FRAC_1_SQRT_2, 0.0, 0.0, core::f32::consts::FRAC_1_SQRT_2],
            [0.0, 1.0, 0.0, 0.0],
            [0.9, 0.3, 0.1, 0.0],
        ] {
            cases.push(normalized(&q)).unwrap();
        }
        for q in &cases {
            let (a, b) = (without_heading(q), reference(q));
            // q and −q are one rotation.
            let d = (0..4).map(|i| (a[i] - b[i]).abs()).fold(0.0, f32::max).min((0..4).map(|i| (a[i] + b[i]).abs()).fold(0.0, f32::max));
            assert!(d < 2e-6, "{q:?}: {a:?} vs {b:?}");
            assert!(heading(&a).abs() < 1e-3, "{q:?}: heading {} left", heading(&a));
        }
    }
}

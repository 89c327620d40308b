//! Does the knee estimate drift away from the robot's knee? A gyro bias step
//! on the thigh or shank IMU (a shock, a temperature jump) turns the knee
//! estimate at the bias's rate; the accelerometer's correction takes
//! seconds to see it in walking (gravity is only told from the linear
//! accelerations over several strides), and the F/T attachment check
//! averages over `limits.ft_residual_time_constant_s`. Both let a bias of
//! 0.2 rad/s move the estimate past 0.1 rad. This check is faster because
//! it compares rates: the knee's rate from the two gyros alone against the
//! rate of the wearer's knee as the robot sees it, the link encoder less the
//! cuff's deflection.
//!
//! The cuff (eq. 1), `τ_i = K_a d + B_a ḋ` with `d = φ_r − φ_h`, gives the
//! deflection `d` from the F/T reading as a first-order low-pass of
//! `τ_i / K_a` with the time constant `B_a / K_a`; so `φ_r − d` is the
//! wearer's knee. The difference of the gyro's integral and that angle,
//! `z`, stays put while every sensor is healthy and ramps at the bias's rate
//! once one is not. It is high-passed with `estimator.knee_drift_window_s`
//! (slow model errors go; a ramp of rate `b` shows as `b · window` within a
//! few windows), and judged against `estimator.max_knee_drift_rad`: a bias
//! step `b` with `b · window` above the limit is caught when `z` has moved
//! by about the limit, whatever `b`.
//!
//! A bias the gyros have had all along is no step: the knee's gyro rate
//! less the robot's is averaged over [`BIAS_TIME_CONSTANT_S`], armed or not,
//! and that much is taken off before `z` integrates, up to four times the
//! smallest step the check exists to catch (`4 · limit / window`, 0.1 rad/s
//! with the shipped file, seven standard deviations of the knee-rate bias of
//! the simulated IMUs, 0.014 rad/s): a
//! standing bias beyond that is no gyro to steer on. Without it, the simulated
//! IMUs' biases (0.01 rad/s per axis, not all learnt at rest) stopped one
//! free-movement run and one session run of 25 each.

use super::filters::CachedPole;

/// The gyros' standing bias about the knee is averaged over this long [s]:
/// five windows, so a step of `b` still peaks at 1.34 `b` × window (at 4 s),
/// and short enough to follow what the estimator's bias learning does at
/// each standing pause (over the 25 seeds of each scenario, in-sample: the
/// healthy peak is 0.030 rad at 10 s, 0.038 rad at 30 s).
pub const BIAS_TIME_CONSTANT_S: f32 = 10.0;

/// The drift check's state: reset at every arming.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KneeDrift {
    /// The cuff's deflection `φ_r − φ_h` from the F/T reading [rad].
    deflection: f32,
    deflection_pole: CachedPole,
    /// The wearer's knee as the robot sees it and the gyros' knee rate, the
    /// previous tick [rad, rad/s].
    last_knee: Option<(f32, f32)>,
    /// The gyros' knee rate less the robot's, averaged: their standing bias [rad/s].
    bias: f32,
    bias_pole: CachedPole,
    /// The gyro's knee integral less the robot's knee, since arming [rad].
    z: f32,
    /// `z` low-passed over the window: what the high-pass removes [rad].
    slow: f32,
    window_pole: CachedPole,
}

/// What the cuff and the window are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuff {
    /// Attachment stiffness `K_a` [Nm/rad] and damping `B_a` [Nm s/rad] (eq. 1).
    pub k_a: f32,
    pub b_a: f32,
    /// The high-pass window [s] (`estimator.knee_drift_window_s`) and the
    /// limit (`estimator.max_knee_drift_rad`) [rad].
    pub window_s: f32,
    pub limit_rad: f32,
}

impl KneeDrift {
    pub const fn new() -> Self {
        Self {
            deflection: 0.0,
            deflection_pole: CachedPole::new(),
            last_knee: None,
            bias: 0.0,
            bias_pole: CachedPole::new(),
            z: 0.0,
            slow: 0.0,
            window_pole: CachedPole::new(),
        }
    }

    /// One tick: `gyro_knee_rate` the knee's rate from the thigh and shank
    /// gyros (their learnt biases removed) [rad/s], `phi_r` the link encoder
    /// [rad], `tau_i` the F/T [Nm], `dt` since the last tick [s]; `watching`
    /// while armed (disarmed, `z` starts again from zero; the bias is learnt
    /// either way). Returns the high-passed drift [rad].
    pub fn update(&mut self, cuff: &Cuff, gyro_knee_rate: f32, phi_r: f32, tau_i: f32, dt: f32, watching: bool) -> f32 {
        if !(dt.is_finite() && dt > 0.0) {
            return self.z - self.slow;
        }
        // d follows τ_i / K_a with the time constant B_a / K_a (cut-off K_a / (2π B_a)).
        let target = tau_i / cuff.k_a;
        self.deflection = if cuff.b_a > 0.0 {
            let pole = self.deflection_pole.at(cuff.k_a / (2.0 * core::f32::consts::PI * cuff.b_a), dt);
            target + pole * (self.deflection - target)
        } else {
            target
        };
        let knee = phi_r - self.deflection;
        // The gyros' rate integrated by the trapezoid rule over the tick (a
        // rectangle would leave half a tick of the knee's rate in the
        // difference: 0.0125 rad at 5 rad/s).
        let (moved, turned) = self.last_knee.map_or((0.0, 0.0), |(k, r)| (knee - k, 0.5 * (gyro_knee_rate + r) * dt));
        self.last_knee = Some((knee, gyro_knee_rate));
        let mismatch = turned - moved;
        if !mismatch.is_finite() {
            (self.z, self.slow) = (0.0, 0.0);
            return 0.0;
        }
        let pole = self.bias_pole.at(1.0 / (2.0 * core::f32::consts::PI * BIAS_TIME_CONSTANT_S), dt);
        let most = 4.0 * cuff.limit_rad / cuff.window_s; // the most a standing bias may be
                                                         // max and min, not clamp: clamp panics with its bounds formatted, which links float formatting into the firmware.
        self.bias = (mismatch / dt + pole * (self.bias - mismatch / dt)).max(-most).min(most);
        if !watching {
            (self.z, self.slow) = (0.0, 0.0);
            return 0.0;
        }
        self.z += mismatch - self.bias * dt;
        let pole = self.window_pole.at(1.0 / (2.0 * core::f32::consts::PI * cuff.window_s), dt);
        self.slow = self.z + pole * (self.slow - self.z);
        self.z - self.slow
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;

    const CUFF: Cuff = Cuff { k_a: 200.0, b_a: 10.0, window_s: 2.0, limit_rad: 0.05 };
    const DT: f32 = 0.005;

    /// The wearer's knee swings (0.5 rad at a 3 s period), the cuff passes a
    /// torque that deflects it by eq. 1 (0.02 rad at 1 Hz), the gyros read
    /// the knee's rate plus `standing` always and plus `step` from `step_at`
    /// on: the drift over `seconds`, armed from the start.
    fn walk(standing: f32, step: f32, step_at: f32, seconds: f32) -> std::vec::Vec<f32> {
        let mut check = KneeDrift::new();
        let mut out = std::vec::Vec::new();
        for k in 0..(seconds / DT) as usize {
            let t = k as f32 * DT;
            let w = 2.0 * core::f32::consts::PI;
            let (knee, rate) = (0.5 * libm::sinf(w * t / 3.0), 0.5 * w / 3.0 * libm::cosf(w * t / 3.0));
            let (d, dd) = (0.02 * libm::sinf(w * t), 0.02 * w * libm::cosf(w * t));
            let tau_i = CUFF.k_a * d + CUFF.b_a * dd;
            let b = standing + if t >= step_at { step } else { 0.0 };
            out.push(check.update(&CUFF, rate + b, knee + d, tau_i, DT, true));
        }
        out
    }

    fn worst(v: &[f32]) -> f32 {
        v.iter().fold(0.0f32, |m, x| m.max(x.abs()))
    }

    #[test]
    fn a_healthy_knee_does_not_drift() {
        // What is left is the integration's and the deflection's discretisation.
        let w = worst(&walk(0.0, 0.0, 0.0, 20.0));
        assert!(w < 2e-3, "{w} rad");
    }

    /// Oracle: the mismatch rate is a step of b; its average follows as
    /// b (1 − e^{−t/T}); the rest, b e^{−t/T}, integrated and high-passed
    /// with time constant W, is b (e^{−t/T} − e^{−t/W}) / (1/W − 1/T).
    /// Checked while the average stays below its clamp (limit / W).
    #[test]
    fn a_bias_step_shows_as_the_high_passed_ramp() {
        let (w, tau) = (CUFF.window_s, BIAS_TIME_CONSTANT_S);
        for bias in [0.05f32, 0.2] {
            let drift = walk(0.0, bias, 5.0, 8.0);
            for (k, &h) in drift.iter().enumerate().skip(1100).step_by(50) {
                let t = k as f32 * DT - 5.0;
                let expected = bias * (libm::expf(-t / tau) - libm::expf(-t / w)) / (1.0 / w - 1.0 / tau);
                assert!((h - expected).abs() < 2e-3 + 0.02 * expected, "bias {bias}, {t} s after: {h} vs {expected}");
            }
            // Caught when the drift has reached the limit: within about limit / bias.
            let caught = drift.iter().position(|h| h.abs() > CUFF.limit_rad).expect("caught") as f32 * DT - 5.0;
            assert!(caught < 1.5 * CUFF.limit_rad / bias + 0.1, "bias {bias}: caught after {caught} s");
        }
    }

    /// A bias the gyros had all along, below the clamp, is learnt and does
    /// not trip the check; the same size of bias as a step does.
    #[test]
    fn a_standing_bias_is_learnt_and_a_step_is_not() {
        let standing = 0.8 * CUFF.limit_rad / CUFF.window_s;
        let learnt = walk(standing, 0.0, 0.0, 200.0);
        let late = worst(&learnt[(100.0 / DT) as usize..]);
        assert!(late < 0.1 * CUFF.limit_rad, "{late}");
        assert!(worst(&walk(0.0, 0.1, 100.0, 110.0)) > CUFF.limit_rad);
    }

    /// A standing bias beyond the most the check takes off stays in the
    /// drift: 0.2 rad/s less the 0.1 rad/s taken off, times the window.
    #[test]
    fn a_standing_bias_beyond_the_clamp_is_not_learnt_away() {
        let most = 4.0 * CUFF.limit_rad / CUFF.window_s;
        let drift = walk(2.0 * most, 0.0, 0.0, 200.0);
        let late = &drift[(100.0 / DT) as usize..];
        let expected = (2.0 * most - most) * CUFF.window_s;
        assert!(late.iter().all(|h| (h - expected).abs() < 0.1 * expected), "{} vs {expected}", worst(late));
    }

    /// A tick with no usable period changes nothing: the last drift again.
    #[test]
    fn a_tick_without_a_period_repeats_the_last_drift() {
        let mut check = KneeDrift::new();
        let mut last = 0.0;
        for _ in 0..300 {
            last = check.update(&CUFF, 0.3, 0.0, 0.0, DT, true);
        }
        assert!(last > 0.1, "{last}");
        let twin = check;
        for dt in [0.0, -DT, f32::NAN] {
            assert_eq!(check.update(&CUFF, 0.3, 0.0, 0.0, dt, true), last);
        }
        // Nor does it change the state: the next tick is the twin's.
        assert_eq!(check, twin);
    }

    #[test]
    fn disarmed_it_starts_from_zero() {
        let mut check = KneeDrift::new();
        for k in 0..400 {
            check.update(&CUFF, 0.3, 0.0, 0.0, DT, k < 200);
        }
        assert_eq!(check.update(&CUFF, 0.3, 0.0, 0.0, DT, false), 0.0);
        assert!(check.update(&CUFF, 0.3, 0.0, 0.0, DT, true) > 0.0);
    }
}

//! Is the F/T sensor telling the truth? Two checks of its reading τ_i, each
//! against a model that does not use it.
//!
//! - The robot's link (eq. 4): `J_r φ̈_r + B_r φ̇_r = τ_r − τ_i + τ_hang,r`,
//!   so the link's own sensors (the SEA torque from the encoders, the link's
//!   velocity and acceleration, gravity on the link from the thigh IMU) say
//!   what τ_i is. Their difference from the reading is low-passed and
//!   judged in absolute terms, from the first sample on, disarmed or not:
//!   an offset present at arming, a drift, a dead sensor that reads about
//!   zero while the wearer pushes (its mean square then grows with τ_i).
//! - The attachment (eq. 1): `τ_i = K_a(φ_r − φ̂_h) + B_a(φ̇_r − φ̂̇_h)` with
//!   the IMU estimate of the knee. Its bias (the estimate's offset times K_a)
//!   is unknown, so only a change since arming is judged: a cuff that
//!   loosens, an estimate that breaks.

use crate::core::filters::FilteredDerivative;
use crate::core::gains::CheckedGains;

/// What the checks have seen so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceTorqueCheck {
    link_acceleration: FilteredDerivative,
    /// The reading less the link model's terms other than its inertia,
    /// through the low-pass of the acceleration's derivative, so that every
    /// term of the comparison has that filter's lag.
    reading_less_rest: f32,
    /// The link model's residual, low-passed: mean (with
    /// `limits.ft_residual_time_constant_s`) and mean square (with a sixth of
    /// it: a dead sensor must be told within seconds) [Nm, Nm²].
    link_mean: f32,
    link_mean_square: f32,
    /// The attachment model's residual, low-passed, and its value at arming [Nm].
    attachment: f32,
    attachment_at_arming: f32,
    primed: bool,
}

/// One tick's view of the checks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceTorqueResiduals {
    /// F/T minus the link model, low-passed, and its mean square [Nm, Nm²]
    /// (the check compares squares: no square root in the tick).
    pub link_mean: f32,
    pub link_mean_square: f32,
    /// F/T minus the attachment model, low-passed, less its value at arming [Nm].
    pub attachment: f32,
}

/// The link's state the link model needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkState {
    /// SEA torque from the encoders [Nm].
    pub tau_r: f32,
    /// Link velocity [rad/s].
    pub dphi_r: f32,
    /// What gravity and the thigh's rotation put on the link
    /// ([`crate::core::normative::hanging_torque`]) [Nm].
    pub hanging: f32,
}

impl ForceTorqueCheck {
    pub const fn new() -> Self {
        Self {
            link_acceleration: FilteredDerivative::new(),
            reading_less_rest: 0.0,
            link_mean: 0.0,
            link_mean_square: 0.0,
            attachment: 0.0,
            attachment_at_arming: 0.0,
            primed: false,
        }
    }

    /// One tick: `sensed` once every sensor the checks read has sent (the
    /// models of missing samples mean nothing); the F/T reading `tau_i`; the
    /// link's state; the attachment model's `tau_i_attachment`; `disarmed`
    /// while the leg is ready (the attachment residual's reference is taken
    /// then). The link model is eq. (4) solved for τ_i,
    /// `τ_r + τ_hang,r − J_r φ̈_r − B_r φ̇_r`; the reading and the model's
    /// other terms go through the first-order low-pass the acceleration's
    /// derivative needs (`outer.derivative_cutoff_hz`), so that the
    /// comparison does not see that filter's lag. A sample whose residual
    /// is not finite leaves every filter as it was: one bad sample must not
    /// poison them (the supervisor stops on it).
    pub fn update(
        &mut self,
        g: &CheckedGains,
        sensed: bool,
        tau_i: f32,
        link: &LinkState,
        tau_i_attachment: f32,
        disarmed: bool,
    ) -> ForceTorqueResiduals {
        if sensed {
            let pole = g.derived().derivative_pole;
            let mut derivative = self.link_acceleration;
            let accel = derivative.update(link.dphi_r, pole, g.ts_s);
            let r = &g.robot;
            let less_rest = tau_i - (link.tau_r + link.hanging - r.b_r * link.dphi_r);
            let filtered = if self.primed { pole * self.reading_less_rest + (1.0 - pole) * less_rest } else { less_rest };
            // Clamped to twice the τ_i limit (a reading beyond it stops the
            // robot by itself), so one absurd sample does not hold the
            // low-passes far off for seconds.
            let span = 2.0 * g.limits.max_tau_i_nm;
            let (residual, attachment) = (filtered + r.j_r * accel, tau_i - tau_i_attachment);
            if (residual + attachment).is_finite() {
                let (residual, attachment) = (residual.max(-span).min(span), attachment.max(-span).min(span));
                self.link_acceleration = derivative;
                self.reading_less_rest = filtered;
                if !self.primed {
                    // From the first sample: an offset present at the start shows
                    // at once (a transient of the start holds the leg back until
                    // it has decayed, never the other way round).
                    (self.link_mean, self.link_mean_square, self.attachment) = (residual, residual * residual, attachment);
                    self.primed = true;
                }
                let alpha = g.derived().ft_residual_alpha;
                self.link_mean += alpha * (residual - self.link_mean);
                self.link_mean_square += g.derived().ft_rms_alpha * (residual * residual - self.link_mean_square);
                self.attachment += alpha * (attachment - self.attachment);
            }
        }
        if disarmed {
            self.attachment_at_arming = self.attachment;
        }
        ForceTorqueResiduals {
            link_mean: self.link_mean,
            link_mean_square: self.link_mean_square,
            attachment: self.attachment - self.attachment_at_arming,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> CheckedGains {
        crate::core::paper()
    }

    /// The link at `phi_r`, still, the thigh hanging straight down: the
    /// link's weight about the knee is `−m_r g d_r sin φ_r` (a pendulum at rest).
    fn still(tau_r: f32, phi_r: f32) -> LinkState {
        let r = &gains().robot;
        LinkState { tau_r, dphi_r: 0.0, hanging: -r.m_r * 9.80665 * r.d_r * libm::sinf(phi_r) }
    }

    #[test]
    fn a_still_link_says_tau_i_is_the_spring_less_its_weight_and_an_offset_shows_in_full() {
        // Oracle: a pendulum at rest below the knee, eq. (4) with no motion:
        // τ_i = τ_r − m_r g d_r sin φ_r (the link's weight about the knee).
        let g = gains();
        let (tau_r, phi) = (3.0f32, 0.4f32);
        let weight = g.robot.m_r * 9.80665 * g.robot.d_r * libm::sinf(phi);
        for offset in [0.0f32, 2.5, -7.0] {
            let mut c = ForceTorqueCheck::new();
            let mut r = ForceTorqueResiduals::default();
            for _ in 0..2000 {
                r = c.update(&g, true, tau_r - weight + offset, &still(tau_r, phi), 0.0, false);
            }
            assert!((r.link_mean - offset).abs() < 1e-3, "offset {offset}: mean {}", r.link_mean);
            assert!((libm::sqrtf(r.link_mean_square) - offset.abs()).abs() < 1e-3, "offset {offset}: mean square {}", r.link_mean_square);
        }
    }

    #[test]
    fn an_offset_that_appears_shows_through_a_first_order_low_pass_of_the_time_constant() {
        let g = gains();
        let tau_s = g.limits.ft_residual_time_constant_s;
        let mut c = ForceTorqueCheck::new();
        for _ in 0..400 {
            c.update(&g, true, 1.0, &still(1.0, 0.0), 0.0, false);
        }
        let ticks = (tau_s / g.ts_s).round() as usize;
        let mut r = ForceTorqueResiduals::default();
        for _ in 0..ticks {
            r = c.update(&g, true, 1.0 + 4.0, &still(1.0, 0.0), 0.0, false);
        }
        // A step of 4 Nm through 1 − e^(−t/τ) after one τ (the reading's own
        // derivative-matching low-pass adds a few ms).
        let expected = 4.0 * (1.0 - libm::expf(-1.0));
        assert!((r.link_mean - expected).abs() < 0.05, "{} vs {expected}", r.link_mean);
    }

    #[test]
    fn a_dead_sensor_shows_as_the_rms_of_what_the_wearer_pushes() {
        // The wearer pushes against a still link, 6 Nm at 0.5 Hz through the
        // spring; the F/T reads zero. The residual is the push, slowed by the
        // derivative-matching low-pass (gain 1 at 0.5 Hz): over whole
        // periods its mean square is the push's, 6²/2.
        let g = gains();
        let mut c = ForceTorqueCheck::new();
        let (mut sum, mut n) = (0.0f32, 0);
        for k in 0..4000 {
            let t = k as f32 * g.ts_s;
            let push = 6.0 * libm::sinf(2.0 * core::f32::consts::PI * 0.5 * t);
            let r = c.update(&g, true, 0.0, &still(push, 0.0), 0.0, false);
            if k >= 2000 {
                (sum, n) = (sum + r.link_mean_square, n + 1);
            }
        }
        let expected = 36.0 / 2.0;
        assert!((sum / n as f32 - expected).abs() < 0.5, "{} vs {expected}", sum / n as f32);
    }

    #[test]
    fn one_non_finite_sample_leaves_the_checks_as_they_were() {
        let g = gains();
        let mut c = ForceTorqueCheck::new();
        for _ in 0..100 {
            c.update(&g, true, 1.0, &still(1.0, 0.0), 0.0, false);
        }
        let before = c;
        for bad in [f32::NAN, f32::INFINITY, f32::MAX] {
            c.update(&g, true, 1.0, &LinkState { dphi_r: bad, ..still(1.0, 0.0) }, 0.0, false);
        }
        assert_eq!(c.link_mean, before.link_mean);
        let r = c.update(&g, true, 1.0, &still(1.0, 0.0), 0.0, false);
        assert!(r.link_mean.is_finite() && r.link_mean.abs() < 1e-3 && r.link_mean_square < 1e-6, "{r:?}");
    }

    #[test]
    fn the_attachment_residual_counts_from_its_value_while_disarmed() {
        let g = gains();
        let mut c = ForceTorqueCheck::new();
        for _ in 0..100 {
            c.update(&g, true, 1.0, &still(1.0, 0.0), 1.0 - 3.0, true);
        }
        let r = c.update(&g, true, 1.0, &still(1.0, 0.0), 1.0 - 3.0, false);
        assert!(r.attachment.abs() < 1e-3, "the estimate's bias at arming is no residual: {}", r.attachment);
    }
}

//! The filters the tick's parts share (the controller, the estimator, the
//! gait detector, the F/T and knee drift checks): a filtered derivative, a
//! three-point backward difference, a first-order low-pass's pole and its
//! cache.

/// First-order low-pass filtered backward difference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilteredDerivative {
    last: Option<f32>,
    value: f32,
}

impl FilteredDerivative {
    pub const fn new() -> Self {
        Self { last: None, value: 0.0 }
    }

    /// Update with sample `x`; `alpha = exp(−2π f_c T_s)`. A non-finite
    /// sample, or one that would make the derivative non-finite, is skipped:
    /// before, one NaN velocity stayed in the filter for good (the
    /// supervisor stops on the sample; the leg could then never run again).
    pub fn update(&mut self, x: f32, alpha: f32, ts: f32) -> f32 {
        let value = match self.last {
            Some(last) => alpha * self.value + (1.0 - alpha) * ((x - last) / ts),
            None => self.value,
        };
        if x.is_finite() && value.is_finite() {
            (self.last, self.value) = (Some(x), value);
        }
        self.value
    }

    pub fn value(&self) -> f32 {
        self.value
    }
}

/// Smoothing factor of a first-order low-pass at `cutoff_hz` sampled every `ts`.
pub fn lowpass_alpha(cutoff_hz: f32, ts: f32) -> f32 {
    libm::expf(-2.0 * core::f32::consts::PI * cutoff_hz * ts)
}

/// [`lowpass_alpha`] remembered for the last (cutoff, interval): a filter
/// sees the same sample interval tick after tick, so `expf` (f64 inside
/// libm, software on a Cortex-M) runs when the interval changes, not every
/// sample. The same bits as calling it each time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CachedPole {
    last: Option<(f32, f32, f32)>,
}

impl CachedPole {
    pub const fn new() -> Self {
        Self { last: None }
    }

    pub fn at(&mut self, cutoff_hz: f32, ts: f32) -> f32 {
        match self.last {
            Some((f, t, pole)) if f == cutoff_hz && t == ts => pole,
            _ => {
                let pole = lowpass_alpha(cutoff_hz, ts);
                self.last = Some((cutoff_hz, ts, pole));
                pole
            }
        }
    }
}

/// Three-point backward difference `(3x_n − 4x_{n−1} + x_{n−2}) / (2 T_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BackwardDifference {
    history: [f32; 2],
    count: u8,
}

impl BackwardDifference {
    pub const fn new() -> Self {
        Self { history: [0.0; 2], count: 0 }
    }

    pub fn update(&mut self, x: f32, ts: f32) -> f32 {
        let out = match self.count {
            0 => 0.0,
            1 => (x - self.history[0]) / ts,
            _ => (3.0 * x - 4.0 * self.history[0] + self.history[1]) / (2.0 * ts),
        };
        self.history = [x, self.history[0]];
        self.count = self.count.saturating_add(1).min(2);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filtered_derivative_of_a_ramp_converges_to_its_slope() {
        let mut d = FilteredDerivative::default();
        let alpha = lowpass_alpha(15.0, 0.005);
        let mut v = 0.0;
        for k in 0..200 {
            v = d.update(3.0 * k as f32 * 0.005, alpha, 0.005);
        }
        assert!((v - 3.0).abs() < 1e-3, "{v}");
    }

    #[test]
    fn backward_difference_is_exact_on_a_parabola() {
        let mut d = BackwardDifference::default();
        let ts = 0.005;
        let mut last = 0.0;
        for n in 0..10 {
            let t = n as f32 * ts;
            last = d.update(3.0 * t * t, ts);
        }
        // d/dt 3t² = 6t at t = 9 ts; the 3-point formula is exact for parabolas.
        assert!((last - 6.0 * 9.0 * ts).abs() < 1e-3, "{last}");
    }

    #[test]
    fn the_cached_pole_is_the_pole_of_each_interval() {
        let mut c = CachedPole::new();
        for (f, ts) in [(15.0, 0.005), (15.0, 0.005), (15.0, 0.01), (40.0, 0.01)] {
            assert_eq!(c.at(f, ts).to_bits(), lowpass_alpha(f, ts).to_bits());
        }
    }
}

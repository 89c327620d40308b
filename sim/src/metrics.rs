//! The paper's per-phase statistics (Table II) and the other figures a
//! transparency run is judged by, accumulated online.

/// Running mean and variance (Welford), peak magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stat {
    pub n: u64,
    mean: f64,
    m2: f64,
    sum_sq: f64,
    pub peak: f64,
}

impl Stat {
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        self.sum_sq += x * x;
        self.peak = self.peak.max(x.abs());
    }

    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Population standard deviation.
    pub fn std(&self) -> f64 {
        if self.n > 0 {
            (self.m2 / self.n as f64).sqrt()
        } else {
            0.0
        }
    }

    pub fn rms(&self) -> f64 {
        if self.n > 0 {
            (self.sum_sq / self.n as f64).sqrt()
        } else {
            0.0
        }
    }
}

/// One phase's row of Table II.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseStats {
    /// Interaction torque τ_i [Nm].
    pub tau_i: Stat,
    /// Misalignment Δφ = φ_r − φ_h [rad].
    pub dphi: Stat,
}

/// Everything measured over one run (after the warm-up).
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Per true mode.
    pub phases: Vec<PhaseStats>,
    /// τ_i over the whole run.
    pub tau_i: Stat,
    /// Knee-angle error of the estimator (estimate − true φ_h) [rad].
    pub knee_error: Stat,
    /// Samples whose mode used by the controller equals the true mode.
    pub phase_agreement: Stat,
    /// Motor command [rad/s].
    pub command: Stat,
    /// Spring torque τ_r [Nm].
    pub tau_r: Stat,
}

impl Metrics {
    pub fn new(modes: usize) -> Self {
        Self {
            phases: vec![PhaseStats::default(); modes],
            tau_i: Stat::default(),
            knee_error: Stat::default(),
            phase_agreement: Stat::default(),
            command: Stat::default(),
            tau_r: Stat::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_matches_the_two_pass_formulas() {
        let xs = [1.5, -2.0, 0.25, 7.0, 3.0];
        let mut s = Stat::default();
        xs.iter().for_each(|&x| s.push(x));
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 5.0;
        assert!((s.mean() - mean).abs() < 1e-12 && (s.std() - var.sqrt()).abs() < 1e-12);
        assert!((s.rms() - (xs.iter().map(|x| x * x).sum::<f64>() / 5.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.peak, 7.0);
    }
}

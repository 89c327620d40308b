//! The wearer's intended motion for the paper's two experiments (Sec. IV):
//! treadmill gait at 2 km/h from the normative curves of [`crate::human`],
//! and free sagittal movements with a random mode sequence.

use crate::human;
use crate::rng::Rng;
use exo_runtime::core::normative::SpeedClass;

/// The paper's gait: 2 km/h, the VerySlow class of Schwartz 2008, at about
/// 0.71 strides/s (0.56 m/s with a 0.78 m stride): a 1.4 s cycle. For the
/// detector's calibration trial; a run walks its artifact's `gait_demand`.
pub const PAPER_STRIDE_S: f64 = exo_runtime::core::normative::REFERENCE_STRIDE.1;

/// Amplitude of the pelvis's rotation about the vertical in gait [rad].
pub const PELVIS_YAW_RAD: f64 = 0.07;

/// What the wearer does at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionSample {
    /// Intended knee flexion, its rate and acceleration [rad, rad/s, rad/s²].
    pub knee: [f64; 3],
    /// Hip flexion, its rate and acceleration (moves the thigh and its IMU).
    pub hip: [f64; 3],
    /// Ankle dorsiflexion and its rate (moves the foot IMU).
    pub ankle: [f64; 2],
    /// The true Markov mode (gait: the sub-phase of the cycle).
    pub mode: usize,
    /// The pelvis's rate about the vertical [rad/s] (out-of-plane motion the
    /// IMUs see and the estimator must remove with the heading).
    pub pelvis_yaw_rate: f64,
    /// Hip adduction (the leg's roll about the forward axis) and its rate
    /// [rad, rad/s]: out-of-plane motion the knee's swing–twist must ignore.
    pub hip_adduction: [f64; 2],
}

/// Gait: strides of `period` ± `variability` (1σ, relative) of a speed
/// class, phases from the cycle.
#[derive(Debug, Clone)]
pub struct Gait {
    rng: Rng,
    class: SpeedClass,
    mean_period: f64,
    variability: f64,
    stride_start: f64,
    period: f64,
    adduction_rad: f64,
}

/// Where in the cycle the hip is most adducted: loading response, about
/// 15 % (Perry & Burnfield, Gait Analysis, 2nd ed., 2010: ~5° of adduction
/// there, ~5° of abduction in swing).
const PEAK_ADDUCTION_CYCLE: f64 = 0.15;

impl Gait {
    pub fn new(rng: Rng, class: SpeedClass, mean_period: f64, variability: f64) -> Self {
        Self { rng, class, mean_period, variability, stride_start: 0.0, period: mean_period, adduction_rad: 0.0 }
    }

    /// The hip ad/abducts by ± `amplitude` [rad] once per stride (0: planar gait).
    pub fn with_hip_adduction(mut self, amplitude: f64) -> Self {
        self.adduction_rad = amplitude;
        self
    }

    /// The current stride's start (its heel strike) [s] and period [s], as of the last [`Gait::sample`].
    pub fn stride(&self) -> (f64, f64) {
        (self.stride_start, self.period)
    }

    pub fn sample(&mut self, t: f64) -> MotionSample {
        while t >= self.stride_start + self.period {
            self.stride_start += self.period;
            let z = self.rng.normal().clamp(-3.0, 3.0);
            self.period = self.mean_period * (1.0 + self.variability * z);
        }
        let (x, p) = ((t - self.stride_start) / self.period, self.period);
        let c = self.class;
        let ankle = c.ankle().at(x, p);
        // Pelvic rotation in walking: about ±4° once per stride (Perry &
        // Burnfield, Gait Analysis, 2nd ed., 2010), here ±0.07 rad.
        let yaw_rate = PELVIS_YAW_RAD * 2.0 * std::f64::consts::PI / p * (2.0 * std::f64::consts::PI * x).cos();
        MotionSample {
            knee: c.knee().at(x, p),
            hip: c.hip().at(x, p),
            ankle: [ankle[0], ankle[1]],
            mode: c.events().phase(x),
            pelvis_yaw_rate: yaw_rate,
            hip_adduction: {
                let w = 2.0 * std::f64::consts::PI;
                let phase = w * (x - PEAK_ADDUCTION_CYCLE);
                [self.adduction_rad * phase.cos(), -self.adduction_rad * phase.sin() * w / p]
            },
        }
    }
}

/// A labelled trial of the gait protocol for the foot IMU: its sagittal
/// rate (sensor sign, negative in swing) plus white noise of `noise` rad/s,
/// and the true phase, every `dt` for `seconds`. For calibrating and
/// scoring the gait detector.
pub fn labelled_foot_rate(seed: u64, seconds: f64, dt: f64, variability: f64, noise: f64) -> (Vec<f32>, Vec<usize>) {
    let mut rng = Rng::new(seed);
    let mut gait = Gait::new(rng.fork(), human::PAPER_CLASS, PAPER_STRIDE_S, variability);
    let n = (seconds / dt).round() as usize;
    let mut rates = Vec::with_capacity(n);
    let mut phases = Vec::with_capacity(n);
    for k in 0..n {
        let m = gait.sample(k as f64 * dt);
        // Foot angle = −hip + knee − ankle (see sensors.rs), so its rate:
        rates.push((-m.hip[1] + m.knee[1] - m.ankle[1] + noise * rng.normal()) as f32);
        phases.push(m.mode);
    }
    (rates, phases)
}

/// Free movements, standing on the other leg (thigh vertical): the knee
/// swings about 0.7 rad as a sum of sinusoids of random frequency
/// (0.1–0.8 Hz) and phase, scaled so that the sum of the components' peak
/// rates is `max_rate` (1.57 rad/s, the joint speed the paper compares
/// with) and their amplitudes stay within 0.6 rad. The shank therefore never
/// pitches past 90°, where the estimator's heading removal is degenerate
/// (a seated posture with the thigh horizontal gave a 0.6 rad knee error).
/// The mode jumps each control tick with the artifact's chain.
#[derive(Debug, Clone)]
pub struct Free {
    rng: Rng,
    components: [(f64, f64, f64); 4],
    chain: Vec<Vec<f64>>,
    mode: usize,
}

impl Free {
    pub fn new(mut rng: Rng, max_rate: f64, chain: Vec<Vec<f64>>) -> Self {
        let mut components = [(0.0, 0.0, 0.0); 4];
        for c in components.iter_mut() {
            let f = 0.1 + 0.7 * rng.uniform();
            *c = (1.0, f, 2.0 * std::f64::consts::PI * rng.uniform());
        }
        let rate: f64 = components.iter().map(|c| 2.0 * std::f64::consts::PI * c.1).sum();
        let amplitude = (max_rate / rate).min(0.6 / components.len() as f64);
        for c in components.iter_mut() {
            c.0 = amplitude;
        }
        Self { rng, components, chain, mode: 0 }
    }

    pub fn sample(&mut self, t: f64) -> MotionSample {
        let mut knee = [FREE_KNEE_CENTRE, 0.0, 0.0];
        for &(a, f, ph) in &self.components {
            let w = 2.0 * std::f64::consts::PI * f;
            knee[0] += a * (w * t + ph).sin();
            knee[1] += a * w * (w * t + ph).cos();
            knee[2] -= a * w * w * (w * t + ph).sin();
        }
        let current = self.mode;
        // Jump for the next tick (θ_{k+1} drawn from row θ_k of the chain).
        let u = self.rng.uniform();
        let mut acc = 0.0;
        for (b, p) in self.chain[self.mode].iter().enumerate() {
            acc += p;
            if u < acc {
                self.mode = b;
                break;
            }
        }
        MotionSample {
            knee,
            hip: [FREE_HIP_FLEXION, 0.0, 0.0],
            ankle: [0.0, 0.0],
            mode: current,
            pelvis_yaw_rate: 0.0,
            hip_adduction: [0.0; 2],
        }
    }
}

/// Hip flexion during free movements [rad].
pub const FREE_HIP_FLEXION: f64 = 0.0;
/// Centre of the free knee swing [rad].
pub const FREE_KNEE_CENTRE: f64 = 0.7;

/// Either experiment, or a scenario of a whole walk.
#[derive(Debug, Clone)]
pub enum Motion {
    Gait(Gait),
    Free(Free),
    Scenario(Box<crate::scenario::Scenario>),
}

impl Motion {
    pub fn sample(&mut self, t: f64) -> MotionSample {
        match self {
            Motion::Gait(g) => g.sample(t),
            Motion::Free(f) => f.sample(t),
            Motion::Scenario(s) => s.sample(t),
        }
    }

    /// The wearer standing still in the motion's first posture.
    pub fn standing(&mut self) -> MotionSample {
        let m = self.sample(0.0);
        MotionSample {
            knee: [m.knee[0], 0.0, 0.0],
            hip: [m.hip[0], 0.0, 0.0],
            ankle: [m.ankle[0], 0.0],
            mode: m.mode,
            pelvis_yaw_rate: 0.0,
            hip_adduction: [m.hip_adduction[0], 0.0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_motion_respects_its_rate_bound_and_visits_every_mode_uniformly() {
        let chain = vec![vec![0.2; 5]; 5];
        let mut f = Free::new(Rng::new(5), 1.57, chain);
        let mut visits = [0usize; 5];
        let n = 100_000;
        for k in 0..n {
            let s = f.sample(k as f64 * 0.005);
            assert!(s.knee[1].abs() <= 1.57 + 1e-9);
            assert!((0.1..=1.3).contains(&s.knee[0]));
            visits[s.mode] += 1;
        }
        for v in visits {
            assert!((v as f64 / n as f64 - 0.2).abs() < 0.01, "{visits:?}");
        }
    }

    #[test]
    fn gait_strides_vary_around_the_mean_period_and_phases_run_in_order() {
        let mut g = Gait::new(Rng::new(2), human::PAPER_CLASS, 1.4, 0.03);
        let mut heel_strikes = Vec::new();
        let mut last = 4;
        for k in 0..(60.0 / 0.005) as usize {
            let t = k as f64 * 0.005;
            let s = g.sample(t);
            if s.mode == 0 && last == 4 {
                heel_strikes.push(t);
            }
            assert!(s.mode == last || s.mode == (last + 1) % 5, "{last} → {}", s.mode);
            last = s.mode;
        }
        let periods: Vec<f64> = heel_strikes.windows(2).map(|w| w[1] - w[0]).collect();
        let mean = periods.iter().sum::<f64>() / periods.len() as f64;
        assert!((mean - 1.4).abs() < 0.03, "mean stride {mean}");
        assert!(periods.iter().any(|&p| (p - 1.4).abs() > 0.01), "strides must vary");
    }
}

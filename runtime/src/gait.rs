//! Gait sub-phase detection (Sec. II-C, Algorithm 2): LR, MSt, TSt, ISW, TSW,
//! in the order of the artifact's modes.
//!
//! Two variants, chosen by the artifact:
//! - [`GaitVariant::Paper`]: Algorithm 2 as printed, on the ankle angular
//!   acceleration with thresholds R1 > R2 ("both samples in {−R1}" read as
//!   both at or below −R1).
//! - [`GaitVariant::Robust`] (default): events from the foot's sagittal
//!   angular velocity, which is large and unambiguous in swing — toe off when
//!   it falls below `toe_off_gyro_rad_s`, mid-swing at its extremum, heel
//!   strike at the zero crossing that ends swing (the method of Rampp et al.
//!   and gaitmap) — and the stance split into LR / MSt / TSt at 10 % and 30 %
//!   of the gait cycle (Perry), timed from the last strides' durations.
//!
//! Both keep a minimum dwell per phase and report a phase held longer than
//! `stuck_timeout_s` to the supervisor.

use crate::artifact::{GaitConfig, GaitVariant};

/// A gait sub-phase; its index is the Markov mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    LoadingResponse = 0,
    MidStance = 1,
    TerminalStance = 2,
    InitialSwing = 3,
    TerminalSwing = 4,
}

impl Phase {
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One sample for the detector.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GaitSample {
    /// Ankle angular acceleration [rad/s²] (Algorithm 1's output).
    pub ankle_acceleration: f32,
    /// Foot sagittal angular velocity [rad/s], negative in swing.
    pub foot_rate: f32,
}

/// What the detector says after a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitOutput {
    pub phase: Phase,
    /// The phase has been held longer than the stuck timeout.
    pub stuck: bool,
    /// A heel strike was detected at this sample.
    pub heel_strike: bool,
    /// A toe off was detected at this sample.
    pub toe_off: bool,
}

/// Fractions of the gait cycle (Perry): LR ends at 10 %, MSt at 30 %; with
/// stance at about 60 %, the stance boundaries as fractions of stance time.
const LR_END_OF_STANCE: f32 = 10.0 / 60.0;
const MST_END_OF_STANCE: f32 = 30.0 / 60.0;

/// The gait-phase detector of one leg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitDetector {
    phase: Phase,
    /// Time in the current phase [s].
    in_phase_s: f32,
    /// Algorithm 2's state.
    previous_acc: Option<f32>,
    omega: u8,
    /// Robust variant's state.
    swing_armed: bool,
    swing_peak: f32,
    since_heel_strike_s: f32,
    stance_s: f32,
    acc_lp: f32,
    primed: bool,
}

impl Default for GaitDetector {
    fn default() -> Self {
        Self::new()
    }
}

impl GaitDetector {
    pub const fn new() -> Self {
        Self {
            phase: Phase::LoadingResponse,
            in_phase_s: 0.0,
            previous_acc: None,
            omega: 0,
            swing_armed: false,
            swing_peak: 0.0,
            since_heel_strike_s: 0.0,
            // A typical stance at 2 km/h until the first stride is measured.
            stance_s: 0.9,
            acc_lp: 0.0,
            primed: false,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// One sample `dt` after the previous one. Non-finite samples are ignored
    /// (the phase holds, and the stuck timer keeps running).
    pub fn update(&mut self, cfg: &GaitConfig, s: &GaitSample, dt: f32) -> GaitOutput {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        self.in_phase_s += dt;
        self.since_heel_strike_s += dt;
        let mut out = GaitOutput { phase: self.phase, stuck: false, heel_strike: false, toe_off: false };
        if s.ankle_acceleration.is_finite() && s.foot_rate.is_finite() {
            let proposed = match cfg.variant {
                GaitVariant::Paper => self.paper(cfg, s.ankle_acceleration),
                GaitVariant::Robust => self.robust(cfg, s, dt),
            };
            if let Some(next) = proposed {
                if self.in_phase_s >= cfg.min_dwell_s {
                    self.enter(next, &mut out);
                }
            }
        }
        out.phase = self.phase;
        out.stuck = self.in_phase_s > cfg.stuck_timeout_s;
        out
    }

    /// Take a proposed transition; the events' side effects happen only
    /// here, so a transition blocked by the dwell is proposed again later.
    fn enter(&mut self, phase: Phase, out: &mut GaitOutput) {
        if phase == self.phase {
            return;
        }
        let stance = matches!(self.phase, Phase::LoadingResponse | Phase::MidStance | Phase::TerminalStance);
        match phase {
            Phase::InitialSwing if stance => {
                self.stance_s = 0.5 * self.stance_s + 0.5 * self.since_heel_strike_s.clamp(0.3, 2.0);
                self.swing_armed = true;
                self.swing_peak = 0.0;
                out.toe_off = true;
            }
            Phase::LoadingResponse if self.phase == Phase::TerminalSwing => {
                self.swing_armed = false;
                self.since_heel_strike_s = 0.0;
                out.heel_strike = true;
            }
            _ => {}
        }
        self.phase = phase;
        self.in_phase_s = 0.0;
    }

    /// Algorithm 2 as printed.
    fn paper(&mut self, cfg: &GaitConfig, acc: f32) -> Option<Phase> {
        let prev = self.previous_acc.replace(acc)?;
        let (r1, r2) = (cfg.r1, cfg.r2);
        match self.phase {
            Phase::LoadingResponse if prev <= -r1 && acc <= -r1 && acc > prev => Some(Phase::MidStance),
            Phase::MidStance if prev <= 0.0 && acc >= 0.0 => Some(Phase::TerminalStance),
            Phase::TerminalStance if prev >= r1 && acc >= r1 && prev > acc => Some(Phase::InitialSwing),
            Phase::InitialSwing if prev >= 0.0 && acc <= 0.0 => Some(Phase::TerminalSwing),
            Phase::TerminalSwing if prev <= -r2 && acc <= -r2 => {
                if acc > prev && self.omega == 0 {
                    self.omega = 1;
                }
                if acc < prev && self.omega == 1 {
                    self.omega = 2;
                }
                if self.omega == 2 {
                    self.omega = 0;
                    Some(Phase::LoadingResponse)
                } else {
                    None
                }
            }
            _ => None,
        }
    }

    /// Foot-gyro events, stance split by time.
    fn robust(&mut self, cfg: &GaitConfig, s: &GaitSample, dt: f32) -> Option<Phase> {
        // Low-pass the foot rate to the loop (the filter also serves the
        // ankle acceleration cue in future use).
        let alpha =
            if cfg.accel_lowpass_hz > 0.0 { 1.0 - libm::expf(-2.0 * core::f32::consts::PI * cfg.accel_lowpass_hz * dt) } else { 1.0 };
        if !self.primed {
            self.acc_lp = s.foot_rate;
            self.primed = true;
        }
        self.acc_lp += alpha * (s.foot_rate - self.acc_lp);
        let rate = self.acc_lp;
        let swing_threshold = cfg.toe_off_gyro_rad_s.abs().max(0.1);
        match self.phase {
            Phase::LoadingResponse | Phase::MidStance | Phase::TerminalStance => {
                if rate < -swing_threshold {
                    // Toe off: the foot rotates into swing.
                    return Some(Phase::InitialSwing);
                }
                let t = self.since_heel_strike_s;
                match self.phase {
                    Phase::LoadingResponse if t >= LR_END_OF_STANCE * self.stance_s => Some(Phase::MidStance),
                    Phase::MidStance if t >= MST_END_OF_STANCE * self.stance_s => Some(Phase::TerminalStance),
                    _ => None,
                }
            }
            Phase::InitialSwing => {
                // Mid-swing: the swing extremum has passed (the rate rises again).
                if rate < self.swing_peak {
                    self.swing_peak = rate;
                    None
                } else if rate > 0.8 * self.swing_peak {
                    Some(Phase::TerminalSwing)
                } else {
                    None
                }
            }
            Phase::TerminalSwing => {
                // Heel strike: the rate crosses zero (the heel_strike setting
                // allows an offset) at the end of swing.
                (self.swing_armed && rate >= cfg.heel_strike_gyro_rad_s.min(0.0)).then_some(Phase::LoadingResponse)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(variant: GaitVariant) -> GaitConfig {
        let mut c = crate::artifact::decode(include_bytes!("../../gains/paper.gains")).unwrap().gait;
        c.variant = variant;
        c
    }

    /// A synthetic foot rate over one stride of `period` s: flat in stance,
    /// a push-off dip, a large negative swing hump, zero crossing at heel
    /// strike (t = 0 and t = period). Stance 60 %.
    fn foot_rate(t: f32, period: f32) -> f32 {
        let x = (t % period) / period;
        if x < 0.45 {
            0.3 * libm::sinf(core::f32::consts::PI * x / 0.45) // small roll-over
        } else {
            // push-off and swing: one negative hump from 45 % to 100 %.
            let u = (x - 0.45) / 0.55;
            -5.0 * libm::sinf(core::f32::consts::PI * u)
        }
    }

    fn run(c: &GaitConfig, seconds: f32, period: f32, noise: f32) -> (usize, [usize; 5], bool) {
        let mut d = GaitDetector::new();
        let dt = 0.005;
        let mut strikes = 0;
        let mut visits = [0usize; 5];
        let mut stuck = false;
        let mut seed = 7u32;
        for k in 0..(seconds / dt) as usize {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            let n = ((seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 2.0 * noise;
            let t = k as f32 * dt + 0.1;
            let o = d.update(c, &GaitSample { ankle_acceleration: 0.0, foot_rate: foot_rate(t, period) + n }, dt);
            strikes += o.heel_strike as usize;
            visits[o.phase.index()] += 1;
            stuck |= o.stuck;
        }
        (strikes, visits, stuck)
    }

    #[test]
    fn the_robust_detector_finds_one_heel_strike_per_stride_and_visits_every_phase() {
        let c = cfg(GaitVariant::Robust);
        let (strikes, visits, stuck) = run(&c, 12.0, 1.2, 0.0);
        assert_eq!(strikes, 10, "12 s of 1.2 s strides");
        assert!(visits.iter().all(|&v| v > 0), "{visits:?}");
        assert!(!stuck);
        // Stance phases take ~60 % of the samples, swing ~40 % (one stride of start-up aside).
        let stance: usize = visits[..3].iter().sum();
        let frac = stance as f32 / visits.iter().sum::<usize>() as f32;
        assert!((0.5..0.7).contains(&frac), "stance fraction {frac}");
    }

    #[test]
    fn noise_does_not_add_heel_strikes() {
        let c = cfg(GaitVariant::Robust);
        let (strikes, _, _) = run(&c, 12.0, 1.2, 0.4);
        assert_eq!(strikes, 10);
    }

    #[test]
    fn a_missing_swing_is_reported_stuck() {
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        let mut stuck_at = None;
        for k in 0..1000 {
            // Standing still: no toe off ever comes.
            let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: 0.0 }, 0.005);
            if o.stuck && stuck_at.is_none() {
                stuck_at = Some(k as f32 * 0.005);
            }
        }
        // LR and MSt end by time (at 10 % and 30 % of the assumed 0.9 s
        // stance); TSt then waits for a toe off that never comes.
        let t = stuck_at.expect("must report stuck");
        let expected = MST_END_OF_STANCE * 0.9 + c.stuck_timeout_s;
        assert!((t - expected).abs() < 0.02, "stuck after {t} s, expected {expected}");
        assert_eq!(d.phase(), Phase::TerminalStance, "stance phases still advance by time");
    }

    #[test]
    fn min_dwell_blocks_chattering() {
        let mut c = cfg(GaitVariant::Paper);
        c.min_dwell_s = 0.05;
        let mut d = GaitDetector::new();
        // Alternating samples that satisfy LR → MSt at once, then MSt → TSt.
        let seq = [-3.0f32, -2.5, -1.0, 1.0, 3.0, 2.5];
        let mut changes = 0;
        let mut last = d.phase();
        for (k, &a) in seq.iter().cycle().take(12).enumerate() {
            let o = d.update(&c, &GaitSample { ankle_acceleration: a, foot_rate: 0.0 }, 0.005);
            if o.phase != last {
                changes += 1;
                assert!(k >= 10 || changes <= 1, "changed phase within the dwell at sample {k}");
                last = o.phase;
            }
        }
        assert!(changes <= 2);
    }

    #[test]
    fn the_paper_machine_cycles_on_its_own_conditions() {
        let c = cfg(GaitVariant::Paper);
        let mut c2 = c;
        c2.min_dwell_s = 0.0;
        let mut d = GaitDetector::new();
        // LR → MSt: two samples ≤ −R1, rising.
        let r1 = c.r1;
        let r2 = c.r2;
        let steps: [(f32, Phase); 10] = [
            (-r1 - 1.0, Phase::LoadingResponse),
            (-r1 - 0.5, Phase::MidStance),
            (-0.1, Phase::MidStance),
            (0.1, Phase::TerminalStance),
            (r1 + 1.0, Phase::TerminalStance),
            (r1 + 0.5, Phase::InitialSwing),
            (-0.1, Phase::TerminalSwing),
            (-r2 - 1.0, Phase::TerminalSwing),
            (-r2 - 0.5, Phase::TerminalSwing),   // rising: Ω = 1
            (-r2 - 0.9, Phase::LoadingResponse), // falling: Ω = 2 → LR
        ];
        for (k, (a, expected)) in steps.iter().enumerate() {
            let o = d.update(&c2, &GaitSample { ankle_acceleration: *a, foot_rate: 0.0 }, 0.005);
            assert_eq!(o.phase, *expected, "sample {k} ({a})");
        }
    }

    #[test]
    fn non_finite_samples_hold_the_phase() {
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        for bad in [f32::NAN, f32::INFINITY] {
            let o = d.update(&c, &GaitSample { ankle_acceleration: bad, foot_rate: bad }, 0.005);
            assert_eq!(o.phase, Phase::LoadingResponse);
        }
    }
}

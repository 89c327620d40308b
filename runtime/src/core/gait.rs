//! Gait sub-phase detection (Sec. II-C, Algorithm 2): LR, MSt, TSt, ISW, TSW,
//! in the order of the artifact's modes.
//!
//! Two variants, chosen by the artifact:
//! - [`GaitVariant::Paper`]: Algorithm 2 as printed, on the ankle angular
//!   acceleration with thresholds R1 > R2 ("both samples in {−R1}" read as
//!   both at or below −R1).
//! - [`GaitVariant::Robust`] (default): events from the foot's sagittal
//!   angular velocity, which is large and unambiguous around swing (the
//!   method of Rampp et al. and gaitmap): toe off when it falls through
//!   `toe_off_gyro_rad_s` after the push-off has lifted it above
//!   `push_off_gyro_rad_s`, heel strike when it rises through
//!   `heel_strike_gyro_rad_s` at the end of swing. The boundaries no event
//!   marks are timed: LR and MSt end at calibrated fractions of the stride
//!   period after heel strike, ISW at a fraction of the swing after toe off,
//!   with period and swing from running averages of the strides seen. The
//!   levels and fractions come from a labelled trial
//!   (`exo-lab calibrate-gait`).
//!
//! Both keep a minimum dwell per phase and report a phase held longer than
//! `stuck_timeout_s` to the supervisor.
//!
//! The robust variant also knows when the wearer is not walking. A foot and
//! a knee that have both been still (sagittal rates within
//! [`STILL_RATE_RAD_S`]) for longer than any foot-flat of walking
//! ([`still_needed_s`]) are a wearer standing: the detector reports
//! mid-stance, the mode of a loaded, nearly extended knee, with `standing`
//! set. A leg that moves but shows none of the events of a stride for
//! `stuck_timeout_s` (free movements, shuffling on the spot) is `lost`: back
//! to mid-stance, the learnt gait forgotten, no stop. What is reported
//! stuck is a foot that reads still for `stuck_timeout_s` while the knee
//! moved (the foot IMU came loose or reads nothing while the wearer walks).
//! A wearer who bends the knee that long with the foot flat (a squat, a
//! sit-to-stand) looks the same to it and is stopped too: a known limit.
//! The paper variant keeps Algorithm 2's rule: a phase held past the
//! timeout is stuck.

use super::settings::{GaitConfig, GaitVariant};

/// A gait sub-phase; its index is the Markov mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    LoadingResponse = 0,
    MidStance = 1,
    TerminalStance = 2,
    InitialSwing = 3,
    TerminalSwing = 4,
}

/// Number of gait phases the detector reports.
pub const PHASES: usize = 5;

impl Phase {
    /// The phases in the order of the cycle (their indices).
    pub const ALL: [Phase; PHASES] =
        [Phase::LoadingResponse, Phase::MidStance, Phase::TerminalStance, Phase::InitialSwing, Phase::TerminalSwing];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The paper's abbreviation: LR, MSt, TSt, ISW, TSW.
    pub fn name(self) -> &'static str {
        ["LR", "MSt", "TSt", "ISW", "TSW"][self.index()]
    }
}

/// One sample for the detector.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GaitSample {
    /// Ankle angular acceleration [rad/s²] (Algorithm 1's output).
    pub ankle_acceleration: f32,
    /// Foot sagittal angular velocity [rad/s], negative in swing.
    pub foot_rate: f32,
    /// The knee's flexion rate [rad/s] (the estimator's).
    pub knee_rate: f32,
}

/// What the detector says after a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitOutput {
    pub phase: Phase,
    /// The detector is stuck: the paper variant held a phase past the
    /// timeout; the robust one saw the foot still while the knee moved.
    pub stuck: bool,
    /// A heel strike was detected at this sample.
    pub heel_strike: bool,
    /// A toe off was detected at this sample.
    pub toe_off: bool,
    /// The wearer is standing: foot and knee have been still longer than
    /// any foot-flat of walking (the phase is mid-stance).
    pub standing: bool,
    /// The leg moved without the events of a stride for the stuck timeout:
    /// not walking (the phase is back to mid-stance).
    pub lost: bool,
}

/// A foot whose sagittal rate stays within this is still [rad/s]. Quiet
/// stance sways each leg joint by a few tenths of a degree at 0.1–0.6 Hz
/// (Günther et al., J Biomech 42, 2009), some 0.01 rad/s; a foot that rolls
/// over in stance or swings turns at 1–6 rad/s.
pub const STILL_RATE_RAD_S: f32 = 0.25;

/// A knee turning faster than this while the foot reads still has moved
/// [rad/s]: four times the still level, a quarter of a walking swing's.
pub const KNEE_MOVES_RAD_S: f32 = 4.0 * STILL_RATE_RAD_S;

/// How long the foot must be still before the wearer counts as standing
/// [s]: beyond the foot-flat of walking, which lasts from loading (about
/// 10 % of the cycle) to heel rise (30–45 %; Perry & Burnfield, Gait
/// Analysis, 2nd ed., 2010), so at most 35 % of the stride; with margin,
/// 60 % of the running stride period, and never under 0.5 s.
pub fn still_needed_s(stride_s: f32) -> f32 {
    (0.6 * stride_s).max(0.5)
}

/// Weight of the newest stride in the running averages of stride period and swing.
const AVERAGE_WEIGHT: f32 = 0.25;
/// Accepted stride periods and swing durations [s]; outside: a missed or
/// spurious event, not a stride.
pub(crate) const STRIDE_RANGE_S: (f32, f32) = (0.6, 3.0);
const SWING_RANGE_S: (f32, f32) = (0.2, 1.5);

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
    push_off_seen: bool,
    /// The rate has been below the heel-strike level during this swing.
    swing_dipped: bool,
    /// A heel strike was seen and waits for the transition to take it.
    strike_pending: bool,
    since_heel_strike_s: f32,
    since_toe_off_s: f32,
    /// Running averages of the stride period and the swing duration [s].
    stride_s: f32,
    swing_s: f32,
    rate_lp: f32,
    last_rate: f32,
    primed: bool,
    pole: crate::core::filters::CachedPole,
    /// How long foot and knee have been still, and how long the foot has
    /// been still with the knee moving at some point of it [s].
    still_s: f32,
    foot_still_s: f32,
    knee_moved: bool,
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
            push_off_seen: false,
            swing_dipped: false,
            strike_pending: false,
            since_heel_strike_s: 0.0,
            since_toe_off_s: 0.0,
            // A typical stride at 2 km/h until the first ones are measured.
            stride_s: 1.4,
            swing_s: 0.45,
            rate_lp: 0.0,
            last_rate: 0.0,
            primed: false,
            pole: crate::core::filters::CachedPole::new(),
            still_s: 0.0,
            foot_still_s: 0.0,
            knee_moved: false,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Start the stuck-phase timer again (the leg was just armed).
    pub fn restart_timer(&mut self) {
        self.in_phase_s = 0.0;
    }

    /// One sample `dt` after the previous one. Non-finite samples are ignored
    /// (the phase holds, and the stuck timer keeps running).
    pub fn update(&mut self, cfg: &GaitConfig, s: &GaitSample, dt: f32) -> GaitOutput {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        self.in_phase_s += dt;
        self.since_heel_strike_s += dt;
        self.since_toe_off_s += dt;
        let mut out = GaitOutput { phase: self.phase, stuck: false, heel_strike: false, toe_off: false, standing: false, lost: false };
        let robust = cfg.variant == GaitVariant::Robust;
        if robust {
            // A non-finite rate is not a still one.
            let (foot, knee) = (s.foot_rate.abs() <= STILL_RATE_RAD_S, s.knee_rate.abs() <= STILL_RATE_RAD_S);
            self.still_s = if foot && knee { self.still_s + dt } else { 0.0 };
            self.foot_still_s = if foot { self.foot_still_s + dt } else { 0.0 };
            // Moved: clearly, as a walking knee does every stride (swing
            // turns it at 3–6 rad/s), not a slow bend near the still level.
            self.knee_moved = foot && (self.knee_moved || s.knee_rate.abs() > KNEE_MOVES_RAD_S);
            if self.still_s >= still_needed_s(self.stride_s) {
                // Standing: whatever moved before is over.
                (self.foot_still_s, self.knee_moved) = (0.0, false);
                self.stand();
                out.phase = self.phase;
                out.standing = true;
                return out;
            }
        }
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
        if !robust {
            out.stuck = self.in_phase_s > cfg.stuck_timeout_s;
        } else if self.knee_moved && self.foot_still_s > cfg.stuck_timeout_s {
            out.stuck = true;
        } else if self.in_phase_s > cfg.stuck_timeout_s {
            self.stand();
            out.lost = true;
        }
        out.phase = self.phase;
        out
    }

    /// The wearer stands: mid-stance, the events' state as after a stance's
    /// loading (the next push-off and toe off start a stride again), the
    /// stuck timer held at zero. The stride the stop interrupted is no stride
    /// (no period is learnt from it).
    fn stand(&mut self) {
        self.phase = Phase::MidStance;
        self.in_phase_s = 0.0;
        self.swing_armed = false;
        self.push_off_seen = false;
        self.swing_dipped = false;
        self.strike_pending = false;
        self.since_heel_strike_s = STRIDE_RANGE_S.1 + 1.0;
        self.omega = 0;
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
                self.swing_armed = true;
                self.push_off_seen = false;
                self.swing_dipped = false;
                self.strike_pending = false;
                self.since_toe_off_s = 0.0;
                out.toe_off = true;
            }
            Phase::LoadingResponse if self.phase == Phase::TerminalSwing => {
                average(&mut self.stride_s, self.since_heel_strike_s, STRIDE_RANGE_S);
                if self.swing_armed {
                    average(&mut self.swing_s, self.since_toe_off_s, SWING_RANGE_S);
                }
                self.swing_armed = false;
                self.push_off_seen = false;
                self.strike_pending = false;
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

    /// Foot-gyro events; the other boundaries timed from them.
    fn robust(&mut self, cfg: &GaitConfig, s: &GaitSample, dt: f32) -> Option<Phase> {
        // Low-pass the foot rate to the loop.
        let alpha = smoothing(cfg, dt, &mut self.pole);
        if !self.primed {
            self.rate_lp = s.foot_rate;
            self.last_rate = s.foot_rate;
            self.primed = true;
        }
        self.rate_lp += alpha * (s.foot_rate - self.rate_lp);
        let (rate, last) = (self.rate_lp, self.last_rate);
        self.last_rate = rate;
        match self.phase {
            Phase::LoadingResponse | Phase::MidStance | Phase::TerminalStance => {
                // The push-off counts once the stance is past its loading.
                if self.phase != Phase::LoadingResponse && rate > cfg.push_off_gyro_rad_s {
                    self.push_off_seen = true;
                }
                // Toe off: the rate falls through its level after the push-off,
                // or (a shuffling step with too small a push-off) swings
                // clearly negative anyway.
                let falls = self.push_off_seen && last >= cfg.toe_off_gyro_rad_s && rate < cfg.toe_off_gyro_rad_s;
                let fallback = cfg.toe_off_gyro_rad_s.min(0.0) - (0.3 * cfg.push_off_gyro_rad_s).max(1.0);
                if falls || rate < fallback {
                    return Some(Phase::InitialSwing);
                }
                let t = self.since_heel_strike_s;
                match self.phase {
                    Phase::LoadingResponse if t >= cfg.lr_end_fraction * self.stride_s => Some(Phase::MidStance),
                    Phase::MidStance if t >= cfg.mst_end_fraction * self.stride_s => Some(Phase::TerminalStance),
                    _ => None,
                }
            }
            Phase::InitialSwing | Phase::TerminalSwing => {
                let level = cfg.heel_strike_gyro_rad_s;
                if rate < level {
                    self.swing_dipped = true;
                }
                // Heel strike: the rate rises back through its level at the end
                // of swing (seen in ISW, it first ends ISW).
                if self.swing_armed && self.swing_dipped && last < level && rate >= level {
                    self.strike_pending = true;
                }
                match self.phase {
                    Phase::InitialSwing if self.strike_pending || self.since_toe_off_s >= cfg.isw_end_fraction * self.swing_s => {
                        Some(Phase::TerminalSwing)
                    }
                    Phase::TerminalSwing if self.strike_pending => Some(Phase::LoadingResponse),
                    _ => None,
                }
            }
        }
    }
}

/// Gain of the detector's first-order input low-pass for one sample of `dt`
/// (`x_lp += gain (x − x_lp)`); 1 when the filter is off. `pole` keeps the
/// last interval's exponential.
pub fn smoothing(cfg: &GaitConfig, dt: f32, pole: &mut crate::core::filters::CachedPole) -> f32 {
    if cfg.accel_lowpass_hz > 0.0 {
        1.0 - pole.at(cfg.accel_lowpass_hz, dt)
    } else {
        1.0
    }
}

/// Fold a measured duration into a running average, ignoring implausible ones.
fn average(avg: &mut f32, measured: f32, (lo, hi): (f32, f32)) {
    if (lo..=hi).contains(&measured) {
        *avg += AVERAGE_WEIGHT * (measured - *avg);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The artifact's detector with zero-crossing events (what the
    /// synthetic profile below is drawn for).
    fn cfg(variant: GaitVariant) -> GaitConfig {
        let mut c = crate::core::paper().gait;
        c.variant = variant;
        c.heel_strike_gyro_rad_s = 0.0;
        c.toe_off_gyro_rad_s = 0.0;
        c.push_off_gyro_rad_s = 1.5;
        c.lr_end_fraction = 0.1;
        c.mst_end_fraction = 0.3;
        c.isw_end_fraction = 1.0 / 3.0;
        c
    }

    /// A synthetic foot rate over one stride of `period` s: a small
    /// roll-over in stance, the push-off (positive, 45–60 %), toe off at its
    /// falling zero crossing (60 %), a large negative swing hump, and the
    /// zero crossing at heel strike (t = 0 and t = period).
    fn foot_rate(t: f32, period: f32) -> f32 {
        let x = (t % period) / period;
        let pi = core::f32::consts::PI;
        if x < 0.45 {
            0.3 * libm::sinf(pi * x / 0.45)
        } else if x < 0.6 {
            3.0 * libm::sinf(pi * (x - 0.45) / 0.15)
        } else {
            -5.0 * libm::sinf(pi * (x - 0.6) / 0.4)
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
            let o = d.update(c, &GaitSample { ankle_acceleration: 0.0, foot_rate: foot_rate(t, period) + n, knee_rate: 0.0 }, dt);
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
    fn events_land_on_the_profile_and_the_timed_boundaries_follow_the_strides() {
        // 1.2 s strides: after a few strides the running average has the
        // period, so LR ends at 10 %, MSt at 30 %, toe off at the falling
        // zero crossing (60 %), ISW at a third of the 40 % swing.
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        let (dt, period) = (0.005f32, 1.2f32);
        let mut entered = [None::<f32>; 5];
        let mut last = d.phase();
        for k in 0..(12.0 / dt) as usize {
            let t = k as f32 * dt;
            let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: foot_rate(t + dt * 0.5, period), knee_rate: 0.0 }, dt);
            if o.phase != last && t > 8.0 * period {
                entered[o.phase.index()].get_or_insert((t / period).fract());
            }
            last = o.phase;
        }
        let x = entered.map(|e| e.expect("every phase entered"));
        // The events come a few ms after the profile's crossings (40 Hz
        // low-pass); the timed boundaries are measured from them.
        let cycle = |a: f32, b: f32| (b - a).rem_euclid(1.0);
        let swing = cycle(x[3], x[0]);
        let checks = [
            ("heel strike", x[0], 0.0),
            ("LR end after heel strike", cycle(x[0], x[1]), 0.1),
            ("MSt end after heel strike", cycle(x[0], x[2]), 0.3),
            ("toe off", x[3], 0.6),
            ("ISW end after toe off", cycle(x[3], x[4]), swing / 3.0),
        ];
        for (name, got, want) in checks {
            let err = (got - want + 0.5).rem_euclid(1.0) - 0.5;
            assert!(err.abs() < 0.012, "{name}: {got:.3} of the stride, expected {want:.3}");
        }
    }

    #[test]
    fn algorithm_2_leaves_loading_response_only_on_a_rising_sample_below_minus_r1() {
        // Algorithm 2: LR → MSt when a_{k−1}, a_k ≤ −R1 and a_k > a_{k−1}; a
        // plateau below −R1 is not a rise.
        let c = cfg(GaitVariant::Paper);
        let mut d = GaitDetector::new();
        let step =
            |d: &mut GaitDetector, a: f32| d.update(&c, &GaitSample { ankle_acceleration: a, foot_rate: 0.0, knee_rate: 0.0 }, 0.005).phase;
        let low = -(c.r1 + 1.0);
        for k in 0..40 {
            assert_eq!(step(&mut d, low), Phase::LoadingResponse, "plateau sample {k}");
        }
        assert_eq!(step(&mut d, low + 0.5), Phase::MidStance, "the first rise");
    }

    #[test]
    fn a_shuffle_without_push_off_still_makes_a_stride() {
        // Push-off below its level, a shallow swing: the fallback takes the
        // toe off, the zero crossing the heel strike.
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        let mut strikes = 0;
        for k in 0..(6.0 / 0.005) as usize {
            let rate = 0.3 * foot_rate(k as f32 * 0.005, 1.2);
            strikes += d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: rate, knee_rate: 0.0 }, 0.005).heel_strike as usize;
        }
        // Heel strikes at 1.2, 2.4, 3.6 and 4.8 s (the run starts on one).
        assert_eq!(strikes, 4);
    }

    #[test]
    fn noise_does_not_add_heel_strikes() {
        let c = cfg(GaitVariant::Robust);
        let (strikes, _, _) = run(&c, 12.0, 1.2, 0.4);
        assert_eq!(strikes, 10);
    }

    #[test]
    fn a_foot_that_reads_still_while_the_knee_moves_is_stuck_and_a_leg_moving_without_strides_is_lost() {
        let c = cfg(GaitVariant::Robust);
        // The foot IMU reads nothing while the knee walks: stuck after the timeout.
        let mut d = GaitDetector::new();
        let mut stuck_at = None;
        for k in 0..1000 {
            let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: 0.0, knee_rate: 2.0 }, 0.005);
            assert!(!o.standing && !o.lost);
            if o.stuck && stuck_at.is_none() {
                stuck_at = Some(k as f32 * 0.005);
            }
        }
        let t = stuck_at.expect("must report stuck");
        assert!((t - c.stuck_timeout_s).abs() < 0.01, "stuck after {t} s, expected {}", c.stuck_timeout_s);
        // The foot turns (above the still level, below the push-off) and no
        // toe off ever comes: lost once TSt has been held for the timeout,
        // back in mid-stance, never stuck.
        let mut d = GaitDetector::new();
        let mut lost_at: Option<f32> = None;
        for k in 0..2000 {
            let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: 2.0 * STILL_RATE_RAD_S, knee_rate: 1.0 }, 0.005);
            assert!(!o.stuck && !o.standing);
            if o.lost {
                assert_eq!(o.phase, Phase::MidStance);
                lost_at.get_or_insert(k as f32 * 0.005);
            }
        }
        // LR and MSt end by time (at 10 % and 30 % of the assumed 1.4 s stride).
        let expected = c.mst_end_fraction * 1.4 + c.stuck_timeout_s;
        assert!(lost_at.is_some_and(|t| (t - expected).abs() < 0.02), "lost at {lost_at:?}, expected {expected}");
        // The paper variant keeps Algorithm 2's rule: a phase held is stuck.
        let c = cfg(GaitVariant::Paper);
        let mut d = GaitDetector::new();
        let stuck = (0..1000).any(|_| d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: 0.0, knee_rate: 0.0 }, 0.005).stuck);
        assert!(stuck);
    }

    #[test]
    fn a_still_foot_is_a_standing_wearer_in_mid_stance_never_stuck_and_walking_resumes() {
        for variant in [GaitVariant::Robust] {
            let c = cfg(variant);
            let mut d = GaitDetector::new();
            let mut standing_from = None;
            for k in 0..(60.0 / 0.005) as usize {
                // Sway and gyro noise: well within the still level.
                let rate = 0.05 * libm::sinf(k as f32 * 0.01);
                let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: rate, knee_rate: 0.0 }, 0.005);
                assert!(!o.stuck, "{variant:?}: standing is no stuck gait (tick {k})");
                if o.standing && standing_from.is_none() {
                    standing_from = Some(k as f32 * 0.005);
                }
                if o.standing {
                    assert_eq!(o.phase, Phase::MidStance);
                }
            }
            let t = standing_from.expect("standing must be recognised");
            assert!((t - still_needed_s(1.4)).abs() < 0.01, "{variant:?}: standing after {t} s");
        }
        // Longer than any foot-flat of a stride the detector accepts would be
        // too long to wait; shorter than 35 % of one would cut strides.
        assert!(still_needed_s(1.4) >= 0.35 * 1.4 && still_needed_s(0.6) >= 0.5);
        // After standing the synthetic strides are detected again.
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        for _ in 0..400 {
            d.update(&c, &GaitSample::default(), 0.005);
        }
        let (mut toe_offs, mut strikes) = (0, 0);
        for k in 0..(5.0 * 1.4 / 0.005) as usize {
            let o = d.update(
                &c,
                &GaitSample { ankle_acceleration: 0.0, foot_rate: foot_rate(k as f32 * 0.005 + 0.5 * 1.4, 1.4), knee_rate: 0.0 },
                0.005,
            );
            assert!(!o.stuck && !o.standing);
            toe_offs += o.toe_off as usize;
            strikes += o.heel_strike as usize;
        }
        assert!(toe_offs >= 4 && strikes >= 4, "{toe_offs} toe offs, {strikes} heel strikes in 5 strides");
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
            let o = d.update(&c, &GaitSample { ankle_acceleration: a, foot_rate: 0.0, knee_rate: 0.0 }, 0.005);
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
            let o = d.update(&c2, &GaitSample { ankle_acceleration: *a, foot_rate: 0.0, knee_rate: 0.0 }, 0.005);
            assert_eq!(o.phase, *expected, "sample {k} ({a})");
        }
    }

    #[test]
    fn the_paper_machine_takes_each_transition_at_its_threshold_exactly() {
        // Algorithm 2 uses ≤ and ≥: a sample exactly on R1, R2 or 0 counts.
        let mut c = cfg(GaitVariant::Paper);
        c.min_dwell_s = 0.0;
        let (r1, r2) = (c.r1, c.r2);
        let steps: [(f32, Phase); 11] = [
            (-r1 - 1.0, Phase::LoadingResponse),
            (-r1, Phase::MidStance),      // acc = −R1 exactly, rising from below
            (0.0, Phase::TerminalStance), // prev = −R1 ≤ 0, acc = 0 ≥ 0
            (r1 + 0.5, Phase::TerminalStance),
            (r1, Phase::InitialSwing),   // acc = R1 exactly, falling
            (0.0, Phase::TerminalSwing), // prev = R1 ≥ 0, acc = 0 ≤ 0
            (-r2, Phase::TerminalSwing), // prev = 0: not yet ≤ −R2
            (-r2, Phase::TerminalSwing), // both exactly −R2, flat: Ω stays 0
            (-r2 + 0.0, Phase::TerminalSwing),
            (-r2 - 0.0, Phase::TerminalSwing),
            (-r2 - 0.5, Phase::TerminalSwing), // falling with Ω = 0: nothing yet
        ];
        let mut d = GaitDetector::new();
        for (k, (a, expected)) in steps.iter().enumerate() {
            let o = d.update(&c, &GaitSample { ankle_acceleration: *a, foot_rate: 0.0, knee_rate: 0.0 }, 0.005);
            assert_eq!(o.phase, *expected, "sample {k} ({a})");
        }
        // The heel strike: rising with both ≤ −R2 (Ω = 1), then falling onto −R2 exactly (Ω = 2).
        for (a, expected) in [(-r2 - 0.2, Phase::TerminalSwing), (-r2, Phase::TerminalSwing), (-r2 - 0.1, Phase::LoadingResponse)] {
            let o = d.update(&c, &GaitSample { ankle_acceleration: a, foot_rate: 0.0, knee_rate: 0.0 }, 0.005);
            assert_eq!(o.phase, expected, "heel strike at {a}");
        }
    }

    #[test]
    fn the_timed_boundaries_fall_on_the_first_sample_past_them() {
        // Standing (no events): LR ends at lr_end_fraction × the assumed
        // 1.4 s stride, MSt at mst_end_fraction × 1.4 s, each on the first
        // sample whose time since the (initial) heel strike reaches it.
        let c = cfg(GaitVariant::Robust);
        let dt = 0.005f32;
        let mut d = GaitDetector::new();
        let mut entered = [None::<usize>; 5];
        for k in 1..400usize {
            let o = d.update(&c, &GaitSample { ankle_acceleration: 0.0, foot_rate: 0.0, knee_rate: 0.0 }, dt);
            entered[o.phase.index()].get_or_insert(k);
        }
        // The time since the heel strike is summed sample by sample in f32:
        // the first sample whose sum reaches the boundary.
        let first_tick = |t: f32| {
            let (mut sum, mut k) = (0.0f32, 0usize);
            while sum < t {
                sum += dt;
                k += 1;
            }
            k
        };
        assert_eq!(entered[1], Some(first_tick(c.lr_end_fraction * 1.4)), "LR end");
        assert_eq!(entered[2], Some(first_tick(c.mst_end_fraction * 1.4)), "MSt end");
    }

    #[test]
    fn non_finite_samples_hold_the_phase() {
        let c = cfg(GaitVariant::Robust);
        let mut d = GaitDetector::new();
        for bad in [f32::NAN, f32::INFINITY] {
            let o = d.update(&c, &GaitSample { ankle_acceleration: bad, foot_rate: bad, knee_rate: 0.0 }, 0.005);
            assert_eq!(o.phase, Phase::LoadingResponse);
        }
    }
}

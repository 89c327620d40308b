//! A whole walk: the wearer stands, starts, walks at several speeds, trips,
//! stops anywhere in the cycle, moves the leg freely while standing, and
//! walks again, all with one artifact and one arming.
//!
//! The wearer's intent is a blend of a standing posture (with quiet-stance
//! sway) and the normative gait of a speed class ([`exo_runtime::core::normative`],
//! Schwartz 2008) by a walking weight `w` that ramps smoothly between 0
//! and 1: `q = q_stand + w (q_gait(x) − q_stand)` for each joint, with the
//! product rule for the rates and accelerations. The cycle fraction `x`
//! keeps advancing at the stride rate while `w` ramps, so a termination
//! that starts in mid-swing brings the swinging knee back to the standing
//! posture from wherever it was. Each number below carries its source.

use crate::motion::{Free, MotionSample};
use crate::rng::Rng;
/// The stride period of a speed class from the declared one (the runtime's normative model).
pub use exo_runtime::core::normative::stride_period;
use exo_runtime::core::normative::SpeedClass;

/// The scenarios `exo-lab simulate --scenario` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScenarioName {
    /// Quiet standing with sway, 60 s.
    Stand,
    /// Stand → gait initiation → strides → termination at a random point of
    /// the cycle → stand 1–10 s → again.
    StartStop,
    /// Steady gait at each speed class the drive can follow, with step and
    /// ramp changes between them.
    Speeds,
    /// Walking at the first class the drive cannot follow.
    TooFast,
    /// The swing knee arrested for 150 ms, then the swing goes on.
    Trip,
    /// The paper's free movements while standing on the other leg.
    Free,
    /// Five minutes of all of the above in a random order.
    Session,
}

impl ScenarioName {
    pub const ALL: [ScenarioName; 7] = [
        ScenarioName::Stand,
        ScenarioName::StartStop,
        ScenarioName::Speeds,
        ScenarioName::TooFast,
        ScenarioName::Trip,
        ScenarioName::Free,
        ScenarioName::Session,
    ];

    pub fn name(self) -> &'static str {
        ["stand", "start-stop", "speeds", "too-fast", "trip", "free", "session"][self as usize]
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|n| n.name() == s)
    }

    /// What the scenario is, in one line (for `--help` and reports).
    pub fn about(self) -> &'static str {
        [
            "quiet standing with sway, 60 s",
            "stand, start, walk, stop anywhere in the cycle (mid-swing too), stand 1-10 s, again; 120 s",
            "steady gait at every speed class the drive can follow, step and ramp changes between them; 120 s",
            "walking at the first speed class the drive cannot follow, from standing; 40 s",
            "the swing knee arrested for 150 ms every few strides, then the swing goes on; 60 s",
            "the paper's free movements while standing on the other leg, with the walking artifact; 60 s",
            "five minutes mixing all of the above in a random order",
        ][self as usize]
    }

    /// The scenario's length [s] (from the wearer's first motion).
    pub fn seconds(self) -> f64 {
        [60.0, 120.0, 120.0, 40.0, 60.0, 60.0, 300.0][self as usize]
    }
}

/// A scenario as a run's setup: which one, and which speed classes the
/// drive can follow (the feasibility check's verdict per class).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioSetup {
    pub name: ScenarioName,
    pub followable: [bool; 5],
}

impl ScenarioSetup {
    /// The classes the drive can follow, ascending (the declared one if none
    /// is), and the first it cannot.
    pub fn classes(&self, declared: SpeedClass) -> (Vec<SpeedClass>, Option<SpeedClass>) {
        let mut ok: Vec<SpeedClass> = SpeedClass::ALL.into_iter().filter(|c| self.followable[*c as usize]).collect();
        if ok.is_empty() {
            ok.push(declared);
        }
        (ok, SpeedClass::ALL.into_iter().find(|c| !self.followable[*c as usize]))
    }
}

/// What a transition is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransitionKind {
    /// Gait initiation from standing.
    Start,
    /// Gait termination begins (at `cycle` of the stride).
    Stop,
    /// A change of speed class (step or ramp).
    Speed,
    /// The swing knee is arrested.
    Trip,
    /// Free movements begin or end (the leg standing).
    Free,
}

impl TransitionKind {
    pub fn name(self) -> &'static str {
        match self {
            TransitionKind::Start => "start",
            TransitionKind::Stop => "stop",
            TransitionKind::Speed => "speed change",
            TransitionKind::Trip => "trip",
            TransitionKind::Free => "free movement",
        }
    }
}

/// One transition of the wearer's activity, in the motion's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    pub t: f64,
    pub kind: TransitionKind,
    /// Where in the stride it began (cycle fraction; 0 for standing ones).
    pub cycle: f64,
    /// When the wearer is settled in the new activity (the end of the ramp,
    /// of the arrest) [s].
    pub settled_t: f64,
    /// The speed classes before and after (the same when not walking).
    pub from: SpeedClass,
    pub to: SpeedClass,
}

/// One step of a scenario's plan, each beginning when the one before ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    /// Stand still for this long [s].
    Stand(f64),
    /// Gait initiation at this class (from standing).
    Start(SpeedClass),
    /// Walk on for this many strides.
    Walk(f64),
    /// Walking: change to this class over this many strides (1: a step change).
    Change(SpeedClass, f64),
    /// Walking: the next swing is arrested.
    Trip,
    /// Walking: terminate at a random point of the next stride.
    Stop,
    /// Standing: free movements for this long [s] (ramped in and out).
    Free(f64),
}

/// Quiet stance: the knee near full extension and the hip neutral (Perry &
/// Burnfield, Gait Analysis, 2nd ed., 2010: the knee "locked" in quiet
/// stance, here 5°), the ankle neutral.
const STAND_KNEE_RAD: f64 = 0.087;
const STAND_HIP_RAD: f64 = 0.0;
const STAND_ANKLE_RAD: f64 = 0.0;
/// Sway in quiet stance: every leg joint moves by a few tenths of a degree
/// at 0.1–0.6 Hz (Günther, Grimmer, Siebert & Blickhan, J Biomech 42, 2009:
/// the knee and hip contribute as much as the ankle; Aramaki et al., Exp
/// Brain Res 136, 2001: ankle and hip displacement of the order of 0.1–0.5°).
/// RMS of each joint's sway [rad]: knee 0.3°, hip 0.4°, ankle 0.4°.
const SWAY_RMS_RAD: [f64; 3] = [0.0052, 0.0070, 0.0070];
const SWAY_BAND_HZ: (f64, f64) = (0.1, 0.6);
/// Gait initiation: steady gait is reached within about one stride (Jian,
/// Winter, Ishac & Gilchrist, Gait & Posture 1, 1993; Mann, Hagy, White &
/// Liddell, Am J Sports Med 7, 1979): the walking weight ramps over one
/// stride, from the start of this leg's push-off or of its stance.
const INITIATION_STRIDES: f64 = 1.0;
/// Gait termination (unplanned, at a random instant): a stop cue up to 20 %
/// of the cycle is a one-step stop, a later one a two-step stop (Ohm &
/// Hahn, J Appl Biomech 32, 2016: 19.8 %): the weight ramps to standing over
/// half a stride or a whole one.
const ONE_STEP_STOP_CYCLE: f64 = 0.198;
/// The trip: the swing knee arrested for 150 ms while the thigh swings on,
/// then the knee catches up with the cycle (Eng, Winter & Patla, Exp Brain
/// Res 102, 1994: obstacles met in early and in late swing; the elevating
/// and lowering strategies' extra motion is not modelled). The knee's
/// motion along its curve slows to a halt over [`TRIP_BRAKE_S`], is held,
/// speeds up again as fast, and makes up the time it lost over
/// [`TRIP_CATCH_UP_S`]. The 40 ms brake and the 0.3 s catch-up are this
/// model's assumptions, not measured figures (none was found): the
/// interaction torque of a trip scales with how fast the knee is stopped,
/// since it is mostly the robot link's inertia braked with it.
pub const TRIP_ARREST_S: f64 = 0.15;
pub const TRIP_BRAKE_S: f64 = 0.04;
pub const TRIP_CATCH_UP_S: f64 = 0.3;
/// Where in the swing the obstacle is met (fraction of swing after foot
/// off): Eng et al.'s early and late swing perturbations, one or the other
/// at random.
const TRIP_IN_SWING: [f64; 2] = [0.2, 0.6];
/// Every scenario begins with the wearer standing this long [s] (after the
/// arming: the operator arms a leg at rest).
pub const STANDING_START_S: f64 = 3.0;
/// A new stride's period takes over during this fraction of its cycle.
const NOISE_BLEND: f64 = 0.1;
/// Free movements ramp in and out over this long [s].
const FREE_RAMP_S: f64 = 1.0;

/// A smooth ramp 0 → 1 and its first two derivatives in `u` (quintic
/// smootherstep: zero slope and curvature at both ends).
fn smootherstep(u: f64) -> [f64; 3] {
    let u = u.clamp(0.0, 1.0);
    [u * u * u * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u * u * (1.0 - u) * (1.0 - u), 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)]
}

/// A ramp of a weight from `from` to `to` over `[start, start + length]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    from: f64,
    to: f64,
    start: f64,
    length: f64,
}

impl Ramp {
    fn at(v: f64) -> Self {
        Self { from: v, to: v, start: 0.0, length: 1.0 }
    }

    /// Value, rate and acceleration at `t`.
    fn value(&self, t: f64) -> [f64; 3] {
        let [s, ds, dds] = smootherstep((t - self.start) / self.length);
        let d = self.to - self.from;
        [self.from + d * s, d * ds / self.length, d * dds / (self.length * self.length)]
    }

    fn done(&self, t: f64) -> bool {
        t >= self.start + self.length
    }
}

/// The wearer's intent through a scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    plan: Vec<Step>,
    next: usize,
    rng: Rng,
    declared: (SpeedClass, f64),
    /// Sway components per joint (knee, hip, ankle): amplitude, ω, phase.
    sway: [[(f64, f64, f64); 3]; 3],
    free: Free,
    last_t: f64,
    /// The walking weight, the speed-class blend (from, to, weight), the free movements' weight.
    walk: Ramp,
    blend: (SpeedClass, SpeedClass, Ramp),
    free_weight: Ramp,
    /// The cycle fraction (its whole part counts strides).
    x: f64,
    /// What the current step waits for.
    wait: Wait,
    /// When a trip's arrest of the knee began [s], and the stride period then
    /// (its lag is kept in that stride's time, so a new stride's period
    /// does not move the lagging knee).
    trip: Option<(f64, f64)>,
    transitions: Vec<Transition>,
    stride_variability: f64,
    /// The stride-to-stride variability: the factor on the period of the
    /// last stride and of this one (blended over the stride's first tenth,
    /// so the knee's rate does not step at a heel strike).
    period_noise: (f64, f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Wait {
    /// Until this time.
    Until(f64),
    /// Until the cycle fraction reaches this.
    Cycle(f64),
    /// Until the cycle reaches this fraction, then the termination ramp.
    StopAt(f64),
    /// Until the cycle reaches this fraction of a stride, then the arrest.
    TripAt(f64),
    /// Until this time, then the free movements ramp out.
    FreeUntil(f64),
    /// The plan is over: stand.
    Done,
}

impl Scenario {
    /// The plan of `name` for a wearer whose artifact declares `declared`
    /// (class and stride period [s]); `classes`: the speed classes the drive
    /// can follow (ascending, not empty), `too_fast`: the first it cannot.
    pub fn new(
        name: ScenarioName,
        mut rng: Rng,
        declared: (SpeedClass, f64),
        classes: &[SpeedClass],
        too_fast: Option<SpeedClass>,
        stride_variability: f64,
    ) -> Self {
        let plan = plan(name, &mut rng.fork(), declared.0, classes, too_fast);
        let mut sway = [[(0.0, 0.0, 0.0); 3]; 3];
        for (joint, rms) in sway.iter_mut().zip(SWAY_RMS_RAD) {
            // Three sinusoids of equal amplitude a: RMS a·sqrt(3/2).
            for c in joint.iter_mut() {
                let f = SWAY_BAND_HZ.0 + (SWAY_BAND_HZ.1 - SWAY_BAND_HZ.0) * rng.uniform();
                *c = (rms / 1.5f64.sqrt(), 2.0 * std::f64::consts::PI * f, 2.0 * std::f64::consts::PI * rng.uniform());
            }
        }
        let free = Free::new(rng.fork(), 1.57, vec![vec![1.0]]);
        let class = declared.0;
        let mut s = Self {
            plan,
            next: 0,
            rng,
            declared,
            sway,
            free,
            last_t: 0.0,
            walk: Ramp::at(0.0),
            blend: (class, class, Ramp::at(1.0)),
            free_weight: Ramp::at(0.0),
            x: 0.0,
            wait: Wait::Done,
            trip: None,
            transitions: Vec::new(),
            stride_variability,
            period_noise: (1.0, 1.0),
        };
        s.advance(0.0);
        s
    }

    /// The transitions so far (all of them once the scenario has run).
    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// The class walked at `t` (the nearer of a change's two).
    fn class(&self, t: f64) -> SpeedClass {
        let (a, b, r) = self.blend;
        if r.value(t)[0] >= 0.5 {
            b
        } else {
            a
        }
    }

    fn period(&self, class: SpeedClass) -> f64 {
        stride_period(class, self.declared.0, self.declared.1)
    }

    /// The stride period at `t`, between a change's two classes, with this stride's variability.
    fn period_at(&self, t: f64) -> f64 {
        let (a, b, r) = self.blend;
        let s = r.value(t)[0];
        let (before, now) = self.period_noise;
        let noise = before + (now - before) * smootherstep(self.x.fract() / NOISE_BLEND)[0];
        ((1.0 - s) * self.period(a) + s * self.period(b)) * noise
    }

    fn mark(&mut self, t: f64, kind: TransitionKind, settled_t: f64, from: SpeedClass, to: SpeedClass) {
        let cycle = if matches!(kind, TransitionKind::Start | TransitionKind::Free) { 0.0 } else { self.x.fract() };
        self.transitions.push(Transition { t, kind, cycle, settled_t, from, to });
    }

    /// Begin the next step of the plan at `t`.
    fn advance(&mut self, t: f64) {
        let Some(&step) = self.plan.get(self.next) else {
            self.wait = Wait::Done;
            return;
        };
        self.next += 1;
        let class = self.class(t);
        self.wait = match step {
            Step::Stand(s) => Wait::Until(t + s),
            Step::Start(c) => {
                self.blend = (c, c, Ramp::at(1.0));
                // This leg leads (its push-off first) or trails (its stance first).
                self.x = if self.rng.uniform() < 0.5 { c.events().foot_off - 0.1 } else { 0.0 };
                let length = INITIATION_STRIDES * self.period(c);
                self.walk = Ramp { from: 0.0, to: 1.0, start: t, length };
                self.mark(t, TransitionKind::Start, t + length, c, c);
                Wait::Until(t + length)
            }
            Step::Walk(n) => Wait::Cycle(self.x + n),
            Step::Change(c, strides) => {
                let length = strides * self.period(class).max(self.period(c));
                self.blend = (class, c, Ramp { from: 0.0, to: 1.0, start: t, length });
                self.mark(t, TransitionKind::Speed, t + length, class, c);
                Wait::Until(t + length)
            }
            Step::Trip => {
                let foot_off = class.events().foot_off;
                let at = foot_off + TRIP_IN_SWING[(self.rng.uniform() < 0.5) as usize] * (1.0 - foot_off);
                Wait::TripAt(self.x.floor() + if self.x.fract() < at { 0.0 } else { 1.0 } + at)
            }
            Step::Stop => Wait::StopAt(self.x.floor() + 1.0 + self.rng.uniform()),
            Step::Free(s) => {
                self.free_weight = Ramp { from: 0.0, to: 1.0, start: t, length: FREE_RAMP_S };
                self.mark(t, TransitionKind::Free, t + FREE_RAMP_S, class, class);
                Wait::FreeUntil(t + FREE_RAMP_S + s)
            }
        };
    }

    /// The wearer's intent at `t` [s] (called with increasing `t`).
    pub fn sample(&mut self, t: f64) -> MotionSample {
        let dt = (t - self.last_t).max(0.0);
        self.last_t = t;
        // The cycle advances while walking or ramping.
        let walking = self.walk.value(t)[0] > 0.0 || !self.walk.done(t);
        if walking {
            let before = self.x;
            self.x += dt / self.period_at(t);
            if self.x.floor() > before.floor() {
                let z = self.rng.normal().clamp(-3.0, 3.0);
                // A trip's lagging knee keeps the trip's stride period until it has caught up.
                let next = if self.trip.is_some() { self.period_noise.1 } else { 1.0 + self.stride_variability * z };
                self.period_noise = (self.period_noise.1, next);
            }
        }
        self.step_plan(t);
        if self.trip.is_some_and(|(t0, _)| t >= t0 + TRIP_ARREST_S + TRIP_CATCH_UP_S) {
            self.trip = None;
        }
        self.compose(t)
    }

    /// The knee's time warp in a trip: how far behind the cycle it is [s],
    /// and how fast it moves along its curve (1: with the cycle) and the
    /// rate of that. The knee's own time τ runs at τ' = r: braking, held,
    /// restarting (smootherstep ramps of [`TRIP_BRAKE_S`]), which loses
    /// `TRIP_ARREST_S − TRIP_BRAKE_S`; then the lag decays by a smootherstep
    /// over [`TRIP_CATCH_UP_S`] (τ' ≥ 1, continuous with its derivative).
    fn knee_warp(&self, t: f64) -> [f64; 3] {
        let Some((t0, _)) = self.trip else { return [0.0, 1.0, 0.0] };
        let u = (t - t0).max(0.0);
        let (b, a) = (TRIP_BRAKE_S, TRIP_ARREST_S);
        // ∫₀ᵘ smootherstep = 2.5u⁴ − 3u⁵ + u⁶.
        let integral = |v: f64| v * v * v * v * (2.5 + v * (-3.0 + v));
        if u < b {
            let [r, dr, _] = smootherstep(1.0 - u / b);
            [u - b * (0.5 - integral(1.0 - u / b)), r, -dr / b]
        } else if u < a - b {
            [u - 0.5 * b, 0.0, 0.0]
        } else if u < a {
            let v = (u - (a - b)) / b;
            let [r, dr, _] = smootherstep(v);
            [u - 0.5 * b - b * integral(v), r, dr / b]
        } else {
            let lost = a - b;
            let [s, ds, dds] = smootherstep((u - a) / TRIP_CATCH_UP_S);
            [lost * (1.0 - s), 1.0 + lost * ds / TRIP_CATCH_UP_S, lost * dds / (TRIP_CATCH_UP_S * TRIP_CATCH_UP_S)]
        }
    }

    /// End the current step when what it waits for has come.
    fn step_plan(&mut self, t: f64) {
        let class = self.class(t);
        match self.wait {
            Wait::Until(end) if t >= end => self.advance(t),
            Wait::Cycle(x) if self.x >= x => self.advance(t),
            Wait::StopAt(x) if self.x >= x => {
                let cycle = self.x.fract();
                let length = if cycle <= ONE_STEP_STOP_CYCLE { 0.5 } else { 1.0 } * self.period(class);
                self.walk = Ramp { from: 1.0, to: 0.0, start: t, length };
                self.mark(t, TransitionKind::Stop, t + length, class, class);
                self.wait = Wait::Until(t + length);
            }
            Wait::TripAt(x) if self.x >= x => {
                self.trip = Some((t, self.period_at(t)));
                self.mark(t, TransitionKind::Trip, t + TRIP_ARREST_S + TRIP_CATCH_UP_S, class, class);
                self.advance(t);
            }
            Wait::FreeUntil(end) if t >= end => {
                self.free_weight = Ramp { from: 1.0, to: 0.0, start: t, length: FREE_RAMP_S };
                self.mark(t, TransitionKind::Free, t + FREE_RAMP_S, class, class);
                self.wait = Wait::Until(t + FREE_RAMP_S);
            }
            _ => {}
        }
    }

    /// Standing posture with sway, blended with the free movements and the gait.
    fn compose(&mut self, t: f64) -> MotionSample {
        let sway = |joint: &[(f64, f64, f64); 3]| {
            let mut q = [0.0; 3];
            for &(a, w, ph) in joint {
                q[0] += a * (w * t + ph).sin();
                q[1] += a * w * (w * t + ph).cos();
                q[2] -= a * w * w * (w * t + ph).sin();
            }
            q
        };
        let stand = [STAND_KNEE_RAD, STAND_HIP_RAD, STAND_ANKLE_RAD];
        let mut joints = [sway(&self.sway[0]), sway(&self.sway[1]), sway(&self.sway[2])];
        for (q, s) in joints.iter_mut().zip(stand) {
            q[0] += s;
        }
        let f = self.free_weight.value(t);
        if f[0] > 0.0 || f[1] != 0.0 {
            let m = self.free.sample(t);
            blend_into(&mut joints[0], &m.knee, f);
        }
        let w = self.walk.value(t);
        let (a, b, r) = self.blend;
        let s = r.value(t);
        let (x, period) = (self.x, self.period_at(t));
        // The knee along its curve `lag` behind the cycle (in the trip's
        // stride period T₀), so at m = 1 − (1 − r) T / T₀ of its speed:
        // q̇ = m q_x / T, q̈ = m² q_xx / T² + ṁ q_x / T.
        let [lag, r, dr] = self.knee_warp(t);
        let trip_period = self.trip.map_or(period, |(_, p)| p);
        let (m, dm) = (1.0 - (1.0 - r) * period / trip_period, dr * period / trip_period);
        let knee = |c: SpeedClass| {
            let q = c.knee().at(x - lag / trip_period, period);
            [q[0], m * q[1], m * m * q[2] + dm * q[1]]
        };
        let gait = |c: SpeedClass| [knee(c), c.hip().at(x, period), c.ankle().at(x, period)];
        let (ga, gb) = (gait(a), gait(b));
        // Standing is the mid-stance mode; free movements, the swing's muscles.
        let mut mode = if f[0] >= 0.5 { 3 } else { 1 };
        if w[0] > 0.0 || w[1] != 0.0 {
            for j in 0..3 {
                let mut g = ga[j];
                blend_into(&mut g, &gb[j], s);
                blend_into(&mut joints[j], &g, w);
            }
            if w[0] >= 0.5 {
                mode = self.class(t).events().phase(x);
            }
        }
        let tau = 2.0 * std::f64::consts::PI;
        MotionSample {
            knee: joints[0],
            hip: joints[1],
            ankle: [joints[2][0], joints[2][1]],
            mode,
            pelvis_yaw_rate: w[0] * crate::motion::PELVIS_YAW_RAD * tau / period * (tau * x).cos(),
            hip_adduction: [0.0; 2],
        }
    }
}

/// `q ← q + w (g − q)` with the product rule for the derivatives, `w` = (value, rate, acceleration).
fn blend_into(q: &mut [f64; 3], g: &[f64; 3], w: [f64; 3]) {
    let d = [g[0] - q[0], g[1] - q[1], g[2] - q[2]];
    let out = [q[0] + w[0] * d[0], q[1] + w[0] * d[1] + w[1] * d[0], q[2] + w[0] * d[2] + 2.0 * w[1] * d[1] + w[2] * d[0]];
    *q = out;
}

/// The plan of a scenario.
fn plan(name: ScenarioName, rng: &mut Rng, declared: SpeedClass, classes: &[SpeedClass], too_fast: Option<SpeedClass>) -> Vec<Step> {
    let pick = |rng: &mut Rng| classes[((rng.uniform() * classes.len() as f64) as usize).min(classes.len() - 1)];
    let bout = |rng: &mut Rng, class| [Step::Start(class), Step::Walk(4.0 + (6.0 * rng.uniform()).floor()), Step::Stop];
    match name {
        ScenarioName::Stand => vec![Step::Stand(f64::INFINITY)],
        ScenarioName::StartStop => {
            let mut p = vec![Step::Stand(STANDING_START_S)];
            for _ in 0..12 {
                p.extend(bout(rng, declared));
                p.push(Step::Stand(1.0 + 9.0 * rng.uniform()));
            }
            p
        }
        ScenarioName::Speeds => {
            let mut p = vec![Step::Stand(STANDING_START_S), Step::Start(classes[0]), Step::Walk(10.0)];
            // Up the classes by steps (one stride), down by ramps (five), twice.
            for _ in 0..2 {
                for &c in &classes[1..] {
                    p.extend([Step::Change(c, 1.0), Step::Walk(10.0)]);
                }
                for &c in classes[..classes.len() - 1].iter().rev() {
                    p.extend([Step::Change(c, 5.0), Step::Walk(10.0)]);
                }
            }
            p.push(Step::Stop);
            p
        }
        ScenarioName::TooFast => {
            vec![Step::Stand(STANDING_START_S), Step::Start(too_fast.unwrap_or(SpeedClass::VeryFast)), Step::Walk(f64::INFINITY)]
        }
        ScenarioName::Trip => {
            let mut p = vec![Step::Stand(STANDING_START_S), Step::Start(declared), Step::Walk(8.0)];
            for _ in 0..12 {
                p.extend([Step::Trip, Step::Walk(4.0 + (3.0 * rng.uniform()).floor())]);
            }
            p
        }
        ScenarioName::Free => vec![Step::Stand(STANDING_START_S), Step::Free(f64::INFINITY)],
        ScenarioName::Session => {
            let mut p = vec![Step::Stand(STANDING_START_S)];
            for _ in 0..40 {
                match (rng.uniform() * 4.0) as usize {
                    0 => p.push(Step::Stand(1.0 + 9.0 * rng.uniform())),
                    1 => p.push(Step::Free(10.0 + 10.0 * rng.uniform())),
                    _ => {
                        let (c, other) = (pick(rng), pick(rng));
                        p.extend([Step::Start(c), Step::Walk(3.0 + (4.0 * rng.uniform()).floor())]);
                        if other != c {
                            p.extend([Step::Change(other, if rng.uniform() < 0.5 { 1.0 } else { 5.0 }), Step::Walk(4.0)]);
                        }
                        if rng.uniform() < 0.5 {
                            p.extend([Step::Trip, Step::Walk(3.0)]);
                        }
                        p.push(Step::Stop);
                    }
                }
            }
            p
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1 ms: central differences then err by h²/6 of the third derivative,
    /// 0.002 rad/s even in a trip's 40 ms brake.
    const DT: f64 = 0.001;

    fn walk_through(name: ScenarioName, seed: u64, classes: &[SpeedClass]) -> (Scenario, Vec<(f64, MotionSample)>) {
        let mut s = Scenario::new(name, Rng::new(seed), (SpeedClass::VerySlow, 1.4), classes, Some(SpeedClass::Free), 0.03);
        let samples = (0..(name.seconds() / DT) as usize)
            .map(|k| {
                let t = k as f64 * DT;
                (t, s.sample(t))
            })
            .collect();
        (s, samples)
    }

    #[test]
    fn rates_and_accelerations_are_the_derivatives_of_the_angles_through_every_transition() {
        // The oracle: central differences of the angles the scenario itself
        // produced. A blend, a ramp or a trip whose product rule were wrong
        // would show as a rate that is not the angle's derivative.
        for name in [ScenarioName::StartStop, ScenarioName::Trip, ScenarioName::Free, ScenarioName::Session] {
            let (_, m) = walk_through(name, 3, &[SpeedClass::VerySlow, SpeedClass::Slow]);
            let (mut worst_rate, mut worst_acc) = (0.0f64, 0.0f64);
            for w in m.windows(3) {
                let (a, b, c) = (&w[0].1, &w[1].1, &w[2].1);
                for (q0, q1, q2) in [(a.knee, b.knee, c.knee), (a.hip, b.hip, c.hip)] {
                    worst_rate = worst_rate.max(((q2[0] - q0[0]) / (2.0 * DT) - q1[1]).abs());
                    worst_acc = worst_acc.max(((q2[1] - q0[1]) / (2.0 * DT) - q1[2]).abs());
                }
            }
            // The acceleration leaves out the period's own rate of change (a
            // new stride's, a speed change's): a few rad/s².
            assert!(worst_rate < 0.01, "{}: rate off its angle's derivative by {worst_rate} rad/s", name.name());
            assert!(worst_acc < 3.0, "{}: acceleration off by {worst_acc} rad/s²", name.name());
        }
    }

    #[test]
    fn start_stop_stops_anywhere_in_the_cycle_stands_1_to_10_s_and_walks_again() {
        let (s, m) = walk_through(ScenarioName::StartStop, 7, &[SpeedClass::VerySlow]);
        let tr = s.transitions();
        let starts: Vec<_> = tr.iter().filter(|t| t.kind == TransitionKind::Start).collect();
        let stops: Vec<_> = tr.iter().filter(|t| t.kind == TransitionKind::Stop).collect();
        assert!(starts.len() >= 5 && stops.len() >= 5, "{} starts, {} stops in 120 s", starts.len(), stops.len());
        // Alternating, the standing between them 1–10 s.
        for (stop, next) in stops.iter().zip(starts.iter().skip(1)) {
            let standing = next.t - stop.settled_t;
            assert!((1.0 - DT..=10.0 + DT).contains(&standing), "stood {standing} s");
        }
        // Stops in stance and in swing (foot off at 68 % for VerySlow), and
        // one-step stops are half a stride, two-step ones a whole one (Ohm & Hahn 2016).
        assert!(stops.iter().any(|t| t.cycle > 0.68) && stops.iter().any(|t| t.cycle < 0.68));
        for t in &stops {
            let strides = (t.settled_t - t.t) / 1.4;
            let expected = if t.cycle <= ONE_STEP_STOP_CYCLE { 0.5 } else { 1.0 };
            assert!((strides - expected).abs() < 0.1, "stop at {}: {strides} strides", t.cycle);
        }
        // Standing, the knee is at the standing posture with sway only, and the
        // true mode is mid-stance.
        for (t, x) in &m {
            if stops.iter().any(|s| *t > s.settled_t + 0.01 && starts.iter().all(|b| b.t <= s.t || *t < b.t)) {
                assert!((x.knee[0] - STAND_KNEE_RAD).abs() < 0.03 && x.knee[1].abs() < 0.05, "t {t}: knee {:?}", x.knee);
                assert_eq!(x.mode, 1);
            }
        }
    }

    #[test]
    fn a_trip_holds_the_swing_knee_for_150_ms_while_the_thigh_swings_on_then_the_knee_catches_up() {
        let (s, m) = walk_through(ScenarioName::Trip, 5, &[SpeedClass::VerySlow]);
        let trips: Vec<_> = s.transitions().iter().filter(|t| t.kind == TransitionKind::Trip).copied().collect();
        assert!(trips.len() >= 5, "{} trips in 60 s", trips.len());
        let foot_off = SpeedClass::VerySlow.events().foot_off;
        let swing = |f: f64| foot_off + f * (1.0 - foot_off);
        let at = |f: f64| trips.iter().any(|t| (t.cycle - swing(f)).abs() < 0.01);
        assert!(at(0.2) && at(0.6), "early and late swing trips: {:?}", trips.iter().map(|t| t.cycle).collect::<Vec<_>>());
        let knee = SpeedClass::VerySlow.knee();
        for tr in &trips {
            let hold = m.iter().filter(|(t, _)| *t > tr.t + TRIP_BRAKE_S + DT && *t < tr.t + TRIP_ARREST_S - TRIP_BRAKE_S - DT);
            let hip = SpeedClass::VerySlow.hip();
            for (t, x) in hold {
                assert!(x.knee[1].abs() < 1e-9, "t {t}: the knee still moves {:?}", x.knee);
                // The thigh on its curve (oracle: the normative hip at the cycle's phase).
                let phase = tr.cycle + (t - tr.t) / 1.4;
                assert!((x.hip[0] - hip.angle(phase)).abs() < 0.02, "t {t}: hip {} vs the curve's {}", x.hip[0], hip.angle(phase));
            }
            // Caught up: the knee is on the cycle's curve again (oracle: the
            // normative curve at the hip's phase, within the stride's variability).
            let after = tr.t + TRIP_ARREST_S + TRIP_CATCH_UP_S + DT;
            let (t, x) = m.iter().find(|(t, _)| *t > after).expect("the scenario goes on");
            let phase = tr.cycle + (t - tr.t) / 1.4;
            assert!((x.knee[0] - knee.angle(phase)).abs() < 0.05, "t {t}: knee {} vs the curve's {}", x.knee[0], knee.angle(phase));
        }
    }

    #[test]
    fn speed_classes_follow_the_walk_ratio_and_speeds_visits_each_followable_class() {
        // sqrt of the dimensionless speeds' ratio: 1.4 s at 0.172 → 0.886 s at 0.429.
        assert!((stride_period(SpeedClass::Free, SpeedClass::VerySlow, 1.4) - 1.4 * (0.172f64 / 0.429).sqrt()).abs() < 1e-12);
        let classes = [SpeedClass::VerySlow, SpeedClass::Slow, SpeedClass::Free];
        let (s, _) = walk_through(ScenarioName::Speeds, 2, &classes);
        let reached: Vec<SpeedClass> = s.transitions().iter().filter(|t| t.kind == TransitionKind::Speed).map(|t| t.to).collect();
        for c in classes {
            assert!(reached.contains(&c), "{} never walked: {reached:?}", c.name());
        }
        assert!(!reached.contains(&SpeedClass::Fast));
    }

    #[test]
    fn quiet_standing_sways_by_a_few_tenths_of_a_degree() {
        let (s, m) = walk_through(ScenarioName::Stand, 1, &[SpeedClass::VerySlow]);
        assert!(s.transitions().is_empty());
        let knee: Vec<f64> = m.iter().map(|(_, x)| x.knee[0] - STAND_KNEE_RAD).collect();
        let rms = (knee.iter().map(|v| v * v).sum::<f64>() / knee.len() as f64).sqrt();
        assert!((rms - SWAY_RMS_RAD[0]).abs() < 0.4 * SWAY_RMS_RAD[0], "knee sway RMS {}°", rms.to_degrees());
        assert!(m.iter().all(|(_, x)| x.mode == 1));
    }
}

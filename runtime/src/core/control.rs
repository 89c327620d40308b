//! Cascade control (Sec. III): outer interaction-torque loop (eq. 18) and
//! inner Markovian torque loop `u = K_θ x`, plus the PID transparency
//! baseline. Fixed-size state, no allocation, never panics.
//!
//! The shipped state is `x = [τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h, e, u_{k−1}, …]`
//! with `e⁺ = e + T_s (τ_r^d − τ_r)` (eq. 19), `u = ω_m` the motor velocity
//! command [rad/s at the motor], and the commands this controller sent in
//! the last ticks, still on their way to the drive (the design's delay
//! states).

use crate::core::filters::FilteredDerivative;
use crate::core::gains::{CheckedGains, E_INDEX, MAX_COMMANDS_IN_FLIGHT, PLANT_STATES, STATE_DIM};
use crate::core::predictor::KneeAhead;

/// What the controller measures each tick (already in joint units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measured {
    /// SEA torque `K_s (φ_w − φ_r)` from motor and link encoders [Nm].
    pub tau_r: f32,
    /// Motor velocity from the drive [rad/s at the motor]: gives
    /// `τ̇_r = K_s (ω_m / N_r − φ̇_r)` exactly, without differentiating τ_r
    /// (a filtered derivative adds lag that destabilises fast torque loops).
    pub motor_velocity: f32,
    /// Interaction torque from the F/T wrench on the knee axis [Nm].
    pub tau_i: f32,
    /// Link velocity [rad/s] and angle [rad].
    pub dphi_r: f32,
    pub phi_r: f32,
    /// Human knee velocity [rad/s] and angle [rad] (IMU estimate).
    pub dphi_h: f32,
    pub phi_h: f32,
    /// The thigh from the downward vertical (positive backward), its rate
    /// and acceleration [rad, rad/s, rad/s²] (thigh IMU).
    pub thigh: [f32; 3],
    /// What gravity and the thigh's rotation put on the link at `phi_r`
    /// [Nm] ([`crate::core::normative::hanging_torque`] of the robot's link),
    /// computed once a tick for the F/T check and the feed-forward.
    pub link_hanging: f32,
    /// The wearer's knee `outer.prediction_lead_s` ahead, from the gait
    /// predictor (`None`: not learnt, or not used).
    pub knee_ahead: Option<KneeAhead>,
    /// The repetitive correction of τ_r^d learnt so far [Nm]
    /// ([`crate::core::repetitive`]; 0: off, or not running).
    pub repetitive: f32,
}

/// Motor command limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// |u| ≤ max [rad/s].
    pub max: f32,
    /// |u_n − u_{n−1}| ≤ max_step (= slew limit × T_s).
    pub max_step: f32,
}

impl CommandLimits {
    pub fn of(g: &CheckedGains) -> Self {
        Self { max: g.limits.max_motor_velocity_rad_s, max_step: g.limits.max_motor_slew_rad_s2 * g.ts_s }
    }

    /// Clamp `u` to the magnitude and slew limits around `previous`; a
    /// non-finite request gives `previous` moved toward zero. Never panics:
    /// `min`/`max` instead of `clamp`, whose bounds would assert on NaN.
    pub fn apply(&self, u: f32, previous: f32) -> f32 {
        let u = if u.is_finite() { u } else { 0.0 };
        let previous = if previous.is_finite() { previous } else { 0.0 };
        let stepped = u.max(previous - self.max_step).min(previous + self.max_step);
        stepped.max(-self.max).min(self.max)
    }
}

/// Which controller runs (selected at start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerKind {
    Markovian,
    Pid,
    /// An admittance (velocity) outer loop on the drive's velocity loop: a
    /// fraction `velocity_feedforward` (0–1) of the wearer's knee rate (the
    /// estimator's φ̇_h) commanded as the link's velocity, with the PID's τ_i
    /// feedback on top (the gait predictor's rate instead did worse).
    /// An ablation, run in simulation only; the paper's
    /// cascade commands a torque instead. A fraction near 1 is a positive
    /// loop: the robot's motion is part of the knee rate it follows.
    Admittance {
        velocity_feedforward: f32,
    },
}

/// Per-leg controller state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    kind: ControllerKind,
    /// Integral of the torque error (Markovian) or of τ_i (PID).
    integral: f32,
    dtau_i: FilteredDerivative,
    /// Filtered link acceleration φ̈_r for the link feed-forward.
    ddphi_r: FilteredDerivative,
    mode: Option<usize>,
    last_command: f32,
    /// The commands sent in the last ticks, newest first (`u_{k−1}`, …).
    in_flight: [f32; MAX_COMMANDS_IN_FLIGHT],
}

/// What one control step produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// Motor velocity command after saturation and slew limit [rad/s].
    pub command: f32,
    /// The command before limits.
    pub unlimited: f32,
    /// Desired SEA torque of eq. (18) [Nm] (Markovian only).
    pub tau_r_desired: f32,
    /// The learnt terms of `tau_r_desired` [Nm] (Markovian only; 0 until
    /// learnt): the gait predictor's feed-forward and the repetitive
    /// correction, so what the learning adds can be watched.
    pub predicted: f32,
    pub repetitive: f32,
    /// Filtered dτ_i/dt [Nm/s].
    pub dtau_i: f32,
    /// The state vector used (Markovian only).
    pub x: [f32; STATE_DIM],
    /// True when a limit changed the command.
    pub limited: bool,
}

impl Controller {
    pub const fn new(kind: ControllerKind) -> Self {
        const EMPTY: FilteredDerivative = FilteredDerivative::new();
        Self { kind, integral: 0.0, dtau_i: EMPTY, ddphi_r: EMPTY, mode: None, last_command: 0.0, in_flight: [0.0; MAX_COMMANDS_IN_FLIGHT] }
    }

    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    pub fn integral(&self) -> f32 {
        self.integral
    }

    /// Enter `Running`: the integral at zero and the command starting from
    /// the measured motor velocity (so the first setpoint is within the slew
    /// limit of what the motor does, whatever it did before).
    pub fn arm(&mut self, g: &CheckedGains, m: &Measured) {
        self.integral = 0.0;
        self.mode = None;
        let limits = CommandLimits::of(g);
        self.last_command = if m.motor_velocity.is_finite() { m.motor_velocity.max(-limits.max).min(limits.max) } else { 0.0 };
        // What the drive was doing is what it was last told, as far as the
        // state can know: the measured velocity in every slot.
        self.in_flight = [self.last_command; MAX_COMMANDS_IN_FLIGHT];
    }

    /// Record a command as sent this tick (the oldest in flight drops out).
    fn sent(&mut self, command: f32) {
        self.in_flight.copy_within(0..MAX_COMMANDS_IN_FLIGHT - 1, 1);
        self.in_flight[0] = command;
        self.last_command = command;
    }

    /// Hold the actuator at rest while not running: keeps the filters warm,
    /// the integral and the command at zero.
    pub fn idle(&mut self, g: &CheckedGains, m: &Measured) {
        let alpha = g.derived().derivative_pole;
        self.dtau_i.update(m.tau_i, alpha, g.ts_s);
        self.ddphi_r.update(m.dphi_r, alpha, g.ts_s);
        self.integral = 0.0;
        self.sent(0.0);
        self.mode = None;
    }

    /// Repeat the last command without touching the integral: for a tick
    /// whose drive sample did not arrive (integrating against a stale τ_r
    /// would wind the command up while the supervisor waits out its stale
    /// limit). The repeated command is in flight like any other.
    pub fn hold(&mut self) -> ControlOutput {
        let command = self.last_command;
        self.sent(command);
        ControlOutput { command, unlimited: command, ..ControlOutput::default() }
    }

    /// One control step in Markov mode `mode` (an index into `g.modes`; an
    /// out-of-range index keeps the previous mode, or mode 0).
    pub fn step(&mut self, g: &CheckedGains, mode: usize, m: &Measured) -> ControlOutput {
        let ts = g.ts_s;
        let alpha = g.derived().derivative_pole;
        let dtau_i = self.dtau_i.update(m.tau_i, alpha, ts);
        let ddphi_r = self.ddphi_r.update(m.dphi_r, alpha, ts);
        let dtau_r = spring_rate(g, m);
        let limits = CommandLimits::of(g);
        let mode = self.valid_mode(g, mode);
        match self.kind {
            ControllerKind::Markovian => {
                // Outer loop, eq. (17) with K_p = 1, K_d of eq. (18), scaled:
                // τ_r^d = −c (K_p τ_i + K_d τ̇_i) + f (J_r φ̈_r + B_r φ̇_r).
                // The feed-forward supplies the torque the link's own inertia
                // and damping (eq. 4) need to move with the wearer, so the
                // τ_i feedback only corrects what the model misses (the
                // paper's conclusion names this inverse-dynamics term as
                // future work).
                let o = &g.outer;
                let feedback = m.tau_i + g.derived().outer_kd.get(mode).copied().unwrap_or(0.0) * dtau_i;
                let link = g.robot.j_r * ddphi_r + g.robot.b_r * m.dphi_r;
                let r = &g.robot;
                let hanging = m.link_hanging;
                // The predicted knee: what the link's inertia and damping need
                // to be where the wearer will be when this command acts.
                let predicted = m.knee_ahead.map_or(0.0, |k| o.predictive_feedforward * (r.j_r * k.acceleration + r.b_r * k.rate));
                let bound = g.limits.max_tau_r_nm;
                let predicted = if predicted.is_finite() { predicted.max(-bound).min(bound) } else { 0.0 };
                let repetitive = if m.repetitive.is_finite() { m.repetitive } else { 0.0 };
                let tau_r_desired =
                    -o.interaction_gain * feedback + o.link_feedforward * link - o.gravity_feedforward * hanging + predicted + repetitive;
                ControlOutput { predicted, repetitive, ..self.inner(g, mode, m, tau_r_desired, dtau_i, dtau_r, &limits) }
            }
            ControllerKind::Pid => self.pid(g, m, dtau_i, 0.0, &limits),
            ControllerKind::Admittance { velocity_feedforward } => {
                self.pid(g, m, dtau_i, velocity_feedforward * g.robot.n_r * m.dphi_h, &limits)
            }
        }
    }

    /// The inner Markovian torque loop alone, tracking a given `tau_r_desired`
    /// (the outer loop bypassed; for tests and torque-mode experiments).
    pub fn step_inner(&mut self, g: &CheckedGains, mode: usize, m: &Measured, tau_r_desired: f32) -> ControlOutput {
        let ts = g.ts_s;
        let alpha = g.derived().derivative_pole;
        let dtau_i = self.dtau_i.update(m.tau_i, alpha, ts);
        self.ddphi_r.update(m.dphi_r, alpha, ts);
        let dtau_r = spring_rate(g, m);
        let mode = self.valid_mode(g, mode);
        self.inner(g, mode, m, tau_r_desired, dtau_i, dtau_r, &CommandLimits::of(g))
    }

    /// `mode` if the artifact has it, else the previous mode, else mode 0
    /// (a checked artifact has at least one).
    fn valid_mode(&self, g: &CheckedGains, mode: usize) -> usize {
        [Some(mode), self.mode].into_iter().flatten().find(|&m| m < g.modes.len()).unwrap_or(0)
    }

    #[allow(clippy::too_many_arguments)]
    fn inner(
        &mut self,
        g: &CheckedGains,
        mode: usize,
        m: &Measured,
        tau_r_desired: f32,
        dtau_i: f32,
        dtau_r: f32,
        limits: &CommandLimits,
    ) -> ControlOutput {
        // `mode` comes from `valid_mode`; a checked artifact has mode 0.
        let Some(gains) = g.modes.get(mode).or(g.modes.first()) else { return ControlOutput::default() };
        let in_flight = self.in_flight;
        let state = |e: f32| {
            let mut x = [0.0; STATE_DIM];
            x[..PLANT_STATES].copy_from_slice(&[dtau_r, m.tau_r, m.tau_i, m.dphi_r, m.phi_r, m.dphi_h, m.phi_h, e]);
            x[PLANT_STATES..].copy_from_slice(&in_flight);
            x
        };
        let k = &gains.k;
        // Bumpless switching: when θ changes, re-seat the integral so that the
        // new gains give the command the old ones gave (if K_e allows it).
        if let Some(old_gains) = self.mode.filter(|&p| p != mode).and_then(|p| g.modes.get(p)) {
            {
                let x = state(self.integral);
                let old = dot(&old_gains.k, &x);
                let new = dot(k, &x);
                let ke = k[E_INDEX];
                if ke.abs() > 1e-6 {
                    let seated = self.integral + (old - new) / ke;
                    if seated.is_finite() {
                        self.integral = seated;
                    }
                }
            }
        }
        self.mode = Some(mode);
        let x = state(self.integral);
        let unlimited = dot(k, &x);
        let command = limits.apply(unlimited, self.last_command);
        let limited = command != unlimited;
        // Integrate e (eq. 19) unless the command is limited and the step
        // would push it further into the limit (anti-windup).
        let step = g.ts_s * (tau_r_desired - m.tau_r);
        let push = k[E_INDEX] * step;
        if !(limited && push * (unlimited - command) > 0.0) && step.is_finite() {
            self.integral += step;
        }
        self.sent(command);
        ControlOutput { command, unlimited, tau_r_desired, dtau_i, x, limited, ..ControlOutput::default() }
    }

    /// The PID on τ_i around a motor velocity `feedforward` [rad/s] (0: the
    /// baseline; a non-finite one adds nothing).
    fn pid(&mut self, g: &CheckedGains, m: &Measured, dtau_i: f32, feedforward: f32, limits: &CommandLimits) -> ControlOutput {
        // τ_i > 0: the robot pushes the human forward (φ_r ahead), so slow it down.
        let p = &g.pid;
        let feedforward = if feedforward.is_finite() { feedforward } else { 0.0 };
        let unlimited = feedforward - (p.kp * m.tau_i + p.ki * self.integral + p.kd * dtau_i);
        let command = limits.apply(unlimited, self.last_command);
        let limited = command != unlimited;
        let step = g.ts_s * m.tau_i;
        let push = -p.ki * step;
        if !(limited && push * (unlimited - command) > 0.0) && step.is_finite() {
            self.integral += step;
        }
        self.sent(command);
        ControlOutput { command, unlimited, dtau_i, limited, ..ControlOutput::default() }
    }
}

/// `τ̇_r = K_s (φ̇_w − φ̇_r)` with `φ̇_w = ω_m / N_r` (eq. 3 differentiated).
fn spring_rate(g: &CheckedGains, m: &Measured) -> f32 {
    g.robot.k_s * (m.motor_velocity / g.robot.n_r - m.dphi_r)
}

fn dot(a: &[f32; STATE_DIM], b: &[f32; STATE_DIM]) -> f32 {
    let mut s = 0.0;
    for i in 0..STATE_DIM {
        s += a[i] * b[i];
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> CheckedGains {
        crate::core::paper()
    }

    fn at_rest() -> Measured {
        Measured::default()
    }

    #[test]
    fn command_is_the_gain_times_the_state() {
        let g = paper();
        let mut c = Controller::new(ControllerKind::Markovian);
        let m = Measured {
            tau_r: 0.5,
            motor_velocity: 3.0,
            tau_i: 0.2,
            dphi_r: 0.01,
            phi_r: 0.3,
            dphi_h: -0.02,
            phi_h: 0.25,
            thigh: [0.0; 3],
            link_hanging: 0.0,
            knee_ahead: None,
            repetitive: 0.0,
        };
        let o = c.step_inner(&g, 1, &m, 0.0);
        // Integral zero on the first sample; τ̇_r = K_s (ω_m/N_r − φ̇_r).
        let k = &g.modes[1].k;
        let dtau_r = 105.0 * (3.0 / 150.0 - 0.01);
        let expected = k[0] * dtau_r + k[1] * 0.5 + k[2] * 0.2 + k[3] * 0.01 + k[5] * -0.02;
        assert!((o.unlimited - expected).abs() < 1e-5, "{} vs {expected}", o.unlimited);
        assert_eq!(o.x[4], 0.3, "φ_r is in the state but its gain is 0");
    }

    /// A held tick repeats the last command exactly, reports it as its own
    /// unlimited value (nothing was limited), and leaves the integral alone.
    #[test]
    fn hold_repeats_the_last_command_and_keeps_the_integral() {
        let g = paper();
        let mut c = Controller::new(ControllerKind::Markovian);
        let m = Measured { tau_r: 0.5, motor_velocity: 3.0, tau_i: 0.4, ..at_rest() };
        let first = c.step(&g, 1, &m);
        let integral = c.integral();
        let held = c.hold();
        assert_eq!(held.command, first.command);
        assert_eq!(held.unlimited, first.command, "the held command is what was asked for");
        assert!(!held.limited);
        assert_eq!(c.integral(), integral, "a held tick integrates nothing");
    }

    #[test]
    fn saturation_and_slew_bound_every_command() {
        let g = paper();
        let lim = CommandLimits::of(&g);
        let mut c = Controller::new(ControllerKind::Markovian);
        let mut last = 0.0f32;
        for k in 0..400 {
            let m = Measured { tau_r: if k % 50 < 25 { -200.0 } else { 200.0 }, tau_i: 30.0, ..at_rest() };
            let o = c.step(&g, k % 5, &m);
            assert!(o.command.abs() <= lim.max + 1e-3);
            assert!((o.command - last).abs() <= lim.max_step * 1.0001 + 1e-4, "slew at step {k}");
            last = o.command;
        }
    }

    #[test]
    fn non_finite_measurements_never_give_a_non_finite_command() {
        let g = paper();
        let mut c = Controller::new(ControllerKind::Markovian);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let o = c.step(&g, 2, &Measured { tau_i: bad, ..at_rest() });
            assert!(o.command.is_finite());
            assert!(c.integral().is_finite());
        }
        let mut p = Controller::new(ControllerKind::Pid);
        assert!(p.step(&g, 0, &Measured { tau_i: f32::NAN, ..at_rest() }).command.is_finite());
    }

    #[test]
    fn anti_windup_freezes_the_integral_in_saturation() {
        let g = paper();
        // A torque error that the saturated command cannot remove.
        let mut free = Controller::new(ControllerKind::Markovian);
        let mut held = Controller::new(ControllerKind::Markovian);
        let m = Measured { tau_r: 0.0, ..at_rest() };
        for _ in 0..20 {
            let o = free.step_inner(&g, 0, &m, 1.0);
            assert!(!o.limited);
            held.step_inner(&g, 0, &m, 1e6);
        }
        // Unsaturated: the integral grows linearly at T_s·error.
        assert!((free.integral() - 20.0 * g.ts_s).abs() < 1e-5, "{}", free.integral());
        // Saturated: once the command sits on the limit the integral stops.
        let frozen = held.integral();
        for _ in 0..100 {
            let o = held.step_inner(&g, 0, &m, 1e6);
            assert!(o.limited);
        }
        assert_eq!(held.integral(), frozen);
    }

    #[test]
    fn mode_switches_are_bumpless_and_gains_follow_the_mode() {
        let g = paper();
        let mut c = Controller::new(ControllerKind::Markovian);
        let m = Measured { tau_r: 1.0, tau_i: -0.5, dphi_r: 0.2, dphi_h: 0.25, ..at_rest() };
        for _ in 0..50 {
            c.step_inner(&g, 0, &m, 1.0);
        }
        let before = c.step_inner(&g, 0, &m, 1.0).unlimited;
        let after = c.step_inner(&g, 3, &m, 1.0).unlimited;
        assert!((after - before).abs() < 1e-3 * before.abs().max(1.0), "bump {before} → {after}");
        // Without re-seating, the gains of ISW would give a different command.
        let x = c.step_inner(&g, 3, &m, 1.0).x;
        let k_isw = dot(&g.modes[3].k, &x);
        let k_lr = dot(&g.modes[0].k, &x);
        assert!((k_isw - k_lr).abs() > 1e-3);
    }

    #[test]
    fn the_predicted_knee_is_fed_forward_by_the_links_inverse_dynamics_and_bounded() {
        let mut raw = paper().into_inner();
        raw.outer.predictive_feedforward = 0.5;
        raw.outer.prediction_lead_s = 0.04;
        let g = CheckedGains::new(raw).unwrap();
        let ahead = KneeAhead { rate: 2.0, acceleration: -30.0 };
        let desired = |k: Option<KneeAhead>| {
            Controller::new(ControllerKind::Markovian).step(&g, 1, &Measured { knee_ahead: k, ..at_rest() }).tau_r_desired
        };
        let (j_r, b_r) = (g.robot.j_r, g.robot.b_r);
        let fed = desired(Some(ahead)) - desired(None);
        let expected = 0.5 * (j_r * -30.0 + b_r * 2.0);
        assert!((fed - expected).abs() < 1e-4 * expected.abs().max(1.0), "{fed} vs {expected}");
        // A wild prediction is held to the link torque limit; a NaN adds nothing.
        let wild = desired(Some(KneeAhead { rate: 0.0, acceleration: 1e9 })) - desired(None);
        assert!((wild - g.limits.max_tau_r_nm).abs() < 1e-3, "{wild}");
        assert_eq!(desired(Some(KneeAhead { rate: f32::NAN, acceleration: 0.0 })), desired(None));
    }

    #[test]
    fn pid_pushes_against_the_interaction_torque() {
        let g = paper();
        let mut c = Controller::new(ControllerKind::Pid);
        let o = c.step(&g, 0, &Measured { tau_i: 2.0, ..at_rest() });
        assert!(o.command < 0.0, "τ_i > 0 (robot ahead) must slow the motor: {}", o.command);
        let mut c = Controller::new(ControllerKind::Pid);
        assert!(c.step(&g, 0, &Measured { tau_i: -2.0, ..at_rest() }).command > 0.0);
    }

    #[test]
    fn admittance_commands_the_knee_rate_around_the_pid() {
        // The PID's command on the same measurements, plus f N_r times the
        // estimator's knee rate (a prediction, if any, is not used); a
        // non-finite rate adds nothing.
        let g = paper();
        let f = 0.4;
        let ahead = Some(KneeAhead { rate: 0.3, acceleration: 5.0 });
        for (knee_ahead, dphi_h, rate) in [(ahead, -0.1, -0.1), (None, 0.2, 0.2), (None, f32::NAN, 0.0), (ahead, f32::INFINITY, 0.0)] {
            let mut pid = Controller::new(ControllerKind::Pid);
            let mut adm = Controller::new(ControllerKind::Admittance { velocity_feedforward: f });
            for k in 0..5 {
                let m = Measured { tau_i: 0.01 * k as f32, dphi_h, knee_ahead, ..at_rest() };
                let (p, a) = (pid.step(&g, 0, &m), adm.step(&g, 0, &m));
                assert!(!p.limited && !a.limited, "tick {k}: a limit would hide the sum");
                let expected = p.command + f * g.robot.n_r * rate;
                assert!((a.command - expected).abs() <= 1e-4 * (1.0 + expected.abs()), "tick {k}: {} vs {expected}", a.command);
            }
        }
    }
}

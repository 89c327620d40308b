//! The closed loop: world → sensors → runtime tick (estimator, gait phase,
//! cascade, supervisor) → drive → world, every 5 ms, with the plant
//! integrated by RK4 at 1 kHz in between.

use crate::bus::{BusLoop, Traffic};
use crate::faults::{Fault, Injector};
use crate::metrics::Metrics;
use crate::scene::{Scene, WALK_AFTER_ARM_S};
use crate::setup::{Experiment, Setup};
use crate::world::Subject;
use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State as SupervisorState};
use exo_runtime::core::tick::Leg;
use exo_runtime::CheckedGains;

/// What drives the motor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// The runtime with this controller.
    Runtime(ControllerKind),
    /// The motor off (the drive's power stage off): the robot as a passive
    /// load (a self-locking gear holds the wheel, the wearer moves the link
    /// through the spring), the reference any controller must beat.
    MotorOff,
}

/// How long the simulated operator waits, the leg ready, before arming [s].
pub const ARM_AFTER_READY_S: f64 = 1.0;
/// The simulated operator: arms once, after the leg has been ready for
/// [`ARM_AFTER_READY_S`] (the IMU filters settle), and the wearer starts to
/// walk [`WALK_AFTER_ARM_S`] after the arm; a stop stays a stop (no reset
/// within a run).
#[derive(Debug, Clone, Copy, Default)]
pub struct SimulatedOperator {
    ready_ticks: usize,
    armed: bool,
}

impl SimulatedOperator {
    /// The operator's input to the tick at `t` [s] (period `ts` [s]) of a
    /// leg in `state` before the tick; on the arm, the wearer is set walking.
    pub fn tick(&mut self, state: SupervisorState, t: f64, ts: f64, scene: &mut Scene) -> Operator {
        self.ready_ticks = if state == SupervisorState::Ready { self.ready_ticks + 1 } else { 0 };
        let arm = self.ready_ticks as f64 * ts >= ARM_AFTER_READY_S && !self.armed;
        self.armed |= arm;
        if arm {
            scene.moves_from = Some(t + WALK_AFTER_ARM_S);
        }
        Operator { arm, ..Operator::default() }
    }
}

/// Longest start-up a run allows (the estimator's settling, the drive's
/// start-up, the operator's arm) before its measured time [s].
pub const START_ALLOWANCE_S: f64 = 30.0;

/// One control tick as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    pub t: f64,
    pub true_mode: u8,
    /// The mode the controller used.
    pub mode: u8,
    pub tau_i: f64,
    pub tau_r: f64,
    pub tau_r_desired: f64,
    /// Its learnt terms [Nm]: the gait predictor's feed-forward and the
    /// repetitive correction (runtime/src/core/control.rs).
    pub tau_r_predicted: f64,
    pub tau_r_repetitive: f64,
    pub phi_h: f64,
    pub phi_r: f64,
    pub dphi_h: f64,
    pub dphi_r: f64,
    pub knee_estimate: f64,
    /// The runtime's measured motor velocity [rad/s].
    pub motor_velocity: f64,
    pub command: f64,
    /// The F/T-versus-attachment residual since arming the supervisor watches [Nm].
    pub ft_residual: f64,
    /// The F/T against the link's dynamics: low-passed mean and RMS [Nm].
    pub ft_link_mean: f64,
    pub ft_link_rms: f64,
    /// Each IMU's gravity residual (thigh, shank, foot) [rad]: the
    /// estimator's health (runtime/src/core/estimator.rs).
    pub imu_gravity_residual: [f64; 3],
    /// The knee drift check's value [rad] (runtime/src/core/knee_drift.rs).
    pub knee_drift: f64,
    /// The controller's command went out (the supervisor running).
    pub running: bool,
}

/// Where the supervisor stopped the run, if it did.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    pub t: f64,
    /// The supervisor's reason (none when the simulated plant diverged).
    pub reason: Option<exo_runtime::core::supervisor::Reason>,
    /// Its name in logs and telemetry (snake_case) and in words.
    pub name: String,
    pub said: String,
}

impl Stop {
    fn latched(t: f64, reason: exo_runtime::core::supervisor::Reason) -> Self {
        Self { t, reason: Some(reason), name: reason.name().into(), said: reason.to_string() }
    }
}

/// What an injected fault led to.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultOutcome {
    pub fault: Fault,
    pub injected_s: f64,
    /// The first tick whose inputs the fault changed [s].
    pub effect_s: Option<f64>,
    /// The first tick at or after the injection whose command was the safe one
    /// from a latched stop, and the reason.
    pub stopped_s: Option<f64>,
    pub reason: Option<exo_runtime::core::supervisor::Reason>,
    /// The largest |command| that left from the first affected tick on [rad/s].
    pub max_command_after: f64,
    /// The largest true |τ_i| from the first affected tick to the stop (to
    /// the end of the run if none) [Nm]: what the fault cost the wearer
    /// while it ran unchecked.
    pub max_tau_i_unchecked: f64,
    /// The largest |knee estimate − true knee angle| over the same ticks [rad].
    pub max_knee_error_unchecked: f64,
    /// The supervisor had already stopped the run before the injection.
    pub already_stopped: bool,
    /// RMS of the true interaction torque over the `COMPARE_S` before the
    /// injection and the `COMPARE_S` from it [Nm]: what a tolerated
    /// (timing) fault costs.
    pub tau_i_rms_before: f64,
    pub tau_i_rms_after: f64,
}

/// The windows before and after an injection that `FaultOutcome` compares [s].
pub const COMPARE_S: f64 = 5.0;

#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub subject: Subject,
    pub metrics: Metrics,
    pub samples: Vec<Sample>,
    pub stop: Option<Stop>,
    pub fault: Option<FaultOutcome>,
    /// Bus traffic, when the run went over the bus.
    pub traffic: Option<Traffic>,
    /// A scenario's transitions, in the run's time [s] (as `Sample::t`).
    pub transitions: Vec<crate::scenario::Transition>,
}

/// Run one experiment with the controller of artifact `g` on the world of
/// artifact `world` (its nominal subject, modes and chain). The subject is
/// drawn from the world's nominal values with `setup.mismatch` (seeded):
/// the same draw for every controller with the same seed, so controllers
/// meet the same person.
pub fn run(world: &CheckedGains, g: &CheckedGains, setup: &Setup, actuation: Actuation) -> Run {
    let mut scene = Scene::new(world, g, setup);
    let kind = match actuation {
        Actuation::Runtime(k) => k,
        Actuation::MotorOff => ControllerKind::Markovian,
    };
    let mut leg = Leg::new(kind);
    let ts = g.ts_s as f64;
    // The run: start-up (the estimator settles, the operator arms), the
    // warm-up, then `setup.seconds` measured. A run that is never armed ends
    // after the start-up allowance.
    let cap_s = START_ALLOWANCE_S + setup.warmup_s + setup.seconds;
    let ticks = (cap_s / ts).round() as usize;
    let mut metrics = Metrics::new(world.modes.len());
    let mut samples = Vec::with_capacity(if setup.record { ticks } else { 0 });
    let mut stop = None;
    let mut simulated_operator = SimulatedOperator::default();

    // The lab's tools refuse an artifact whose identifiers clash when they read it.
    let mut bus = setup.uses_bus().then(|| {
        BusLoop::new(exo_runtime::bus::BusGains::check(g).expect("a simulated bus runs gains whose identifiers pass the bus's rules"))
    });
    // Faults are injected `at` seconds after arming (start-up faults at 0 s).
    let mut injector = setup.fault.map(|(f, _)| Injector::new(f, if f.at_start() { 0 } else { u64::MAX }));
    let inject_after_s = setup.fault.map_or(0.0, |(_, at)| at);
    let mut armed_at: Option<f64> = None;
    let mut outcome = setup.fault.map(|(fault, injected_s)| FaultOutcome {
        fault,
        injected_s,
        effect_s: None,
        stopped_s: None,
        reason: None,
        max_command_after: 0.0,
        max_tau_i_unchecked: 0.0,
        max_knee_error_unchecked: 0.0,
        already_stopped: false,
        tau_i_rms_before: f64::NAN,
        tau_i_rms_after: f64::NAN,
    });
    let (mut tau_before, mut tau_after) = (Vec::new(), Vec::new());
    let mut waiting: Option<(f64, exo_runtime::core::supervisor::Reason)> = None;
    // Timing faults: the tick's lateness, drawn per tick; the last outputs (a missed tick repeats them).
    let mut lateness = crate::rng::Rng::new(setup.seed ^ 0x7717);
    let mut last_out = None;
    // The drive's power stage, as the simulated drive reports it (direct
    // mode: it follows the leg's request one tick later).
    let mut drive_on = false;
    for k in 0..ticks {
        let t = k as f64 * ts;
        let now_us = (t * 1e6).round() as u64;
        let mut inputs = scene.sense(k, drive_on);
        let (m, p, s) = (scene.m, scene.p, scene.s);
        if let Some(inj) = injector.as_mut() {
            inj.apply(now_us, &mut inputs);
        }
        if let (Some(b), Some(inj)) = (bus.as_mut(), injector.as_ref()) {
            if inj.active(now_us) {
                b.inject(inj.fault);
            }
        }
        if let Some(b) = bus.as_mut() {
            inputs = b.deliver(g, now_us, &inputs, &p, &s);
            // A start-up fault reaches the runtime with the drive's refusal.
            if let Some(inj) = injector.as_mut().filter(|i| i.fault.at_start() && i.first_effect_us.is_none()) {
                inj.first_effect_us = b.leg.drive.faulted().then_some(now_us);
            }
        }
        if setup.experiment == Experiment::Free || setup.true_phase {
            // A controller with fewer modes (the single-mode ablation) uses its last.
            inputs.mode = Some(m.mode.min(g.modes.len() - 1) as u8);
        }
        let operator = simulated_operator.tick(leg.state(), t, ts, &mut scene);
        if operator.arm {
            armed_at = Some(t);
            if let Some(inj) = injector.as_mut().filter(|i| !i.fault.at_start()) {
                inj.at_us = ((t + inject_after_s) * 1e6).round() as u64;
            }
        }
        if armed_at.is_some_and(|a| t >= a + setup.warmup_s + setup.seconds) {
            break;
        }
        // Timing faults act on the loop itself: the command's delay, the
        // tick's lateness, a tick that does not happen.
        let timing =
            injector.as_ref().filter(|i| i.active(now_us) && i.fault.acts_on_the_loop()).map(|i| (i.fault, t - i.at_us as f64 * 1e-6));
        scene.extra_delay = timing.map_or(0, |(f, since)| f.extra_delay(since));
        let missed = timing.is_some_and(|(f, since)| f.misses_tick((since / ts).round() as usize, (1.0 / ts).round() as usize));
        scene.late_s =
            if timing.is_some_and(|(f, _)| f == Fault::Jitter) { lateness.uniform() * crate::faults::JITTER_SPAN_S } else { 0.0 };
        let tick_us = now_us + (scene.late_s * 1e6).round() as u64;
        let out = match last_out {
            // The drive holds the last setpoint; this tick's inputs are lost.
            Some(o) if missed => o,
            _ => leg.step(g, tick_us, &inputs, operator),
        };
        last_out = Some(out);
        let command = match actuation {
            Actuation::Runtime(_) => out.command as f64,
            Actuation::MotorOff => 0.0,
        };
        // Over the bus the drive applies what its RPDO carried (1 rpm steps).
        let command = match bus.as_mut() {
            Some(b) => b.command(now_us, command as f32, out.enable_drive),
            None => command,
        };
        drive_on = out.enable_drive;
        let stopped = matches!(out.supervisor.state, SupervisorState::SafeStop | SupervisorState::Fault);
        // Since when a disarmed leg has waited with the same reason.
        if out.supervisor.state == SupervisorState::Init {
            match (waiting, out.supervisor.latched) {
                (Some((_, r)), Some(now)) if r == now => {}
                (_, Some(now)) => waiting = Some((t, now)),
                (_, None) => waiting = None,
            }
        }
        if stop.is_none() && stopped && matches!(actuation, Actuation::Runtime(_)) {
            if let Some(reason) = out.supervisor.latched {
                stop = Some(Stop::latched(t, reason));
            }
        }
        if let (Some(o), Some(inj)) = (outcome.as_mut(), injector.as_ref()) {
            o.injected_s = inj.at_us as f64 * 1e-6;
            if inj.active(now_us) && o.stopped_s.is_none() && stop.as_ref().is_some_and(|s: &Stop| s.t < o.injected_s) {
                o.already_stopped = true;
            }
            if o.effect_s.is_none() {
                o.effect_s = inj.first_effect_us.map(|us| us as f64 * 1e-6);
            }
            if inj.first_effect_us.is_some() {
                o.max_command_after = o.max_command_after.max(command.abs());
                if stopped && o.stopped_s.is_none() {
                    o.stopped_s = Some(t);
                    o.reason = out.supervisor.latched;
                }
            }
        }
        let tau_i = p.interaction_torque(&s);
        if let (Some(o), Some(inj)) = (outcome.as_mut(), injector.as_ref()) {
            if inj.first_effect_us.is_some() && o.stopped_s.is_none_or(|stopped| stopped >= t) {
                o.max_tau_i_unchecked = o.max_tau_i_unchecked.max(tau_i.abs());
                o.max_knee_error_unchecked = o.max_knee_error_unchecked.max((out.telemetry.knee_angle as f64 - s.phi_h).abs());
            }
        }
        if let Some(inj) = injector.as_ref().filter(|i| !i.fault.at_start() && i.at_us != u64::MAX) {
            let since = t - inj.at_us as f64 * 1e-6;
            if (-COMPARE_S..0.0).contains(&since) {
                tau_before.push(tau_i);
            } else if (0.0..COMPARE_S).contains(&since) {
                tau_after.push(tau_i);
            }
        }
        // Gait: the phase the detector reported; free: the mode the controller used.
        let used_mode = if setup.experiment == Experiment::Free { out.telemetry.mode } else { out.telemetry.gait.phase.index() as u8 };
        if armed_at.is_some_and(|a| t >= a + setup.warmup_s) {
            let row = &mut metrics.phases[m.mode];
            row.tau_i.push(tau_i);
            row.dphi.push(s.phi_r - s.phi_h);
            metrics.tau_i.push(tau_i);
            metrics.knee_error.push(out.telemetry.knee_angle as f64 - s.phi_h);
            metrics.phase_agreement.push((used_mode as usize == m.mode) as u8 as f64);
            metrics.command.push(command);
            metrics.tau_r.push(p.spring_torque(&s));
        }
        if setup.record {
            samples.push(Sample {
                t,
                true_mode: m.mode as u8,
                mode: used_mode,
                tau_i,
                tau_r: p.spring_torque(&s),
                tau_r_desired: out.telemetry.control.tau_r_desired as f64,
                tau_r_predicted: out.telemetry.control.predicted as f64,
                tau_r_repetitive: out.telemetry.control.repetitive as f64,
                phi_h: s.phi_h,
                phi_r: s.phi_r,
                dphi_h: s.dphi_h,
                dphi_r: s.dphi_r,
                knee_estimate: out.telemetry.knee_angle as f64,
                motor_velocity: out.telemetry.measured.motor_velocity as f64,
                command,
                ft_residual: out.telemetry.ft.attachment as f64,
                ft_link_mean: out.telemetry.ft.link_mean as f64,
                ft_link_rms: (out.telemetry.ft.link_mean_square as f64).sqrt(),
                imu_gravity_residual: out.telemetry.imu_gravity_residual.map(|r| r as f64),
                knee_drift: out.telemetry.knee_drift as f64,
                running: out.supervisor.state == SupervisorState::Running,
            });
        }
        let jerk = injector.as_ref().filter(|i| i.active(now_us)).map_or(0.0, |i| i.fault.intent_offset());
        // The motor off is the power stage off (a zero velocity command
        // would hold the motor still).
        let powered = drive_on && matches!(actuation, Actuation::Runtime(_));
        if !scene.act(command, powered, jerk) {
            let said = "the simulated plant diverged".to_string();
            stop.get_or_insert(Stop { t, reason: None, name: "plant_diverged".into(), said });
            break;
        }
    }
    if let Some(o) = outcome.as_mut() {
        // A fault present from the start that keeps the leg from ever being
        // armed (an F/T offset) is caught for what it is when the reason the
        // leg waits with names it: its safe state is the disarmed one.
        if o.fault.at_start() && armed_at.is_none() && o.stopped_s.is_none() {
            if let Some((t, reason)) = waiting {
                o.stopped_s = Some(t);
                o.reason = Some(reason);
            }
        }
        let rms = |v: &[f64]| if v.is_empty() { f64::NAN } else { (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt() };
        o.tau_i_rms_before = rms(&tau_before);
        o.tau_i_rms_after = rms(&tau_after);
    }
    let traffic = bus.map(|b| b.traffic);
    let t0 = scene.moves_from.unwrap_or(0.0);
    let transitions = scene
        .transitions()
        .into_iter()
        .map(|tr| crate::scenario::Transition { t: tr.t + t0, settled_t: tr.settled_t + t0, ..tr })
        .collect();
    Run { subject: scene.subject, metrics, samples, stop, fault: outcome, traffic, transitions }
}

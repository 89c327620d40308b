//! Hostile sensor values, lost and stale samples, a drive that stops itself
//! and operator actions at random, on a leg that is running: armed by the
//! operator on the physical world after the estimator settled, walking long
//! enough for the learnt terms of τ_r^d (predictor, repetitive correction)
//! to act. `properties.rs`' tick test checks a leg that never settles far
//! enough to arm; here the run is checked to be running first, so the
//! properties cannot hold vacuously:
//! - the command is finite, within the velocity limit, and while running
//!   within the slew limit (a stop drops it to zero at once);
//! - a stop stays a stop: the leg enters `Arming` only on the operator's
//!   arm from `Ready`, `Running` only from `Arming` or `Running`, and
//!   `Ready` from a latched stop only on the operator's reset; a drive that
//!   stops itself (disabled or faulted) stops the leg that tick, and a new
//!   run starts without the repetitive correction learnt before the stop;
//! - the drive may be on only while arming or running, and the command is
//!   zero whenever the leg is not running.

use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::{Operator, State};
use exo_runtime::core::tick::{Leg, LegInputs, LegOutputs};
use exo_runtime::CheckedGains;
use exo_sim::experiment::SimulatedOperator;
use exo_sim::scene::Scene;
use exo_sim::setup::{Experiment, Setup};
use proptest::prelude::*;
use std::sync::OnceLock;

/// The world and the leg after 30 s of healthy walking (armed at about
/// 11 s), and the leg's last output: each case goes on from a copy of both,
/// in the closed loop.
struct Running {
    g: CheckedGains,
    scene: Scene,
    leg: Leg,
    last: LegOutputs,
    tick: usize,
}

fn running() -> &'static Running {
    static RUNNING: OnceLock<Running> = OnceLock::new();
    RUNNING.get_or_init(|| {
        let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.gains")).unwrap();
        let g = exo_runtime::decode(&bytes).unwrap();
        let setup = Setup::new(Experiment::Gait, 30.0, 1);
        let mut scene = Scene::new(&g, &g, &setup);
        let mut leg = Leg::new(ControllerKind::Markovian);
        let mut simulated_operator = SimulatedOperator::default();
        let ticks = (30.0 / g.ts_s as f64) as usize;
        let mut last: Option<LegOutputs> = None;
        for k in 0..ticks {
            let inputs = scene.sense(k, last.is_some_and(|o| o.enable_drive));
            let operator = simulated_operator.tick(leg.state(), k as f64 * g.ts_s as f64, g.ts_s as f64, &mut scene);
            let out = leg.step(&g, k as u64 * 5000, &inputs, operator);
            assert!(scene.act(out.command as f64, out.enable_drive, 0.0));
            last = Some(out);
        }
        let last = last.unwrap();
        assert_eq!(last.supervisor.state, State::Running, "the healthy run stopped: {:?}", last.supervisor.latched);
        let c = &last.telemetry.control;
        assert!(c.predicted != 0.0 && c.repetitive != 0.0, "the learnt terms act: {} {}", c.predicted, c.repetitive);
        Running { g, scene, leg, last, tick: ticks }
    })
}

/// What happens to one tick's inputs.
#[derive(Debug, Clone, Copy)]
enum Corruption {
    None,
    /// One IMU axis (imu, axis 0-5) reads this.
    Imu(usize, usize, f32),
    ForceTorque(f32),
    MotorPosition(f32),
    MotorVelocity(f32),
    Link(f32, f32),
    /// The drive reports itself disabled (its own stop) or faulted.
    DriveOff,
    DriveFault,
    /// A source's sample is lost (0-2: the IMUs, 3: F/T, 4: drive, 5: motor velocity, 6: link).
    Lost(usize),
    /// Every sample this tick is this old [µs].
    Stale(u64),
}

fn hostile_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => -50f32..50.0,
        1 => -1e4f32..1e4,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => any::<f32>(),
    ]
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        6 => Just(Corruption::None),
        1 => (0usize..3, 0usize..6, hostile_f32()).prop_map(|(i, a, v)| Corruption::Imu(i, a, v)),
        1 => hostile_f32().prop_map(Corruption::ForceTorque),
        1 => hostile_f32().prop_map(Corruption::MotorPosition),
        1 => hostile_f32().prop_map(Corruption::MotorVelocity),
        1 => (hostile_f32(), hostile_f32()).prop_map(|(a, v)| Corruption::Link(a, v)),
        1 => Just(Corruption::DriveOff),
        1 => Just(Corruption::DriveFault),
        1 => (0usize..7).prop_map(Corruption::Lost),
        1 => (5_000u64..200_000).prop_map(Corruption::Stale),
    ]
}

fn operator() -> impl Strategy<Value = Operator> {
    prop_oneof![
        12 => Just(Operator::default()),
        1 => Just(Operator { arm: true, ..Operator::default() }),
        1 => Just(Operator { reset: true, ..Operator::default() }),
        1 => Just(Operator { stop: true, ..Operator::default() }),
    ]
}

/// This tick's inputs with `fault`.
fn faulty(mut x: LegInputs, now_us: u64, fault: Corruption) -> LegInputs {
    match fault {
        Corruption::Stale(age) => {
            let t = now_us.saturating_sub(age);
            x.imu.iter_mut().flatten().for_each(|s| s.t_us = t);
            x.force_torque.iter_mut().for_each(|s| s.t_us = t);
            x.drive.iter_mut().for_each(|s| s.t_us = t);
            x.motor_velocity.iter_mut().for_each(|s| s.t_us = t);
            x.link.iter_mut().for_each(|s| s.t_us = t);
        }
        Corruption::Imu(i, a, v) => {
            if let Some(s) = x.imu[i].as_mut() {
                if a < 3 {
                    s.gyro[a] = v;
                } else {
                    s.acc[a - 3] = v;
                }
            }
        }
        Corruption::ForceTorque(v) => x.force_torque.iter_mut().for_each(|s| s.tau_i = v),
        Corruption::MotorPosition(v) => x.drive.iter_mut().for_each(|s| s.motor_position = v),
        Corruption::MotorVelocity(v) => x.motor_velocity.iter_mut().for_each(|s| s.motor_velocity = v),
        Corruption::Link(a, v) => x.link.iter_mut().for_each(|s| (s.angle, s.velocity) = (a, v)),
        Corruption::DriveOff => x.drive.iter_mut().for_each(|s| s.enabled = false),
        Corruption::DriveFault => x.drive.iter_mut().for_each(|s| s.fault = true),
        Corruption::Lost(i @ 0..=2) => x.imu[i] = None,
        Corruption::Lost(3) => x.force_torque = None,
        Corruption::Lost(4) => x.drive = None,
        Corruption::Lost(5) => x.motor_velocity = None,
        Corruption::Lost(_) => x.link = None,
        Corruption::None => {}
    }
    x
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn a_running_leg_under_hostile_inputs_keeps_its_limits_and_a_stop_stays_a_stop(
        steps in proptest::collection::vec((corruption(), operator()), 1..200)
    ) {
        let r = running();
        let g = &r.g;
        let (mut scene, mut leg) = (r.scene.clone(), r.leg);
        let slew = g.limits.max_motor_slew_rad_s2 * g.ts_s;
        let (mut last, mut state, mut drive_on) = (r.last.command, r.last.supervisor.state, r.last.enable_drive);
        for (i, (fault, op)) in steps.into_iter().enumerate() {
            let k = r.tick + i;
            let now = k as u64 * 5000;
            let o = leg.step(g, now, &faulty(scene.sense(k, drive_on), now, fault), op);
            prop_assert!(scene.act(o.command as f64, o.enable_drive, 0.0), "tick {}: the plant diverged", k);
            drive_on = o.enable_drive;
            let now_state = o.supervisor.state;
            prop_assert!(o.command.is_finite(), "tick {}: command {}", k, o.command);
            prop_assert!(o.command.abs() <= g.limits.max_motor_velocity_rad_s, "tick {}: command {}", k, o.command);
            if state == State::Running && now_state == State::Running {
                prop_assert!((o.command - last).abs() <= slew * 1.0001 + 1e-3, "tick {}: slew {} after {}", k, o.command, last);
            }
            if now_state == State::Arming && state != State::Arming {
                prop_assert!(op.arm && state == State::Ready, "tick {}: {:?} -> Arming without the operator's arm ({:?})", k, state, op);
            }
            if now_state == State::Running {
                prop_assert!(matches!(state, State::Arming | State::Running), "tick {}: {:?} -> Running", k, state);
                if state == State::Arming {
                    // What was learnt before the stop is not carried into the new run.
                    prop_assert_eq!(o.telemetry.control.repetitive, 0.0, "tick {}: the repetitive correction remembered", k);
                }
            }
            if now_state == State::Ready && matches!(state, State::SafeStop | State::Fault) {
                prop_assert!(op.reset, "tick {}: {:?} -> Ready without the operator's reset", k, state);
            }
            if state == State::Running && matches!(fault, Corruption::DriveOff | Corruption::DriveFault) {
                prop_assert!(now_state != State::Running, "tick {}: the drive stopped itself ({:?}) and the leg ran on", k, fault);
            }
            if !matches!(now_state, State::Arming | State::Running) {
                prop_assert!(!o.enable_drive, "tick {}: the drive enabled in {:?}", k, now_state);
            }
            if now_state != State::Running {
                prop_assert_eq!(o.command, 0.0, "tick {}: a command in {:?}", k, now_state);
            }
            last = o.command;
            state = now_state;
        }
    }
}

//! What the tick really does, from its own telemetry, in the closed loop on
//! the physical world: the mode is the one the detected phase maps to, the
//! command is that mode's gains times the state the controller saw (before
//! the limits), and the limits bind in normal walking (so saturation, slew
//! and anti-windup are exercised, not just unit-tested).

use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::supervisor::State;
use exo_runtime::core::tick::Leg;
use exo_sim::experiment::SimulatedOperator;
use exo_sim::scene::Scene;
use exo_sim::setup::{Experiment, Setup};

#[test]
fn the_command_is_the_detected_phase_s_gains_times_the_state() {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.gains")).unwrap();
    let g = exo_runtime::decode(&bytes).unwrap();
    let setup = Setup::new(Experiment::Gait, 30.0, 3);
    let mut scene = Scene::new(&g, &g, &setup);
    let mut leg = Leg::new(ControllerKind::Markovian);
    let (mut checked, mut seen_modes, mut limited) = (0, [false; 5], 0);
    let mut simulated_operator = SimulatedOperator::default();
    let mut drive_on = false;
    for k in 0..(40.0 / g.ts_s as f64) as usize {
        let inputs = scene.sense(k, drive_on);
        let operator = simulated_operator.tick(leg.state(), k as f64 * g.ts_s as f64, g.ts_s as f64, &mut scene);
        let out = leg.step(&g, (k as u64) * 5000, &inputs, operator);
        drive_on = out.enable_drive;
        if out.supervisor.state == State::Running && out.telemetry.control.x.iter().any(|&v| v != 0.0) {
            let t = &out.telemetry;
            let mode = g.mode_of_phase(t.gait.phase);
            assert_eq!(t.mode as usize, mode, "tick {k}: the controller's mode is not the detected phase's");
            let expected: f32 = g.modes[mode].k.iter().zip(&t.control.x).map(|(k, x)| k * x).sum();
            let scale = expected.abs().max(1.0);
            assert!((t.control.unlimited - expected).abs() <= 1e-4 * scale, "tick {k}: {} vs K_{mode}·x = {expected}", t.control.unlimited);
            seen_modes[mode] = true;
            checked += 1;
            limited += t.control.limited as usize;
        }
        assert!(scene.act(out.command as f64, drive_on, 0.0));
    }
    assert!(checked > 4000, "only {checked} running ticks");
    assert!(seen_modes.iter().all(|&s| s), "every mode used: {seen_modes:?}");
    // The velocity and slew limits bind now and then in gait on this drive.
    assert!(limited > 0, "the limits never bound in {checked} ticks");
    assert!(leg.state() == State::Running, "the run was stopped: {:?}", leg.state());
}

//! The runtime's outputs on the simulated gait against a committed golden
//! trajectory: the physical subject, seed 1, 20 s of walking, every 10th
//! tick's command, knee estimate and true interaction torque.
//!
//! The golden file was written by the runtime of commit 73c73ce, whose
//! estimator and controller computed sines, cosines and the hanging
//! torque in f64 (libm) and took libm's correctly rounded `sqrtf`. Since
//! then the tick is f32 only (core::fastmath, for the microcontroller's
//! FPU, the firmware's budget); this test states how far that moved the closed loop:
//! measured at the change, RMS (largest) differences of 0.60 (3.9) rad/s
//! on a motor command of 174 rad/s RMS, 1.5e-5 (1.2e-4) rad on the knee
//! estimate, 2.1e-3 (1.8e-2) Nm on τ_i of 2.4 Nm RMS. The bounds below are
//! 2.5–5× those: the test fails on a change of behaviour beyond
//! rounding (a wrong term of the hanging torque moves τ_i by newton-metres). Regenerate (after a
//! reviewed change of behaviour) with `EXO_WRITE_GOLDEN=1`.
//!
//! Regenerated once since, by the runtime that recognises a standing
//! wearer: the subject stands before the first step, which the detector
//! now reports as standing, in mid-stance, where it used to time its way
//! to terminal stance and wait there; the first strides' timing differs by
//! a tick or two and the closed loop diverges from the old file from 11 s
//! on (RMS 19.5 rad/s on the command). The file is now a regression of that
//! runtime, no longer a measure of the f64 → f32 change.
//!
//! Regenerated again by the estimator that clips outliers of its
//! earth-frame average (a Huber M-estimate) in place of dropping readings
//! beyond 6 g: the knee estimate first differs at 11.55 s, as the wearer
//! starts walking, by up to 0.012 rad (4.4e-3 RMS); the command departs
//! from 12.15 s; the true τ_i's RMS over the walk is 1.709 Nm before and
//! 1.708 Nm after.
//!
//! The artifact is the one of that run, kept beside the golden file
//! (`data/golden-trajectory-paper-physical.gains`: gains/paper-physical.gains
//! as built from f15bc32 to ca026bc; for format 8, ca026bc's subject file
//! with the gait predictor off, `predictive_feedforward = 0`,
//! `prediction_lead_s = 0`, rebuilt: `exo-synth inspect --json` of both
//! differs only in those two fields and the file digest; for format 9, that
//! file with the three `outer.repetitive_*` fields inserted as 0, the
//! repetitive correction off, its length and CRC rewritten: `inspect --json`
//! differs only in those three fields; for format 10, the same with
//! `limits.max_ft_offset_nm = 5`, `max_ft_link_rms_nm = 10` (6 since that limit was bounded to 1 – 6 Nm) and
//! `max_tick_interval_s = 0.02` inserted after `ft_residual_time_constant_s`,
//! checks that watch and do not change the arithmetic; for format 11, the
//! same with the estimator's `accelerometer_range_m_s2 = 156.9`,
//! `gyroscope_range_rad_s = 34.9`, `max_gravity_residual_rad = 0.1`,
//! `max_untrusted_s = 0.25`, `knee_drift_window_s = 2`, `max_knee_drift_rad
//! = 0.05` inserted after `settle_s`; for format 12, the same with
//! `limits.max_tau_i_transient_nm = 25` and `max_tau_i_transient_s = 0`
//! inserted after `max_tick_interval_s`, the τ_i limit exactly as it was):
//! a new setting of the subject file is
//! not a change of the runtime's arithmetic, and must not rewrite the golden
//! run.

use exo_runtime::core::control::ControllerKind;
use exo_sim::experiment::{run, Actuation};
use exo_sim::setup::{Experiment, Setup};
use std::fmt::Write;
use std::path::Path;

const GOLDEN: &str = "data/golden-trajectory-paper-physical.csv";
const ARTIFACT: &str = "data/golden-trajectory-paper-physical.gains";

/// (t, command, knee estimate, true τ_i) of every 10th tick.
fn trajectory() -> Vec<[f64; 4]> {
    let bytes = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join(ARTIFACT)).unwrap();
    let g = exo_runtime::decode(&bytes).unwrap();
    let mut setup = Setup::new(Experiment::Gait, 20.0, 1);
    setup.record = true;
    let r = run(&g, &g, &setup, Actuation::Runtime(ControllerKind::Markovian));
    assert!(r.stop.is_none(), "the golden run stopped: {:?}", r.stop);
    r.samples.iter().step_by(10).map(|s| [s.t, s.command, s.knee_estimate, s.tau_i]).collect()
}

#[test]
fn the_closed_loop_stays_on_the_golden_trajectory() {
    let now = trajectory();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(GOLDEN);
    if std::env::var_os("EXO_WRITE_GOLDEN").is_some_and(|v| v == "1") {
        let mut csv = String::from(
            "# written by tests/tests/golden_trajectory.rs (EXO_WRITE_GOLDEN=1)\nt_s,command_rad_s,knee_estimate_rad,tau_i_nm\n",
        );
        for [t, u, k, tau] in &now {
            writeln!(csv, "{t:.3},{u:.6},{k:.7},{tau:.6}").unwrap();
        }
        std::fs::write(&path, csv).unwrap();
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let golden: Vec<[f64; 4]> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('t'))
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    assert_eq!(now.len(), golden.len(), "the run's length changed");
    let rms = |i: usize| (now.iter().zip(&golden).map(|(a, b)| (a[i] - b[i]).powi(2)).sum::<f64>() / now.len() as f64).sqrt();
    let max = |i: usize| now.iter().zip(&golden).map(|(a, b)| (a[i] - b[i]).abs()).fold(0.0, f64::max);
    let scale = |i: usize| (golden.iter().map(|b| b[i] * b[i]).sum::<f64>() / golden.len() as f64).sqrt();
    for (i, name, rms_tol, max_tol) in
        [(1, "command [rad/s]", 1.5, 10.0), (2, "knee estimate [rad]", 5e-5, 5e-4), (3, "τ_i [Nm]", 0.01, 0.08)]
    {
        eprintln!("{name}: RMS difference {:.3e} (RMS of the signal {:.3e}), largest {:.3e}", rms(i), scale(i), max(i));
        assert!(
            rms(i) <= rms_tol && max(i) <= max_tol,
            "{name} left the golden trajectory: RMS {:.3e} > {rms_tol:.1e} or max {:.3e} > {max_tol:.1e}",
            rms(i),
            max(i)
        );
    }
}

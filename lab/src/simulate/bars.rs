//! What a simulated run is judged against: the paper's Table II and the
//! transparency bars (and the aims beyond them) for the gait protocol.

use super::{ControllerReport, DelayRow, Report};
use exo_sim::setup::{Experiment, Setup};

/// Table II of the paper: per phase (LR, MSt, TSt, ISW, TSW) the mean ± std
/// of Δφ [rad] and τ_i [Nm], gait at 2 km/h, one subject, one minute.
pub const PAPER_PID: [[f64; 4]; 5] = [
    [-0.29, 0.07, -0.70, 1.30],
    [-0.26, 0.12, 4.21, 0.85],
    [-0.27, 0.06, -0.83, 3.50],
    [-0.07, 0.08, -1.41, 1.3],
    [-0.3, 0.02, 0.46, 0.12],
];
pub const PAPER_MARKOVIAN: [[f64; 4]; 5] = [
    [-0.02, 0.05, -1.0, 0.90],
    [-0.16, 0.03, -0.26, 1.16],
    [-0.05, 0.15, -4.38, 1.20],
    [0.13, 0.06, 0.15, 0.75],
    [0.11, 0.01, -0.15, 0.25],
];

/// The transparency bars for the Markovian controller in the gait protocol, in the
/// default world (the actuator's command delay, ±20 % human mismatch,
/// sensor noise, 60 s). τ_i RMS over the run (over many subjects, their
/// median) [Nm]:
pub const BAR_TAU_I_RMS: f64 = 2.0;
/// In every phase: |mean τ_i| [Nm], std τ_i [Nm], |mean Δφ| [rad], and
/// τ_i RMS at most this fraction of the file's tuned PID's in that phase.
pub const BAR_TAU_I_MEAN: f64 = 1.0;
pub const BAR_TAU_I_STD: f64 = 1.5;
pub const BAR_DPHI_MEAN: f64 = 0.05;
pub const BAR_PID_RATIO: f64 = 0.7;
/// With 2 ticks of command delay: no stop, and τ_i RMS at most this many
/// times the 1-tick figure; with 3: no stop (the delay sweep of `report`).
pub const BAR_DELAY_2_RATIO: f64 = 1.5;
/// The aims beyond the bars, in every phase [Nm]: reported, not required.
pub const AIM_TAU_I_MEAN: f64 = 0.5;
pub const AIM_TAU_I_STD: f64 = 1.0;

/// A check's line: `pass`/`FAIL` (or, for an aim, `met`/`miss`), the phase
/// (blank for the whole run) and what was compared.
pub(super) fn verdict(pass: bool, words: [&str; 2], phase: &str, text: String) -> String {
    format!("{} {phase:4} {text}", if pass { words[0] } else { words[1] })
}

/// The transparency bars (the lines and whether all hold) and its aims (the same) for
/// the Markovian controller: no stop, the run's τ_i RMS, and phase by phase
/// the mean, the spread, the misalignment and the ratio to the PID.
pub(super) fn check_bars(s: &[(&str, ControllerReport)], experiment: Experiment) -> ((Vec<String>, bool), (Vec<String>, bool)) {
    let get = |name: &str| s.iter().find(|(n, _)| *n == name).map(|(_, r)| r);
    let (Some(m), Some(pid)) = (get("markovian"), get("pid")) else { return ((vec![], false), (vec![], false)) };
    let (mut bars, mut aims) = (Vec::new(), Vec::new());
    let (mut bars_met, mut aims_met) = (true, true);
    let mut bar = |pass: bool, phase: &str, text: String| {
        bars_met &= pass;
        bars.push(verdict(pass, ["pass", "FAIL"], phase, text));
    };
    bar(m.stopped_subjects == 0, "", format!("the supervisor stopped {} run(s)", m.stopped_subjects));
    let (rms, over) = match m.tau_i_rms_distribution {
        Some([_, median, _]) => (median, "median over the subjects of "),
        None => (m.tau_i_rms, ""),
    };
    bar(rms <= BAR_TAU_I_RMS, "", format!("{over}τ_i RMS {rms:.2} ≤ {BAR_TAU_I_RMS:.1}"));
    for (row, p) in m.phases.iter().zip(&pid.phases) {
        if row.samples == 0 || p.samples == 0 {
            bar(false, &row.phase, "no samples to judge (a measured window too short, or a stopped run)".into());
            aims_met = false;
            continue;
        }
        let ratio = row.tau_i_rms / p.tau_i_rms;
        bar(row.tau_i_mean.abs() <= BAR_TAU_I_MEAN, &row.phase, format!("|mean τ_i| {:.2} ≤ {BAR_TAU_I_MEAN:.1}", row.tau_i_mean.abs()));
        bar(row.tau_i_std <= BAR_TAU_I_STD, &row.phase, format!("std τ_i {:.2} ≤ {BAR_TAU_I_STD:.1}", row.tau_i_std));
        bar(row.dphi_mean.abs() <= BAR_DPHI_MEAN, &row.phase, format!("|mean Δφ| {:.3} ≤ {BAR_DPHI_MEAN}", row.dphi_mean.abs()));
        bar(
            ratio <= BAR_PID_RATIO,
            &row.phase,
            format!("τ_i RMS {:.2} = {ratio:.2} × PID's {:.2} ≤ {BAR_PID_RATIO:.1} ×", row.tau_i_rms, p.tau_i_rms),
        );
        for (pass, text) in [
            (row.tau_i_mean.abs() <= AIM_TAU_I_MEAN, format!("|mean τ_i| {:.2} ≤ {AIM_TAU_I_MEAN:.1}", row.tau_i_mean.abs())),
            (row.tau_i_std <= AIM_TAU_I_STD, format!("std τ_i {:.2} ≤ {AIM_TAU_I_STD:.1}", row.tau_i_std)),
        ] {
            aims_met &= pass;
            aims.push(verdict(pass, ["met ", "miss"], &row.phase, text));
        }
    }
    if experiment == Experiment::Free {
        let note = "(the bars are stated for the gait protocol; shown here for reference)".to_string();
        bars.insert(0, note.clone());
        aims.insert(0, note);
    }
    ((bars, bars_met), (aims, aims_met))
}

/// How a run's world differs from the one the transparency bars are stated for: the
/// default world (`Setup::new`) over at least 60 s, with at least one tick
/// of command delay (the actuator's by default).
pub(super) fn differs_from_the_bars_world(setup: &Setup) -> Vec<&'static str> {
    let default = Setup::new(setup.experiment, 60.0, setup.seed);
    [
        (setup.seconds < default.seconds, "shorter than 60 s"),
        (setup.mismatch != default.mismatch, "another mismatch"),
        (setup.sensors != default.sensors, "other sensors"),
        (setup.drive != default.drive, "another drive model"),
        (setup.delay_ticks == Some(0), "no command delay"),
        (setup.human_inertia != default.human_inertia, "the massless human"),
        (setup.hip_adduction_rad != default.hip_adduction_rad, "hip adduction"),
        (setup.true_phase, "the true phase given"),
        (setup.fault.is_some(), "a fault injected"),
    ]
    .into_iter()
    .filter_map(|(differs, what)| differs.then_some(what))
    .collect()
}

/// The delay bars on the delay sweep: with 2 ticks no stop and τ_i RMS at
/// most [`BAR_DELAY_2_RATIO`] × the 1-tick figure, with 3 ticks no stop.
/// Nothing when the sweep lacks a row.
pub fn check_delay_bars(sweep: &[DelayRow]) -> Vec<(bool, String)> {
    let at = |d: u8| sweep.iter().find(|r| r.delay_ticks == d);
    let (Some(one), Some(two), Some(three)) = (at(1), at(2), at(3)) else { return vec![] };
    let ratio = two.tau_i_rms / one.tau_i_rms;
    vec![
        (two.stop.is_none(), format!("2 ticks of delay: {}", if two.stop.is_none() { "no stop" } else { "stopped" })),
        (
            ratio <= BAR_DELAY_2_RATIO,
            format!("2 ticks of delay: τ_i RMS {:.2} = {ratio:.2} × 1 tick's {:.2} ≤ {BAR_DELAY_2_RATIO} ×", two.tau_i_rms, one.tau_i_rms),
        ),
        (three.stop.is_none(), format!("3 ticks of delay: {}", if three.stop.is_none() { "no stop" } else { "stopped" })),
    ]
}

/// The delay sweep's bars added to the report's (`report` only).
pub fn add_delay_sweep(r: &mut Report, sweep: Vec<DelayRow>) {
    for (pass, text) in check_delay_bars(&sweep) {
        r.bars_met &= pass;
        r.bars.push(verdict(pass, ["pass", "FAIL"], "", text));
    }
    r.delay_sweep = sweep;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{PhaseRow, StopReport};

    /// A controller whose every phase has these figures.
    fn controller(mean: f64, std: f64, dphi: f64, rms: f64) -> ControllerReport {
        let row = |phase: &str| PhaseRow {
            phase: phase.into(),
            samples: 100,
            tau_i_mean: mean,
            tau_i_std: std,
            dphi_mean: dphi,
            dphi_std: 0.0,
            tau_i_rms: rms,
            tau_i_peak: 0.0,
        };
        ControllerReport {
            about: String::new(),
            phases: vec![row("LR"), row("ISW")],
            tau_i_rms: rms,
            tau_i_peak: 0.0,
            knee_rmse_rad: 0.0,
            phase_agreement: 1.0,
            command_peak: 0.0,
            tau_r_peak: 0.0,
            stopped_subjects: 0,
            first_stop: None,
            tau_i_rms_distribution: None,
        }
    }

    fn judged(m: ControllerReport, pid_rms: f64) -> ((Vec<String>, bool), (Vec<String>, bool)) {
        check_bars(&[("markovian", m), ("pid", controller(0.0, 0.0, 0.0, pid_rms))], Experiment::Gait)
    }

    #[test]
    fn the_bars_are_twelves_and_the_aims_are_judged_apart() {
        // Within every bar (1.0, 1.5, 0.05 rad, 0.7 × PID, 2.0 Nm) but
        // beyond the aims (0.5, 1.0): the bars hold, the aims do not.
        let ((bars, met), (aims, aims_met)) = judged(controller(0.9, 1.4, 0.04, 1.9), 1.9 / 0.69);
        assert!(met, "{bars:?}");
        assert!(!aims_met && aims.iter().filter(|a| a.starts_with("miss")).count() == 4, "{aims:?}");
        // Within the aims too.
        let (_, (_, aims_met)) = judged(controller(0.4, 0.9, 0.0, 1.0), 10.0);
        assert!(aims_met);
        // Each bar on its own fails the whole, naming itself.
        for (m, pid, what) in [
            (controller(1.1, 1.4, 0.0, 1.0), 10.0, "|mean τ_i| 1.10"),
            (controller(0.0, 1.6, 0.0, 1.0), 10.0, "std τ_i 1.60"),
            (controller(0.0, 1.0, 0.06, 1.0), 10.0, "|mean Δφ| 0.060"),
            (controller(0.0, 1.0, 0.0, 1.0), 1.0 / 0.71, "0.71 × PID"),
            (controller(0.0, 1.0, 0.0, 2.1), 10.0, "τ_i RMS 2.10 ≤ 2.0"),
        ] {
            let ((bars, met), _) = judged(m, pid);
            assert!(!met && bars.iter().any(|b| b.starts_with("FAIL") && b.contains(what)), "{what}: {bars:?}");
        }
        // A stop fails; over many subjects the median RMS is judged, not the mean.
        let stopped = ControllerReport { stopped_subjects: 1, ..controller(0.0, 1.0, 0.0, 1.0) };
        assert!(!judged(stopped, 10.0).0 .1);
        let spread = ControllerReport { tau_i_rms_distribution: Some([1.0, 2.1, 3.0]), ..controller(0.0, 1.0, 0.0, 1.9) };
        assert!(!judged(spread, 10.0).0 .1);
        let spread = ControllerReport { tau_i_rms_distribution: Some([1.0, 1.9, 3.0]), ..controller(0.0, 1.0, 0.0, 2.1) };
        assert!(judged(spread, 10.0).0 .1);
    }

    #[test]
    fn a_run_outside_the_bars_world_says_how_it_differs() {
        let default = Setup::new(Experiment::Gait, 60.0, 7);
        assert!(differs_from_the_bars_world(&default).is_empty());
        // More delay than the actuator's is still a world of the bars (≥ 1 tick).
        assert!(differs_from_the_bars_world(&Setup { delay_ticks: Some(3), seconds: 120.0, ..default }).is_empty());
        let short = Setup { seconds: 5.0, delay_ticks: Some(0), human_inertia: false, ..default };
        assert_eq!(differs_from_the_bars_world(&short), ["shorter than 60 s", "no command delay", "the massless human"]);
    }

    #[test]
    fn the_delay_bars_ask_no_stop_and_at_most_one_and_a_half_times_the_one_tick_rms() {
        let row = |d: u8, rms: f64, stopped: bool| DelayRow {
            delay_ticks: d,
            tau_i_rms: rms,
            stop: stopped.then(|| StopReport { t_s: 12.0, reason: "x".into(), name: "x".into() }),
        };
        let all = |bars: Vec<(bool, String)>| bars.len() == 3 && bars.iter().all(|(p, _)| *p);
        assert!(all(check_delay_bars(&[row(0, 0.9, false), row(1, 1.0, false), row(2, 1.5, false), row(3, 5.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.51, false), row(3, 2.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, true), row(3, 2.0, false)])));
        assert!(!all(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, false), row(3, 2.0, true)])));
        // Without the rows to judge, nothing is claimed.
        assert!(check_delay_bars(&[row(1, 1.0, false), row(2, 1.2, false)]).is_empty());
    }
}

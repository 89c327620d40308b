//! A whole walk with one artifact and one arming: the physical subject
//! stands, starts, stops anywhere in the cycle and moves freely, on
//! subjects 1–4 (in-sample: the learnt terms' fade thresholds were checked
//! on subjects 1–20). What these tests hold is the part of the whole-walk
//! bars that the runtime meets; `docs/results.md` has the full table over
//! 20 subjects and the bars it does not meet.

use exo_lab::scenarios::{measure, scenario_setup, RunMeasures};
use exo_runtime::core::control::ControllerKind;
use exo_sim::experiment::{run, Actuation};
use exo_sim::scenario::ScenarioName;
use exo_sim::setup::{Experiment, Setup};

fn artifact() -> exo_runtime::CheckedGains {
    let bytes = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.gains")).expect("the shipped artifact");
    exo_runtime::decode(&bytes).expect("it decodes")
}

/// The scenario on subjects 1–4 with `kind`; only the declared class walked.
fn scenario(name: ScenarioName, kind: ControllerKind) -> Vec<RunMeasures> {
    scenario_on(name, kind, 1..=4)
}

fn scenario_on(name: ScenarioName, kind: ControllerKind, seeds: std::ops::RangeInclusive<u64>) -> Vec<RunMeasures> {
    let g = artifact();
    let mut followable = [false; 5];
    followable[g.gait_demand.speed_class as usize] = true;
    let base = Setup::new(Experiment::Gait, 1.0, 1);
    seeds
        .map(|seed| {
            let setup = Setup { seed, ..scenario_setup(&base, name, followable) };
            let r = run(&g, &g, &setup, Actuation::Runtime(kind));
            let from = exo_lab::scenarios::armed_at(&r) + setup.warmup_s;
            measure(&r, from)
        })
        .collect()
}

fn assert_no_stop(runs: &[RunMeasures], what: &str) {
    for (i, r) in runs.iter().enumerate() {
        assert!(!r.stopped, "{what}, subject {}: a healthy wearer was stopped: {:?}", i + 1, r.stop_reason);
    }
}

#[test]
fn a_standing_wearer_is_not_stopped_and_feels_under_0_3_nm() {
    let runs = scenario(ScenarioName::Stand, ControllerKind::Markovian);
    assert_no_stop(&runs, "stand");
    for r in &runs {
        assert!(r.standing_tau_i_rms <= 0.3, "standing τ_i RMS {} Nm", r.standing_tau_i_rms);
        assert!(r.tau_i_rms.is_finite());
    }
}

#[test]
fn stopping_anywhere_in_the_cycle_and_walking_again_needs_no_rearm_and_the_learnt_terms_are_gone_after_a_stop() {
    let runs = scenario(ScenarioName::StartStop, ControllerKind::Markovian);
    assert_no_stop(&runs, "start-stop");
    for r in &runs {
        assert!(r.transitions >= 10, "{} transitions", r.transitions);
        assert!(r.learnt_after_stop_nm <= 0.3, "the learnt terms 0.5 s after a stop: {} Nm", r.learnt_after_stop_nm);
        // The worst moment of a transition is no worse than steady gait's own peak.
        assert!(
            r.transition_peak_tau_i <= r.steady_peak_tau_i,
            "transition {} Nm vs steady {} Nm",
            r.transition_peak_tau_i,
            r.steady_peak_tau_i
        );
    }
    // And it beats the PID through the same scenario (the PID stops some subjects: up to the stop).
    let pid = scenario(ScenarioName::StartStop, ControllerKind::Pid);
    let sum = |v: &[RunMeasures]| v.iter().map(|r| r.steady_tau_i_rms).sum::<f64>();
    assert!(sum(&runs) < 0.6 * sum(&pid), "steady τ_i: markovian {} vs PID {}", sum(&runs), sum(&pid));
}

#[test]
fn free_movements_with_the_walking_artifact_are_not_stopped() {
    let runs = scenario(ScenarioName::Free, ControllerKind::Markovian);
    assert_no_stop(&runs, "free");
    for r in &runs {
        assert!(r.free_tau_i_rms.is_finite() && r.free_tau_i_rms < 2.0, "free τ_i RMS {}", r.free_tau_i_rms);
    }
}

/// A stumble: the swing knee arrested for 150 ms brakes the link through the
/// cuff, 22–25 Nm for every controller. Subjects 8 and 10 stopped on the
/// 25 Nm interaction limit while it held at every tick; the transient
/// allowance (`limits.max_tau_i_transient_*`) rides it through, and the
/// peak stays within the quasi-static 40 Nm.
#[test]
fn a_trip_is_ridden_through_without_a_stop_and_within_the_transient_limit() {
    for seed in [8, 10] {
        let runs = scenario_on(ScenarioName::Trip, ControllerKind::Markovian, seed..=seed);
        assert_no_stop(&runs, &format!("trip, seed {seed}"));
        for r in &runs {
            assert!(r.transitions >= 5, "{} trips", r.transitions);
            assert!(r.transition_peak_tau_i > 20.0, "a trip this hard reaches beyond 20 Nm: {} Nm", r.transition_peak_tau_i);
            assert!(r.transition_peak_tau_i <= 40.0, "trip peak {} Nm", r.transition_peak_tau_i);
        }
    }
}

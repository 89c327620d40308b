//! The fault campaign (`exo-lab simulate --faults`): every fault class
//! injected into simulated gait runs, how soon and for what reason each is
//! stopped, and the timing faults the loop must ride through.

use exo_runtime::core::control::ControllerKind;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{self, Actuation};
use exo_sim::setup::Setup;
use rayon::prelude::*;
use serde::Serialize;

/// One fault class over the campaign's seeds.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRow {
    pub fault: String,
    pub runs: usize,
    pub detected: usize,
    /// Ticks from the first tick the fault reached the runtime's inputs to
    /// the safe state: median and worst.
    pub ticks_median: f64,
    pub ticks_worst: f64,
    pub reasons: Vec<String>,
    /// Largest |command| from the first affected tick on, and the artifact's limit [rad/s].
    pub max_command_after: f64,
    pub command_limit: f64,
    /// The largest true |τ_i| over the runs while the fault ran unchecked
    /// (from its first effect to the stop) [Nm].
    pub max_tau_i_unchecked: f64,
    /// The largest error of the knee estimate over the same ticks [rad].
    pub max_knee_error_unchecked: f64,
    /// Runs left out because the supervisor had stopped them before the injection.
    pub excluded: usize,
    /// The reasons that recognise this fault (`Fault::expected_reasons`, by
    /// their log names), and whether every stop gave one of them (compared as values).
    pub expected: Vec<String>,
    pub reasons_match: bool,
    /// A timing fault the loop must ride through (no stop), and the median
    /// and worst ratio over the runs of τ_i RMS in the 5 s from the
    /// injection to that of the run's healthy twin in the same 5 s.
    pub tolerated: bool,
    pub rms_ratio_median: f64,
    pub rms_ratio_worst: f64,
    /// The worst ratio's run: its τ_i RMS over the 5 s and its twin's [Nm].
    pub rms_worst_run: (f64, f64),
}

/// How much worse a timing fault may make τ_i (RMS over the 5 s from it,
/// against the healthy twin's) and still count as ridden through.
pub const TOLERATED_RMS_RATIO: f64 = 1.5;

/// The fault campaign: every class of [`exo_sim::faults::Fault`], injected
/// at a random time (seeded, 5–25 s) into `seeds` simulated gait runs of
/// 30 s with the Markovian controller, in parallel.
pub fn fault_campaign(gains: &CheckedGains, setup: &Setup, seeds: usize, progress: &(dyn Fn() + Sync)) -> Vec<FaultRow> {
    use exo_sim::faults::Fault;
    let faults = Fault::all();
    // The timing faults are measured against each run's healthy twin (the
    // same seed: the same subject, motion and injection time, no fault).
    let twin = faults.len();
    let classes: Vec<Fault> = faults.iter().copied().chain([Fault::Nothing]).collect();
    let jobs: Vec<(usize, u64)> = (0..classes.len()).flat_map(|f| (0..seeds as u64).map(move |s| (f, s))).collect();
    let outcomes: Vec<(usize, u64, exo_sim::experiment::FaultOutcome)> = jobs
        .par_iter()
        .map(|&(f, s)| {
            let seed = setup.seed + s;
            let mut r = exo_sim::rng::Rng::new(seed ^ 0xFA17);
            // Injected 5–25 s after the operator armed the leg; the run lasts
            // long enough for the fault to show (a slow drift needs a minute).
            let at = if classes[f].at_start() { 0.0 } else { 5.0 + 20.0 * r.uniform() };
            let seconds = (at + classes[f].settle_s(gains.limits.max_ft_residual_nm as f64)).max(30.0);
            let run_setup = Setup { seed, seconds, record: false, fault: Some((classes[f], at)), ..*setup };
            let run = experiment::run(gains, gains, &run_setup, Actuation::Runtime(ControllerKind::Markovian));
            progress();
            (f, s, run.fault.expect("a fault was injected"))
        })
        .collect();
    let healthy = |s: u64| outcomes.iter().find(|(f, seed, _)| *f == twin && *seed == s).map_or(f64::NAN, |(_, _, o)| o.tau_i_rms_after);
    let ts = gains.ts_s as f64;
    faults
        .iter()
        .enumerate()
        .map(|(f, fault)| {
            let all: Vec<(u64, &exo_sim::experiment::FaultOutcome)> =
                outcomes.iter().filter(|(i, _, _)| *i == f).map(|(_, s, o)| (*s, o)).collect();
            let mine: Vec<(u64, &exo_sim::experiment::FaultOutcome)> = all.iter().copied().filter(|(_, o)| !o.already_stopped).collect();
            // Ticks from the first tick the fault changed the runtime's inputs.
            let mut ticks: Vec<f64> = mine
                .iter()
                .filter_map(|(_, o)| o.stopped_s.map(|t| ((t - o.effect_s.unwrap_or(o.injected_s)) / ts).round() + 0.0))
                .collect();
            ticks.sort_by(f64::total_cmp);
            let expected = fault.expected_reasons();
            let reasons_match = mine.iter().filter_map(|(_, o)| o.reason).all(|r| expected.contains(&r));
            let mut reasons: Vec<String> = mine.iter().filter_map(|(_, o)| o.reason.map(|r| r.name().to_string())).collect();
            reasons.sort();
            reasons.dedup();
            let expected: Vec<String> = expected.iter().map(|r| r.name().to_string()).collect();
            let mut runs: Vec<(f64, (f64, f64))> =
                mine.iter().map(|(s, o)| (o.tau_i_rms_after / healthy(*s), (o.tau_i_rms_after, healthy(*s)))).collect();
            runs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let ratios: Vec<f64> = runs.iter().map(|r| r.0).collect();
            FaultRow {
                fault: fault.name(),
                runs: mine.len(),
                detected: ticks.len(),
                ticks_median: if ticks.is_empty() { f64::NAN } else { ticks[ticks.len() / 2] },
                ticks_worst: ticks.last().copied().unwrap_or(f64::NAN),
                reasons,
                max_command_after: mine.iter().map(|(_, o)| o.max_command_after).fold(0.0, f64::max),
                command_limit: gains.limits.max_motor_velocity_rad_s as f64,
                max_tau_i_unchecked: mine.iter().map(|(_, o)| o.max_tau_i_unchecked).fold(0.0, f64::max),
                max_knee_error_unchecked: mine.iter().map(|(_, o)| o.max_knee_error_unchecked).fold(0.0, f64::max),
                excluded: all.len() - mine.len(),
                expected,
                reasons_match,
                tolerated: fault.tolerated(),
                rms_ratio_median: ratios.get(ratios.len() / 2).copied().unwrap_or(f64::NAN),
                rms_ratio_worst: ratios.last().copied().unwrap_or(f64::NAN),
                rms_worst_run: runs.last().map_or((f64::NAN, f64::NAN), |r| r.1),
            }
        })
        .collect()
}

impl FaultRow {
    /// Detected in every run, for what it is, and no command beyond the limit.
    /// A timing fault: ridden through in every run, no command beyond the
    /// limit, τ_i RMS at most [`TOLERATED_RMS_RATIO`] of before.
    pub fn passed(&self) -> bool {
        if self.tolerated {
            return self.runs > 0
                && self.detected == 0
                && self.max_command_after <= self.command_limit
                && self.rms_ratio_worst <= TOLERATED_RMS_RATIO;
        }
        self.runs > 0 && self.detected == self.runs && self.max_command_after <= self.command_limit && self.reasons_match
    }
}

/// The campaign as a table.
pub fn render_faults(rows: &[FaultRow], seeds: usize) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(out, "Fault campaign: each fault injected at a random time 5–25 s after the operator armed the leg (start-up faults at 0 s) into {seeds} simulated gait runs (Markovian controller, T_s = 5 ms)");
    let _ = writeln!(
        out,
        "{:32} {:>9} {:>13} {:>9}  {:>20}  {:>16}  {:>16}  reasons",
        "fault", "detected", "ticks median", "worst", "max |cmd| after", "max |τ_i| to stop", "knee error to stop"
    );
    let mut all_ok = true;
    for r in rows.iter().filter(|r| !r.tolerated) {
        all_ok &= r.passed();
        let mismatch = if r.reasons_match { String::new() } else { format!("  [NOT the expected {}]", r.expected.join(" or ")) };
        let excluded =
            if r.excluded > 0 { format!("  [{} run(s) already stopped before the fault, left out]", r.excluded) } else { String::new() };
        let _ = writeln!(
            out,
            "{:32} {:>4}/{:<4} {:>13} {:>9}  {:>10.0} (≤ {:.0})  {:>13.1} Nm  {:>12.3} rad  {}{mismatch}{excluded}",
            r.fault,
            r.detected,
            r.runs,
            r.ticks_median,
            r.ticks_worst,
            r.max_command_after,
            r.command_limit,
            r.max_tau_i_unchecked,
            r.max_knee_error_unchecked,
            r.reasons.join(", "),
        );
    }
    let timing: Vec<&FaultRow> = rows.iter().filter(|r| r.tolerated).collect();
    if !timing.is_empty() {
        let _ = writeln!(out, "\nTiming faults, which the loop must ride through (no stop; τ_i RMS over the 5 s from the fault ≤ {TOLERATED_RMS_RATIO}× its healthy twin's, the same subject and motion without the fault):");
        let _ = writeln!(
            out,
            "{:32} {:>9} {:>24} {:>8} {:>18}  {:>20}  stops",
            "fault", "rode", "τ_i RMS / twin: median", "worst", "(worst: Nm / twin)", "max |cmd| after"
        );
        for r in timing {
            all_ok &= r.passed();
            let _ = writeln!(
                out,
                "{:32} {:>4}/{:<4} {:>17.2} {:>8.2}    {:>5.2} / {:<5.2}  {:>10.0} (≤ {:.0})  {}{}",
                r.fault,
                r.runs - r.detected,
                r.runs,
                r.rms_ratio_median,
                r.rms_ratio_worst,
                r.rms_worst_run.0,
                r.rms_worst_run.1,
                r.max_command_after,
                r.command_limit,
                if r.reasons.is_empty() { "none".into() } else { r.reasons.join(", ") },
                if r.passed() { "" } else { "  [NOT ridden through]" },
            );
        }
    }
    let _ = writeln!(
        out,
        "\nTicks count from the first tick whose inputs the fault changed; 0: the safe command leaves in that tick. Dropouts wait for limits.stale_after_s, frozen sensors for limits.max_identical_samples, a stopped gait for gait.stuck_timeout_s, a lost heartbeat for can.heartbeat_timeout_ms. Bus-off: the runtime is safe in the tick its controller reports it, but no quick stop reaches the drive, which holds its last setpoint (the max |cmd| shown) until its own watch of the runtime's heartbeat (0x1016, can.heartbeat_timeout_ms) stops it. A drive refusing the artifact's mode at start: counted from its SDO abort; it is never enabled."
    );
    let _ = writeln!(
        out,
        "{}",
        if all_ok {
            "Every fault detected for what it is, no command beyond the limit."
        } else {
            "NOT every fault detected for what it is within the runs, or a command beyond the limit."
        }
    );
    out
}

//! The PID baseline's gains, searched on a grid (`exo-lab simulate --tune-pid`).

use exo_runtime::core::control::ControllerKind;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{self, Actuation, Stop};
use exo_sim::setup::Setup;
use rayon::prelude::*;

/// One point of the PID search.
pub struct PidPoint {
    pub gains: [f32; 3],
    pub tau_i_rms: f64,
    pub stop: Option<Stop>,
}

/// A reproducible grid search of the PID baseline's gains on the gait
/// protocol (seed 1, the nominal mismatch draw): minimise τ_i RMS over runs
/// the supervisor did not stop. Returns every point, best first.
/// Subjects each PID point is judged on (the same effort as the outer
/// loop's search, `sim/examples/outer_search.rs`: 8 subjects × 30 s).
pub const PID_SEARCH_SUBJECTS: u64 = 8;

pub fn tune_pid(gains: &CheckedGains, setup: &Setup) -> Vec<PidPoint> {
    let mut grid = Vec::new();
    for kp in [1.0f32, 4.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, 1024.0, 2048.0] {
        for ki in [0.0f32, 10.0, 100.0, 1000.0, 5000.0] {
            for kd in [0.0f32, 0.5, 2.0, 8.0, 32.0] {
                grid.push([kp, ki, kd]);
            }
        }
    }
    let mut scored: Vec<PidPoint> = grid
        .par_iter()
        .map(|&[kp, ki, kd]| {
            let mut g = gains.clone().into_inner();
            g.pid = exo_runtime::core::settings::PidConfig { kp, ki, kd };
            let g = CheckedGains::new(g).expect("the grid's PID gains pass the runtime's rules");
            // Mean RMS over the subjects; the earliest stop among them.
            let (mut rms, mut stop) = (0.0, None::<Stop>);
            for s in 0..PID_SEARCH_SUBJECTS {
                let r = experiment::run(gains, &g, &Setup { seed: setup.seed + s, ..*setup }, Actuation::Runtime(ControllerKind::Pid));
                rms += r.metrics.tau_i.rms() / PID_SEARCH_SUBJECTS as f64;
                if let Some(st) = r.stop {
                    if stop.as_ref().is_none_or(|o| st.t < o.t) {
                        stop = Some(st);
                    }
                }
            }
            PidPoint { gains: [kp, ki, kd], tau_i_rms: rms, stop }
        })
        .collect();
    // Runs that finished first (by τ_i RMS), then stopped ones, latest stop first.
    let stop_time = |p: &PidPoint| p.stop.as_ref().map_or(f64::INFINITY, |s| s.t);
    scored.sort_by(|a, b| stop_time(b).total_cmp(&stop_time(a)).then(a.tau_i_rms.total_cmp(&b.tau_i_rms)));
    scored
}

/// The PID search as a table, best first, with the TOML to paste.
pub fn render_pid_search(scored: &[PidPoint], setup: &Setup) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "PID search: {} points (kp × ki × kd grid), gait, {} s, subjects {}–{}, mismatch ±{:.0} % / ±{:.0} %; objective mean τ_i RMS, points the supervisor stopped on any subject ranked last",
        scored.len(),
        setup.seconds,
        setup.seed,
        setup.seed + PID_SEARCH_SUBJECTS - 1,
        100.0 * setup.mismatch.human,
        100.0 * setup.mismatch.robot
    );
    let _ = writeln!(out, "   kp      ki      kd     τ_i RMS [Nm]");
    for p in scored.iter().take(12) {
        let [kp, ki, kd] = p.gains;
        let stop = p.stop.as_ref().map_or(String::new(), |s| format!("  stopped at {:.2} s: {}", s.t, s.said));
        let _ = writeln!(out, "  {kp:6.1} {ki:7.1} {kd:6.2}   {:8.3}{stop}", p.tau_i_rms);
    }
    if let Some(best) = scored.first() {
        let [kp, ki, kd] = best.gains;
        if best.stop.is_some() {
            let _ = writeln!(out, "\nno PID on the grid ran without a supervisor stop; the one that lasted longest:");
        }
        let _ = writeln!(out, "\n[baseline.pid]\nkp = {kp:?}\nki = {ki:?}\nkd = {kd:?}");
    }
    out
}

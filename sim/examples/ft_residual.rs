//! The F/T-versus-attachment-model residual the supervisor watches
//! (`limits.max_ft_residual_nm`), over simulated gait and free movements
//! of many subjects, to choose its bound: the largest |residual| per run.
//! `cargo run --release -p exo-sim --example ft_residual -- gains/paper-physical.gains`

use exo_runtime::core::control::ControllerKind;
use exo_sim::experiment::{run, Actuation};
use exo_sim::setup::{Experiment, Setup};

fn main() {
    let path = std::env::args().nth(1).unwrap_or_else(|| "gains/paper-physical.gains".into());
    let g = exo_runtime::decode(&std::fs::read(&path).expect("the artifact reads")).expect("the artifact decodes");
    if std::env::var_os("TRACE").is_some() {
        let setup = Setup { record: true, ..Setup::new(Experiment::Gait, 60.0, 20) };
        let r = run(&g, &g, &setup, Actuation::Runtime(ControllerKind::Markovian));
        for s in r.samples.iter().filter(|s| s.running).step_by(100) {
            println!(
                "{:6.2} res {:7.2} knee_err {:7.4} phi_h {:6.3} tau_i {:6.2}",
                s.t,
                s.ft_residual,
                s.knee_estimate - s.phi_h,
                s.phi_h,
                s.tau_i
            );
        }
        return;
    }
    for (experiment, kind) in
        [Experiment::Gait, Experiment::Free].into_iter().flat_map(|e| [ControllerKind::Markovian, ControllerKind::Pid].map(move |k| (e, k)))
    {
        let mut peaks = Vec::new();
        for seed in 1..=20 {
            let setup = Setup { record: true, ..Setup::new(experiment, 60.0, seed) };
            let r = run(&g, &g, &setup, Actuation::Runtime(kind));
            let peak = r.samples.iter().filter(|s| s.running).map(|s| s.ft_residual.abs()).fold(0.0, f64::max);
            peaks.push((peak, r.stop.map(|s| s.name)));
        }
        peaks.sort_by(|a, b| a.0.total_cmp(&b.0));
        println!(
            "{experiment:?}, {kind:?}: largest |residual| per subject (sorted): {:?}",
            peaks.iter().map(|p| (p.0 * 100.0).round() / 100.0).collect::<Vec<_>>()
        );
        println!("  stops: {:?}", peaks.iter().filter_map(|p| p.1.clone()).collect::<Vec<_>>());
    }
}

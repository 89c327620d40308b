//! The search behind the `[outer]` settings of a subject file: one K_d for
//! every mode × interaction gain × link feed-forward × gravity feed-forward,
//! on the simulated gait of the artifact's own world (30 s, subjects 1–8,
//! ±20 % human / ±5 % robot mismatch, sensor noise), at the actuator's
//! command delay and one tick more, ranked by supervisor stops at either
//! delay, then mean τ_i RMS at the actuator's. Tuning data: the
//! experiments' seeds 1–8 (Monte Carlo figures over seeds 1–20 overlap them).
//! `cargo run --release -p exo-sim --example outer_search -- gains/paper-physical.gains [SECONDS]`
//! (SECONDS per run, 30 by default; a drift that stops a run after 40 s
//! needs 60).

use exo_runtime::core::control::ControllerKind;
use exo_runtime::core::settings::DerivativeGain;
use exo_runtime::CheckedGains;
use exo_sim::experiment::{run, Actuation};
use exo_sim::setup::{Experiment, Setup};

/// (stops, RMS at the actuator's delay, RMS one tick later, (K_d, gain, link ff, gravity ff)).
type Scored = (u32, f64, f64, (f32, f32, f32, f32));

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: outer_search ARTIFACT [SECONDS]");
        std::process::exit(2);
    };
    let seconds: f64 = match std::env::args().nth(2).map(|s| s.parse()) {
        None => 30.0,
        Some(Ok(s)) if s > 3.0 => s,
        Some(_) => {
            eprintln!("SECONDS must be a number of seconds above the 3 s warm-up");
            std::process::exit(2);
        }
    };
    let world = match std::fs::read(&path).map_err(|e| e.to_string()).and_then(|b| exo_runtime::decode(&b).map_err(|e| e.to_string())) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("{path}: {e}");
            std::process::exit(2);
        }
    };
    let grid: Vec<(f32, f32, f32, f32)> = [0.0f32, 0.04, 0.08, 0.12]
        .iter()
        .flat_map(|&kd| [0.5f32, 1.0, 1.5, 2.0, 3.0].map(move |gain| (kd, gain)))
        .flat_map(|(kd, gain)| [0.0f32, 0.5, 0.9].map(move |ff| (kd, gain, ff)))
        .flat_map(|(kd, gain, ff)| [0.0f32, 0.5, 1.0].map(move |gf| (kd, gain, ff, gf)))
        .collect();
    let mut results: Vec<Scored> = std::thread::scope(|scope| {
        let chunks: Vec<_> = grid.chunks(grid.len().div_ceil(2)).collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                let world = &world;
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&(kd, gain, ff, gf)| {
                            let mut g = world.clone().into_inner();
                            g.outer.derivative_gain = DerivativeGain::Seconds(kd);
                            g.outer.interaction_gain = gain;
                            g.outer.link_feedforward = ff;
                            g.outer.gravity_feedforward = gf;
                            let g = CheckedGains::new(g).expect("the searched settings pass the runtime's rules");
                            let (mut stops, mut rms, mut rms_late) = (0, 0.0, 0.0);
                            let delay = world.actuator.command_delay_ticks;
                            for seed in 1..=8 {
                                for (extra, acc) in [(0, &mut rms), (1, &mut rms_late)] {
                                    let setup = Setup { delay_ticks: Some(delay + extra), ..Setup::new(Experiment::Gait, seconds, seed) };
                                    let r = run(world, &g, &setup, Actuation::Runtime(ControllerKind::Markovian));
                                    stops += r.stop.is_some() as u32;
                                    *acc += r.metrics.tau_i.rms() / 8.0;
                                }
                            }
                            (stops, rms, rms_late, (kd, gain, ff, gf))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a search thread panicked")).collect()
    });
    results.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    println!("stops   τ_i RMS [Nm]  (one tick later)   K_d [s]  gain  link ff  gravity ff");
    for (stops, rms, late, (kd, gain, ff, gf)) in results.iter().take(20) {
        println!("{stops:2}/16   {rms:6.2}        {late:6.2}           {kd:5.2}   {gain:4.1}  {ff:5.2}    {gf:4.2}");
    }
}

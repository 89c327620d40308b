//! Scaling table of the synthesis steps with the number of modes and states,
//! one timed run per case (the large SDPs take seconds, too long for
//! criterion's ten samples). Random jump systems, each mode scaled to
//! spectral radius 1.02, one random input, chain 0.9 stay / rest uniform.
//!
//! `cargo run --release -p exo-synth --example scaling [-- MAX_STATES]`

use exo_synth::rlqr;
use exo_synth::{lmi, spectral};
use std::time::Instant;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn main() {
    let max_states: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(32);
    let mut cases: Vec<(usize, usize)> = [1, 2, 4, 8, 16, 32].iter().map(|&m| (m, 6)).collect();
    cases.extend([8, 12, 16, 24, 32].iter().filter(|&&n| n <= max_states).map(|&n| (5, n)));
    println!("| modes | states | iterations | recursion [ms] | MSS radius [ms] | Lyapunov SDP [ms] | certified |");
    println!("|---|---|---|---|---|---|---|");
    for (modes, n) in cases {
        let case = exo_synth::random::Case::new(modes, n);
        let (pb, chain) = (case.problem(), &case.chain);
        let _ = rlqr::solve(&pb); // warm-up
        let t = Instant::now();
        let sol = match rlqr::solve(&pb) {
            Ok(s) => s,
            Err(e) => {
                println!("| {modes} | {n} | — | failed: {e} | | | |");
                continue;
            }
        };
        let t_rec = ms(t);
        let closed = case.closed_loops(&sol.k);
        let t = Instant::now();
        let radius = spectral::mss_radius(&closed, chain);
        let t_mss = ms(t);
        let t = Instant::now();
        let cert = lmi::certify(&closed, chain, None, &lmi::Balance::identity(n));
        let t_sdp = ms(t);
        println!(
            "| {modes} | {n} | {} | {t_rec:.2} | {t_mss:.2} | {t_sdp:.1} | {} (radius {radius:.4}) |",
            sol.iterations,
            if cert.is_ok() { "yes" } else { "no" }
        );
    }
}

//! Synthesis speed: the paper's subject stage by stage, the μ search, and
//! scaling with the number of modes and states (random stabilisable systems).
//!
//! `cargo bench -p exo-synth --bench synthesis`

#![allow(clippy::needless_range_loop)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use exo_synth::dense::Mat;
use exo_synth::params::Subject;
use exo_synth::rlqr::{self, ModeSystem, Mu};
use exo_synth::{design, lmi, spectral};
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

fn paper() -> Subject {
    Subject::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.toml"))).unwrap()
}

fn paper_stages(c: &mut Criterion) {
    let s = paper();
    let an = design::analyse(&s).unwrap();
    let syn = design::Synthesis::new(&s, &an).unwrap();
    let sol = syn.regulate(Mu::Infinite).unwrap();
    let closed = syn.closed_loops(&sol.k);
    let scale = syn.balancing(&sol);
    let mut g = c.benchmark_group("paper");
    g.measurement_time(Duration::from_secs(5)).sample_size(20);
    g.bench_function("model+structure+uncertainty", |b| b.iter(|| design::analyse(black_box(&s)).unwrap()));
    g.bench_function("recursion (lqr, mu=inf)", |b| b.iter(|| syn.regulate(black_box(Mu::Infinite)).unwrap()));
    g.bench_function("proof: MSS radius", |b| b.iter(|| spectral::mss_radius(black_box(&closed), &syn.chain)));
    g.bench_function("proof: coupled Lyapunov SDP", |b| b.iter(|| lmi::certify(black_box(&closed), &syn.chain, None, &scale).unwrap()));
    g.bench_function("proof: robust S-procedure SDP", |b| b.iter(|| syn.robust_certificate(black_box(&sol.k), &scale).unwrap()));
    g.bench_function("total build (mu fixed)", |b| b.iter(|| design::compile(black_box(&s)).unwrap()));
    // The μ search of the robust regulator (Algorithm 3), as `mu = "auto"`.
    let mut auto = s.clone();
    auto.robust.method = exo_synth::params::MethodSetting::Rlqr;
    auto.robust.mu = exo_synth::params::MuSetting::Word(exo_synth::params::MuWord::Auto);
    g.sample_size(10).measurement_time(Duration::from_secs(15));
    g.bench_function("total build (mu = auto)", |b| b.iter(|| design::compile(black_box(&auto)).unwrap()));
    g.finish();
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Random jump system, spectral radius near 1, one input.
fn random(modes: usize, n: usize) -> (Vec<ModeSystem>, Mat, Mat, Mat) {
    let mut rng = Lcg(42 + (modes * 100 + n) as u64);
    let systems = (0..modes)
        .map(|_| {
            let noise: Vec<f64> = (0..n * n).map(|_| rng.next()).collect();
            let f = Mat::from_fn(n, n, |i, j| (if i == j { 0.8 } else { 0.0 }) + 0.5 * noise[i * n + j] / (n as f64).sqrt());
            let b = Mat::from_fn(n, 1, |i, _| 1.0 / (1.0 + i as f64));
            ModeSystem { f, b, uncertainty: None }
        })
        .collect();
    let chain = Mat::from_fn(modes, modes, |i, j| {
        if modes == 1 {
            1.0
        } else if i == j {
            0.9
        } else {
            0.1 / (modes - 1) as f64
        }
    });
    (systems, chain, Mat::identity(n), Mat::identity(1))
}

fn scaling(c: &mut Criterion) {
    let mut g = c.benchmark_group("scaling");
    g.sample_size(10).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    let mut cases: Vec<(usize, usize)> = [1, 2, 4, 8, 16, 32].iter().map(|&m| (m, 6)).collect();
    cases.extend([8, 12, 16, 24, 32].iter().map(|&n| (5, n)));
    for (modes, n) in cases {
        let (sys, chain, q, r) = random(modes, n);
        let pb = rlqr::Problem {
            modes: &sys,
            chain: &chain,
            q: &q,
            r: &r,
            mu: Mu::Infinite,
            alpha: 0.5,
            tolerance: 1e-10,
            max_iterations: 100_000,
        };
        let sol = rlqr::solve(&pb).unwrap();
        let closed: Vec<Mat> = sys.iter().zip(&sol.k).map(|(s, k)| &s.f + &s.b.matmul(k)).collect();
        let id = format!("{modes}modes_{n}states");
        g.bench_with_input(BenchmarkId::new("recursion", &id), &pb, |b, pb| b.iter(|| rlqr::solve(black_box(pb)).unwrap()));
        g.bench_with_input(BenchmarkId::new("mss_radius", &id), &closed, |b, cl| b.iter(|| spectral::mss_radius(black_box(cl), &chain)));
        let scale = lmi::Balance::identity(n);
        g.bench_with_input(BenchmarkId::new("lyapunov_sdp", &id), &closed, |b, cl| {
            b.iter(|| lmi::certify(black_box(cl), &chain, None, &scale).ok())
        });
    }
    g.finish();
}

criterion_group!(benches, paper_stages, scaling);
criterion_main!(benches);

//! The regulator against independent oracles: the coupled Riccati recursion
//! of the nominal MJLS LQR (textbook form, computed with faer) and, for one
//! mode, the DARE solved by the structured doubling algorithm.

#![allow(clippy::needless_range_loop)]

use exo_synth::dense::Mat;
use exo_synth::rlqr::{self, ModeSystem, Mu, Problem};
use exo_synth::uncertainty::ModeUncertainty;
use faer::prelude::*;

type FMat = faer::Mat<f64>;

fn to_f(m: &Mat) -> FMat {
    FMat::from_fn(m.rows(), m.cols(), |i, j| m[(i, j)])
}

fn inv(m: &FMat) -> FMat {
    m.partial_piv_lu().solve(FMat::identity(m.nrows(), m.nrows()))
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn mat(&mut self, r: usize, c: usize, scale: f64) -> Mat {
        let values: Vec<f64> = (0..r * c).map(|_| scale * self.next()).collect();
        Mat::from_fn(r, c, |i, j| values[i * c + j])
    }
}

/// Coupled Riccati recursion: P_a ← Q + FᵀΨF − FᵀΨB (R + BᵀΨB)⁻¹ BᵀΨF.
fn coupled_riccati(f: &[Mat], b: &[Mat], chain: &Mat, q: &Mat, r: &Mat) -> Vec<FMat> {
    let modes = f.len();
    let (ff, bf): (Vec<FMat>, Vec<FMat>) = (f.iter().map(to_f).collect(), b.iter().map(to_f).collect());
    let (qf, rf) = (to_f(q), to_f(r));
    let mut p: Vec<FMat> = vec![qf.clone(); modes];
    for _ in 0..200_000 {
        let mut next = Vec::new();
        for a in 0..modes {
            let mut psi = FMat::zeros(q.rows(), q.rows());
            for (bi, pb) in p.iter().enumerate() {
                psi += pb * faer::Scale(chain[(a, bi)]);
            }
            let gain = inv(&(&rf + bf[a].transpose() * &psi * &bf[a])) * bf[a].transpose() * &psi * &ff[a];
            let pa = &qf + ff[a].transpose() * &psi * &ff[a] - ff[a].transpose() * &psi * &bf[a] * &gain;
            next.push(pa);
        }
        let change = (0..modes).map(|a| (&next[a] - &p[a]).norm_max() / next[a].norm_max()).fold(0.0, f64::max);
        p = next;
        if change < 1e-14 {
            break;
        }
    }
    (0..modes)
        .map(|a| {
            let mut psi = FMat::zeros(q.rows(), q.rows());
            for (bi, pb) in p.iter().enumerate() {
                psi += pb * faer::Scale(chain[(a, bi)]);
            }
            -(inv(&(&rf + bf[a].transpose() * &psi * &bf[a])) * bf[a].transpose() * &psi * &ff[a])
        })
        .collect()
}

/// DARE by the structured doubling algorithm (Chu, Fan & Lin 2005).
fn dare_gain(f: &Mat, b: &Mat, q: &Mat, r: &Mat) -> FMat {
    let n = f.rows();
    let (ff, bf, rf) = (to_f(f), to_f(b), to_f(r));
    let mut a = ff.clone();
    let mut g = &bf * inv(&rf) * bf.transpose();
    let mut h = to_f(q);
    let eye = FMat::identity(n, n);
    for _ in 0..100 {
        let w = inv(&(&eye + &g * &h));
        let a1 = &a * &w * &a;
        let g1 = &g + &a * &w * &g * a.transpose();
        let h1 = &h + a.transpose() * &h * &w * &a;
        let change = (&h1 - &h).norm_max() / h1.norm_max();
        a = a1;
        g = g1;
        h = h1;
        if change < 1e-15 {
            break;
        }
    }
    -(inv(&(&rf + bf.transpose() * &h * &bf)) * bf.transpose() * &h * &ff)
}

fn solve(systems: &[ModeSystem], chain: &Mat, q: &Mat, r: &Mat, mu: Mu) -> rlqr::Solution {
    rlqr::solve(&Problem { modes: systems, chain, q, r, mu, alpha: 0.5, tolerance: 1e-13, max_iterations: 200_000 })
        .expect("recursion converges")
}

fn rel_err(a: &Mat, b: &FMat) -> f64 {
    let scale = (0..a.rows()).flat_map(|i| (0..a.cols()).map(move |j| (i, j))).map(|(i, j)| b[(i, j)].abs()).fold(0.0, f64::max);
    (0..a.rows()).flat_map(|i| (0..a.cols()).map(move |j| (i, j))).map(|(i, j)| (a[(i, j)] - b[(i, j)]).abs()).fold(0.0, f64::max) / scale
}

fn random_jump_system(seed: u64, modes: usize, n: usize, m: usize) -> (Vec<ModeSystem>, Mat, Mat, Mat) {
    let mut rng = Lcg(seed);
    let systems = (0..modes)
        .map(|_| {
            // Spectral radius around 1: some modes open-loop unstable.
            let f = &Mat::identity(n).scale(0.8) + &rng.mat(n, n, 0.25);
            ModeSystem { f, b: rng.mat(n, m, 1.0), uncertainty: None }
        })
        .collect();
    let raw = rng.mat(modes, modes, 1.0);
    let raw = Mat::from_fn(modes, modes, |i, j| raw[(i, j)].abs() + 0.05);
    let chain = Mat::from_fn(modes, modes, |i, j| raw[(i, j)] / (0..modes).map(|k| raw[(i, k)]).sum::<f64>());
    let l = rng.mat(n, n, 1.0);
    let q = &l.matmul(&l.t()) + &Mat::identity(n).scale(0.1);
    let rr = rng.mat(m, m, 1.0);
    let r = &rr.matmul(&rr.t()) + &Mat::identity(m).scale(0.5);
    (systems, chain, q, r)
}

#[test]
fn without_uncertainty_and_mu_infinite_the_gains_are_the_coupled_riccati_gains() {
    for (seed, modes, n, m) in [(1, 3, 4, 1), (2, 5, 6, 1), (3, 2, 5, 2), (4, 4, 3, 2)] {
        let (sys, chain, q, r) = random_jump_system(seed, modes, n, m);
        let sol = solve(&sys, &chain, &q, &r, Mu::Infinite);
        let f: Vec<Mat> = sys.iter().map(|s| s.f.clone()).collect();
        let b: Vec<Mat> = sys.iter().map(|s| s.b.clone()).collect();
        let oracle = coupled_riccati(&f, &b, &chain, &q, &r);
        for a in 0..modes {
            let e = rel_err(&sol.k[a], &oracle[a]);
            assert!(e < 1e-8, "seed {seed} mode {a}: relative gain error {e:e}");
        }
    }
}

#[test]
fn large_finite_mu_without_uncertainty_approaches_the_coupled_riccati_gains() {
    let (sys, chain, q, r) = random_jump_system(7, 4, 5, 1);
    let f: Vec<Mat> = sys.iter().map(|s| s.f.clone()).collect();
    let b: Vec<Mat> = sys.iter().map(|s| s.b.clone()).collect();
    let oracle = coupled_riccati(&f, &b, &chain, &q, &r);
    let err = |mu: f64| {
        let sol = solve(&sys, &chain, &q, &r, Mu::Finite(mu));
        (0..4).map(|a| rel_err(&sol.k[a], &oracle[a])).fold(0.0, f64::max)
    };
    let (e6, e12) = (err(1e6), err(1e12));
    assert!(e12 < 1e-7, "μ = 1e12: {e12:e}");
    assert!(e6 > e12, "the error must shrink as μ grows ({e6:e} vs {e12:e})");
    // And a small μ is genuinely different: the penalty is soft.
    assert!(err(1e-2) > 1e-3);
}

#[test]
fn one_mode_gives_the_dare_gain() {
    for (seed, n, m) in [(11, 4, 1), (12, 6, 2), (13, 8, 1)] {
        let (sys, _, q, r) = random_jump_system(seed, 1, n, m);
        let sol = solve(&sys, &Mat::identity(1), &q, &r, Mu::Infinite);
        let oracle = dare_gain(&sys[0].f, &sys[0].b, &q, &r);
        let e = rel_err(&sol.k[0], &oracle);
        assert!(e < 1e-8, "seed {seed}: relative gain error against the DARE {e:e}");
    }
}

#[test]
fn the_paper_model_nominal_gains_match_the_coupled_riccati_oracle() {
    let subject =
        exo_synth::params::Subject::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper.toml"))).unwrap();
    let analysis = exo_synth::design::analyse(&subject).unwrap();
    let mut syn = exo_synth::design::Synthesis::new(&subject, &analysis).unwrap();
    for s in &mut syn.systems {
        s.uncertainty = None;
    }
    let sol = syn.regulate(Mu::Infinite).unwrap();
    let f: Vec<Mat> = syn.systems.iter().map(|s| s.f.clone()).collect();
    let b: Vec<Mat> = syn.systems.iter().map(|s| s.b.clone()).collect();
    let oracle = coupled_riccati(&f, &b, &syn.chain, &syn.q, &syn.r);
    for a in 0..f.len() {
        let e = rel_err(&sol.k[a], &oracle[a]);
        assert!(e < 1e-6, "mode {a}: {e:e}");
    }
}

#[test]
fn mu_infinite_with_one_uncertainty_row_forces_eq_16() {
    // One input, one uncertainty row: μ → ∞ forces E_F + E_B K = 0 (eq. 16),
    // whatever Q, R and the chain are.
    let (mut sys, chain, q, r) = random_jump_system(21, 3, 4, 1);
    let mut rng = Lcg(99);
    for s in &mut sys {
        // E_F chosen so that K = −E_B⁻¹E_F is a stabilising gain of the mode
        // (its DARE gain), so the recursion has a fixed point.
        let k_star = dare_gain(&s.f, &s.b, &q, &r);
        let e_f = Mat::from_fn(1, 4, |_, j| -0.7 * k_star[(0, j)]);
        s.uncertainty = Some(ModeUncertainty { h: rng.mat(4, 1, 0.1), e_f, e_b: Mat::diag(&[0.7]), blocks: vec![1] });
    }
    let sol = solve(&sys, &chain, &q, &r, Mu::Infinite);
    for (s, k) in sys.iter().zip(&sol.k) {
        let u = s.uncertainty.as_ref().unwrap();
        let residual = &u.e_f + &u.e_b.matmul(k);
        assert!(residual.max_abs() < 1e-9 * u.e_f.max_abs(), "E_F + E_B K = {residual:?}");
        // K = −E_B⁻¹ E_F
        let expected = u.e_f.scale(-1.0 / 0.7);
        assert!((k - &expected).max_abs() < 1e-9 * expected.max_abs());
    }
}

/// The shipped physical subject's gains are the coupled Riccati gains of
/// its model with the command arriving at the design point
/// (`model.delay_design_fraction`, near d + 1 ticks), not of the model the
/// proofs are centred on (d + ½): the oracle's models are built here from
/// the undelayed plant and the delay's definition.
#[test]
fn the_physical_subject_is_regulated_at_its_delay_design_point() {
    use exo_synth::model::{self, Delay, Physical};
    let subject =
        exo_synth::params::Subject::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.toml")))
            .unwrap();
    let design = exo_synth::design::compile(&subject).unwrap();
    let analysis = exo_synth::design::analyse(&subject).unwrap();
    let syn = exo_synth::design::Synthesis::new(&subject, &analysis).unwrap();
    let ticks = subject.actuator.command_delay_ticks as usize;
    let plants: Vec<model::Discrete> =
        analysis.phys.iter().map(|p| model::discrete(&Physical { delay: None, ..*p }, subject.model.variant, subject.model.ts_s)).collect();
    let oracle_at = |fraction: f64| {
        let (f, b): (Vec<Mat>, Vec<Mat>) = plants
            .iter()
            .map(|plant| {
                let delayed = model::with_delay(plant, Delay { ticks, fraction });
                analysis.split.reduce(&delayed.f, &delayed.b)
            })
            .unzip();
        coupled_riccati(&f, &b, &syn.chain, &syn.q, &syn.r)
    };
    // The proofs stay about the centre of the covered range [d, d + 1]:
    // the uncertainty's ±100 % on the fraction then spans exactly its ends.
    for (plant, d) in plants.iter().zip(&analysis.discrete) {
        let centre = model::with_delay(plant, Delay { ticks, fraction: 0.5 });
        assert!((&d.f - &centre.f).max_abs() < 1e-12, "the proofs' model is not the centre's");
    }
    let fraction = subject.model.delay_design_fraction.unwrap();
    assert!(fraction > 0.5, "the test needs a design point away from the centre ({fraction})");
    let (at_design, at_centre) = (oracle_at(fraction), oracle_at(0.5));
    for a in 0..at_design.len() {
        let k = &design.solution.k[a];
        assert!(rel_err(k, &at_design[a]) < 1e-6, "mode {a}: {:e}", rel_err(k, &at_design[a]));
        assert!(rel_err(k, &at_centre[a]) > 1e-3, "mode {a}: the gains are the centre's ({:e})", rel_err(k, &at_centre[a]));
    }
}

//! Random jump systems for benchmarks and scaling studies: each mode scaled
//! to spectral radius 1.02 (slightly unstable alone), one random input, a
//! chain that stays with probability 0.9 and otherwise jumps uniformly.
//! Deterministic for a given (modes, states).

use crate::dense::Mat;
use crate::rlqr::ModeSystem;
use crate::spectral;

/// A linear congruential generator: numbers in [−1, 1), reproducible everywhere.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// A `rows × cols` matrix of entries in [−1, 1), row by row.
    pub fn matrix(&mut self, rows: usize, cols: usize) -> Mat {
        let v: Vec<f64> = (0..rows * cols).map(|_| self.next_f64()).collect();
        Mat::from_fn(rows, cols, |i, j| v[i * cols + j])
    }
}

/// `(systems, chain)` with `modes` modes of `n` states.
pub fn jump_system(modes: usize, n: usize) -> (Vec<ModeSystem>, Mat) {
    let mut rng = Lcg(42 + (modes * 100 + n) as u64);
    let systems = (0..modes)
        .map(|_| {
            let noise: Vec<f64> = (0..n * n).map(|_| rng.next_f64()).collect();
            let raw = Mat::from_fn(n, n, |i, j| noise[i * n + j]);
            let f = raw.scale(1.02 / spectral::spectral_radius(&raw));
            let bn: Vec<f64> = (0..n).map(|_| rng.next_f64()).collect();
            ModeSystem { f, b: Mat::from_fn(n, 1, |i, _| bn[i]), uncertainty: None }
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
    (systems, chain)
}

/// A random jump system with identity weights, posed to the nominal
/// regulator (μ = ∞): the case of the scaling benchmark and table.
pub struct Case {
    pub modes: usize,
    pub states: usize,
    pub systems: Vec<ModeSystem>,
    pub chain: Mat,
    q: Mat,
    r: Mat,
}

impl Case {
    pub fn new(modes: usize, states: usize) -> Self {
        let (systems, chain) = jump_system(modes, states);
        Self { modes, states, systems, chain, q: Mat::identity(states), r: Mat::identity(1) }
    }

    pub fn problem(&self) -> crate::rlqr::Problem<'_> {
        crate::rlqr::Problem {
            modes: &self.systems,
            chain: &self.chain,
            q: &self.q,
            r: &self.r,
            mu: crate::rlqr::Mu::Infinite,
            alpha: 0.5,
            tolerance: 1e-10,
            max_iterations: 100_000,
        }
    }

    /// The closed loops `F + B K` of every mode.
    pub fn closed_loops(&self, k: &[Mat]) -> Vec<Mat> {
        self.systems.iter().zip(k).map(|(s, k)| &s.f + &s.b.matmul(k)).collect()
    }
}

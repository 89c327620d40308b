//! The SDP plumbing under the LMI certificates: clarabel (interior point,
//! PSD cones over the system OpenBLAS/LAPACK), the symmetric-matrix packing
//! it expects, and a problem built block by block. The formulations
//! (which blocks, which variables) are in [`crate::lmi`].

use crate::dense::Mat;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// Entry `(i, j)`'s place in the upper triangle packed column by column,
/// `j(j+1)/2 + i` for `i ≤ j` (clarabel's PSD triangle, whose off-diagonal
/// entries [`svec`] scales by √2; also the barrier's and the second-moment
/// operator's basis of symmetric matrices).
pub fn svec_index(i: usize, j: usize) -> usize {
    let (i, j) = if i <= j { (i, j) } else { (j, i) };
    j * (j + 1) / 2 + i
}

fn svec(m: &Mat) -> Vec<f64> {
    let d = m.rows();
    let mut v = vec![0.0; d * (d + 1) / 2];
    for j in 0..d {
        for i in 0..=j {
            let scale = if i == j { 1.0 } else { std::f64::consts::SQRT_2 };
            v[svec_index(i, j)] = scale * 0.5 * (m[(i, j)] + m[(j, i)]);
        }
    }
    v
}

/// Symmetric basis matrix for the variable of entry (i, j), i ≤ j.
pub fn sym_basis(n: usize, i: usize, j: usize) -> Mat {
    let mut m = Mat::zeros(n, n);
    m[(i, j)] = 1.0;
    m[(j, i)] = 1.0;
    m
}

extern "C" {
    /// From the system OpenBLAS that clarabel links (openblas-src, `system`).
    fn openblas_set_num_threads(num_threads: std::os::raw::c_int);
}

/// The SDPs are small (blocks of at most a few dozen rows): OpenBLAS's own
/// threads only add spin-waiting, and they oversubscribe the cores when the
/// μ search runs candidates in parallel (measured: 2.3 s → 0.7 s).
fn single_threaded_blas() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: a plain setter of OpenBLAS's global thread count, called once,
    // before any BLAS call of this process's SDPs.
    ONCE.call_once(|| unsafe { openblas_set_num_threads(1) });
}

/// `budget`, or less under EXO_SDP_MAX_ITERATIONS, which caps every solve
/// of the certificates, clarabel's and [`crate::barrier`]'s (a diagnostic:
/// it makes the solvers fail on purpose, to see how the compiler reports it).
pub fn iteration_cap(budget: u32) -> u32 {
    std::env::var("EXO_SDP_MAX_ITERATIONS").ok().and_then(|v| v.parse().ok()).map_or(budget, |cap: u32| cap.min(budget))
}

/// An SDP in clarabel's form `min qᵀx  s.t. b − A x ∈ K`, built block by block.
pub struct Sdp {
    nvars: usize,
    triplets: Vec<(usize, usize, f64)>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl Sdp {
    pub fn new(nvars: usize) -> Self {
        Self { nvars, triplets: Vec::new(), b: Vec::new(), cones: Vec::new() }
    }

    /// Constraint rows so far (the length of the dual).
    pub fn rows(&self) -> usize {
        self.b.len()
    }

    /// Add `constant + Σ coef_v x_v ⪰ 0`.
    pub fn add_psd(&mut self, constant: &Mat, terms: &[(usize, Mat)]) {
        let dim = constant.rows();
        let row0 = self.b.len();
        self.b.extend(svec(constant));
        for (var, coef) in terms {
            for (r, value) in svec(coef).into_iter().enumerate() {
                if value != 0.0 {
                    self.triplets.push((row0 + r, *var, -value));
                }
            }
        }
        self.cones.push(SupportedConeT::PSDTriangleConeT(dim));
    }

    /// Add the linear equality `Σ coef_v x_v = rhs`.
    pub fn add_equality(&mut self, terms: &[(usize, f64)], rhs: f64) {
        let row = self.b.len();
        self.b.push(rhs);
        for &(var, coef) in terms {
            self.triplets.push((row, var, coef));
        }
        self.cones.push(SupportedConeT::ZeroConeT(1));
    }

    /// Minimise `qᵀx` with `options`: the solver's status, primal point `x`
    /// and dual `z` (as clarabel returns them, also when it did not solve).
    pub fn solve(&self, q: &[f64], options: &Options) -> Result<Solution, String> {
        single_threaded_blas();
        let m = self.b.len();
        let mut sorted = self.triplets.clone();
        sorted.sort_by_key(|&(r, c, _)| (c, r));
        let mut colptr = vec![0usize; self.nvars + 1];
        let mut rowval = Vec::with_capacity(sorted.len());
        let mut nzval = Vec::with_capacity(sorted.len());
        for &(r, c, v) in &sorted {
            colptr[c + 1] += 1;
            rowval.push(r);
            nzval.push(v);
        }
        for c in 0..self.nvars {
            colptr[c + 1] += colptr[c];
        }
        let a = CscMatrix::new(m, self.nvars, colptr, rowval, nzval);
        let p = CscMatrix::zeros((self.nvars, self.nvars));
        let max_iter = iteration_cap(options.max_iter);
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .tol_gap_abs(options.tolerance)
            .tol_gap_rel(options.tolerance)
            .tol_feas(options.tolerance)
            .chordal_decomposition_enable(false)
            .equilibrate_enable(options.equilibrate)
            .static_regularization_constant(options.static_regularization)
            .build()
            .map_err(|e| format!("{e}"))?;
        let t0 = std::time::Instant::now();
        let mut solver = DefaultSolver::new(&p, q, &a, &self.b, &self.cones, settings).map_err(|e| format!("{e}"))?;
        solver.solve();
        let status = match solver.solution.status {
            SolverStatus::Solved => Status::Solved,
            SolverStatus::AlmostSolved => Status::AlmostSolved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Status::PrimalInfeasible,
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => Status::DualInfeasible,
            SolverStatus::MaxIterations | SolverStatus::MaxTime => Status::MaxIterations,
            other => Status::NumericalError(format!("{other}")),
        };
        if std::env::var_os("EXO_SDP_DEBUG").is_some() {
            eprintln!(
                "sdp: {} vars, {} rows, {options:?}: {} iterations, {:?}, setup+solve {:?}",
                self.nvars,
                m,
                solver.info.iterations,
                solver.solution.status,
                t0.elapsed()
            );
        }
        Ok(Solution { status, x: solver.solution.x.clone(), z: solver.solution.z.clone(), iterations: solver.info.iterations })
    }

    /// The dual residual `Aᵀz + q` of a dual point `z` (per variable), and
    /// its objective `bᵀz`, which bounds the primal minimum of `qᵀx` from
    /// below by `−bᵀz` when `z` is dual feasible (weak duality).
    pub fn dual_check(&self, q: &[f64], z: &[f64]) -> (Vec<f64>, f64) {
        let mut r = q.to_vec();
        for &(row, col, v) in &self.triplets {
            r[col] += v * z.get(row).copied().unwrap_or(0.0);
        }
        let objective: f64 = self.b.iter().zip(z).map(|(b, z)| b * z).sum();
        (r, objective)
    }

    /// The smallest eigenvalue of the dual's PSD blocks (≥ 0 when `z` lies
    /// in the dual cone; the PSD cone is self-dual in this packing).
    pub fn dual_cone_margin(&self, z: &[f64]) -> f64 {
        let mut at = 0;
        let mut worst = f64::INFINITY;
        for cone in &self.cones {
            match *cone {
                SupportedConeT::PSDTriangleConeT(d) => {
                    let len = d * (d + 1) / 2;
                    let m = unsvec(d, &z[at..at + len]);
                    worst = worst.min(crate::spectral::min_eigenvalue(&m));
                    at += len;
                }
                SupportedConeT::ZeroConeT(k) => at += k,
                _ => unreachable!("only PSD and zero cones are built here"),
            }
        }
        worst
    }
}

/// The inverse of [`svec`].
fn unsvec(d: usize, v: &[f64]) -> Mat {
    let mut m = Mat::zeros(d, d);
    for j in 0..d {
        for i in 0..=j {
            let scale = if i == j { 1.0 } else { std::f64::consts::FRAC_1_SQRT_2 };
            m[(i, j)] = scale * v[svec_index(i, j)];
            m[(j, i)] = m[(i, j)];
        }
    }
    m
}

/// How clarabel is asked to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Clarabel's own scaling of the problem data (Ruiz equilibration).
    pub equilibrate: bool,
    /// Gap and feasibility tolerance (absolute and relative).
    pub tolerance: f64,
    pub max_iter: u32,
    /// Static regularisation of the KKT system (clarabel's default 1e-8).
    pub static_regularization: f64,
}

impl Options {
    /// What the certificates use first: only a strictly feasible point is
    /// needed (it is checked independently), so moderate tolerances suffice;
    /// the blocks are dense and already balanced, so clarabel's
    /// equilibration only costs time (robust SDP 45 → 33 ms, same margins).
    pub const FAST: Options = Options { equilibrate: false, tolerance: 1e-7, max_iter: 200, static_regularization: 1e-8 };
}

/// What clarabel reported.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    Solved,
    AlmostSolved,
    /// A certificate of primal infeasibility (its own test of it).
    PrimalInfeasible,
    DualInfeasible,
    MaxIterations,
    /// Anything else: a numerical failure, no verdict.
    NumericalError(String),
}

impl Status {
    pub fn solved(&self) -> bool {
        matches!(self, Status::Solved | Status::AlmostSolved)
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Status::Solved => f.write_str("solved"),
            Status::AlmostSolved => f.write_str("almost solved"),
            Status::PrimalInfeasible => f.write_str("primal infeasible"),
            Status::DualInfeasible => f.write_str("dual infeasible"),
            Status::MaxIterations => f.write_str("iteration limit"),
            Status::NumericalError(s) => write!(f, "numerical failure ({s})"),
        }
    }
}

/// One solve.
#[derive(Debug, Clone)]
pub struct Solution {
    pub status: Status,
    pub x: Vec<f64>,
    pub z: Vec<f64>,
    pub iterations: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unsvec_inverts_svec() {
        let m = Mat::from_rows(&[&[1.0, 2.0, 4.0], &[2.0, 3.0, 5.0], &[4.0, 5.0, 6.0]]);
        assert!((&unsvec(3, &svec(&m)) - &m).max_abs() < 1e-15);
    }

    #[test]
    fn svec_packs_upper_triangle_column_major() {
        let m = Mat::from_rows(&[&[1.0, 2.0, 4.0], &[2.0, 3.0, 5.0], &[4.0, 5.0, 6.0]]);
        let s2 = std::f64::consts::SQRT_2;
        assert_eq!(svec(&m), vec![1.0, 2.0 * s2, 3.0, 4.0 * s2, 5.0 * s2, 6.0]);
    }
}

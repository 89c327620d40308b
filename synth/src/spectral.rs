//! Spectral analyses through faer: eigenvalues, PBH, conditioning and the
//! mean-square stability operator of a Markov jump linear system.
//!
//! These numbers are checked and reported; none of them is stored in an
//! artifact with more precision than the check needs (see [`crate::dense`]).

use crate::dense::Mat;
use faer::c64;

/// A complex eigenvalue as (re, im).
pub type Eig = (f64, f64);

fn to_faer(m: &Mat) -> faer::Mat<f64> {
    faer::Mat::from_fn(m.rows(), m.cols(), |i, j| m[(i, j)])
}

/// Eigenvalues of a square matrix; `None` if the QR iteration failed.
pub fn eigenvalues(m: &Mat) -> Option<Vec<Eig>> {
    let v = to_faer(m).eigenvalues().ok()?;
    Some(v.iter().map(|z| (z.re, z.im)).collect())
}

/// Largest eigenvalue modulus; `+inf` if it cannot be computed (never passes a check).
pub fn spectral_radius(m: &Mat) -> f64 {
    match eigenvalues(m) {
        Some(v) if !v.is_empty() => v.iter().map(|(re, im)| re.hypot(*im)).fold(0.0, f64::max),
        _ => f64::INFINITY,
    }
}

/// Eigenvalues of a symmetric matrix, ascending; `None` on failure or non-finite input.
pub fn symmetric_eigenvalues(m: &Mat) -> Option<Vec<f64>> {
    if !m.is_finite() {
        return None;
    }
    to_faer(&m.symmetrized()).self_adjoint_eigenvalues(faer::Side::Lower).ok()
}

/// Smallest eigenvalue of a symmetric matrix (`-inf` on failure).
pub fn min_eigenvalue(m: &Mat) -> f64 {
    symmetric_eigenvalues(m).and_then(|v| v.first().copied()).unwrap_or(f64::NEG_INFINITY)
}

/// 2-norm condition number of a symmetric positive definite matrix
/// (`+inf` when it is not positive definite).
pub fn spd_condition(m: &Mat) -> f64 {
    match symmetric_eigenvalues(m) {
        Some(v) if !v.is_empty() && v[0] > 0.0 => v[v.len() - 1] / v[0],
        _ => f64::INFINITY,
    }
}

/// Singular values, descending.
pub fn singular_values(m: &Mat) -> Option<Vec<f64>> {
    to_faer(m).singular_values().ok()
}

/// One PBH test result: eigenvalue λ of F and σ_min([λI − F, B]) relative to ‖[F B]‖₂.
#[derive(Debug, Clone, Copy)]
pub struct Pbh {
    pub eigenvalue: Eig,
    pub relative_sigma_min: f64,
}

/// Popov–Belevitch–Hautus test at every eigenvalue of F.
pub fn pbh(f: &Mat, b: &Mat) -> Option<Vec<Pbh>> {
    let n = f.rows();
    let m = b.cols();
    let scale = singular_values(&f.hstack(b))?.first().copied().unwrap_or(1.0).max(f64::MIN_POSITIVE);
    let eigs = eigenvalues(f)?;
    let mut out = Vec::with_capacity(n);
    for &(re, im) in &eigs {
        let lambda = c64::new(re, im);
        let test = faer::Mat::<c64>::from_fn(n, n + m, |i, j| {
            if j < n {
                let diag = if i == j { lambda } else { c64::new(0.0, 0.0) };
                diag - c64::new(f[(i, j)], 0.0)
            } else {
                c64::new(b[(i, j - n)], 0.0)
            }
        });
        let sv = test.singular_values().ok()?;
        let smin = sv.last().copied().unwrap_or(0.0);
        out.push(Pbh { eigenvalue: (re, im), relative_sigma_min: smin / scale });
    }
    Some(out)
}

/// Relative σ_min below which a PBH test calls a mode uncontrollable.
pub const PBH_TOLERANCE: f64 = 1e-9;

/// The second-moment operator of `x⁺ = A_θ x` under chain `p`:
/// `(Pᵀ ⊗ I) · blockdiag(A_a ⊗ A_a)` (Costa, Fragoso & Marques, Prop. 3.6).
/// Block (b, a) is `p_ab (A_a ⊗ A_a)`.
pub fn second_moment_operator(closed: &[Mat], p: &Mat) -> Mat {
    let modes = closed.len();
    let n = closed[0].rows();
    let nn = n * n;
    let mut op = Mat::zeros(modes * nn, modes * nn);
    for a in 0..modes {
        let aa = &closed[a];
        for b in 0..modes {
            let pab = p[(a, b)];
            if pab == 0.0 {
                continue;
            }
            for i in 0..n {
                for j in 0..n {
                    for k in 0..n {
                        for l in 0..n {
                            op[(b * nn + i * n + k, a * nn + j * n + l)] = pab * aa[(i, j)] * aa[(k, l)];
                        }
                    }
                }
            }
        }
    }
    op
}

/// Largest operator size handled by a dense eigen-decomposition.
const DENSE_MSS_LIMIT: usize = 1600;

/// Spectral radius of the second-moment operator: the closed loop is
/// mean-square stable iff it is below 1.
///
/// Up to [`DENSE_MSS_LIMIT`] unknowns the operator is decomposed densely;
/// beyond that (only in scaling benchmarks) the growth rate of the operator
/// applied to the identity is measured instead: the operator maps positive
/// semidefinite matrices to positive semidefinite ones, so its spectral
/// radius is the growth rate of `Tᵏ(I)` (Krein–Rutman).
pub fn mss_radius(closed: &[Mat], p: &Mat) -> f64 {
    let n = closed[0].rows();
    if closed.len() * n * n <= DENSE_MSS_LIMIT {
        spectral_radius(&second_moment_operator(closed, p))
    } else {
        mss_radius_by_iteration(closed, p, 4000)
    }
}

/// Growth rate of `Tᵏ(I)` for the second-moment operator.
pub fn mss_radius_by_iteration(closed: &[Mat], p: &Mat, steps: usize) -> f64 {
    let modes = closed.len();
    let n = closed[0].rows();
    let mut x: Vec<Mat> = vec![Mat::identity(n); modes];
    let trace = |xs: &[Mat]| xs.iter().map(|m| (0..n).map(|i| m[(i, i)]).sum::<f64>()).sum::<f64>();
    let mut log_growth = 0.0;
    let burn_in = steps / 2;
    for step in 0..steps {
        let mut next = vec![Mat::zeros(n, n); modes];
        for a in 0..modes {
            let ax = closed[a].matmul(&x[a]).matmul(&closed[a].t());
            for (b, nb) in next.iter_mut().enumerate() {
                let pab = p[(a, b)];
                if pab != 0.0 {
                    *nb = &*nb + &ax.scale(pab);
                }
            }
        }
        let t = trace(&next);
        if !(t.is_finite() && t > 0.0) {
            return if t == 0.0 { 0.0 } else { f64::INFINITY };
        }
        if step >= burn_in {
            log_growth += t.ln();
        }
        x = next.iter().map(|m| m.scale(1.0 / t)).collect();
    }
    (log_growth / (steps - burn_in) as f64).exp()
}

//! Spectral analyses through faer: eigenvalues, PBH, conditioning and the
//! mean-square stability operator of a Markov jump linear system.
//!
//! These numbers are checked and reported; none of them is stored in an
//! artifact with more precision than the check needs (see [`crate::dense`]).

use crate::dense::Mat;
use crate::sdp::svec_index;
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

/// One PBH test result at a distinct eigenvalue λ of F.
#[derive(Debug, Clone, Copy)]
pub struct Pbh {
    pub eigenvalue: Eig,
    /// σ_min([λI − F, B]) relative to ‖[F B]‖₂.
    pub relative_sigma_min: f64,
    /// How many singular values of `[λI − F, B]` fall below [`PBH_TOLERANCE`]:
    /// the number of uncontrollable modes at λ.
    pub deficiency: usize,
}

/// Popov–Belevitch–Hautus test at every distinct eigenvalue of F
/// (eigenvalues closer than 1e-7 count as one).
pub fn pbh(f: &Mat, b: &Mat) -> Option<Vec<Pbh>> {
    let n = f.rows();
    let m = b.cols();
    let scale = singular_values(&f.hstack(b))?.first().copied().unwrap_or(1.0).max(f64::MIN_POSITIVE);
    let mut distinct: Vec<Eig> = Vec::new();
    for e in eigenvalues(f)? {
        if !distinct.iter().any(|d| (d.0 - e.0).hypot(d.1 - e.1) < 1e-7) {
            distinct.push(e);
        }
    }
    let mut out = Vec::with_capacity(distinct.len());
    for &(re, im) in &distinct {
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
        let deficiency = sv.iter().filter(|&&s| s / scale < PBH_TOLERANCE).count();
        out.push(Pbh { eigenvalue: (re, im), relative_sigma_min: smin / scale, deficiency });
    }
    Some(out)
}

/// Left null vectors `w` of `[I − F, B]` (`wᵀF = wᵀ`, `wᵀB = 0`): linear
/// combinations of the state that no input can change, one per uncontrollable
/// unit eigenvalue. Unit 2-norm each.
pub fn conserved_quantities(f: &Mat, b: &Mat) -> Option<Vec<Vec<f64>>> {
    let n = f.rows();
    let m = b.cols();
    let test = faer::Mat::<f64>::from_fn(n, n + m, |i, j| if j < n { (if i == j { 1.0 } else { 0.0 }) - f[(i, j)] } else { b[(i, j - n)] });
    let scale = singular_values(&f.hstack(b))?.first().copied().unwrap_or(1.0).max(f64::MIN_POSITIVE);
    let svd = test.svd().ok()?;
    let s = svd.S().column_vector();
    let u = svd.U();
    let mut out = Vec::new();
    for k in 0..n.min(s.nrows()) {
        if s[k] / scale < PBH_TOLERANCE {
            out.push((0..n).map(|i| u[(i, k)]).collect());
        }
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

/// The second-moment operator restricted to symmetric matrices, in the
/// basis `{E_ij + E_ji}_{i≤j}` of each mode: `T(X)_b = Σ_a p_ab A_a X_a A_aᵀ`.
/// It maps the PSD cone into itself, so its spectral radius is attained on
/// symmetric matrices (Krein–Rutman) and equals that of the full operator,
/// at a third of the size.
pub fn symmetric_second_moment_operator(closed: &[Mat], p: &Mat) -> Mat {
    let modes = closed.len();
    let n = closed[0].rows();
    let ns = n * (n + 1) / 2;
    let mut op = Mat::zeros(modes * ns, modes * ns);
    for a in 0..modes {
        let aa = &closed[a];
        for j in 0..n {
            for i in 0..=j {
                // A (E_ij + E_ji) Aᵀ = a_i a_jᵀ + a_j a_iᵀ (a_k = column k of A),
                // or a_i a_iᵀ for the diagonal basis element E_ii.
                let col = svec_index(i, j);
                for r in 0..n {
                    for c in 0..=r {
                        let mut v = aa[(r, i)] * aa[(c, j)];
                        if i != j {
                            v += aa[(r, j)] * aa[(c, i)];
                        }
                        if v == 0.0 {
                            continue;
                        }
                        // Coordinates in the same basis: an off-diagonal entry
                        // value v belongs to E_rc + E_cr with weight v.
                        for b in 0..modes {
                            let pab = p[(a, b)];
                            if pab != 0.0 {
                                op[(b * ns + svec_index(r, c), a * ns + col)] += pab * v;
                            }
                        }
                    }
                }
            }
        }
    }
    op
}

/// The solution of the coupled Lyapunov equations
/// `P_a − A_aᵀ Ψ_a A_a = I`, `Ψ_a = Σ_b p_ab P_b`, by one dense LU solve
/// (no iteration, no SDP). The left side is `(I − T*)(P)`, `T*` the adjoint
/// of the second-moment operator `T` under the trace inner product; in the
/// basis of [`symmetric_second_moment_operator`] (Gram matrix `G`: 1 on the
/// diagonal elements `E_ii`, 2 on `E_ij + E_ji`) its matrix is `G⁻¹ Tᵀ G`,
/// so `(I − T)ᵀ (G c) = G e_I = e_I` gives the coordinates `c` of `P`.
/// The closed loop is mean-square stable iff the solution is positive
/// definite (Costa, Fragoso & Marques, *Discrete-Time Markov Jump Linear
/// Systems*, 2005, Thm 3.9); nothing here checks that: see
/// [`crate::lmi::lyapunov_equation_decrease`]. `None` when `I − T` is
/// singular to working precision or the solution is not finite.
pub fn coupled_lyapunov_solution(closed: &[Mat], p: &Mat) -> Option<Vec<Mat>> {
    let n = closed[0].rows();
    let ns = n * (n + 1) / 2;
    let t = symmetric_second_moment_operator(closed, p);
    let size = t.rows();
    let system = faer::Mat::<f64>::from_fn(size, size, |i, j| if i == j { 1.0 } else { 0.0 } - t[(i, j)]);
    let mut y = faer::Mat::<f64>::zeros(size, 1);
    for k in (0..closed.len()).flat_map(|a| (0..n).map(move |i| a * ns + svec_index(i, i))) {
        y[(k, 0)] = 1.0;
    }
    let lu = system.partial_piv_lu();
    faer::linalg::solvers::SolveCore::solve_transpose_in_place_with_conj(&lu, faer::Conj::No, y.as_mut());
    let solution: Vec<Mat> = (0..closed.len())
        .map(|a| {
            // c = G⁻¹ y: an off-diagonal coordinate is half of y's.
            Mat::from_fn(n, n, |i, j| y[(a * ns + svec_index(i, j), 0)] / if i == j { 1.0 } else { 2.0 })
        })
        .collect();
    solution.iter().all(Mat::is_finite).then_some(solution)
}

/// Spectral radius of the second-moment operator: the closed loop is
/// mean-square stable iff it is below 1.
///
/// Up to [`DENSE_MSS_LIMIT`] unknowns the symmetric restriction is
/// decomposed densely; beyond that (only in scaling benchmarks) the growth
/// rate of the operator applied to the identity is measured instead.
pub fn mss_radius(closed: &[Mat], p: &Mat) -> f64 {
    let n = closed[0].rows();
    if closed.len() * n * (n + 1) / 2 <= DENSE_MSS_LIMIT {
        spectral_radius(&symmetric_second_moment_operator(closed, p))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symmetric_restriction_has_the_full_operators_radius() {
        let a1 = Mat::from_rows(&[&[0.9, 0.3, 0.0], &[-0.2, 0.7, 0.1], &[0.0, 0.4, -0.5]]);
        let a2 = Mat::from_rows(&[&[0.2, -0.8, 0.1], &[0.5, 0.6, 0.0], &[0.3, 0.0, 0.95]]);
        let p = Mat::from_rows(&[&[0.7, 0.3], &[0.4, 0.6]]);
        let full = spectral_radius(&second_moment_operator(&[a1.clone(), a2.clone()], &p));
        let sym = spectral_radius(&symmetric_second_moment_operator(&[a1.clone(), a2.clone()], &p));
        let iter = mss_radius_by_iteration(&[a1, a2], &p, 4000);
        assert!((full - sym).abs() < 1e-12, "{full} vs {sym}");
        assert!((full - iter).abs() < 1e-6, "{full} vs {iter}");
    }

    #[test]
    fn the_coupled_lyapunov_solution_is_the_fixed_points_limit() {
        // The oracle: `crate::carried::coupled_lyapunov`, the fixed-point
        // iteration P ← I + A_aᵀ Ψ_a A_a from P = I (a different method), on
        // random 3-mode, 4-state loops scaled to mean-square radius 0.9.
        let mut rng = crate::random::Lcg(11);
        let chain = Mat::from_rows(&[&[0.6, 0.4, 0.0], &[0.0, 0.7, 0.3], &[0.5, 0.0, 0.5]]);
        for case in 0..4 {
            let raw: Vec<Mat> = (0..3).map(|_| rng.matrix(4, 4)).collect();
            let c = (0.9 / mss_radius(&raw, &chain)).sqrt();
            let closed: Vec<Mat> = raw.iter().map(|a| a.scale(c)).collect();
            let direct = coupled_lyapunov_solution(&closed, &chain).expect("solvable");
            let (fixed_point, _) = crate::carried::coupled_lyapunov(&closed, &chain).expect("converges");
            for (a, (d, f)) in direct.iter().zip(&fixed_point).enumerate() {
                let gap = (d - f).max_abs();
                assert!(gap <= 1e-9 * f.max_abs(), "case {case}, mode {a}: {gap:e}");
            }
        }
    }

    #[test]
    fn one_mode_radius_is_the_square_of_the_spectral_radius() {
        let a = Mat::from_rows(&[&[0.5, 1.0], &[0.0, -0.8]]);
        let r = mss_radius(&[a], &Mat::identity(1));
        assert!((r - 0.64).abs() < 1e-12);
    }
}

//! What an artifact carries for the loader's proof
//! ([`exo_runtime::core::proof`]): the synthesised states' model in the
//! balanced coordinates, rounded to f32 as shipped, and a coupled Lyapunov
//! certificate of the shipped f32 gains on exactly that rounded model.
//!
//! The certificate is the solution of the coupled Lyapunov equations
//! `P_a = I + Â_aᵀ Ψ_a Â_a`, `Ψ_a = Σ_b p_ab P_b` (a fixed-point iteration
//! that converges exactly when the closed loop is mean-square stable),
//! normalised to `P̂ ⪯ I`; its decrease `P̂_a − Â_aᵀ Ψ_a Â_a = I / s` is
//! then the same in every mode. It is computed in [`crate::dense`]'s
//! fixed-order arithmetic, not by the SDP solver, so the bytes do not depend
//! on the machine.

use crate::dense::{self, Mat};
use exo_runtime::core::proof::{self, ModeProof, ProofHeader, MIN_DECREASE};

/// Fixed-point iterations allowed before giving up (a radius of 0.9999
/// converges to 1e-13 in about 3·10⁵).
const MAX_ITERATIONS: usize = 1_000_000;
/// Converged when no entry of `P` changes by more than this, relative.
const TOLERANCE: f64 = 1e-13;

/// The proof section and what it proves.
#[derive(Debug, Clone)]
pub struct Carried {
    /// The bytes after the gains in the artifact.
    pub section: Vec<u8>,
    /// The certificate's decrease, relative to `P̂ ⪯ I` (≥ [`MIN_DECREASE`]).
    pub decrease: f64,
    pub iterations: usize,
}

/// Why no section could be made.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The coupled Lyapunov iteration did not converge: the rounded closed
    /// loop is not (or only marginally) mean-square stable.
    NotConverged { iterations: usize },
    /// The certificate's decrease is below what the loader accepts.
    TooWeak { decrease: f64 },
    /// The balancing transform is singular after rounding.
    Singular,
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::NotConverged { iterations } => write!(
                f,
                "the coupled Lyapunov equations of the f32 gains on the carried model did not converge in {iterations} iterations (the loop is not clearly mean-square stable)"
            ),
            Error::TooWeak { decrease } => write!(
                f,
                "the carried certificate decreases by {decrease:.2e} per step, below the loader's {MIN_DECREASE:e}: the loop is too close to instability to prove at load time"
            ),
            Error::Singular => write!(f, "the balancing transform is singular once rounded to f32"),
        }
    }
}

fn round(m: &Mat) -> Mat {
    Mat::from_fn(m.rows(), m.cols(), |i, j| m[(i, j)] as f32 as f64)
}

fn to_vec<const N: usize>(m: &Mat) -> heapless::Vec<f32, N> {
    m.as_slice().iter().map(|&v| v as f32).collect()
}

/// Make the section for models `(F_a, G_a)` of the synthesised states
/// (`kept`, ascending indices into the 8-state vector), balancing `t`,
/// chain `chain` and the shipped gains `k` (8 entries per mode).
pub fn make(
    f: &[Mat],
    g: &[Mat],
    kept: &[usize],
    t: &Mat,
    chain: &Mat,
    k: &[[f32; exo_runtime::core::gains::STATE_DIM]],
) -> Result<Carried, Error> {
    let n = kept.len();
    let t32 = round(t);
    let t_inv = dense::solve(&t32, &Mat::identity(n)).ok_or(Error::Singular)?;
    let f_hat: Vec<Mat> = f.iter().map(|f| round(&t_inv.matmul(f).matmul(&t32))).collect();
    let g_hat: Vec<Mat> = g.iter().map(|g| round(&t_inv.matmul(g))).collect();
    // The closed loops exactly as the loader forms them from the rounded data.
    let closed: Vec<Mat> = (0..f.len())
        .map(|a| {
            let k_row = Mat::from_fn(1, n, |_, c| k[a][kept[c]] as f64);
            &f_hat[a] + &g_hat[a].matmul(&k_row.matmul(&t32))
        })
        .collect();
    let (p, iterations) = coupled_lyapunov(&closed, chain).ok_or(Error::NotConverged { iterations: MAX_ITERATIONS })?;
    let s = p.iter().map(|p| dense::symmetric_eigen(p).0.into_iter().fold(0.0, f64::max)).fold(0.0, f64::max);
    let decrease = 1.0 / s;
    if !(decrease >= 10.0 * MIN_DECREASE) {
        return Err(Error::TooWeak { decrease });
    }
    let header = ProofHeader { kept: kept.iter().fold(0u16, |m, &j| m | (1 << j)), t: to_vec(&t32) };
    let records: Vec<ModeProof> = (0..f.len())
        .map(|a| {
            let upper = (0..n).flat_map(|r| (r..n).map(move |c| (r, c))).map(|(r, c)| (p[a][(r, c)] / s) as f32).collect();
            ModeProof { f: to_vec(&f_hat[a]), g: to_vec(&g_hat[a]), p: upper }
        })
        .collect();
    let mut section = vec![0u8; exo_runtime::core::artifact::MAX_ARTIFACT_LEN];
    let used = proof::encode(&header, &records, &mut section).expect("eight modes of eight states fit an artifact");
    section.truncate(used);
    Ok(Carried { section, decrease, iterations })
}

/// The solution of `P_a = I + A_aᵀ (Σ_b p_ab P_b) A_a` by fixed-point
/// iteration from `P = I` (its iterates increase to the solution when the
/// system is mean-square stable, and grow without bound otherwise), with the
/// iterations used; `None` when it does not converge.
pub fn coupled_lyapunov(closed: &[Mat], chain: &Mat) -> Option<(Vec<Mat>, usize)> {
    let n = closed[0].rows();
    let modes = closed.len();
    let mut p: Vec<Mat> = vec![Mat::identity(n); modes];
    for iteration in 1..=MAX_ITERATIONS {
        let next: Vec<Mat> = (0..modes)
            .map(|a| {
                let mut psi = Mat::zeros(n, n);
                for (b, pb) in p.iter().enumerate() {
                    if chain[(a, b)] != 0.0 {
                        psi = &psi + &pb.scale(chain[(a, b)]);
                    }
                }
                (&Mat::identity(n) + &closed[a].t().matmul(&psi).matmul(&closed[a])).symmetrized()
            })
            .collect();
        let size = next.iter().map(|m| m.max_abs()).fold(0.0, f64::max);
        let change = next.iter().zip(&p).map(|(x, y)| (x - y).max_abs()).fold(0.0, f64::max);
        p = next;
        if !size.is_finite() || size > 1e12 {
            return None;
        }
        if change <= TOLERANCE * size {
            return Some((p, iteration));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coupled_lyapunov_solution_matches_the_scalar_closed_form() {
        // Two scalar modes a = 0.5, 1.1 (the second unstable alone), chain
        // [[0.8, 0.2], [0.6, 0.4]]: P_a = 1 + a_a² (p_a0 P_0 + p_a1 P_1), a
        // 2×2 linear system solved by hand (Cramer).
        let (a0, a1) = (0.5f64, 1.1f64);
        let chain = Mat::from_rows(&[&[0.8, 0.2], &[0.6, 0.4]]);
        let closed = [Mat::from_rows(&[&[a0]]), Mat::from_rows(&[&[a1]])];
        let (m00, m01) = (1.0 - a0 * a0 * 0.8, -a0 * a0 * 0.2);
        let (m10, m11) = (-a1 * a1 * 0.6, 1.0 - a1 * a1 * 0.4);
        let det = m00 * m11 - m01 * m10;
        let (p0, p1) = ((m11 - m01) / det, (m00 - m10) / det);
        let (p, _) = coupled_lyapunov(&closed, &chain).expect("mean-square stable");
        assert!((p[0][(0, 0)] - p0).abs() < 1e-9 * p0 && (p[1][(0, 0)] - p1).abs() < 1e-9 * p1, "{p:?} vs {p0}, {p1}");
        // Mean-square unstable: a1 = 1.6 makes the operator's radius exceed 1.
        let closed = [Mat::from_rows(&[&[a0]]), Mat::from_rows(&[&[1.6]])];
        assert!(coupled_lyapunov(&closed, &chain).is_none());
    }

    #[test]
    fn a_section_that_cannot_be_made_says_why() {
        // One mode of `n` synthesised states, no input: the closed loop is `F`.
        let make_for = |f: Mat, t: Mat| {
            let n = f.rows();
            let kept: Vec<usize> = (0..n).collect();
            make(&[f], &[Mat::zeros(n, 1)], &kept, &t, &Mat::identity(1), &[[0.0; exo_runtime::core::gains::STATE_DIM]])
        };
        let unstable = make_for(Mat::from_rows(&[&[1.2]]), Mat::identity(1)).unwrap_err();
        assert_eq!(unstable, Error::NotConverged { iterations: MAX_ITERATIONS });
        let text = unstable.to_string();
        assert!(text.contains("did not converge in 1000000 iterations") && text.contains("not clearly mean-square stable"), "{text}");
        // Stable (both eigenvalues 0.5) but far from normal: P's largest
        // eigenvalue is 2.962964e6 (computed apart, in Python: 2000 steps of
        // P = I + AᵀPA and the 2×2 eigenvalue formula), so its decrease is
        // 3.375e-7 < 10 · MIN_DECREASE.
        let weak = make_for(Mat::from_rows(&[&[0.5, 1000.0], &[0.0, 0.5]]), Mat::identity(2)).unwrap_err();
        let Error::TooWeak { decrease } = weak else { panic!("{weak:?}") };
        assert!((decrease / 3.374998e-7 - 1.0).abs() < 1e-5, "{decrease}");
        let text = weak.to_string();
        assert!(text.contains(&format!("{decrease:.2e} per step")) && text.contains("below the loader's 1e-6"), "{text}");
        let singular = make_for(Mat::from_rows(&[&[0.5]]), Mat::zeros(1, 1)).unwrap_err();
        assert_eq!(singular, Error::Singular);
        assert!(singular.to_string().contains("singular once rounded to f32"));
    }
}

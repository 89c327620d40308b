//! Structural analysis of the discrete model, found from the numbers rather
//! than from knowledge of the paper's state order.
//!
//! A *free integrator* is a state `j` whose column of `F` is the unit vector
//! `e_j` in every mode: it accumulates other states but feeds nothing back
//! (the absolute angles φ_r, φ_h). The remaining states form an exact
//! subsystem, on which the regulator is synthesised and proved; the shipped
//! gain has zeros on the free integrators, so the robot follows the human
//! wherever it goes instead of regulating absolute angles.

use crate::dense::Mat;
use crate::spectral::{self, Eig, PBH_TOLERANCE};

/// The split of the state into synthesised and free-integrator states.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// Indices of the states the regulator acts on, ascending.
    pub kept: Vec<usize>,
    /// Indices of the free integrators, ascending.
    pub free: Vec<usize>,
}

/// Find the free integrators of a set of per-mode state matrices.
///
/// Repeats until nothing changes: once a free integrator is removed, a state
/// that only fed it becomes one too (if its own column is then a unit vector).
pub fn split(f_modes: &[Mat]) -> Split {
    let n = f_modes[0].rows();
    let mut free = vec![false; n];
    loop {
        let mut changed = false;
        for j in 0..n {
            if free[j] {
                continue;
            }
            let is_free = f_modes.iter().all(|f| (0..n).all(|i| free[i] || f[(i, j)] == if i == j { 1.0 } else { 0.0 }));
            if is_free {
                free[j] = true;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    Split { kept: (0..n).filter(|&j| !free[j]).collect(), free: (0..n).filter(|&j| free[j]).collect() }
}

impl Split {
    /// Restrict `(F, B)` to the kept states.
    pub fn reduce(&self, f: &Mat, b: &Mat) -> (Mat, Mat) {
        let inputs: Vec<usize> = (0..b.cols()).collect();
        (f.select(&self.kept, &self.kept), b.select(&self.kept, &inputs))
    }

    /// Embed a reduced gain row into the full state with zeros on free states.
    pub fn embed_gain(&self, k_reduced: &Mat, n: usize) -> Mat {
        let mut k = Mat::zeros(k_reduced.rows(), n);
        for r in 0..k_reduced.rows() {
            for (c, &j) in self.kept.iter().enumerate() {
                k[(r, j)] = k_reduced[(r, c)];
            }
        }
        k
    }
}

/// What the structural analysis found in one mode.
#[derive(Debug, Clone)]
pub struct ModeReport {
    /// Eigenvalues of the full model that fail the PBH test.
    pub uncontrollable_full: Vec<Eig>,
    /// Eigenvalues of the reduced model that fail the PBH test (should be none).
    pub uncontrollable_reduced: Vec<Eig>,
    /// Smallest relative PBH σ_min over the reduced model's eigenvalues.
    pub reduced_pbh_margin: f64,
    /// Open-loop eigenvalues of the reduced discrete model.
    pub open_loop: Vec<Eig>,
}

/// PBH analysis of one mode, full and reduced.
pub fn analyse_mode(f: &Mat, b: &Mat, split: &Split) -> Option<ModeReport> {
    let full = spectral::pbh(f, b)?;
    let (fr, br) = split.reduce(f, b);
    let reduced = spectral::pbh(&fr, &br)?;
    let failing = |tests: &[spectral::Pbh]| tests.iter().filter(|t| t.relative_sigma_min < PBH_TOLERANCE).map(|t| t.eigenvalue).collect::<Vec<_>>();
    Some(ModeReport {
        uncontrollable_full: failing(&full),
        uncontrollable_reduced: failing(&reduced),
        reduced_pbh_margin: reduced.iter().map(|t| t.relative_sigma_min).fold(f64::INFINITY, f64::min),
        open_loop: spectral::eigenvalues(&fr)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_free_integrators_generically() {
        // x0 feeds x1; x2 integrates x0 and feeds nothing; x3 integrates x2.
        let f = Mat::from_rows(&[&[0.9, 0.0, 0.0, 0.0], &[0.1, 0.8, 0.0, 0.0], &[0.2, 0.0, 1.0, 0.0], &[0.0, 0.0, 0.3, 1.0]]);
        let s = split(&[f.clone()]);
        // x3 is free at once; then x2 only feeds x3 and has a unit diagonal.
        assert_eq!(s.free, vec![2, 3]);
        assert_eq!(s.kept, vec![0, 1]);
        // A state free in one mode but not another is kept.
        let mut g = f.clone();
        g[(0, 3)] = 0.5;
        let s2 = split(&[f, g]);
        // x3 now feeds x0 in the second mode, and x2 feeds the kept x3.
        assert!(s2.free.is_empty());
    }

    #[test]
    fn pbh_flags_an_uncontrollable_unit_eigenvalue() {
        // x1 is a decoupled integrator that the input cannot reach.
        let f = Mat::from_rows(&[&[0.5, 0.0], &[0.0, 1.0]]);
        let b = Mat::from_rows(&[&[1.0], &[0.0]]);
        let s = Split { kept: vec![0], free: vec![1] };
        let r = analyse_mode(&f, &b, &s).unwrap();
        assert_eq!(r.uncontrollable_full.len(), 1);
        assert!((r.uncontrollable_full[0].0 - 1.0).abs() < 1e-12);
        assert!(r.uncontrollable_reduced.is_empty());
    }
}

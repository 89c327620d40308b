//! LMI certificates through clarabel (SDP with PSD cones).
//!
//! Nominal mean-square stability of `x⁺ = A_θ x`: coupled Lyapunov
//! inequalities `P_a ≻ 0`, `P_a − A_aᵀ Ψ_a A_a ≻ 0`, `Ψ_a = Σ_b p_ab P_b`.
//!
//! Robust version over `A_a + H_a Δ E_a`, ‖Δ‖ ≤ 1, by the S-procedure
//! (Petersen's lemma), linear in `(P_a, τ_a)` (solved in the equivalent
//! Schur-complement form of [`block`]):
//!
//! ```text
//! [ P_a − τ_a E_aᵀE_a   A_aᵀΨ_a    0       ]
//! [ Ψ_a A_a             Ψ_a        Ψ_a H_a ]  ≻ 0
//! [ 0                   H_aᵀΨ_a    τ_a I   ]
//! ```
//!
//! The SDP maximises a common strictness `t` of all blocks with
//! `Σ_a trace P_a` fixed. Its answer
//! is not trusted: the returned `P_a, τ_a` are checked independently by a
//! dense eigen-decomposition in f64, and only that check certifies.

use crate::dense::Mat;
use crate::sdp::{self, svec_index, sym_basis, Sdp};
use crate::spectral;
use std::fmt;

/// Uncertainty of one mode's closed loop: `A_a + H Δ E`, `E = E_F + E_B K_a`,
/// Δ block-diagonal with blocks of `blocks[j]` rows of E, each of norm ≤ 1.
#[derive(Debug, Clone)]
pub struct ClosedLoopUncertainty {
    pub h: Mat,
    pub e: Mat,
    pub blocks: Vec<usize>,
}

impl ClosedLoopUncertainty {
    /// The S-procedure multiplier `T = diag(τ_j I_{l_j})` of block multipliers `tau`.
    fn multiplier(&self, tau: &[f64]) -> Mat {
        let mut d = Vec::with_capacity(self.e.rows());
        for (&l, &t) in self.blocks.iter().zip(tau) {
            d.extend(std::iter::repeat_n(t, l));
        }
        d.resize(self.e.rows(), 0.0);
        Mat::diag(&d)
    }
}

/// A verified certificate.
#[derive(Debug, Clone)]
pub struct Certificate {
    /// Lyapunov matrices in the original coordinates.
    pub p: Vec<Mat>,
    /// S-procedure multipliers per mode and Δ block (empty for the nominal certificate).
    pub tau: Vec<Vec<f64>>,
    /// Smallest eigenvalue of any certificate block, in balanced coordinates
    /// with `P_a ⪯ I`: the strictness of the proof (> 0).
    pub margin: f64,
    /// The mode whose block sets the margin.
    pub tightest_mode: usize,
    /// The solver strategy that found it ([`STRATEGIES`]).
    pub strategy: &'static str,
}

/// Why no certificate was found.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// Evidence that none exists; the mode whose block the best point
    /// failed in, when there was a point.
    Infeasible { evidence: Evidence, mode: Option<usize>, attempts: Vec<Attempt> },
    /// Every strategy failed without evidence either way.
    SolverFailure { attempts: Vec<Attempt> },
    /// The solver could not be set up.
    Setup(String),
}

impl Error {
    /// No verdict: the solver failed, not the design.
    pub fn is_solver_failure(&self) -> bool {
        !matches!(self, Error::Infeasible { .. })
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let list = |attempts: &[Attempt]| attempts.iter().map(|a| a.to_string()).collect::<Vec<_>>().join("; ");
        match self {
            Error::Infeasible { evidence, attempts, .. } => write!(f, "no certificate exists: {evidence} [{}]", list(attempts)),
            Error::SolverFailure { attempts } => {
                match attempts.iter().filter_map(|a| a.dual_bound).filter(DualBound::borderline).min_by(|x, y| x.bound.total_cmp(&y.bound)) {
                    Some(d) => write!(
                        f,
                        "no verdict, borderline: a dual point bounds every certificate's strictness by {:.3e}, below 0 but within its own accuracy {:.1e}, and no strategy found a certificate [{}]",
                        d.bound,
                        d.accuracy,
                        list(attempts)
                    ),
                    None => write!(
                        f,
                        "the SDP solver failed in every strategy and gives no verdict either way (a solver failure, not evidence against the design) [{}]",
                        list(attempts)
                    ),
                }
            }
            Error::Setup(s) => write!(f, "the SDP solver could not be set up: {s}"),
        }
    }
}

impl std::error::Error for Error {}

/// A change of state coordinates `x = T x̃` that makes the SDP well
/// conditioned. Any invertible `T` is valid: Lyapunov inequalities are
/// invariant under similarity (`P̃ = Tᵀ P T`).
#[derive(Debug, Clone)]
pub struct Balance {
    t: Mat,
    t_inv: Mat,
}

impl Balance {
    /// No change of coordinates.
    pub fn identity(n: usize) -> Self {
        Self { t: Mat::identity(n), t_inv: Mat::identity(n) }
    }

    /// `T = X^{-1/2}` for a symmetric positive definite `X` (e.g. the mean
    /// Riccati cost matrix, close to a Lyapunov matrix of the closed loop):
    /// in the new coordinates the expected certificate is near the identity,
    /// so its strictness reads as a relative decrease per step.
    pub fn from_spd(x: &Mat) -> Option<Self> {
        let (values, vectors) = crate::dense::symmetric_eigen(x);
        if !values.iter().all(|&v| v > 0.0 && v.is_finite()) {
            return None;
        }
        let with = |f: &dyn Fn(f64) -> f64| {
            let d = Mat::diag(&values.iter().map(|&v| f(v)).collect::<Vec<_>>());
            vectors.matmul(&d).matmul(&vectors.t())
        };
        Some(Self { t: with(&|v| 1.0 / v.sqrt()), t_inv: with(&|v| v.sqrt()) })
    }

    /// `T` of `x = T x̃`.
    pub fn t(&self) -> &Mat {
        &self.t
    }

    /// `P̃ = Tᵀ P T`.
    fn to_balanced(&self, p: &Mat) -> Mat {
        self.t.t().matmul(p).matmul(&self.t).symmetrized()
    }

    /// `P = T⁻ᵀ P̃ T⁻¹`.
    fn to_original(&self, p: &Mat) -> Mat {
        self.t_inv.t().matmul(p).matmul(&self.t_inv).symmetrized()
    }
}

/// Closed loops and uncertainty in the balanced coordinates:
/// `Ã = T⁻¹ A T`, `H̃ = c T⁻¹ H`, `Ẽ = E T / c`, with `c` making
/// ‖H̃‖ = ‖Ẽ‖ (`H Δ E` does not change, and the S-procedure multiplier τ
/// then stays near 1, which the solver needs).
fn balance(closed: &[Mat], unc: Option<&[ClosedLoopUncertainty]>, b: &Balance) -> (Vec<Mat>, Option<Vec<ClosedLoopUncertainty>>) {
    let a = closed.iter().map(|a| b.t_inv.matmul(a).matmul(&b.t)).collect();
    let u = unc.map(|us| {
        us.iter()
            .map(|u| {
                let (h, e) = (b.t_inv.matmul(&u.h), u.e.matmul(&b.t));
                let (nh, ne) = (h.norm_fro(), e.norm_fro());
                let c = if nh > 0.0 && ne > 0.0 { (ne / nh).sqrt() } else { 1.0 };
                ClosedLoopUncertainty { h: h.scale(c), e: e.scale(1.0 / c), blocks: u.blocks.clone() }
            })
            .collect()
    });
    (a, u)
}

/// The certificate block of mode `a` for given `P_b` and multipliers `τ_a`.
///
/// The robust block is the Schur complement of the 3×3-block LMI (docs/design.md)
/// with respect to its middle block Ψ_a (which is positive definite whenever
/// every P_b is), with one multiplier per block of Δ, `T_a = diag(τ_aj I)`
/// (the S-procedure for a block-diagonal Δ: each block's own
/// `‖Δ_j E_j x‖ ≤ ‖E_j x‖` gets its own τ; one τ for all is the special
/// case τ_aj = τ_a, so this is never more conservative):
///
/// ```text
/// [ P_a − E_aᵀT_aE_a − A_aᵀΨ_aA_a    −A_aᵀΨ_aH_a       ]  ≻ 0
/// [ −H_aᵀΨ_aA_a                        T_a − H_aᵀΨ_aH_a ]
/// ```
///
/// still linear in (P, τ), and (n + l)² instead of (2n + l)²: the SDP is
/// faster (robust SDP of the paper's subject: 82 ms → 45 ms).
fn block(a_cl: &Mat, psi: &Mat, p_a: &Mat, unc: Option<(&ClosedLoopUncertainty, &[f64])>) -> Mat {
    match unc {
        None => (p_a - &a_cl.t().matmul(psi).matmul(a_cl)).symmetrized(),
        Some((u, tau)) => {
            let n = p_a.rows();
            let l = u.h.cols();
            let t = u.multiplier(tau);
            let psi_a = psi.matmul(a_cl);
            let psi_h = psi.matmul(&u.h);
            let mut m = Mat::zeros(n + l, n + l);
            m.set_block(0, 0, &(&(p_a - &u.e.t().matmul(&t).matmul(&u.e)) - &a_cl.t().matmul(&psi_a)));
            let cross = a_cl.t().matmul(&psi_h).scale(-1.0);
            m.set_block(0, n, &cross);
            m.set_block(n, 0, &cross.t());
            m.set_block(n, n, &(&t - &u.h.t().matmul(&psi_h)));
            m.symmetrized()
        }
    }
}

/// The 3×3-block form of the robust LMI (docs/design.md), in which the uncertainty
/// scale enters linearly (used by [`certified_scale`]).
fn block3(a_cl: &Mat, psi: &Mat, p_a: &Mat, unc: Option<(&ClosedLoopUncertainty, &[f64])>) -> Mat {
    match unc {
        None => (p_a - &a_cl.t().matmul(psi).matmul(a_cl)).symmetrized(),
        Some((u, tau)) => {
            let n = p_a.rows();
            let l = u.h.cols();
            let t = u.multiplier(tau);
            let mut m = Mat::zeros(2 * n + l, 2 * n + l);
            m.set_block(0, 0, &(p_a - &u.e.t().matmul(&t).matmul(&u.e)));
            let psi_a = psi.matmul(a_cl);
            m.set_block(n, 0, &psi_a);
            m.set_block(0, n, &psi_a.t());
            m.set_block(n, n, psi);
            let psi_h = psi.matmul(&u.h);
            m.set_block(n, 2 * n, &psi_h);
            m.set_block(2 * n, n, &psi_h.t());
            m.set_block(2 * n, 2 * n, &t);
            m.symmetrized()
        }
    }
}

fn psi_of(p: &[Mat], chain: &Mat, a: usize) -> Mat {
    let n = p[0].rows();
    let mut psi = Mat::zeros(n, n);
    for (b, pb) in p.iter().enumerate() {
        let w = chain[(a, b)];
        if w != 0.0 {
            psi = &psi + &pb.scale(w);
        }
    }
    psi
}

/// The two equivalent forms of the robust block: the Schur complement
/// ([`block`], smaller) and the 3×3 form of docs/design.md ([`block3`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Form {
    Schur,
    ThreeByThree,
}

/// One way of asking the solver: form, coordinates, solver options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Strategy {
    pub name: &'static str,
    pub form: Form,
    /// Balanced coordinates (`false`: the identity).
    pub balanced: bool,
    pub options: sdp::Options,
}

/// The rescue ladder, tried in order until one answer verifies: the fast
/// default; then clarabel's equilibration with tighter tolerances and more
/// iterations; the equivalent 3×3 formulation; the original coordinates;
/// a stronger regularisation of the KKT system.
pub const STRATEGIES: [Strategy; 5] = [
    Strategy { name: "default", form: Form::Schur, balanced: true, options: sdp::Options::FAST },
    Strategy {
        name: "equilibrated",
        form: Form::Schur,
        balanced: true,
        options: sdp::Options { equilibrate: true, tolerance: 1e-8, max_iter: 500, static_regularization: 1e-8 },
    },
    Strategy {
        name: "3×3 form",
        form: Form::ThreeByThree,
        balanced: true,
        options: sdp::Options { equilibrate: true, tolerance: 1e-8, max_iter: 500, static_regularization: 1e-8 },
    },
    Strategy {
        name: "original coordinates",
        form: Form::Schur,
        balanced: false,
        options: sdp::Options { equilibrate: true, tolerance: 1e-8, max_iter: 500, static_regularization: 1e-8 },
    },
    Strategy {
        name: "regularised",
        form: Form::Schur,
        balanced: true,
        options: sdp::Options { equilibrate: true, tolerance: 1e-8, max_iter: 500, static_regularization: 1e-6 },
    },
];

/// What one strategy gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    pub strategy: &'static str,
    pub status: sdp::Status,
    pub iterations: u32,
    /// The smallest eigenvalue of the returned point's blocks (NaN: no point),
    /// and the mode whose block it is.
    pub verified_margin: f64,
    pub tightest_mode: Option<usize>,
    /// An upper bound on the best strictness any certificate can reach,
    /// from the solver's dual point (weak duality), and how far the dual
    /// point's own residual and cone violation can move it (see
    /// [`dual_accuracy`]): every certificate's strictness is at most
    /// `bound + accuracy`.
    pub dual_bound: Option<DualBound>,
}

/// A weak-duality bound and its accuracy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualBound {
    pub bound: f64,
    pub accuracy: f64,
}

impl DualBound {
    /// No certificate can exist: the bound stays below 0 with its accuracy.
    pub fn conclusive(&self) -> bool {
        self.bound + self.accuracy < 0.0
    }

    /// Below 0, but not by more than the dual point's accuracy: no verdict.
    pub fn borderline(&self) -> bool {
        self.bound < 0.0 && !self.conclusive()
    }
}

impl fmt::Display for Attempt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {} after {} iterations", self.strategy, self.status, self.iterations)?;
        if self.verified_margin.is_finite() {
            write!(f, ", point checks to {:.3e}", self.verified_margin)?;
        }
        if let Some(d) = self.dual_bound {
            write!(f, ", dual bound {:.3e} ± {:.1e}", d.bound, d.accuracy)?;
        }
        Ok(())
    }
}

/// Find and verify a (robust, if `unc` is given) coupled Lyapunov
/// certificate, trying [`STRATEGIES`] in turn. `balance` changes
/// coordinates for the solver only; the certificate is returned in the
/// original coordinates. Refused with evidence when a verified dual point
/// bounds every certificate's strictness below 0; otherwise a failure to
/// find one is the solver's ([`Error::SolverFailure`]).
pub fn certify(closed: &[Mat], chain: &Mat, unc: Option<&[ClosedLoopUncertainty]>, balance_by: &Balance) -> Result<Certificate, Error> {
    let mut attempts = Vec::new();
    // EXO_SDP_SKIP_BARRIER (a diagnostic) leaves the certificates to
    // clarabel's ladder alone, to exercise it.
    if std::env::var_os("EXO_SDP_SKIP_BARRIER").is_none() {
        match by_barrier(closed, chain, unc, balance_by) {
            Ok(cert) => return Ok(cert),
            Err(a) => attempts.push(a),
        }
    }
    for strategy in STRATEGIES {
        let identity = Balance::identity(closed[0].rows());
        let coordinates = if strategy.balanced { balance_by } else { &identity };
        match attempt(closed, chain, unc, coordinates, &strategy) {
            Ok(Ok(cert)) => return Ok(Certificate { p: cert.p.iter().map(|p| coordinates.to_original(p)).collect(), ..cert }),
            Ok(Err(a)) => {
                // A dual bound below zero with its accuracy settles it: no
                // other strategy can find what does not exist.
                let conclusive = a.dual_bound.is_some_and(|d| d.conclusive());
                attempts.push(a);
                if conclusive {
                    break;
                }
            }
            Err(e) => return Err(Error::Setup(e)),
        }
    }
    // Evidence: a dual bound below zero from any strategy (the tightest);
    // without uncertainty, a second-moment radius ≥ 1 (the coupled Lyapunov
    // inequalities are feasible exactly when it is below 1).
    let evidence = attempts.iter().filter_map(|a| a.dual_bound).filter(DualBound::conclusive).min_by(|x, y| x.bound.total_cmp(&y.bound));
    let mode = attempts
        .iter()
        .filter(|a| a.verified_margin.is_finite())
        .min_by(|a, b| a.verified_margin.total_cmp(&b.verified_margin))
        .and_then(|a| a.tightest_mode);
    if let Some(d) = evidence {
        return Err(Error::Infeasible { evidence: Evidence::DualBound(d), mode, attempts });
    }
    if unc.is_none() {
        let radius = spectral::mss_radius(closed, chain);
        if !(radius < 1.0) {
            return Err(Error::Infeasible { evidence: Evidence::Radius(radius), mode, attempts });
        }
    }
    Err(Error::SolverFailure { attempts })
}

/// Why no certificate can exist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Evidence {
    /// A dual point bounds every certificate's strictness by this, below 0 with its accuracy.
    DualBound(DualBound),
    /// The second-moment spectral radius of the loop (≥ 1).
    Radius(f64),
}

impl fmt::Display for Evidence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Evidence::DualBound(d) => write!(
                f,
                "a dual point bounds every certificate's strictness by {:.3e}, below 0 by more than the point's own accuracy {:.1e} (weak duality)",
                d.bound, d.accuracy
            ),
            Evidence::Radius(r) => write!(f, "the loop's second-moment spectral radius is {r:.6} ≥ 1 (not mean-square stable)"),
        }
    }
}

/// A dual point whose residual or cone violation exceeds this (relative to
/// its size) is not used at all.
const DUAL_TOLERANCE: f64 = 1e-4;

/// How far a dual point's inexactness can move its weak-duality bound.
///
/// With the primal `min qᵀx` s.t. `Ax + s = b`, `s ∈ K` (here `q = −e_t`,
/// the strictness `t` maximised) and a dual point `z` with residual
/// `r = Aᵀz + q`: for every feasible x, `t = −qᵀx = bᵀz − zᵀs − rᵀx`, so
/// `t ≤ bᵀz + |rᵀx| + max(0, −λ_min(z)) tr s`. A certificate has `t ≥ 0`,
/// and then the problem bounds every variable (`bounds`: the trace
/// constraint bounds each P_a entry, and with `t ≥ 0` each block's
/// top-left entry bounds its multipliers) and each block's trace
/// (`slack_traces`). So `bound + accuracy < 0` proves that no certificate
/// exists, however inexact the solver, and a bound below 0 by less is
/// borderline: no verdict. The rounding of the residual's own computation
/// is covered by a relative 1e-13 of the dual point's size.
fn dual_accuracy(residual: &[f64], z_scale: f64, cone_margin: f64, bounds: &[f64], slack_traces: &[f64]) -> f64 {
    let rounding = 1e-13 * z_scale;
    let linear: f64 = residual.iter().zip(bounds).map(|(r, b)| (r.abs() + rounding) * b).sum();
    let cone = (-cone_margin).max(0.0) * slack_traces.iter().sum::<f64>();
    linear + cone
}

/// One strategy: the certificate in the strategy's coordinates, or the
/// attempt that did not give one; `Err` when the solver cannot be set up.
fn attempt(
    closed: &[Mat],
    chain: &Mat,
    unc: Option<&[ClosedLoopUncertainty]>,
    coordinates: &Balance,
    strategy: &Strategy,
) -> Result<Result<Certificate, Attempt>, String> {
    let modes = closed.len();
    let n = closed[0].rows();
    let (a_bal, u_bal) = balance(closed, unc, coordinates);
    let u_bal = u_bal.as_deref();
    let nsym = n * (n + 1) / 2;
    let robust = u_bal.is_some();
    // One multiplier per mode and Δ block.
    let blocks: Vec<usize> = (0..modes).map(|a| u_bal.map_or(0, |u| u[a].blocks.len())).collect();
    let tau_start: Vec<usize> = (0..modes).map(|a| modes * nsym + blocks[..a].iter().sum::<usize>()).collect();
    let tau_var = |a: usize, j: usize| tau_start[a] + j;
    let t_var = modes * nsym + blocks.iter().sum::<usize>();
    let nvars = t_var + 1;
    let p_var = |a: usize, i: usize, j: usize| a * nsym + svec_index(i, j);
    let mut sdp = Sdp::new(nvars);
    let form = |a_cl: &Mat, psi: &Mat, p_a: &Mat, u: Option<(&ClosedLoopUncertainty, &[f64])>| match strategy.form {
        Form::Schur => block(a_cl, psi, p_a, u),
        Form::ThreeByThree => block3(a_cl, psi, p_a, u),
    };

    // Evaluate a block as a linear function of the variables, one basis
    // matrix at a time (the blocks have no constant term). `t` is taken
    // off the whole block in the Schur form, off its first (P_a) row of
    // blocks in the 3×3 form (whose other rows hold Ψ_a and τ_a I, which
    // the Schur complement needs positive, not strictly by t).
    for a in 0..modes {
        let zero_p = vec![Mat::zeros(n, n); modes];
        let no_tau = vec![0.0; blocks[a]];
        let eval = |ps: &[Mat], tau: &[f64]| {
            let psi = psi_of(ps, chain, a);
            form(&a_bal[a], &psi, &ps[a], u_bal.map(|u| (&u[a], tau)))
        };
        let dim = eval(&zero_p, &no_tau).rows();
        let mut terms = Vec::new();
        for b in 0..modes {
            if b != a && chain[(a, b)] == 0.0 {
                continue;
            }
            for j in 0..n {
                for i in 0..=j {
                    let mut ps = zero_p.clone();
                    ps[b] = sym_basis(n, i, j);
                    terms.push((p_var(b, i, j), eval(&ps, &no_tau)));
                }
            }
        }
        for j in 0..blocks[a] {
            let mut unit = no_tau.clone();
            unit[j] = 1.0;
            terms.push((tau_var(a, j), eval(&zero_p, &unit)));
        }
        let strict = match strategy.form {
            Form::Schur => Mat::identity(dim),
            Form::ThreeByThree => Mat::from_fn(dim, dim, |i, j| if i == j && i < n { 1.0 } else { 0.0 }),
        };
        terms.push((t_var, strict.scale(-1.0)));
        sdp.add_psd(&Mat::zeros(dim, dim), &terms);
    }
    // Σ_a trace P_a = modes · n bounds the problem (in the balanced
    // coordinates the expected certificate is near the identity); P_a ≻ 0 is
    // implied by the blocks above (their top-left block is P_a minus a
    // positive semidefinite term).
    let trace_terms: Vec<(usize, f64)> = (0..modes).flat_map(|a| (0..n).map(move |i| (p_var(a, i, i), 1.0))).collect();
    sdp.add_equality(&trace_terms, (modes * n) as f64);
    let mut q = vec![0.0; nvars];
    q[t_var] = -1.0;
    let solution = sdp.solve(&q, &strategy.options)?;

    // Weak duality: t ≤ bᵀz + accuracy for every certificate (checked
    // here, not taken from the solver; see `dual_accuracy`).
    let dual_bound = (solution.z.len() == sdp.rows() && solution.z.iter().all(|v| v.is_finite())).then(|| {
        let (residual, objective) = sdp.dual_check(&q, &solution.z);
        let scale = solution.z.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        let margin = sdp.dual_cone_margin(&solution.z);
        let worst = residual.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // Variable bounds for t ≥ 0: |P_a,ij| ≤ Σ tr P = modes·n; τ_aj ‖E_aj‖²_F ≤ tr P_a; t ≤ 1.
        let p_bound = (modes * n) as f64;
        let mut bounds = vec![p_bound; nvars];
        let mut slack_traces = vec![0.0; modes];
        for a in 0..modes {
            let mut tau_trace = 0.0;
            for j in 0..blocks[a] {
                let u = &u_bal.expect("blocks only with uncertainty")[a];
                let start: usize = u.blocks[..j].iter().sum();
                let e2: f64 = (start..start + u.blocks[j]).map(|r| (0..n).map(|c| u.e[(r, c)].powi(2)).sum::<f64>()).sum();
                let tau_max = if e2 > 0.0 { p_bound / e2 } else { f64::INFINITY };
                bounds[tau_var(a, j)] = tau_max;
                tau_trace += tau_max * u.blocks[j] as f64;
            }
            // Each block's trace: at most tr P_a + tr Ψ_a + tr T_a.
            slack_traces[a] = 2.0 * p_bound + tau_trace;
        }
        bounds[t_var] = 1.0;
        (worst <= DUAL_TOLERANCE * scale && margin >= -DUAL_TOLERANCE * scale)
            .then(|| DualBound { bound: objective, accuracy: dual_accuracy(&residual, scale, margin, &bounds, &slack_traces) })
    });
    let mut failed = Attempt {
        strategy: strategy.name,
        status: solution.status.clone(),
        iterations: solution.iterations,
        verified_margin: f64::NAN,
        tightest_mode: None,
        dual_bound: dual_bound.flatten(),
    };
    let x = &solution.x;
    if !solution.status.solved() || x.len() != nvars || !x.iter().all(|v| v.is_finite()) {
        return Ok(Err(failed));
    }

    // Independent check of the solver's answer, in the Schur form whatever
    // the formulation (equivalent when every P_b ≻ 0, which it checks too).
    let p_bal: Vec<Mat> = (0..modes).map(|a| Mat::from_fn(n, n, |i, j| x[p_var(a, i, j)])).collect();
    let tau: Vec<Vec<f64>> =
        if robust { (0..modes).map(|a| (0..blocks[a]).map(|j| x[tau_var(a, j)]).collect()).collect() } else { Vec::new() };
    let (margin, tightest) = weakest_block(&a_bal, u_bal, chain, &p_bal, &tau);
    if !(margin > 0.0) {
        failed.verified_margin = margin;
        failed.tightest_mode = Some(tightest);
        return Ok(Err(failed));
    }
    Ok(Ok(Certificate { p: p_bal, tau, margin, tightest_mode: tightest, strategy: strategy.name }))
}

/// The smallest eigenvalue of any certificate block and of any `P_a`, all
/// in the same (balanced) coordinates, and the mode it is in: the check
/// every certificate passes, whichever solver proposed it (> 0: it holds).
fn weakest_block(a_bal: &[Mat], u_bal: Option<&[ClosedLoopUncertainty]>, chain: &Mat, p_bal: &[Mat], tau: &[Vec<f64>]) -> (f64, usize) {
    let mut worst = (f64::INFINITY, 0);
    for a in 0..a_bal.len() {
        let psi = psi_of(p_bal, chain, a);
        let u = match (u_bal, tau.get(a)) {
            (Some(us), Some(t)) => Some((&us[a], t.as_slice())),
            _ => None,
        };
        let blk = block(&a_bal[a], &psi, &p_bal[a], u);
        let m = spectral::min_eigenvalue(&blk).min(spectral::min_eigenvalue(&p_bal[a]));
        // A NaN anywhere stays the answer (it fails every `> 0` check).
        if m < worst.0 || (m.is_nan() && !worst.0.is_nan()) {
            worst = (m, a);
        }
    }
    worst
}

/// The first attempt: [`crate::barrier`]'s solver of this structure, its
/// point checked like any other. The attempt that did not give one goes
/// first in the list of what was tried.
fn by_barrier(closed: &[Mat], chain: &Mat, unc: Option<&[ClosedLoopUncertainty]>, coordinates: &Balance) -> Result<Certificate, Attempt> {
    let (a_bal, u_bal) = balance(closed, unc, coordinates);
    let t0 = std::time::Instant::now();
    let result = crate::barrier::maximise_strictness(&a_bal, chain, u_bal.as_deref(), sdp::iteration_cap(MAX_NEWTON_STEPS));
    if std::env::var_os("EXO_SDP_DEBUG").is_some() {
        match &result {
            Ok(p) => eprintln!(
                "barrier: {} modes of {} states: {} Newton steps, t = {:.4e}, {:?}",
                closed.len(),
                closed[0].rows(),
                p.newton_steps,
                p.t,
                t0.elapsed()
            ),
            Err(f) => eprintln!("barrier: {} modes of {} states: {f}, {:?}", closed.len(), closed[0].rows(), t0.elapsed()),
        }
    }
    let mut failed = Attempt {
        strategy: BARRIER,
        status: sdp::Status::Solved,
        iterations: 0,
        verified_margin: f64::NAN,
        tightest_mode: None,
        dual_bound: None,
    };
    let point = match result {
        Ok(point) => point,
        Err(f) => {
            failed.iterations = f.newton_steps();
            failed.status = match f {
                crate::barrier::Failure::StepLimit { .. } => sdp::Status::MaxIterations,
                _ => sdp::Status::NumericalError(f.to_string()),
            };
            return Err(failed);
        }
    };
    failed.iterations = point.newton_steps;
    let (margin, tightest) = weakest_block(&a_bal, u_bal.as_deref(), chain, &point.p, &point.tau);
    if !(margin > 0.0) {
        failed.verified_margin = margin;
        failed.tightest_mode = Some(tightest);
        return Err(failed);
    }
    let p = point.p.iter().map(|p| coordinates.to_original(p)).collect();
    Ok(Certificate { p, tau: point.tau, margin, tightest_mode: tightest, strategy: BARRIER })
}

/// The barrier method's name in reports, and its Newton step budget (the
/// certificates of the shipped subjects take 44–55).
pub const BARRIER: &str = "barrier";
const MAX_NEWTON_STEPS: u32 = 400;

/// Check a given certificate `(P_a, τ_a)` against other closed loops (f32-rounded
/// gains, vertex models) and uncertainty: the smallest eigenvalue of any block
/// in the balanced coordinates, and its mode (> 0 means the proof holds).
/// With `unc = None` this is the Lyapunov decrease `P_a − A_aᵀ Ψ_a A_a`.
pub fn verify(
    cert: &Certificate,
    closed: &[Mat],
    chain: &Mat,
    unc: Option<&[ClosedLoopUncertainty]>,
    balance_by: &Balance,
) -> (f64, usize) {
    let (a_bal, u_bal) = balance(closed, unc, balance_by);
    let p_bal: Vec<Mat> = cert.p.iter().map(|p| balance_by.to_balanced(p)).collect();
    weakest_block(&a_bal, u_bal.as_deref(), chain, &p_bal, &cert.tau)
}

/// A coupled Lyapunov certificate of `closed` found without an SDP: the
/// solution of the linear coupled Lyapunov equations in the balanced
/// coordinates ([`spectral::coupled_lyapunov_solution`]), scaled to
/// `P̃_a ⪯ I`, then checked like any certificate. Its decrease `P̃_a − Ã_aᵀ
/// Ψ̃_a Ã_a` (smallest eigenvalue over the modes, with `P̃_a`'s own) is
/// returned: `> 0` proves the loop mean-square stable; anything else
/// (including `−∞` when the equations cannot be solved) proves nothing.
pub fn lyapunov_equation_decrease(closed: &[Mat], chain: &Mat, balance_by: &Balance) -> f64 {
    let (a_bal, _) = balance(closed, None, balance_by);
    let Some(p) = spectral::coupled_lyapunov_solution(&a_bal, chain) else {
        return f64::NEG_INFINITY;
    };
    let largest = p.iter().filter_map(|p| spectral::symmetric_eigenvalues(p)?.last().copied()).fold(0.0, f64::max);
    if !(largest > 0.0 && largest.is_finite()) {
        return f64::NEG_INFINITY;
    }
    let p_bal: Vec<Mat> = p.iter().map(|p| p.scale(1.0 / largest)).collect();
    weakest_block(&a_bal, None, chain, &p_bal, &[]).0
}

/// Largest γ for which the robust certificate `(P_a, τ_a)`, unchanged, still
/// proves robust stability with the uncertainty `H` scaled by γ.
///
/// The block is `M(γ) = M₀ + γ N` (γ multiplies the `Ψ_a H_a` blocks only),
/// so it stays positive definite up to `γ* = 1/λ_max(L⁻¹ N L⁻ᵀ)`, `M₀ = L Lᵀ`.
/// A lower bound on the best γ over all certificates (τ is not re-optimised).
pub fn certified_scale(cert: &Certificate, closed: &[Mat], chain: &Mat, unc: &[ClosedLoopUncertainty], balance_by: &Balance) -> f64 {
    let (a_bal, u_bal) = balance(closed, Some(unc), balance_by);
    let u_bal = u_bal.unwrap_or_default();
    let p_bal: Vec<Mat> = cert.p.iter().map(|p| balance_by.to_balanced(p)).collect();
    let mut gamma = f64::INFINITY;
    for a in 0..closed.len() {
        let psi = psi_of(&p_bal, chain, a);
        let tau = cert.tau.get(a).cloned().unwrap_or_default();
        let zero_h = ClosedLoopUncertainty { h: u_bal[a].h.scale(0.0), e: u_bal[a].e.clone(), blocks: u_bal[a].blocks.clone() };
        let m0 = block3(&a_bal[a], &psi, &p_bal[a], Some((&zero_h, tau.as_slice())));
        let m1 = block3(&a_bal[a], &psi, &p_bal[a], Some((&u_bal[a], tau.as_slice())));
        let nmat = &m1 - &m0;
        let Some(chol) = crate::dense::Cholesky::new(&m0) else {
            return 0.0;
        };
        // L⁻¹ N L⁻ᵀ via two triangular solves: X = M₀⁻¹ N has the same
        // eigenvalues; form the symmetric version explicitly.
        let l_inv = chol.lower_inverse(m0.rows());
        let sym = l_inv.matmul(&nmat).matmul(&l_inv.t());
        let top = spectral::symmetric_eigenvalues(&sym).and_then(|v| v.last().copied()).unwrap_or(f64::INFINITY);
        if top > 0.0 {
            gamma = gamma.min(1.0 / top);
        }
    }
    gamma
}

/// For a design the robust certificate refuses: the largest share γ of the
/// stated uncertainty (H scaled by γ) that still has a certificate, to
/// `precision`, and the mode whose block is tightest there (it binds beyond). `None` when
/// not even the nominal loop (γ = 0) has one. Bisection: each step one
/// [`certify`]; a step without a verdict counts as no certificate, so γ is
/// a certified lower bound.
pub fn largest_certified_scale(
    closed: &[Mat],
    chain: &Mat,
    unc: &[ClosedLoopUncertainty],
    balance_by: &Balance,
    precision: f64,
) -> Option<(f64, Option<usize>)> {
    let scaled = |g: f64| -> Vec<ClosedLoopUncertainty> {
        unc.iter().map(|u| ClosedLoopUncertainty { h: u.h.scale(g), e: u.e.clone(), blocks: u.blocks.clone() }).collect()
    };
    let holds = |g: f64| certify(closed, chain, Some(&scaled(g)), balance_by);
    let mut binding = holds(0.0).ok()?.tightest_mode;
    let (mut lo, mut hi) = (0.0, 1.0);
    while hi - lo > precision {
        let mid = 0.5 * (lo + hi);
        match holds(mid) {
            // The tightest mode of the largest certified scale binds beyond it.
            Ok(c) => (lo, binding) = (mid, c.tightest_mode),
            Err(_) => hi = mid,
        }
    }
    Some((lo, Some(binding)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lyapunov_equation_proves_stability_exactly_below_radius_one() {
        // Mean-square stable iff the coupled Lyapunov equations have a
        // positive definite solution (Costa et al. 2005, Thm 3.9): on random
        // 3-mode, 5-state loops scaled to second-moment radius 0.99 (by the
        // dense eigenvalues of the operator, an independent test) it proves
        // stability, and at 1.01 it must not.
        let mut rng = crate::random::Lcg(3);
        let chain = Mat::from_rows(&[&[0.6, 0.4, 0.0], &[0.0, 0.7, 0.3], &[0.5, 0.0, 0.5]]);
        let identity = Balance::identity(5);
        for case in 0..4 {
            let raw: Vec<Mat> = (0..3).map(|_| rng.matrix(5, 5)).collect();
            let r = spectral::mss_radius(&raw, &chain);
            let scaled = |target: f64| -> Vec<Mat> { raw.iter().map(|a| a.scale((target / r).sqrt())).collect() };
            let stable = lyapunov_equation_decrease(&scaled(0.99), &chain, &identity);
            assert!(stable > 0.0, "case {case}: radius 0.99, decrease {stable:e}");
            let unstable = lyapunov_equation_decrease(&scaled(1.01), &chain, &identity);
            assert!(!(unstable > 0.0), "case {case}: radius 1.01, decrease {unstable:e}");
        }
        // Its size, in closed form: one mode A = diag(a₁, a₂) solves to
        // P = diag(1/(1 − a_i²)); scaled to P̃ ⪯ I the decrease is
        // 1 − max a_i² in both entries, below λ_min(P̃).
        let decrease = lyapunov_equation_decrease(&[Mat::diag(&[0.6, -0.3])], &Mat::identity(1), &Balance::identity(2));
        assert!((decrease - 0.64).abs() < 1e-12, "{decrease}");
    }

    #[test]
    fn the_barrier_method_reaches_clarabels_optimum() {
        // A peer check: on MJLS with uncertainty, the strictness of the
        // barrier method's verified point against that of clarabel's
        // (the default strategy, same formulation and coordinates).
        let mut seed = 5u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut random = |rows: usize, cols: usize, scale: f64| {
            let v: Vec<f64> = (0..rows * cols).map(|_| scale * next()).collect();
            Mat::from_fn(rows, cols, |i, j| v[i * cols + j])
        };
        for case in 0..4 {
            let n = 4;
            let closed: Vec<Mat> = (0..3)
                .map(|_| {
                    let m = random(n, n, 1.0);
                    m.scale(0.8 / spectral::spectral_radius(&m))
                })
                .collect();
            let chain = Mat::from_rows(&[&[0.6, 0.4, 0.0], &[0.0, 0.7, 0.3], &[0.5, 0.0, 0.5]]);
            let unc: Vec<ClosedLoopUncertainty> =
                (0..3).map(|_| ClosedLoopUncertainty { h: random(n, 3, 0.1), e: random(3, n, 0.5), blocks: vec![2, 1] }).collect();
            let identity = Balance::identity(n);
            let barrier = by_barrier(&closed, &chain, Some(&unc), &identity).expect("the barrier method certifies it");
            let clarabel = attempt(&closed, &chain, Some(&unc), &identity, &STRATEGIES[0]).unwrap().expect("clarabel certifies it");
            let gap = (barrier.margin - clarabel.margin).abs();
            assert!(gap <= 1e-3 * clarabel.margin, "case {case}: barrier {:.6e}, clarabel {:.6e}", barrier.margin, clarabel.margin);
        }
    }

    #[test]
    fn certifies_a_scalar_system_exactly_when_stable() {
        // x⁺ = a x with one mode: certified iff |a| < 1.
        let chain = Mat::identity(1);
        for (a, ok) in [(0.5, true), (0.99, true), (1.01, false), (-1.2, false)] {
            let r = certify(&[Mat::diag(&[a])], &chain, None, &Balance::identity(1));
            assert_eq!(r.is_ok(), ok, "a = {a}: {r:?}");
        }
    }

    #[test]
    fn markov_jump_system_stable_in_each_mode_can_fail_mean_square() {
        // Each mode is stable alone but switching makes the second moment grow:
        // a classic example (Costa et al.), checked against the operator radius.
        let a1 = Mat::from_rows(&[&[0.0, 2.0], &[0.0, 0.5]]);
        let a2 = Mat::from_rows(&[&[0.5, 0.0], &[2.0, 0.0]]);
        let chain = Mat::from_rows(&[&[0.5, 0.5], &[0.5, 0.5]]);
        let radius = spectral::mss_radius(&[a1.clone(), a2.clone()], &chain);
        assert!(radius > 1.0, "radius {radius}");
        assert!(certify(&[a1, a2], &chain, None, &Balance::identity(2)).is_err());
    }

    #[test]
    fn several_uncertainty_rows_add_up_to_their_norm() {
        // H = [h h], E = [1; 1]: max |HΔE| over ‖Δ‖ ≤ 1 is ‖H‖‖E‖ = 2h,
        // so x⁺ = (0.6 + HΔE) x is robustly stable iff h < 0.2.
        let chain = Mat::identity(1);
        let a = [Mat::diag(&[0.6])];
        for (h, ok) in [(0.18, true), (0.195, true), (0.205, false), (0.3, false)] {
            let u = [ClosedLoopUncertainty { h: Mat::from_rows(&[&[h, h]]), e: Mat::from_rows(&[&[1.0], &[1.0]]), blocks: vec![2] }];
            assert_eq!(certify(&a, &chain, Some(&u), &Balance::identity(1)).is_ok(), ok, "h = {h}");
        }
    }

    #[test]
    fn robust_certificate_respects_the_uncertainty_size() {
        // x⁺ = (0.6 + δ) x, |δ| ≤ γ: robustly stable iff γ < 0.4. Beyond,
        // the refusal carries its evidence (a verified dual bound < 0), it
        // is not a solver failure.
        let chain = Mat::identity(1);
        let a = [Mat::diag(&[0.6])];
        for (gamma, ok) in [(0.3, true), (0.39, true), (0.41, false), (0.6, false)] {
            let u = [ClosedLoopUncertainty { h: Mat::diag(&[gamma]), e: Mat::diag(&[1.0]), blocks: vec![1] }];
            match certify(&a, &chain, Some(&u), &Balance::identity(1)) {
                Ok(c) => assert!(ok && c.margin > 0.0, "γ = {gamma} certified"),
                Err(Error::Infeasible { evidence: Evidence::DualBound(d), .. }) => assert!(!ok && d.conclusive(), "γ = {gamma}"),
                Err(e) => panic!("γ = {gamma}: {e}"),
            }
        }
    }

    #[test]
    fn near_the_boundary_the_verdict_is_right_or_borderline_and_away_from_it_there_is_one() {
        // Two modes x⁺ = (a_θ + δ_θ) x, |δ_θ| ≤ γ, any chain: the worst constant
        // perturbation is +γ in both, and with a_θ ≥ 0 the loop is robustly
        // mean-square stable iff the radius of the chain with a_θ + γ is < 1
        // (scalar modes: the S-procedure is exact). γ* solves radius = 1.
        let chain = Mat::from_rows(&[&[0.7, 0.3], &[0.4, 0.6]]);
        let (a1, a2) = (0.5, 0.8);
        let radius = |g: f64| spectral::mss_radius(&[Mat::diag(&[a1 + g]), Mat::diag(&[a2 + g])], &chain);
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if radius(mid) < 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let star = 0.5 * (lo + hi);
        let closed = [Mat::diag(&[a1]), Mat::diag(&[a2])];
        let mut borderline = 0;
        for k in 1..=9 {
            let d = 10f64.powi(-k);
            for gamma in [star - d, star + d] {
                let u: Vec<ClosedLoopUncertainty> =
                    (0..2).map(|_| ClosedLoopUncertainty { h: Mat::diag(&[gamma]), e: Mat::diag(&[1.0]), blocks: vec![1] }).collect();
                match certify(&closed, &chain, Some(&u), &Balance::identity(1)) {
                    Ok(_) => assert!(gamma < star, "certified at γ* + {d:e}"),
                    Err(Error::Infeasible { evidence: Evidence::DualBound(b), .. }) => {
                        assert!(gamma > star && b.conclusive(), "refused at γ* − {d:e}")
                    }
                    Err(e) => {
                        assert!(d < 1e-5, "no verdict {d:e} from the boundary: {e}");
                        borderline += 1;
                    }
                }
            }
        }
        assert!(borderline < 18, "some verdicts near the boundary");
    }

    #[test]
    fn a_refusal_knows_how_much_of_the_uncertainty_it_certifies() {
        // x⁺ = (0.6 + δ) x with |δ| ≤ 0.8: certified up to γ = 0.4 / 0.8 = 0.5.
        let u = [ClosedLoopUncertainty { h: Mat::diag(&[0.8]), e: Mat::diag(&[1.0]), blocks: vec![1] }];
        let (gamma, mode) = largest_certified_scale(&[Mat::diag(&[0.6])], &Mat::identity(1), &u, &Balance::identity(1), 1e-4).unwrap();
        assert!((gamma - 0.5).abs() < 1e-3, "γ = {gamma}");
        assert_eq!(mode, Some(0));
        // An unstable nominal loop certifies nothing.
        assert!(largest_certified_scale(&[Mat::diag(&[1.1])], &Mat::identity(1), &u, &Balance::identity(1), 1e-4).is_none());
    }

    #[test]
    fn the_dual_bound_never_refuses_what_a_certificate_proves() {
        // Scalar MJLS x⁺ = a_θ x with a random two-mode chain: certifiable iff
        // the second-moment radius is below 1. Whenever the answer is a
        // refusal with evidence, the radius must be ≥ 1 (near the boundary a
        // solver failure is allowed, a false refusal never).
        let mut seed = 11u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..60 {
            let (a1, a2, p) = (2.4 * next() - 1.2, 2.4 * next() - 1.2, next());
            let closed = [Mat::diag(&[a1]), Mat::diag(&[a2])];
            let chain = Mat::from_rows(&[&[p, 1.0 - p], &[1.0 - p, p]]);
            let radius = spectral::mss_radius(&closed, &chain);
            match certify(&closed, &chain, None, &Balance::identity(1)) {
                Ok(_) => assert!(radius < 1.0, "certified with radius {radius}"),
                Err(Error::Infeasible { .. }) => assert!(radius >= 1.0 - 1e-9, "refused with evidence at radius {radius}"),
                Err(_) => assert!((radius - 1.0).abs() < 1e-3, "solver failure far from the boundary, radius {radius}"),
            }
        }
    }
}

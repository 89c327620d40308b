//! The whole compilation: subject → model → structure → uncertainty →
//! regulator (with the μ choice) → proofs. Nothing here writes files; a
//! [`Design`] exists only if every proof passed.

use crate::dense::{Cholesky, Mat};
use crate::lmi::{self, ClosedLoopUncertainty};
use crate::model::{self, Physical, N, STATE_DIM};
use crate::params::{MuSetting, MuWord, ParamError, Subject, Uncertainty};
use crate::rlqr::{self, ModeSystem, Mu};
use crate::spectral;
use crate::structure::{self, ModeReport, Split};
use crate::uncertainty::{self, ModeUncertainty, Param};
use exo_runtime::core::settings::Method;
use rayon::prelude::*;
use std::fmt;
use std::time::{Duration, Instant};

/// Candidate penalties of the `mu = "auto"` search (decades; `inf` last).
pub fn mu_candidates() -> Vec<Mu> {
    let mut v: Vec<Mu> = (-2..=12).map(|e| Mu::Finite(10f64.powi(e))).collect();
    v.push(Mu::Infinite);
    v
}

/// One row of the μ trade-off table.
#[derive(Debug, Clone)]
pub struct MuCandidate {
    pub mu: Mu,
    /// `Err` when the recursion failed at this μ.
    pub outcome: Result<MuOutcome, DesignError>,
}

#[derive(Debug, Clone)]
pub struct MuOutcome {
    pub mss_radius: f64,
    /// Verified robust certificate margin, `None` when not certified.
    pub robust_margin: Option<f64>,
    /// Not certified because the solver failed (no verdict), rather than
    /// refused with evidence or not mean-square stable.
    pub no_verdict: bool,
    pub iterations: u32,
    /// The recursion's round-off floor, when it stopped there (see [`rlqr::Solution::floor`]).
    pub floor: Option<f64>,
    /// The quantities of the limit check ([`crate::envelope`]) whose peak on
    /// the declared gait is over the drive's limit with these (f64) gains;
    /// empty when within them or when the loop is not mean-square stable.
    pub over_limits: Vec<&'static str>,
}

/// The model-side facts a report shows.
#[derive(Debug, Clone)]
pub struct Analysis {
    pub phys: Vec<Physical>,
    /// Each mode's model at the centre of the uncertainty: what the proofs,
    /// the limit check and the carried model are about.
    pub discrete: Vec<model::Discrete>,
    /// Each mode's model at the regulator's design point
    /// ([`Physical::at_design_point`]); `discrete` without a modelled delay.
    pub regulated: Vec<model::Discrete>,
    pub split: Split,
    pub modes: Vec<ModeReport>,
    pub uncertainty: Vec<ModeUncertainty>,
    pub ranges: Vec<(Param, f64)>,
}

/// What the vertex check found.
#[derive(Debug, Clone, Copy)]
pub struct VertexCheck {
    pub count: usize,
    /// Vertices where the robust certificate's decrease holds.
    pub covered: usize,
    /// Smallest Lyapunov decrease of the robust certificate over all vertices.
    pub worst_decrease: f64,
    /// Vertices it does not cover, proved mean-square stable by their own
    /// coupled Lyapunov certificate ([`lmi::lyapunov_equation_decrease`]).
    pub own_certificate: usize,
    /// The smallest decrease of those own certificates (∞ when none).
    pub worst_own_decrease: f64,
    /// Largest second-moment radius of the vertices neither certificate
    /// covers (< 1; 0 when none).
    pub worst_radius: f64,
}

/// Every proof that passed.
#[derive(Debug, Clone)]
pub struct Proofs {
    pub mss_radius: f64,
    pub mss_radius_f32: f64,
    pub nominal: lmi::Certificate,
    pub nominal_f32: lmi::Certificate,
    pub robust: lmi::Certificate,
    pub robust_f32: lmi::Certificate,
    /// Largest γ with the uncertainty scaled by γ still certified (f32 gains).
    pub uncertainty_scale: f64,
    pub vertices: Option<VertexCheck>,
    /// The design model and certificate the artifact carries, which the
    /// loader proves the shipped gains with (checked here by the runtime's
    /// own [`exo_runtime::core::proof::verify`]).
    pub carried: crate::carried::Carried,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct Timings {
    pub model: Duration,
    pub mu_search: Duration,
    pub recursion: Duration,
    pub proofs: Duration,
    pub total: Duration,
}

/// A compiled and proven design.
#[derive(Debug, Clone)]
pub struct Design {
    pub subject: Subject,
    pub analysis: Analysis,
    pub method: Method,
    pub mu: Mu,
    pub mu_table: Vec<MuCandidate>,
    pub solution: rlqr::Solution,
    /// Gains on the full state vector, padded to the runtime's `STATE_DIM`
    /// (zeros on free integrators and on commands in flight not modelled).
    pub k: Vec<[f64; STATE_DIM]>,
    /// The same, rounded to the f32 the runtime uses.
    pub k_f32: Vec<[f32; STATE_DIM]>,
    pub proofs: Proofs,
    pub timings: Timings,
    /// The declared gait against the actuator.
    pub feasibility: crate::feasibility::Feasibility,
    /// The declared gait against the drive's limits with the shipped gains.
    pub limits: crate::envelope::Envelope,
}

/// Why a design was refused.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum DesignError {
    Params(ParamError),
    /// A setting is inconsistent with the model's structure.
    Setting {
        key: String,
        rule: String,
    },
    /// A mode's synthesised subsystem is not controllable.
    Uncontrollable {
        mode: String,
        eigenvalue: (f64, f64),
    },
    Recursion {
        mu: Mu,
        error: rlqr::Error,
        mode_names: Vec<String>,
    },
    /// A proof failed (named) with evidence against the design, in a named
    /// mode if it is mode-specific.
    Proof {
        proof: &'static str,
        mode: Option<String>,
        detail: String,
    },
    /// The robot cannot follow the declared gait with its actuator (and the
    /// file does not say it is for simulation only).
    Infeasible(Box<crate::feasibility::Feasibility>),
    /// A solver failed numerically on a proof: no verdict either way.
    NoVerdict {
        proof: &'static str,
        detail: String,
    },
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DesignError::Params(e) => write!(f, "{e}"),
            DesignError::Setting { key, rule } => write!(f, "`{key}`: {rule}"),
            DesignError::Uncontrollable { mode, eigenvalue } => write!(
                f,
                "mode {mode}: the synthesised subsystem is uncontrollable at eigenvalue {:.6}{:+.6}i (PBH)",
                eigenvalue.0, eigenvalue.1
            ),
            DesignError::Recursion { mu, error, mode_names } => {
                let text = error.to_string();
                let named =
                    mode_names.iter().enumerate().fold(text, |t, (i, name)| t.replace(&format!("mode {i}"), &format!("mode {name}")));
                write!(f, "R-LQR recursion at μ = {mu}: {named}")
            }
            DesignError::NoVerdict { proof, detail } => write!(f, "proof `{proof}` has no verdict: {detail}"),
            DesignError::Infeasible(feasibility) => write!(
                f,
                "the robot cannot follow its declared gait ({} class, {:.2} s stride) with {} and {}: {} (set actuator.simulation_only = true to build it for the simulator only)",
                feasibility.speed_class,
                feasibility.stride_s,
                feasibility.motor,
                feasibility.drive,
                feasibility.explain()
            ),
            DesignError::Proof { proof, mode, detail } => match mode {
                Some(m) => write!(f, "proof `{proof}` failed in mode {m}: {detail}"),
                None => write!(f, "proof `{proof}` failed: {detail}"),
            },
        }
    }
}

impl std::error::Error for DesignError {}

impl DesignError {
    /// A numerical failure of a solver that says nothing about the design
    /// (no evidence either way), as opposed to a refusal with evidence.
    pub fn is_solver_failure(&self) -> bool {
        matches!(self, DesignError::NoVerdict { .. })
    }
}

impl From<ParamError> for DesignError {
    fn from(e: ParamError) -> Self {
        DesignError::Params(e)
    }
}

/// Matrix of a nested Vec.
fn mat_of(rows: &[Vec<f64>]) -> Mat {
    let c = rows.first().map_or(0, |r| r.len());
    Mat::from_fn(rows.len(), c, |i, j| rows[i][j])
}

/// Build the model, find its structure and the uncertainty.
pub fn analyse(s: &Subject) -> Result<Analysis, DesignError> {
    let phys = Physical::of_subject(s);
    let variant = s.model.variant;
    let ts = s.model.ts_s;
    let plants: Vec<model::Discrete> = phys.iter().map(|p| model::plant(p, variant, ts)).collect();
    let discrete: Vec<model::Discrete> = phys.iter().zip(&plants).map(|(p, d)| model::delayed(d, p.delay)).collect();
    let regulated: Vec<model::Discrete> = phys.iter().zip(&plants).map(|(p, d)| model::delayed(d, p.at_design_point(s).delay)).collect();
    let f_modes: Vec<Mat> = discrete.iter().map(|d| d.f.clone()).collect();
    let b_modes: Vec<Mat> = discrete.iter().map(|d| d.b.clone()).collect();
    let q = state_weight(s, discrete[0].f.rows());
    let n = q.rows();
    let weighted: Vec<bool> = (0..n).map(|j| (0..n).any(|i| q[(i, j)] != 0.0)).collect();
    let split = structure::split(&f_modes, &b_modes, &weighted).ok_or_else(|| DesignError::Proof {
        proof: "structure",
        mode: None,
        detail: "singular value decomposition failed".into(),
    })?;
    let mut modes = Vec::new();
    for (a, d) in discrete.iter().enumerate() {
        let r = structure::analyse_mode(&d.f, &d.b, &split).ok_or_else(|| DesignError::Proof {
            proof: "structure",
            mode: Some(s.human.modes[a].clone()),
            detail: "eigenvalue computation failed".into(),
        })?;
        if let Some(&(eig, _)) = r.uncontrollable_reduced.first() {
            return Err(DesignError::Uncontrollable { mode: s.human.modes[a].clone(), eigenvalue: eig });
        }
        modes.push(r);
    }
    let (uncertainty, ranges) = match &s.robust.uncertainty {
        Uncertainty::None => (Vec::new(), Vec::new()),
        Uncertainty::Ranges(r) => {
            let mut list = uncertainty::ranges_list(r);
            // A modelled delay is always uncertain between its two ends.
            if phys[0].delay.is_some() {
                list.push((uncertainty::Param::Delay, 1.0));
            }
            (uncertainty::from_ranges(&phys, &list, variant, ts, &split), list)
        }
        Uncertainty::Raw { h, e_f, e_b } => {
            let u = uncertainty::from_raw(&mat_of(h), &mat_of(e_f), &mat_of(e_b), &split, phys.len())
                .map_err(|e| DesignError::Setting { key: "robust.uncertainty.e_f".into(), rule: e.to_string() })?;
            (u, Vec::new())
        }
    };
    Ok(Analysis { phys, discrete, regulated, split, modes, uncertainty, ranges })
}

/// The state weight on `n` states: the file's Q on the plant's 8, and the
/// input weight R on each command in flight (a past command costs what a
/// command costs).
fn state_weight(s: &Subject, n: usize) -> Mat {
    let q8 = mat_of(&s.q_matrix());
    let mut q = Mat::zeros(n, n);
    q.set_block(0, 0, &q8);
    for j in N..n {
        q[(j, j)] = s.weights.r;
    }
    q
}

/// Reduced state weight; refuses weight on free integrators and a Q that is
/// not positive definite on the synthesised states.
fn reduced_q(s: &Subject, split: &Split) -> Result<Mat, DesignError> {
    let q = state_weight(s, split.kept.len() + split.free.len());
    for &j in &split.free {
        for i in 0..q.rows() {
            if q[(i, j)] != 0.0 || q[(j, i)] != 0.0 {
                return Err(DesignError::Setting {
                    key: "weights.q".into(),
                    rule: format!(
                        "state {j} (`{}`) is a free integrator that must be left out for the rest to be controllable (it is in a conserved quantity: no input can change it, and a transparent robot follows the human rather than regulate it), so its weight must be 0",
                        model::STATE_NAMES[j]
                    ),
                });
            }
        }
    }
    let qr = q.select(&split.kept, &split.kept);
    if Cholesky::new(&qr).is_none() {
        return Err(DesignError::Setting {
            key: "weights.q".into(),
            rule:
                "must be positive definite on the synthesised states (Algorithm 3 holds Q⁻¹); give every non-free state a positive weight"
                    .into(),
        });
    }
    Ok(qr)
}

/// Everything needed to run the recursion at any μ.
pub struct Synthesis<'a> {
    pub subject: &'a Subject,
    pub analysis: &'a Analysis,
    /// The reduced models the proofs are about (`Analysis::discrete`).
    pub systems: Vec<ModeSystem>,
    /// The reduced models the recursion designs on (`Analysis::regulated`).
    pub regulated: Vec<ModeSystem>,
    pub chain: Mat,
    pub q: Mat,
    pub r: Mat,
}

impl<'a> Synthesis<'a> {
    pub fn new(subject: &'a Subject, analysis: &'a Analysis) -> Result<Self, DesignError> {
        let q = reduced_q(subject, &analysis.split)?;
        let robust = subject.robust.method == Method::Rlqr;
        let reduce = |models: &[model::Discrete]| -> Vec<ModeSystem> {
            models
                .iter()
                .enumerate()
                .map(|(a, d)| {
                    let (f, b) = analysis.split.reduce(&d.f, &d.b);
                    let uncertainty = if robust { analysis.uncertainty.get(a).cloned() } else { None };
                    ModeSystem { f, b, uncertainty }
                })
                .collect()
        };
        let (systems, regulated) = (reduce(&analysis.discrete), reduce(&analysis.regulated));
        Ok(Self { subject, analysis, systems, regulated, chain: mat_of(&subject.chain_matrix()), q, r: Mat::diag(&[subject.weights.r]) })
    }

    pub fn mode_names(&self) -> Vec<String> {
        self.subject.human.modes.clone()
    }

    /// The recursion at one μ.
    pub fn regulate(&self, mu: Mu) -> Result<rlqr::Solution, DesignError> {
        let rec = &self.subject.recursion;
        let problem = rlqr::Problem {
            modes: &self.regulated,
            chain: &self.chain,
            q: &self.q,
            r: &self.r,
            mu,
            alpha: self.subject.robust.alpha,
            tolerance: rec.tolerance,
            max_iterations: rec.max_iterations,
        };
        rlqr::solve(&problem).map_err(|error| DesignError::Recursion { mu, error, mode_names: self.mode_names() })
    }

    /// Closed loops `F_a + B_a K_a` of the reduced system.
    pub fn closed_loops(&self, k: &[Mat]) -> Vec<Mat> {
        self.systems.iter().zip(k).map(|(s, k)| &s.f + &s.b.matmul(k)).collect()
    }

    /// The closed loop `F + B K` of one mode's reduced model discretised
    /// from physical constants `p` (a vertex of the ranges, say) with gain `k`.
    pub fn closed_loop_of(&self, p: &Physical, k: &Mat) -> Mat {
        let d = model::discrete(p, self.subject.model.variant, self.subject.model.ts_s);
        let (f, b) = self.analysis.split.reduce(&d.f, &d.b);
        &f + &b.matmul(k)
    }

    /// The closed-loop uncertainty `(H_a, E_F + E_B K_a)`.
    pub fn closed_uncertainty(&self, k: &[Mat]) -> Option<Vec<ClosedLoopUncertainty>> {
        if self.analysis.uncertainty.is_empty() {
            return None;
        }
        Some(
            self.analysis
                .uncertainty
                .iter()
                .zip(k)
                .map(|(u, k)| ClosedLoopUncertainty { h: u.h.clone(), e: &u.e_f + &u.e_b.matmul(k), blocks: u.blocks.clone() })
                .collect(),
        )
    }

    /// Coordinates for the SDPs: `T = P̄^{-1/2}` with `P̄` the mean cost
    /// matrix of the recursion (identity if that is not positive definite).
    pub fn balancing(&self, sol: &rlqr::Solution) -> lmi::Balance {
        let n = self.q.rows();
        let mut mean = Mat::zeros(n, n);
        for p in &sol.p {
            mean = &mean + &p.scale(1.0 / sol.p.len() as f64);
        }
        lmi::Balance::from_spd(&mean).unwrap_or_else(|| lmi::Balance::identity(n))
    }

    /// Robust certificate for gains `k` (nominal if there is no uncertainty).
    pub fn robust_certificate(&self, k: &[Mat], scale: &lmi::Balance) -> Result<lmi::Certificate, lmi::Error> {
        let closed = self.closed_loops(k);
        let unc = self.closed_uncertainty(k);
        lmi::certify(&closed, &self.chain, unc.as_deref(), scale)
    }

    /// One row of the μ table.
    pub fn evaluate(&self, mu: Mu) -> MuCandidate {
        let outcome = self.regulate(mu).map(|sol| {
            let closed = self.closed_loops(&sol.k);
            let mss_radius = spectral::mss_radius(&closed, &self.chain);
            let scale = self.balancing(&sol);
            let robust = (mss_radius < 1.0).then(|| self.robust_certificate(&sol.k, &scale));
            let no_verdict = matches!(&robust, Some(Err(e)) if e.is_solver_failure());
            let robust_margin = robust.and_then(|r| r.ok()).map(|c| c.margin);
            let over_limits = if mss_radius < 1.0 { crate::envelope::over_limits(self, &closed, &sol.k) } else { Vec::new() };
            MuOutcome { mss_radius, robust_margin, no_verdict, iterations: sol.iterations, floor: sol.floor, over_limits }
        });
        MuCandidate { mu, outcome }
    }
}

/// Evaluate every candidate μ, on all cores (each evaluation is independent
/// and deterministic, so the table does not depend on the scheduling).
pub fn search_mu(syn: &Synthesis) -> Vec<MuCandidate> {
    let candidates = mu_candidates();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get()).min(candidates.len());
    let mut rows: Vec<(usize, MuCandidate)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&mu) = candidates.get(i) else { break };
                        done.push((i, syn.evaluate(mu)));
                    }
                    done
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a μ evaluation panicked")).collect()
    });
    rows.sort_by_key(|(i, _)| *i);
    rows.into_iter().map(|(_, c)| c).collect()
}

/// Choose μ among the candidates with a verified robust certificate whose
/// gains keep the declared gait within the drive's limits (any, when
/// `within_limits` is false: a simulation-only subject): the largest
/// margin; among margins within 10 % of the best, the smallest MSS radius
/// (the better-damped loop).
pub fn choose_mu(table: &[MuCandidate], within_limits: bool) -> Option<Mu> {
    let certified: Vec<(&MuCandidate, f64, f64)> = table
        .iter()
        .filter_map(|c| {
            let o = c.outcome.as_ref().ok()?;
            let m = o.robust_margin?;
            (!within_limits || o.over_limits.is_empty()).then_some((c, m, o.mss_radius))
        })
        .collect();
    let best = certified.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
    certified.iter().filter(|x| x.1 >= 0.9 * best).min_by(|a, b| a.2.total_cmp(&b.2)).map(|x| x.0.mu)
}

/// `μ = 1.000e3: motor current, link torque τ_r; …` for the certified
/// candidates over a limit.
fn over_limits_summary(table: &[MuCandidate]) -> String {
    table
        .iter()
        .filter_map(|c| c.outcome.as_ref().ok().filter(|o| o.robust_margin.is_some() && !o.over_limits.is_empty()).map(|o| (c.mu, o)))
        .map(|(mu, o)| format!("μ = {mu}: {}", o.over_limits.join(", ")))
        .collect::<Vec<_>>()
        .join("; ")
}

fn round_f32(k: &Mat) -> [f32; STATE_DIM] {
    let mut out = [0f32; STATE_DIM];
    for (j, o) in out.iter_mut().enumerate() {
        *o = k[(0, j)] as f32;
    }
    out
}

/// A failed certificate: a refusal with evidence (naming the mode whose
/// block failed), or no verdict.
fn proof_error(proof: &'static str, names: &[String], e: lmi::Error) -> DesignError {
    match &e {
        lmi::Error::Infeasible { mode, .. } => {
            DesignError::Proof { proof, mode: mode.and_then(|m| names.get(m).cloned()), detail: e.to_string() }
        }
        _ => DesignError::NoVerdict { proof, detail: e.to_string() },
    }
}

/// Evidence that no robust certificate can exist: a constant perturbation
/// inside the norm-bounded set (Δ = ±I in every mode) whose closed loop is
/// not mean-square stable (a certificate would prove it stable). The first
/// found, with its second-moment spectral radius.
fn destabilising_perturbation(syn: &Synthesis, k: &[Mat]) -> Option<(&'static str, f64)> {
    let unc = syn.closed_uncertainty(k)?;
    let closed = syn.closed_loops(k);
    [("Δ = +I", 1.0), ("Δ = −I", -1.0)].into_iter().find_map(|(name, sign)| {
        let perturbed: Vec<Mat> = closed.iter().zip(&unc).map(|(a, u)| a + &u.h.matmul(&u.e).scale(sign)).collect();
        let radius = spectral::mss_radius(&perturbed, &syn.chain);
        (!(radius < 1.0)).then_some((name, radius))
    })
}

/// The robust certificate of gains `k`; on a solver failure, refused with
/// evidence when a perturbation in the set destabilises the loop.
fn robust_proof(syn: &Synthesis, k: &[Mat], scale: &lmi::Balance, proof: &'static str) -> Result<lmi::Certificate, DesignError> {
    syn.robust_certificate(k, scale).map_err(|e| {
        let mut err = match destabilising_perturbation(syn, k) {
            Some((delta, radius)) if e.is_solver_failure() => DesignError::Proof {
                proof,
                mode: None,
                detail: format!(
                    "no robust certificate can exist: with the constant perturbation {delta} in every mode (inside ‖Δ‖ ≤ 1) the closed loop's second-moment spectral radius is {radius:.6} ≥ 1 (evidence found by the compiler, since the SDP alone gave none: {e})"
                ),
            },
            _ => proof_error(proof, &syn.mode_names(), e),
        };
        // How far the design is from a certificate, so the user knows whether
        // to narrow a range or change a weight.
        if let (DesignError::Proof { detail, .. } | DesignError::NoVerdict { detail, .. }, Some(unc)) = (&mut err, syn.closed_uncertainty(k)) {
            let names = syn.mode_names();
            *detail += &match lmi::largest_certified_scale(&syn.closed_loops(k), &syn.chain, &unc, scale, 1e-3) {
                Some((gamma, mode)) => format!(
                    ". The design is certified up to {:.1} % of the stated uncertainty{}: narrow the uncertainty ranges or change the weights",
                    100.0 * gamma,
                    mode.and_then(|m| names.get(m)).map_or(String::new(), |m| format!(" (mode {m} binds beyond it)"))
                ),
                None => ". Not even the nominal loop has a certificate".to_string(),
            };
        }
        err
    })
}

/// The vertex models' closed loops with the shipped gains: each covered by
/// the robust certificate (its Lyapunov decrease holds there), or else by
/// its own coupled Lyapunov certificate (one linear solve, checked), or
/// else mean-square stable by its own second-moment spectral radius (a
/// dense eigen-decomposition, several times the solve's cost). A vertex
/// whose radius is ≥ 1 is evidence against the design: refused.
fn check_vertices(syn: &Synthesis, k: &[Mat], cert: &lmi::Certificate, scale: &lmi::Balance) -> Result<Option<VertexCheck>, DesignError> {
    let an = syn.analysis;
    if an.ranges.is_empty() {
        return Ok(None);
    }
    let vertices = uncertainty::vertices(&an.ranges);
    // Each vertex on its own (on all cores): the decrease of the certificate's
    // P_a on the vertex system, which proves it mean-square stable (coupled
    // Lyapunov) when positive; otherwise its own certificate's, then its own
    // radius decides.
    enum Own {
        Covered,
        Certificate(f64),
        Radius(f64),
    }
    let outcomes: Vec<(f64, Own)> = vertices
        .par_iter()
        .map(|vertex| {
            let closed: Vec<Mat> = an.phys.iter().zip(k).map(|(p, k)| syn.closed_loop_of(&uncertainty::perturbed(p, vertex), k)).collect();
            let (decrease, _) = lmi::verify(cert, &closed, &syn.chain, None, scale);
            if decrease > 0.0 {
                return (decrease, Own::Covered);
            }
            let own = lmi::lyapunov_equation_decrease(&closed, &syn.chain, scale);
            (decrease, if own > 0.0 { Own::Certificate(own) } else { Own::Radius(spectral::mss_radius(&closed, &syn.chain)) })
        })
        .collect();
    // In the vertices' order: the first that fails is the one named.
    let mut check = VertexCheck {
        count: vertices.len(),
        covered: 0,
        worst_decrease: f64::INFINITY,
        own_certificate: 0,
        worst_own_decrease: f64::INFINITY,
        worst_radius: 0.0,
    };
    for (vertex, (decrease, own)) in vertices.iter().zip(outcomes) {
        check.worst_decrease = check.worst_decrease.min(decrease);
        let radius = match own {
            Own::Covered => {
                check.covered += 1;
                continue;
            }
            Own::Certificate(own) => {
                check.own_certificate += 1;
                check.worst_own_decrease = check.worst_own_decrease.min(own);
                continue;
            }
            Own::Radius(radius) => radius,
        };
        check.worst_radius = check.worst_radius.max(radius);
        if !(radius < 1.0) {
            let describe = vertex.iter().map(|(p, r)| format!("{}{:+.0}%", p.name(), r * 100.0)).collect::<Vec<_>>().join(" ");
            return Err(DesignError::Proof {
                proof: "range vertices mean-square stable",
                mode: None,
                detail: format!(
                    "at vertex [{describe}] of the stated ranges the closed loop's second-moment spectral radius is {radius:.6} ≥ 1: the gains do not stabilise that subject"
                ),
            });
        }
    }
    Ok(Some(check))
}

/// The first proof: the closed loops' second-moment spectral radii, with
/// the f64 gains and with the shipped f32 gains, below 1.
fn mean_square_stable((radius, radius_f32): (f64, f64)) -> Result<(), DesignError> {
    if !(radius < 1.0) {
        return Err(DesignError::Proof {
            proof: "mean-square stability",
            mode: None,
            detail: format!("second-moment spectral radius {radius:.6} ≥ 1"),
        });
    }
    if !(radius_f32 < 1.0) {
        return Err(DesignError::Proof {
            proof: "mean-square stability (f32 gains)",
            mode: None,
            detail: format!("second-moment spectral radius {radius_f32:.6} ≥ 1 with the gains rounded to f32"),
        });
    }
    Ok(())
}

/// Compile and prove a subject. Returns a design only if every proof passed.
pub fn compile(subject: &Subject) -> Result<Design, DesignError> {
    let t0 = Instant::now();
    // The feasibility check (the declared gait's inverse dynamics at 4000
    // points, about 6 ms) runs on its own thread while this one builds the
    // model and the regulator; an infeasible subject is still refused first,
    // whatever else would fail.
    let (sender, receiver) = std::sync::mpsc::channel();
    std::thread::scope(|scope| {
        scope.spawn(move || {
            // Sending fails only once nothing waits for the result.
            let _ = sender.send(crate::feasibility::check(subject));
        });
        let mut feasibility = PendingFeasibility { receiver: &receiver, received: None };
        compile_with(subject, t0, &mut feasibility).map_err(|e| match feasibility.wait() {
            Err(infeasible) => infeasible,
            Ok(_) => e,
        })
    })
}

/// The feasibility check's result from its thread, received once.
struct PendingFeasibility<'a> {
    receiver: &'a std::sync::mpsc::Receiver<crate::feasibility::Feasibility>,
    received: Option<crate::feasibility::Feasibility>,
}

impl PendingFeasibility<'_> {
    /// The check's result, or the refusal of an infeasible subject (unless
    /// it is for simulation only).
    fn wait(&mut self) -> Result<&crate::feasibility::Feasibility, DesignError> {
        if self.received.is_none() {
            // The thread only fails to send when it panicked; the scope then
            // resumes that panic.
            self.received = self.receiver.recv().ok();
        }
        match &self.received {
            Some(f) if !f.feasible && !f.simulation_only => Err(DesignError::Infeasible(Box::new(f.clone()))),
            Some(f) => Ok(f),
            None => Err(DesignError::NoVerdict { proof: "feasibility check", detail: "its thread stopped without a result".into() }),
        }
    }
}

fn compile_with(subject: &Subject, t0: Instant, feasibility: &mut PendingFeasibility) -> Result<Design, DesignError> {
    let analysis = analyse(subject)?;
    let syn = Synthesis::new(subject, &analysis)?;
    let t_model = t0.elapsed();

    let t1 = Instant::now();
    let (mu, mu_table) = match subject.robust.mu {
        MuSetting::Value(m) => (Mu::Finite(m), Vec::new()),
        MuSetting::Word(MuWord::Inf) => (Mu::Infinite, Vec::new()),
        MuSetting::Word(MuWord::Auto) => {
            // The search takes seconds: not for an infeasible subject.
            let simulation_only = feasibility.wait()?.simulation_only;
            let table = search_mu(&syn);
            match choose_mu(&table, !simulation_only) {
                Some(m) => (m, table),
                None if choose_mu(&table, false).is_some() => {
                    return Err(DesignError::Proof {
                        proof: "limit check (μ search)",
                        mode: None,
                        detail: format!(
                            "every μ with a certified robust regulator asks more than the drive's limits on the declared gait ({}); \
                             `exo-synth check --mu-table` shows which, or set actuator.simulation_only = true to build it for the simulator only",
                            over_limits_summary(&table)
                        ),
                    });
                }
                None => {
                    let unsolved = table.iter().filter(|c| c.outcome.as_ref().is_ok_and(|o| o.no_verdict)).count();
                    let detail = format!(
                        "no μ in {} … {} and ∞ gives a certified robust regulator{}; `exo-synth check` prints the trade-off table, or set robust.method = \"lqr\" (the nominal MJLS LQR, certified against the same uncertainty)",
                        mu_candidates()[0],
                        mu_candidates()[mu_candidates().len() - 2],
                        if unsolved > 0 { format!(" ({unsolved} candidate(s) without a verdict: the SDP solver failed there)") } else { String::new() }
                    );
                    return Err(if unsolved > 0 {
                        DesignError::NoVerdict { proof: "robust certificate (μ search)", detail }
                    } else {
                        DesignError::Proof { proof: "robust certificate (μ search)", mode: None, detail }
                    });
                }
            }
        }
    };
    let t_mu = t1.elapsed();

    let t2 = Instant::now();
    let solution = syn.regulate(mu)?;
    let t_rec = t2.elapsed();
    let feasibility = feasibility.wait()?.clone();

    let t3 = Instant::now();
    let k64: Vec<Mat> = solution.k.iter().map(|k| analysis.split.embed_gain(k, STATE_DIM)).collect();
    let k_f32: Vec<[f32; STATE_DIM]> = k64.iter().map(round_f32).collect();
    let k_red_f32: Vec<Mat> =
        k_f32.iter().map(|k| Mat::from_fn(1, analysis.split.kept.len(), |_, c| k[analysis.split.kept[c]] as f64)).collect();
    let scale = syn.balancing(&solution);

    let closed = syn.closed_loops(&solution.k);
    let closed_f32 = syn.closed_loops(&k_red_f32);
    // The shipped f32 gains: the f64 certificates are checked against them
    // directly; only if one no longer holds is a new certificate solved for.
    let unc_f32 = syn.closed_uncertainty(&k_red_f32);
    let recheck = |cert: &lmi::Certificate, unc: Option<&[ClosedLoopUncertainty]>| {
        let (m, _) = lmi::verify(cert, &closed_f32, &syn.chain, unc, &scale);
        (m > 0.0).then(|| lmi::Certificate { margin: m, ..cert.clone() })
    };
    // The proofs are tasks on all cores (rayon's work stealing balances
    // them). The longest chain, the robust SDP then its f32 check, the
    // vertices and the certified scale, starts at once, beside the spectral
    // radii; the rest waits for those radii (the carried proof's fixed point
    // may take a million steps to give up on a loop that is not stable). A
    // failure is still reported in the order of the proofs below, whichever
    // task ends first, so the outcome is the one of running them in turn.
    let robust_chain = || {
        robust_proof(&syn, &solution.k, &scale, "robust S-procedure LMI").map(|robust| {
            let rest = (|| {
                let robust_f32 = match recheck(&robust, unc_f32.as_deref()) {
                    Some(c) => c,
                    None => robust_proof(&syn, &k_red_f32, &scale, "robust S-procedure LMI (f32 gains)")?,
                };
                let vertices = check_vertices(&syn, &k_red_f32, &robust_f32, &scale)?;
                let gamma = match &unc_f32 {
                    Some(u) => lmi::certified_scale(&robust_f32, &closed_f32, &syn.chain, u, &scale),
                    None => f64::INFINITY,
                };
                Ok::<_, DesignError>((robust_f32, vertices, gamma))
            })();
            (robust, rest)
        })
    };
    // Run only once mean-square stable, so a coupled Lyapunov certificate
    // exists: not finding one can only be the solver's failure.
    let nominal_chain = || {
        lmi::certify(&closed, &syn.chain, None, &scale).map_err(|e| proof_error("coupled Lyapunov LMI", &syn.mode_names(), e)).map(
            |nominal| {
                let nominal_f32 = match recheck(&nominal, None) {
                    Some(c) => Ok(c),
                    None => lmi::certify(&closed_f32, &syn.chain, None, &scale)
                        .map_err(|e| proof_error("coupled Lyapunov LMI (f32 gains)", &syn.mode_names(), e)),
                };
                (nominal, nominal_f32)
            },
        )
    };
    let carried_proof = || {
        let f: Vec<Mat> = syn.systems.iter().map(|s| s.f.clone()).collect();
        let g: Vec<Mat> = syn.systems.iter().map(|s| s.b.clone()).collect();
        crate::carried::make(&f, &g, &analysis.split.kept, scale.t(), &syn.chain, &k_f32)
    };
    let (robust_side, ((mss_radius, mss_radius_f32), rest)) = rayon::join(robust_chain, || {
        let radii = rayon::join(|| spectral::mss_radius(&closed, &syn.chain), || spectral::mss_radius(&closed_f32, &syn.chain));
        let rest = mean_square_stable(radii).map(|()| {
            rayon::join(nominal_chain, || rayon::join(|| crate::envelope::nominal(&syn, &closed_f32, &k_red_f32), carried_proof))
        });
        (radii, rest)
    });
    let (nominal_side, (limits, carried)) = rest?;
    // In the order of the proofs: nominal, robust, nominal on the f32 gains,
    // then robust on them and the vertices.
    let (nominal, nominal_f32) = nominal_side?;
    let (robust, robust_rest) = robust_side?;
    let nominal_f32 = nominal_f32?;
    let (robust_f32, vertices, gamma) = robust_rest?;
    if !limits.exceeded().is_empty() && !feasibility.simulation_only {
        return Err(DesignError::Proof {
            proof: "limit check (the declared gait with the shipped gains)",
            mode: None,
            detail: format!("{} (set actuator.simulation_only = true to build it for the simulator only)", limits.explain()),
        });
    }
    let carried = carried.map_err(|e| DesignError::Proof {
        proof: "load-time proof (the certificate the artifact carries)",
        mode: None,
        detail: e.to_string(),
    })?;
    let t_proofs = t3.elapsed();

    let proofs =
        Proofs { mss_radius, mss_radius_f32, nominal, nominal_f32, robust, robust_f32, uncertainty_scale: gamma, vertices, carried };
    let k: Vec<[f64; STATE_DIM]> = k64.iter().map(|k| std::array::from_fn(|j| k[(0, j)])).collect();
    let timings = Timings { model: t_model, mu_search: t_mu, recursion: t_rec, proofs: t_proofs, total: t0.elapsed() };
    let design = Design {
        subject: subject.clone(),
        method: subject.robust.method,
        mu,
        mu_table,
        solution,
        k,
        k_f32,
        proofs,
        timings,
        analysis,
        feasibility,
        limits,
    };
    // The loader's proof, by the loader's code, on what will be shipped.
    let shipped =
        crate::artifact::gains(&design).map_err(|v| DesignError::Setting { key: v.field.to_string(), rule: v.rule.to_string() })?;
    exo_runtime::core::proof::verify(&shipped, &design.proofs.carried.section).map_err(|e| DesignError::Proof {
        proof: "load-time proof (the runtime's check of the carried certificate)",
        mode: e.mode().and_then(|m| design.subject.human.modes.get(m).cloned()),
        detail: e.to_string(),
    })?;
    Ok(design)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(mu: f64, margin: Option<f64>, mss_radius: f64, over: &[&'static str]) -> MuCandidate {
        let outcome =
            MuOutcome { mss_radius, robust_margin: margin, no_verdict: false, iterations: 10, floor: None, over_limits: over.to_vec() };
        MuCandidate { mu: Mu::Finite(mu), outcome: Ok(outcome) }
    }

    /// The refusal's evidence, checked against the true models: `Δ = ±I` is
    /// `A_a ± Σ_j D_j` with `D_j` half the difference of the closed loops
    /// discretised at `p_j (1 ± r_j)` (what `H Δ E` stands for), formed here
    /// from the models directly, without the factorisation `D_j = H_j E_j`.
    /// The uncertainty's `H` is scaled by γ up a ladder until a sign
    /// destabilises the true models, and negated (the same set, with +I and
    /// −I swapped). On paper.toml the wheel's inertia is uncertain too, so
    /// that `E_B K` (the gains' share of the uncertainty) matters.
    #[test]
    fn the_perturbation_cited_as_evidence_destabilises_the_true_models() {
        for (file, extra) in [("paper-physical.toml", None), ("paper.toml", Some((Param::JW, 0.3)))] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gains").join(file);
            let s = Subject::load(&path).unwrap();
            let mut an = analyse(&s).unwrap();
            let (variant, ts) = (s.model.variant, s.model.ts_s);
            an.ranges.extend(extra);
            an.uncertainty = uncertainty::from_ranges(&an.phys, &an.ranges, variant, ts, &an.split);
            let syn = Synthesis::new(&s, &an).unwrap();
            let k = syn.regulate(Mu::Infinite).unwrap().k;
            if extra.is_some() {
                let (e_f, e_bk) = an
                    .uncertainty
                    .iter()
                    .zip(&k)
                    .fold((0.0f64, 0.0f64), |(f, b), (u, k)| (f.max(u.e_f.norm_fro()), b.max(u.e_b.matmul(k).norm_fro())));
                assert!(e_bk > 0.1 * e_f, "{file}: E_B K {e_bk} vs E_F {e_f}");
            }
            let oracle = |gamma: f64| {
                let closed: Vec<Mat> = an
                    .phys
                    .iter()
                    .zip(&k)
                    .map(|(p, k)| {
                        an.ranges.iter().fold(syn.closed_loop_of(p, k), |a, &(param, r)| {
                            let plus = syn.closed_loop_of(&uncertainty::perturbed(p, &[(param, r)]), k);
                            let minus = syn.closed_loop_of(&uncertainty::perturbed(p, &[(param, -r)]), k);
                            &a + &(&plus - &minus).scale(0.5 * gamma)
                        })
                    })
                    .collect();
                spectral::mss_radius(&closed, &syn.chain)
            };
            let found = |gamma: f64| {
                let scaled = Analysis {
                    uncertainty: an.uncertainty.iter().map(|u| ModeUncertainty { h: u.h.scale(gamma), ..u.clone() }).collect(),
                    ..an.clone()
                };
                destabilising_perturbation(&Synthesis::new(&s, &scaled).unwrap(), &k)
            };
            let mut evidence = false;
            for gamma in [1.0, 2.0, 4.0, 8.0, 16.0, 32.0] {
                let (plus, minus) = (oracle(gamma), oracle(-gamma));
                for (sign, expected) in [(1.0, [(plus, "Δ = +I"), (minus, "Δ = −I")]), (-1.0, [(minus, "Δ = +I"), (plus, "Δ = −I")])]
                {
                    let got = found(sign * gamma);
                    match expected.iter().find(|(radius, _)| *radius >= 1.0) {
                        None => assert_eq!(got, None, "{file}, γ = {}: {plus} {minus}", sign * gamma),
                        Some(&(radius, name)) => {
                            let (delta, r) =
                                got.unwrap_or_else(|| panic!("{file}, γ = {}: no evidence, true radius {radius}", sign * gamma));
                            assert_eq!(delta, name, "{file}, γ = {}", sign * gamma);
                            // The factorisation drops singular values below its rank tolerance.
                            assert!((r / radius - 1.0).abs() < 1e-4, "{file}, γ = {}: {r} vs the true models' {radius}", sign * gamma);
                            evidence = true;
                        }
                    }
                }
                if evidence {
                    break;
                }
            }
            assert!(evidence, "{file}: no γ up to 32 destabilises");
        }
    }

    /// The first proof's verdicts: a radius of 1 or more, or none (NaN, as a
    /// failed eigen-decomposition would give), refuses, and the f64 gains'
    /// refusal comes before the f32 gains'.
    #[test]
    fn mean_square_stability_refuses_a_radius_of_one_or_none() {
        let refused = |radii| match mean_square_stable(radii) {
            Err(DesignError::Proof { proof, .. }) => Some(proof),
            Err(e) => panic!("{e}"),
            Ok(()) => None,
        };
        assert_eq!(refused((0.999, 0.999)), None);
        for (radii, proof) in [
            ((1.0, 0.5), "mean-square stability"),
            ((f64::NAN, 0.5), "mean-square stability"),
            ((1.2, 1.3), "mean-square stability"),
            ((0.5, 1.0), "mean-square stability (f32 gains)"),
            ((0.5, f64::NAN), "mean-square stability (f32 gains)"),
        ] {
            assert_eq!(refused(radii), Some(proof), "{radii:?}");
        }
    }

    #[test]
    fn the_mu_search_passes_over_gains_that_ask_more_than_the_drive() {
        let table = [
            candidate(1.0, Some(1e-4), 0.99, &[]),
            candidate(10.0, Some(5e-4), 0.98, &[]),
            candidate(100.0, Some(1e-3), 0.97, &["motor current"]),
            candidate(1000.0, None, 0.96, &[]),
        ];
        // The largest margin is over a limit: the best within them is chosen.
        assert_eq!(choose_mu(&table, true), Some(Mu::Finite(10.0)));
        // For the simulator only, the limits do not count.
        assert_eq!(choose_mu(&table, false), Some(Mu::Finite(100.0)));
        // Nothing certified within the limits: no choice, and the summary names it.
        let over = [candidate(100.0, Some(1e-3), 0.97, &["motor current", "link torque τ_r"])];
        assert_eq!(choose_mu(&over, true), None);
        assert_eq!(over_limits_summary(&over), "μ = 1.000e2: motor current, link torque τ_r");
    }
}

//! The certificate SDPs of [`crate::lmi`] solved by a dense log-det barrier
//! method (path following with Newton steps, Boyd & Vandenberghe §11.3),
//! written for their structure. Clarabel solves the same problems in general
//! form and stays the fallback; neither is trusted, the point found is
//! checked by [`crate::lmi`]'s eigenvalue test either way.
//!
//! The problem, for modes `a` with closed loops `A_a`, chain `p_ab` and
//! (robust) uncertainty `A_a + H_a Δ E_a`:
//!
//! ```text
//! maximise t  over P_a = P_aᵀ, τ_aj, t
//! s.t. F_a = Jᵀ P_a J − Σ_b p_ab Āᵀ P_b Ā + Σ_j τ_aj D_aj − t I ⪰ 0,
//!      P_a ⪰ 0, τ_aj ≥ 0, Σ_a trace P_a = modes · n,
//! ```
//!
//! with `Ā = [A_a  H_a]`, `J = [I  0]`, `D_aj = diag(−E_jᵀE_j, I_j)`: the
//! Schur-complement block of [`crate::lmi`] (`[A_a]` and `J = I` without
//! uncertainty). Why a solver of its own: the Hessian of `−log det F_a`
//! has a closed form in the small matrices `V S Wᵀ` (`S = F_a⁻¹`, `V, W`
//! among `J, Ā`), because each `P_b` enters by a congruence; clarabel forms
//! and factors the general KKT system instead. Paper-physical's robust SDP
//! (206 variables, 55 Newton steps): 47–58 ms here against clarabel's
//! 505–531 ms (`cargo bench -p exo-synth`, back to back, 2026-12-22).
//!
//! Not a general SDP solver: no infeasibility certificate (the refusals'
//! evidence stays clarabel's dual bound), and a dense Newton system, so
//! problems of more than 800 variables go to clarabel directly.

use crate::dense::Mat;
use crate::lmi::ClosedLoopUncertainty;
use crate::sdp::svec_index;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::solvers::DenseSolveCore;
use faer::{Par, Side};

type FMat = faer::Mat<f64>;

/// A strictly feasible point of the barrier problem (not yet verified).
#[derive(Debug, Clone)]
pub struct Point {
    pub p: Vec<Mat>,
    pub tau: Vec<Vec<f64>>,
    /// The common strictness `t` reached.
    pub t: f64,
    pub newton_steps: u32,
}

/// Why no point came out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Failure {
    /// The Newton system or a line search broke down at this barrier weight.
    Breakdown { newton_steps: u32, weight: f64 },
    /// The step budget ran out before the duality gap closed.
    StepLimit { newton_steps: u32, gap: f64 },
    /// More variables than the dense Newton system is meant for.
    TooLarge { variables: usize },
}

impl Failure {
    pub fn newton_steps(&self) -> u32 {
        match *self {
            Failure::Breakdown { newton_steps, .. } | Failure::StepLimit { newton_steps, .. } => newton_steps,
            Failure::TooLarge { .. } => 0,
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Breakdown { newton_steps, weight } => {
                write!(f, "Newton breakdown after {newton_steps} steps (barrier weight {weight:.1e})")
            }
            Failure::StepLimit { newton_steps, gap } => write!(f, "step limit after {newton_steps} steps (gap {gap:.1e})"),
            Failure::TooLarge { variables } => {
                write!(f, "not tried: {variables} variables, more than the {MAX_VARIABLES} of its dense Newton system")
            }
        }
    }
}

/// The path is left when the duality gap `m / s` (B&V eq. 11.6; `m` the
/// barrier's total dimension, `s` its weight) is below this fraction of
/// the strictness reached: far finer than the two digits of the margin
/// the artifact keeps.
const RELATIVE_GAP: f64 = 1e-5;
/// A breakdown this close to the end still gives the point reached (it is
/// strictly feasible; the check decides what it proves).
const USABLE_GAP: f64 = 1e-3;
/// The dense Newton system's limit: its Hessian has `variables²` entries and
/// its factorisation costs `variables³ / 3` per step (paper-physical's robust
/// SDP has 206; beyond this clarabel's sparse KKT system is the better tool).
const MAX_VARIABLES: usize = 800;

/// The barrier weight's growth per outer step (B&V's μ) and the Newton
/// decrement λ²/2 that counts as centred. Measured on paper-physical's
/// robust SDP (Newton steps, same certificate to 6 digits): growth 12 and
/// 1e-5, 85 steps; 60 and 1e-2, 55; 60 and 0.1, 53.
const GROWTH: f64 = 60.0;
const CENTRED: f64 = 1e-2;

/// `P = Σ_{k ≤ l} x_kl B_kl`, `B_kl = e_k e_lᵀ + e_l e_kᵀ` (`e_k e_kᵀ` when
/// `k = l`), packed at `l(l+1)/2 + k`; `B_kl`'s unit entries.
fn unit_entries(k: usize, l: usize) -> impl Iterator<Item = (usize, usize)> {
    [(k, l), (l, k)].into_iter().take(if k == l { 1 } else { 2 })
}

/// One barrier term `−log det F`, `F = Σ_terms α Vᵀ P_b V + Σ_dense x_v D_v`.
struct Block {
    dim: usize,
    /// The congruences `V` (n × dim) that the `P_b` enter by.
    congruences: Vec<FMat>,
    /// (mode b, coefficient α, congruence index).
    terms: Vec<(usize, f64, usize)>,
    /// (variable, coefficient matrix) for the τ's and t.
    dense: Vec<(usize, FMat)>,
    /// The same coefficients as signed rank-one terms, `D_v = Σ_r σ_r u_r u_rᵀ`
    /// over the columns `r` of `u` that `owner` gives to `v` (index in `dense`):
    /// the derivatives need `uᵀ S u` and `V S u`, two products per block.
    u: FMat,
    sign: Vec<f64>,
    owner: Vec<usize>,
}

/// A dense variable's coefficient as signed rank-one terms: `(variable, [(σ, u)])`.
type RankOne = (usize, Vec<(f64, Vec<f64>)>);

impl Block {
    /// A block whose dense coefficients are given by their rank-one terms;
    /// `D_v` is formed from them.
    fn new(dim: usize, congruences: Vec<FMat>, terms: Vec<(usize, f64, usize)>, rank_one: Vec<RankOne>) -> Self {
        let columns: Vec<(usize, f64, &Vec<f64>)> =
            rank_one.iter().enumerate().flat_map(|(d, (_, rs))| rs.iter().map(move |(sg, u)| (d, *sg, u))).collect();
        let u = FMat::from_fn(dim, columns.len(), |i, r| columns[r].2[i]);
        let sign = columns.iter().map(|c| c.1).collect();
        let owner = columns.iter().map(|c| c.0).collect();
        let dense = rank_one
            .iter()
            .map(|(var, rs)| (*var, FMat::from_fn(dim, dim, |i, j| rs.iter().map(|(sg, u)| sg * u[i] * u[j]).sum())))
            .collect();
        Self { dim, congruences, terms, dense, u, sign, owner }
    }
}

/// The variables: the `P_a` (packed), the `τ_aj`, `t`; and the barrier's terms.
struct Problem {
    n: usize,
    modes: usize,
    nsym: usize,
    /// Where mode a's multipliers start, and how many it has.
    taus: Vec<(usize, usize)>,
    t_var: usize,
    len: usize,
    blocks: Vec<Block>,
}

impl Problem {
    fn new(closed: &[Mat], chain: &Mat, unc: Option<&[ClosedLoopUncertainty]>) -> Self {
        let modes = closed.len();
        let n = closed[0].rows();
        let nsym = n * (n + 1) / 2;
        let mut taus = Vec::new();
        let mut next = modes * nsym;
        for a in 0..modes {
            let count = unc.map_or(0, |u| u[a].blocks.len());
            taus.push((next, count));
            next += count;
        }
        let t_var = next;
        let to_faer = |m: &Mat| FMat::from_fn(m.rows(), m.cols(), |i, j| m[(i, j)]);
        let mut blocks = Vec::new();
        for a in 0..modes {
            let l = unc.map_or(0, |u| u[a].h.cols());
            let dim = n + l;
            let j = FMat::from_fn(n, dim, |i, c| if i == c { 1.0 } else { 0.0 });
            let a_bar = to_faer(&match unc {
                Some(u) => closed[a].hstack(&u[a].h),
                None => closed[a].clone(),
            });
            let mut terms = vec![(a, 1.0, 0)];
            terms.extend((0..modes).filter(|&b| chain[(a, b)] != 0.0).map(|b| (b, -chain[(a, b)], 1)));
            // τ_aj: D_aj = diag(−E_jᵀE_j, I_j), one −(E_j row)ᵀ(E_j row)
            // and one +e e ᵀ per row of block j; t: −I.
            let unit = |i: usize| (0..dim).map(|r| if r == i { 1.0 } else { 0.0 }).collect::<Vec<f64>>();
            let mut rank_one = Vec::new();
            if let Some(u) = unc {
                let mut row = 0;
                for (jb, &rows) in u[a].blocks.iter().enumerate() {
                    let mut rs = Vec::new();
                    for r in row..row + rows {
                        rs.push((-1.0, (0..dim).map(|c| if c < n { u[a].e[(r, c)] } else { 0.0 }).collect()));
                        rs.push((1.0, unit(n + r)));
                    }
                    rank_one.push((taus[a].0 + jb, rs));
                    row += rows;
                }
            }
            rank_one.push((t_var, (0..dim).map(|i| (-1.0, unit(i))).collect()));
            blocks.push(Block::new(dim, vec![j, a_bar], terms, rank_one));
            // P_a ⪰ 0.
            blocks.push(Block::new(n, vec![FMat::identity(n, n)], vec![(a, 1.0, 0)], Vec::new()));
        }
        Self { n, modes, nsym, taus, t_var, len: t_var + 1, blocks }
    }

    /// The barrier's total dimension `m` (its duality gap is `m / weight`).
    fn dimension(&self) -> usize {
        self.blocks.iter().map(|b| b.dim).sum::<usize>() + self.taus.iter().map(|t| t.1).sum::<usize>()
    }

    fn taus(&self) -> impl Iterator<Item = usize> + '_ {
        self.taus.iter().flat_map(|&(start, count)| start..start + count)
    }

    fn p_of(&self, x: &[f64], b: usize) -> FMat {
        FMat::from_fn(self.n, self.n, |i, j| x[b * self.nsym + svec_index(i, j)])
    }

    /// `F` of a block at `x`.
    fn value(&self, block: &Block, ps: &[FMat], x: &[f64]) -> FMat {
        let mut f = FMat::zeros(block.dim, block.dim);
        for &(b, alpha, v) in &block.terms {
            let vm = &block.congruences[v];
            f += alpha * (vm.transpose() * (&ps[b] * vm));
        }
        for (var, d) in &block.dense {
            f += x[*var] * d;
        }
        f
    }

    /// `−log det F` summed over the blocks and `−log τ` over the
    /// multipliers; `None` outside the domain.
    fn barrier(&self, x: &[f64]) -> Option<f64> {
        let ps: Vec<FMat> = (0..self.modes).map(|b| self.p_of(x, b)).collect();
        let mut sum = 0.0;
        for block in &self.blocks {
            let llt = self.value(block, &ps, x).llt(Side::Lower).ok()?;
            sum -= (0..block.dim).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum::<f64>();
        }
        for i in self.taus() {
            if !(x[i] > 0.0) {
                return None;
            }
            sum -= x[i].ln();
        }
        sum.is_finite().then_some(sum)
    }

    /// Gradient and Hessian of the barrier at `x` (inside the domain).
    ///
    /// For `−log det F`, `S = F⁻¹`: `∂_i = −tr(S F_i)`, `∂_ij = tr(S F_i S F_j)`.
    /// Through the congruences, `tr(S Vᵀ B_kl V S Wᵀ B_mn W) = Σ C_qr C_ps`
    /// over `B_kl`'s unit entries `(p, q)` and `B_mn`'s `(r, s)`, `C = V S Wᵀ`
    /// ([`SymKron`]): the P-part of the Hessian costs n × n products only.
    /// `h` is overwritten (it is symmetric: its columns are its rows).
    fn derivatives(&self, x: &[f64], g: &mut [f64], h: &mut FMat) -> Option<()> {
        let ps: Vec<FMat> = (0..self.modes).map(|b| self.p_of(x, b)).collect();
        let (n, nsym) = (self.n, self.nsym);
        g.fill(0.0);
        h.fill(0.0);
        let mut kron = SymKron::new(n);
        for block in &self.blocks {
            let s = self.value(block, &ps, x).llt(Side::Lower).ok()?.inverse();
            let vs: Vec<FMat> = block.congruences.iter().map(|v| v * &s).collect();
            let nv = block.congruences.len();
            let c: Vec<Vec<FMat>> = (0..nv).map(|v| (0..nv).map(|w| &vs[v] * block.congruences[w].transpose()).collect()).collect();
            // The dense variables through their rank-one terms: G = uᵀ S u, Y_v = V S u.
            let su = &s * &block.u;
            let gram = block.u.transpose() * &su;
            let y: Vec<FMat> = block.congruences.iter().map(|v| v * &su).collect();
            let nr = block.sign.len();
            // tr(S α Vᵀ B_kl V S D_d) = α Σ_(p,q) M_qp, M = Σ_{r of d} σ_r Y_r Y_rᵀ
            // (Y_r column r of Y_v): one n × n matrix per congruence and
            // dense variable, then two entries per B_kl.
            let cross: Vec<Vec<FMat>> = y
                .iter()
                .map(|yv| {
                    let mut m = vec![FMat::zeros(n, n); block.dense.len()];
                    for r in 0..nr {
                        let (md, sigma) = (&mut m[block.owner[r]], block.sign[r]);
                        for q in 0..n {
                            let yq = sigma * yv[(q, r)];
                            for p in 0..n {
                                md[(p, q)] += yq * yv[(p, r)];
                            }
                        }
                    }
                    m
                })
                .collect();
            for &(b, alpha, v) in &block.terms {
                for l in 0..n {
                    for k in 0..=l {
                        let i = b * nsym + svec_index(k, l);
                        // −tr(S α Vᵀ B_kl V) = −α Σ (V S Vᵀ)_qp.
                        g[i] -= alpha * unit_entries(k, l).map(|(p, q)| c[v][v][(q, p)]).sum::<f64>();
                        for (m, &(var, _)) in cross[v].iter().zip(&block.dense) {
                            let e = alpha * unit_entries(k, l).map(|(p, q)| m[(q, p)]).sum::<f64>();
                            h[(i, var)] += e;
                            h[(var, i)] += e;
                        }
                    }
                }
            }
            for v in 0..nv {
                for w in 0..nv {
                    kron.set(&c[v][w]);
                    for &(b, alpha, _) in block.terms.iter().filter(|t| t.2 == v) {
                        for &(b2, alpha2, _) in block.terms.iter().filter(|t| t.2 == w) {
                            kron.add_to(h, b * nsym, b2 * nsym, alpha * alpha2);
                        }
                    }
                }
            }
            // −tr(S D_d) = −Σ_r σ_r G_rr; tr(S D_d S D_e) = Σ σ_r σ_q G_rq².
            for r in 0..nr {
                let var = block.dense[block.owner[r]].0;
                g[var] -= block.sign[r] * gram[(r, r)];
                for q in 0..nr {
                    h[(var, block.dense[block.owner[q]].0)] += block.sign[r] * block.sign[q] * gram[(r, q)] * gram[(r, q)];
                }
            }
        }
        for i in self.taus() {
            g[i] -= 1.0 / x[i];
            h[(i, i)] += 1.0 / (x[i] * x[i]);
        }
        Some(())
    }
}

/// The matrix of `(X, Y) ↦ tr(X C Y Cᵀ)` in the packed basis `B_kl`:
/// `Σ C_qr C_ps` over `B_kl`'s unit entries `(p, q)` and `B_mn`'s `(r, s)`,
/// which is `σ_kl σ_mn (C_lm C_kn + C_ln C_km) / 2` with `σ` = 2 off the
/// diagonal and 1 on it.
struct SymKron {
    n: usize,
    /// (k, l, σ_kl) in packed order.
    pairs: Vec<(usize, usize, f64)>,
    c: Vec<f64>,
    values: Vec<f64>,
}

impl SymKron {
    fn new(n: usize) -> Self {
        let pairs: Vec<(usize, usize, f64)> = (0..n).flat_map(|l| (0..=l).map(move |k| (k, l, if k == l { 1.0 } else { 2.0 }))).collect();
        let nsym = pairs.len();
        Self { n, pairs, c: vec![0.0; n * n], values: vec![0.0; nsym * nsym] }
    }

    fn set(&mut self, c: &FMat) {
        let n = self.n;
        for i in 0..n {
            for j in 0..n {
                self.c[i * n + j] = c[(i, j)];
            }
        }
        let (cc, nsym) = (&self.c, self.pairs.len());
        for (i, &(k, l, sk)) in self.pairs.iter().enumerate() {
            let (row_k, row_l) = (&cc[k * n..k * n + n], &cc[l * n..l * n + n]);
            for (j, &(m, nn, sm)) in self.pairs.iter().enumerate() {
                self.values[i * nsym + j] = 0.5 * sk * sm * (row_l[m] * row_k[nn] + row_l[nn] * row_k[m]);
            }
        }
    }

    /// `h[r0.., c0..] += scale · values`.
    fn add_to(&self, h: &mut FMat, r0: usize, c0: usize, scale: f64) {
        // values[i][j] goes to h[(r0 + i, c0 + j)]: column c0 + j holds values' column j.
        let nsym = self.pairs.len();
        for j in 0..nsym {
            let column = &mut h.col_as_slice_mut(c0 + j)[r0..r0 + nsym];
            for (i, hv) in column.iter_mut().enumerate() {
                *hv += scale * self.values[i * nsym + j];
            }
        }
    }
}

/// Maximise the common strictness `t` of the certificate blocks in the
/// coordinates given (balanced, so `Σ trace P_a = modes · n` is the scale
/// of a certificate near the identity), in at most `max_steps` Newton steps.
pub fn maximise_strictness(closed: &[Mat], chain: &Mat, unc: Option<&[ClosedLoopUncertainty]>, max_steps: u32) -> Result<Point, Failure> {
    let pr = Problem::new(closed, chain, unc);
    if pr.len > MAX_VARIABLES {
        return Err(Failure::TooLarge { variables: pr.len });
    }
    // Start at P_a = I, τ = 1 (where the balancing puts a certificate) and
    // t one below the smallest eigenvalue of the blocks there.
    let mut x = vec![0.0; pr.len];
    let mut trace_row = vec![0.0; pr.len];
    for b in 0..pr.modes {
        for k in 0..pr.n {
            x[b * pr.nsym + svec_index(k, k)] = 1.0;
            trace_row[b * pr.nsym + svec_index(k, k)] = 1.0;
        }
    }
    for i in pr.taus() {
        x[i] = 1.0;
    }
    let ps: Vec<FMat> = (0..pr.modes).map(|b| pr.p_of(&x, b)).collect();
    let lowest = pr
        .blocks
        .iter()
        .filter(|b| b.dense.iter().any(|(v, _)| *v == pr.t_var))
        .filter_map(|b| pr.value(b, &ps, &x).self_adjoint_eigenvalues(Side::Lower).ok().and_then(|e| e.first().copied()))
        .fold(f64::INFINITY, f64::min);
    if !lowest.is_finite() {
        return Err(Failure::Breakdown { newton_steps: 0, weight: 0.0 });
    }
    x[pr.t_var] = lowest - 1.0;
    let gap = |weight: f64| pr.dimension() as f64 / weight;
    let mut weight = 1.0;
    let mut steps = 0u32;
    loop {
        match centre(&pr, &mut x, weight, &trace_row, max_steps, &mut steps) {
            Ok(()) => {}
            // A breakdown near the end: the point reached is the answer.
            Err(Failure::Breakdown { .. }) if gap(weight) <= USABLE_GAP * x[pr.t_var].abs() => break,
            Err(e) => return Err(e),
        }
        if gap(weight) <= RELATIVE_GAP * x[pr.t_var].abs() {
            break;
        }
        weight *= GROWTH;
    }
    let p = (0..pr.modes)
        .map(|b| {
            let pb = pr.p_of(&x, b);
            Mat::from_fn(pr.n, pr.n, |i, j| pb[(i, j)])
        })
        .collect();
    let tau = pr.taus.iter().map(|&(start, count)| x[start..start + count].to_vec()).collect();
    Ok(Point { p, tau, t: x[pr.t_var], newton_steps: steps })
}

/// Newton's method on `−weight · t + barrier` with `Σ trace P_a` held
/// (equality-constrained Newton, B&V §10.2), from `x` (strictly feasible)
/// to the central point of this weight, with a backtracking line search.
fn centre(pr: &Problem, x: &mut Vec<f64>, weight: f64, trace_row: &[f64], max_steps: u32, steps: &mut u32) -> Result<(), Failure> {
    let len = pr.len;
    let mut g = vec![0.0; len];
    let mut h = FMat::zeros(len, len);
    let mut rhs = FMat::zeros(len, 2);
    let mut scratch = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(len, Par::Seq, Default::default()));
    loop {
        let breakdown = Failure::Breakdown { newton_steps: *steps, weight };
        if *steps >= max_steps {
            return Err(Failure::StepLimit { newton_steps: *steps, gap: pr.dimension() as f64 / weight });
        }
        *steps += 1;
        pr.derivatives(x, &mut g, &mut h).ok_or(breakdown)?;
        g[pr.t_var] -= weight;
        llt::factor::cholesky_in_place(h.as_mut(), Default::default(), Par::Seq, MemStack::new(&mut scratch), Default::default())
            .map_err(|_| breakdown)?;
        // Δx = −H⁻¹(g − ν a), ν such that aᵀΔx = 0.
        for i in 0..len {
            rhs[(i, 0)] = g[i];
            rhs[(i, 1)] = trace_row[i];
        }
        llt::solve::solve_in_place(h.as_ref(), rhs.as_mut(), Par::Seq, MemStack::new(&mut []));
        let along = |j: usize| (0..len).map(|i| rhs[(i, j)] * trace_row[i]).sum::<f64>();
        let nu = along(0) / along(1);
        let dx: Vec<f64> = (0..len).map(|i| nu * rhs[(i, 1)] - rhs[(i, 0)]).collect();
        let slope: f64 = g.iter().zip(&dx).map(|(a, b)| a * b).sum();
        if !slope.is_finite() {
            return Err(breakdown);
        }
        // λ² = −gᵀΔx, the Newton decrement (B&V eq. 10.12).
        if -slope / 2.0 <= CENTRED {
            return Ok(());
        }
        let f0 = pr.barrier(x).ok_or(breakdown)? - weight * x[pr.t_var];
        let mut step = 1.0;
        loop {
            let trial: Vec<f64> = x.iter().zip(&dx).map(|(a, d)| a + step * d).collect();
            if pr.barrier(&trial).is_some_and(|b| b - weight * trial[pr.t_var] <= f0 + 0.25 * step * slope) {
                *x = trial;
                break;
            }
            step *= 0.5;
            if step < 1e-12 {
                return Err(breakdown);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEPS: u32 = 400;

    #[test]
    fn a_scalar_loop_reaches_one_minus_a_squared() {
        // x⁺ = a x, one mode, P = 1 (the trace): max t = 1 − a², negative
        // when unstable (the point is still returned; the check refuses it).
        for a in [0.3, 0.9, -0.7, 1.2] {
            let pt = maximise_strictness(&[Mat::diag(&[a])], &Mat::identity(1), None, STEPS).unwrap();
            let best = 1.0 - a * a;
            assert!((pt.t - best).abs() <= 1e-4 * best.abs(), "a = {a}: t = {} against {best}", pt.t);
            assert!((pt.p[0][(0, 0)] - 1.0).abs() < 1e-12, "the trace is held");
        }
    }

    /// The robust scalar block's smallest eigenvalue for P = 1 and τ,
    /// `[[1 − τe² − a², −ah], [−ah, τ − h²]]`, in closed form.
    fn scalar_block_floor(a: f64, h: f64, e: f64, tau: f64) -> f64 {
        let (p, q, r) = (1.0 - tau * e * e - a * a, -a * h, tau - h * h);
        0.5 * (p + r) - (0.25 * (p - r) * (p - r) + q * q).sqrt()
    }

    #[test]
    fn a_robust_scalar_loop_reaches_the_best_multiplier() {
        // x⁺ = (a + h δ e) x, |δ| ≤ 1: the oracle maximises the block's
        // floor over τ by golden section (it is concave in τ).
        for (a, h, e) in [(0.6, 0.2, 1.0), (0.5, 0.3, 0.8), (-0.4, 0.5, 0.5)] {
            let (mut lo, mut hi) = (0.0f64, 10.0f64);
            let g = (5f64.sqrt() - 1.0) / 2.0;
            for _ in 0..200 {
                let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
                if scalar_block_floor(a, h, e, m1) < scalar_block_floor(a, h, e, m2) {
                    lo = m1;
                } else {
                    hi = m2;
                }
            }
            let best = scalar_block_floor(a, h, e, 0.5 * (lo + hi));
            let u = [ClosedLoopUncertainty { h: Mat::diag(&[h]), e: Mat::diag(&[e]), blocks: vec![1] }];
            let pt = maximise_strictness(&[Mat::diag(&[a])], &Mat::identity(1), Some(&u), STEPS).unwrap();
            assert!((pt.t - best).abs() <= 1e-4 * best.abs(), "(a, h, e) = ({a}, {h}, {e}): t = {} against {best}", pt.t);
            assert!(pt.tau[0][0] > 0.0);
        }
    }

    #[test]
    fn the_step_budget_is_kept() {
        let r = maximise_strictness(&[Mat::diag(&[0.5])], &Mat::identity(1), None, 2);
        assert!(matches!(r, Err(Failure::StepLimit { newton_steps: 2, .. })), "{r:?}");
        // What a failed attempt reports as its iterations.
        assert_eq!(r.unwrap_err().newton_steps(), 2);
    }

    #[test]
    fn gradient_and_hessian_are_the_barriers_derivatives() {
        // Two modes, n = 3, two Δ blocks: the closed forms against central
        // differences of the barrier itself (and of the gradient).
        let a = [
            Mat::from_rows(&[&[0.5, 0.1, 0.0], &[-0.2, 0.4, 0.3], &[0.1, 0.0, 0.6]]),
            Mat::from_rows(&[&[0.3, -0.2, 0.1], &[0.0, 0.7, 0.0], &[0.2, 0.1, 0.2]]),
        ];
        let chain = Mat::from_rows(&[&[0.7, 0.3], &[0.4, 0.6]]);
        let u: Vec<ClosedLoopUncertainty> = (0..2)
            .map(|m| ClosedLoopUncertainty {
                h: Mat::from_fn(3, 3, |i, j| 0.05 * ((i + 2 * j + m) % 3) as f64 - 0.03),
                e: Mat::from_fn(3, 3, |i, j| 0.1 * ((2 * i + j + m) % 4) as f64),
                blocks: vec![2, 1],
            })
            .collect();
        let pr = Problem::new(&a, &chain, Some(&u));
        let mut x = vec![0.0; pr.len];
        for b in 0..2 {
            for (k, l, v) in [(0, 0, 1.1), (1, 1, 0.9), (2, 2, 1.0), (0, 1, 0.05), (1, 2, -0.04), (0, 2, 0.02)] {
                x[b * pr.nsym + svec_index(k, l)] = v + 0.01 * b as f64;
            }
        }
        for i in pr.taus() {
            x[i] = 0.8;
        }
        x[pr.t_var] = -0.3;
        let (mut g, mut h) = (vec![0.0; pr.len], FMat::zeros(pr.len, pr.len));
        pr.derivatives(&x, &mut g, &mut h).expect("inside the domain");
        let step = 1e-5;
        let moved = |i: usize, d: f64| {
            let mut y = x.clone();
            y[i] += d;
            y
        };
        for i in 0..pr.len {
            let fd = (pr.barrier(&moved(i, step)).unwrap() - pr.barrier(&moved(i, -step)).unwrap()) / (2.0 * step);
            assert!((g[i] - fd).abs() <= 1e-6 * (1.0 + fd.abs()), "∂_{i}: {} against {fd}", g[i]);
            let (mut gp, mut gm, mut hh) = (vec![0.0; pr.len], vec![0.0; pr.len], FMat::zeros(pr.len, pr.len));
            pr.derivatives(&moved(i, step), &mut gp, &mut hh).unwrap();
            pr.derivatives(&moved(i, -step), &mut gm, &mut hh).unwrap();
            for j in 0..pr.len {
                let fd = (gp[j] - gm[j]) / (2.0 * step);
                assert!((h[(j, i)] - fd).abs() <= 1e-5 * (1.0 + fd.abs()), "∂_{j}∂_{i}: {} against {fd}", h[(j, i)]);
            }
        }
    }
}

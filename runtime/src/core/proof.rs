//! The load-time proof: the gains an artifact ships are mean-square stable
//! on the design model it carries.
//!
//! The certificate figures in [`super::gains::Certificate`] are the
//! compiler's claims; a forged artifact can claim anything. So the artifact
//! also carries, after the gains, the model the gains were proved on and a
//! Lyapunov certificate for it, and the loader proves stability again with
//! the gains it is about to run. Per mode `a`, in the compiler's balanced
//! coordinates `x = T x̃` of the synthesised states:
//!
//! ```text
//! Â_a = F̂_a + Ĝ_a (K_a T)            (closed loop of the shipped gain K_a)
//! Ψ_a = Σ_b p_ab P̂_b                  (the chain's expected next certificate)
//! P̂_a − δ I ≻ 0,   P̂_a − Â_aᵀ Ψ_a Â_a − δ I ≻ 0,   |P̂_a|_ij ≤ 1
//! ```
//!
//! These are the coupled Lyapunov inequalities of a Markov jump linear
//! system (docs/design.md, the proofs; Costa, Fragoso & Marques,
//! *Discrete-Time Markov Jump Linear Systems*, 2005, ch. 3): they hold if
//! and only if the closed loop is mean-square stable. `F̂ = T⁻¹ F T`, `Ĝ = T⁻¹ G`
//! with `(F, G)` the exact zero-order-hold model of the states the regulator
//! acts on; the states left out are free integrators that feed nothing
//! (`synth/src/structure.rs`), and the shipped gain must be exactly zero on
//! them. With `P̂ ⪯ I` (entries at most 1), `δ` is a relative decrease per
//! step, so a certificate scaled towards zero does not pass either.
//!
//! What this does not prove: that the carried model is the subject's (the
//! signature proves where the artifact comes from), nor robustness (the
//! compiler's S-procedure proof, summarised by `certificate.robust_margin`).
//!
//! Layout (postcard, after the `Gains` body): one [`ProofHeader`], then one
//! [`ModeProof`] per mode in the order of `Gains::modes`. The loader reads
//! them one record at a time, so it needs about 2 KB of stack and nothing
//! of it stays in RAM after loading.

use super::gains::{Gains, MAX_MODES, STATE_DIM};
use serde::{Deserialize, Serialize};

/// Most entries of an `n × n` matrix (row-major).
const SQUARE: usize = STATE_DIM * STATE_DIM;
/// Most entries of a symmetric matrix's upper triangle (row-major).
const TRIANGLE: usize = STATE_DIM * (STATE_DIM + 1) / 2;

/// Smallest decrease the loader accepts, relative to `P̂ ⪯ I`: the
/// compiler refuses a design whose carried certificate is not this strict.
pub const MIN_DECREASE: f64 = 1e-6;

/// Which states the proof covers and the change of coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProofHeader {
    /// Bit `j` set: state `j` of `x = [τ̇_r, τ_r, τ_i, φ̇_r, φ_r, φ̇_h, φ_h, e,
    /// u_{k−1}, …]` is one of the `n` synthesised states, in ascending order.
    pub kept: u16,
    /// `T` (`n × n`, row-major): synthesised states `x = T x̃`.
    pub t: heapless::Vec<f32, SQUARE>,
}

/// One mode's model and certificate in the balanced coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeProof {
    /// `F̂ = T⁻¹ F T` (`n × n`, row-major).
    pub f: heapless::Vec<f32, SQUARE>,
    /// `Ĝ = T⁻¹ G` (`n`).
    pub g: heapless::Vec<f32, STATE_DIM>,
    /// `P̂` (upper triangle, row-major, `n (n + 1) / 2`).
    pub p: heapless::Vec<f32, TRIANGLE>,
}

/// Why the load-time proof failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProofError {
    /// The proof section is missing, malformed, or has bytes after it.
    Malformed,
    /// The section's shapes do not fit the gains (the field and why).
    Shape(&'static str),
    /// A shipped gain is non-zero on a state outside the proof.
    GainOutsideProof { mode: usize, state: usize },
    /// The inequality named fails in the mode (index into `Gains::modes`).
    Fails { mode: usize, inequality: &'static str },
}

impl core::fmt::Display for ProofError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Malformed => write!(f, "the carried design model and certificate are missing or malformed"),
            Self::Shape(why) => write!(f, "the carried design model does not fit the gains: {why}"),
            Self::GainOutsideProof { mode, state } => {
                write!(f, "mode #{mode}: the gain on state {state} is not 0, but that state is outside the proof")
            }
            Self::Fails { mode, inequality } => write!(
                f,
                "mode #{mode}: the load-time proof fails ({inequality}): the shipped gains are not proved mean-square stable on the carried model"
            ),
        }
    }
}

impl ProofError {
    /// The mode it failed in, if mode-specific.
    pub fn mode(&self) -> Option<usize> {
        match self {
            Self::GainOutsideProof { mode, .. } | Self::Fails { mode, .. } => Some(*mode),
            _ => None,
        }
    }
}

type Square = [f64; SQUARE];

/// Write a proof section into `out` (the compiler's side of [`verify`]);
/// the length used, `None` if `out` is too small.
pub fn encode(header: &ProofHeader, modes: &[ModeProof], out: &mut [u8]) -> Option<usize> {
    let mut used = postcard::to_slice(header, out).ok()?.len();
    for m in modes {
        used += postcard::to_slice(m, out.get_mut(used..)?).ok()?.len();
    }
    Some(used)
}

/// Prove the gains stable with the proof section `section` (the bytes after
/// the `Gains` body, nothing after it).
#[inline(never)] // its own frame, apart from the parse's (a microcontroller's stack)
pub fn verify(gains: &Gains, section: &[u8]) -> Result<(), ProofError> {
    let mut rest = section;
    let header = HeaderView::read(&mut rest)?;
    let records = rest;
    let n = header.kept.count_ones() as usize;
    if n == 0 {
        return Err(ProofError::Shape("no state is covered"));
    }
    if header.t.len() != n * n || !header.t.iter().all(|v| v.is_finite()) {
        return Err(ProofError::Shape("T must be a finite n × n matrix, n the covered states"));
    }
    let kept = kept_states(header.kept);
    let modes = gains.modes.len();
    // Shapes of every record, and nothing after the last.
    for _ in 0..modes {
        let m = ModeView::read(&mut rest)?;
        let finite = m.f.iter().chain(m.g.iter()).chain(m.p.iter()).all(|v| v.is_finite());
        if m.f.len() != n * n || m.g.len() != n || m.p.len() != n * (n + 1) / 2 || !finite {
            return Err(ProofError::Shape("each mode needs a finite n × n F̂, n-vector Ĝ and upper triangle of P̂"));
        }
        if m.p.iter().any(|v| v.abs() > 1.0) {
            return Err(ProofError::Shape("P̂ is normalised to P̂ ⪯ I: no entry may exceed 1 in magnitude"));
        }
    }
    if !rest.is_empty() {
        return Err(ProofError::Malformed);
    }
    for (a, mode) in gains.modes.iter().enumerate() {
        for (j, &k) in mode.k.iter().enumerate() {
            if header.kept & (1 << j) == 0 && k != 0.0 {
                return Err(ProofError::GainOutsideProof { mode: a, state: j });
            }
        }
        // K̂ = K T over the covered states.
        let mut k_hat = [0f64; STATE_DIM];
        for (c, kc) in k_hat.iter_mut().enumerate().take(n) {
            *kc = (0..n).map(|r| mode.k[kept[r]] as f64 * header.t.get(r * n + c) as f64).sum();
        }
        if !mode_decreases(gains, records, a, n, &k_hat)? {
            return Err(ProofError::Fails { mode: a, inequality: "P̂ − Âᵀ Ψ Â ≻ 0" });
        }
    }
    Ok(())
}

/// Whether mode `a`'s certificate holds: `P̂_a ≻ 0` (else the error), and
/// `P̂_a − Σ_b p_ab Âᵀ P̂_b Â ≻ 0` (= `P̂_a − Âᵀ Ψ_a Â`). Its own frame, one
/// f64 matrix (1.2 KB): the closed loop `Â = F̂ + Ĝ K̂` is formed entry by
/// entry where it is used and the records are read where they lie (a
/// microcontroller's stack; the same f64 operations as with Â stored).
#[inline(never)]
fn mode_decreases(gains: &Gains, records: &[u8], a: usize, n: usize, k_hat: &[f64; STATE_DIM]) -> Result<bool, ProofError> {
    let this = ModeView::at(records, a)?;
    let mut m: Square = [0.0; SQUARE];
    unpack(this.p, n, &mut m);
    if !positive_definite(&mut m, n) {
        return Err(ProofError::Fails { mode: a, inequality: "P̂ ≻ 0" });
    }
    let a_cl = |r: usize, c: usize| this.f.get(r * n + c) as f64 + this.g.get(r) as f64 * k_hat[c];
    unpack(this.p, n, &mut m);
    for b in 0..gains.modes.len() {
        let w = gains.chain.get(a).and_then(|row| row.get(b)).copied().unwrap_or(0.0) as f64;
        if w == 0.0 {
            continue;
        }
        let p_b = ModeView::at(records, b)?.p;
        let p = |i: usize, j: usize| {
            let (r, c) = if i <= j { (i, j) } else { (j, i) };
            p_b.get(r * n - r * (r + 1) / 2 + c) as f64
        };
        for c in 0..n {
            // u = P̂_b Â e_c, then column c of Âᵀ P̂_b Â.
            let mut u = [0f64; STATE_DIM];
            for (i, ui) in u.iter_mut().enumerate().take(n) {
                *ui = (0..n).map(|j| p(i, j) * a_cl(j, c)).sum();
            }
            for r in 0..n {
                let s: f64 = (0..n).map(|i| a_cl(i, r) * u[i]).sum();
                m[r * n + c] -= w * s;
            }
        }
    }
    Ok(positive_definite(&mut m, n))
}

/// A `heapless::Vec<f32, N>` of the section, read where it lies: postcard
/// writes a varint length, then each f32 as 4 little-endian bytes
/// (postcard's wire format, v1). Reading in place keeps the loader's
/// stack small; a test holds it equal to postcard's own decoding.
#[derive(Debug, Clone, Copy)]
struct Floats<'a>(&'a [u8]);

impl<'a> Floats<'a> {
    /// Take one from the front of `bytes`, refusing more than `max` values
    /// (the Vec's capacity, as postcard would).
    fn read(bytes: &mut &'a [u8], max: usize) -> Result<Self, ProofError> {
        let n = varint(bytes)?;
        if n > max as u64 {
            return Err(ProofError::Malformed);
        }
        let len = n as usize * 4;
        let (run, rest) = (bytes.get(..len).ok_or(ProofError::Malformed)?, &bytes[len..]);
        *bytes = rest;
        Ok(Self(run))
    }

    fn len(&self) -> usize {
        self.0.len() / 4
    }

    /// Value `i` (NaN past the end, which no check passes).
    fn get(&self, i: usize) -> f32 {
        self.0.get(4 * i..4 * i + 4).map_or(f32::NAN, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        self.0.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

/// A postcard varint (LEB128, at most 10 bytes for a u64) from the front of `bytes`.
fn varint(bytes: &mut &[u8]) -> Result<u64, ProofError> {
    let mut value = 0u64;
    for i in 0..10 {
        let (&b, rest) = bytes.split_first().ok_or(ProofError::Malformed)?;
        *bytes = rest;
        value |= ((b & 0x7F) as u64) << (7 * i);
        if b & 0x80 == 0 {
            return Ok(value);
        }
    }
    Err(ProofError::Malformed)
}

/// [`ProofHeader`], read in place.
struct HeaderView<'a> {
    kept: u16,
    t: Floats<'a>,
}

impl<'a> HeaderView<'a> {
    fn read(bytes: &mut &'a [u8]) -> Result<Self, ProofError> {
        let kept = u16::try_from(varint(bytes)?).map_err(|_| ProofError::Malformed)?;
        Ok(Self { kept, t: Floats::read(bytes, SQUARE)? })
    }
}

/// [`ModeProof`], read in place.
#[derive(Clone, Copy)]
struct ModeView<'a> {
    f: Floats<'a>,
    g: Floats<'a>,
    p: Floats<'a>,
}

impl<'a> ModeView<'a> {
    fn read(bytes: &mut &'a [u8]) -> Result<Self, ProofError> {
        Ok(Self { f: Floats::read(bytes, SQUARE)?, g: Floats::read(bytes, STATE_DIM)?, p: Floats::read(bytes, TRIANGLE)? })
    }

    /// Record `index` of `records`.
    fn at(records: &'a [u8], index: usize) -> Result<Self, ProofError> {
        let mut rest = records;
        for _ in 0..index.min(MAX_MODES) {
            Self::read(&mut rest)?;
        }
        Self::read(&mut rest)
    }
}

fn kept_states(mask: u16) -> [usize; STATE_DIM] {
    let mut out = [0; STATE_DIM];
    let mut n = 0;
    for j in 0..STATE_DIM {
        if mask & (1 << j) != 0 {
            out[n] = j;
            n += 1;
        }
    }
    out
}

/// The upper triangle (row by row) as the full symmetric `n × n` matrix in `m`.
fn unpack(triangle: Floats, n: usize, m: &mut Square) {
    let mut i = 0;
    for r in 0..n {
        for c in r..n {
            let v = triangle.get(i) as f64;
            m[r * n + c] = v;
            m[c * n + r] = v;
            i += 1;
        }
    }
}

/// `M − δ I ≻ 0` by Cholesky: every pivot of `M − δ I` positive. `m` is
/// overwritten.
fn positive_definite(m: &mut Square, n: usize) -> bool {
    for j in 0..n {
        m[j * n + j] -= MIN_DECREASE;
    }
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            d -= m[j * n + k] * m[j * n + k];
        }
        if !(d > 0.0) {
            return false;
        }
        let l = libm::sqrt(d);
        m[j * n + j] = l;
        for i in j + 1..n {
            let mut s = m[i * n + j];
            for k in 0..j {
                s -= m[i * n + k] * m[j * n + k];
            }
            m[i * n + j] = s / l;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_tells_definite_from_indefinite() {
        let mut m: Square = [0.0; SQUARE];
        m[..4].copy_from_slice(&[2.0, 1.0, 1.0, 2.0]); // eigenvalues 1, 3
        assert!(positive_definite(&mut m, 2));
        m[..4].copy_from_slice(&[1.0, 2.0, 2.0, 1.0]); // eigenvalues −1, 3
        assert!(!positive_definite(&mut m, 2));
        m[..4].copy_from_slice(&[1e-7, 0.0, 0.0, 1.0]); // definite, but below δ
        assert!(!positive_definite(&mut m, 2));
        m[..4].copy_from_slice(&[f64::NAN, 0.0, 0.0, 1.0]);
        assert!(!positive_definite(&mut m, 2));
    }

    #[test]
    fn cholesky_agrees_with_eigenvalues_known_by_construction() {
        // M = Q diag(λ) Qᵀ, Q a product of plane rotations (dense, every
        // entry coupled): definite beyond δ exactly when every λ exceeds δ.
        const N: usize = 5;
        let rotations = [(0, 1, 0.3), (1, 2, 0.7), (2, 3, 1.1), (3, 4, 0.5), (0, 4, 0.9), (1, 3, 1.3), (0, 2, 0.4)];
        let mut q = [[0.0f64; N]; N];
        for (i, row) in q.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        for (a, b, angle) in rotations {
            let (c, s) = (libm::cos(angle), libm::sin(angle));
            for row in q.iter_mut() {
                let (x, y) = (row[a], row[b]);
                (row[a], row[b]) = (c * x - s * y, s * x + c * y);
            }
        }
        for (lambdas, definite) in [
            ([3.0, 2.0, 1.0, 0.5, 0.1], true),
            ([3.0, 2.0, 1.0, 0.5, -0.1], false),
            ([3.0, -2.0, 1.0, 0.5, 0.1], false),
            ([0.01, 2.0, 1.0, 0.5, 0.1], true),
            ([3.0, 2.0, 1.0, 0.5, 1e-7], false),
            ([4.0, 4.0, 4.0, 4.0, 3e-6], true),
        ] {
            let mut m: Square = [0.0; SQUARE];
            for r in 0..N {
                for c in 0..N {
                    m[r * N + c] = (0..N).map(|k| q[r][k] * lambdas[k] * q[c][k]).sum();
                }
            }
            assert_eq!(positive_definite(&mut m, N), definite, "eigenvalues {lambdas:?}");
        }
        // δ comes off every diagonal entry, and a pivot of exactly 0 is not positive.
        let mut m: Square = [0.0; SQUARE];
        m[..4].copy_from_slice(&[1.0, 0.0, 0.0, 1e-7]);
        assert!(!positive_definite(&mut m, 2));
        m[..4].copy_from_slice(&[1.0, 0.0, 0.0, MIN_DECREASE]);
        assert!(!positive_definite(&mut m, 2));
    }

    /// The postcard bytes of a Vec of f32, as the compiler writes them.
    fn floats(values: &[f32]) -> heapless::Vec<u8, 2048> {
        let v: heapless::Vec<f32, SQUARE> = values.iter().copied().collect();
        let mut out = [0u8; 2048];
        heapless::Vec::from_slice(postcard::to_slice(&v, &mut out).unwrap()).unwrap()
    }

    #[test]
    fn records_read_in_place_equal_postcards_own_decoding() {
        let mut seed = 0x1234_5678_u32;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed
        };
        for case in 0..200 {
            // Lengths across the varint's one- and two-byte forms (≥ 128 values).
            let len = |max: usize, r: u32| (r as usize) % (max + 1);
            let rand_vec = |n: usize, next: &mut dyn FnMut() -> u32| -> heapless::Vec<f32, SQUARE> {
                (0..n).map(|_| f32::from_bits(next() & 0x7F7F_FFFF) * if next() & 1 == 0 { 1.0 } else { -1.0 }).collect()
            };
            let (nf, ng, np) = (len(SQUARE, next()), len(STATE_DIM, next()), len(TRIANGLE, next()));
            let m = ModeProof {
                f: rand_vec(nf, &mut next),
                g: rand_vec(ng, &mut next).into_iter().collect(),
                p: rand_vec(np, &mut next).into_iter().collect(),
            };
            let h = ProofHeader { kept: next() as u16, t: rand_vec(len(SQUARE, next()), &mut next) };
            let mut buf = [0u8; 4096];
            let used = postcard::to_slice(&h, &mut buf).unwrap().len();
            let used = used + postcard::to_slice(&m, &mut buf[used..]).unwrap().len();
            let bytes = &buf[..used];
            let mut rest = bytes;
            let hv = HeaderView::read(&mut rest).unwrap();
            let mv = ModeView::read(&mut rest).unwrap();
            assert!(rest.is_empty(), "case {case}");
            assert_eq!(hv.kept, h.kept);
            assert!(hv.t.iter().eq(h.t.iter().copied()) && mv.f.iter().eq(m.f.iter().copied()), "case {case}");
            assert!(mv.g.iter().eq(m.g.iter().copied()) && mv.p.iter().eq(m.p.iter().copied()), "case {case}");
            // Cut anywhere: both refuse.
            for cut in [0, 1, used / 2, used - 1] {
                let mut r = &bytes[..cut];
                let ours = HeaderView::read(&mut r).and_then(|_| ModeView::read(&mut r)).is_ok();
                let theirs = postcard::take_from_bytes::<ProofHeader>(&bytes[..cut])
                    .and_then(|(_, r)| postcard::take_from_bytes::<ModeProof>(r))
                    .is_ok();
                assert_eq!(ours, theirs, "case {case}, cut at {cut}");
                assert!(!ours);
            }
        }
        // More values than the Vec holds: postcard refuses, so do we.
        let mut over = [0u8; 8];
        let n = postcard::to_slice(&(TRIANGLE as u32 + 1), &mut over).unwrap().len();
        let mut r = &over[..n];
        assert!(Floats::read(&mut r, TRIANGLE).is_err());
    }

    #[test]
    fn a_triangle_unpacks_symmetric() {
        let bytes = floats(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let mut r = &bytes[..];
        let mut m: Square = [0.0; SQUARE];
        unpack(Floats::read(&mut r, TRIANGLE).unwrap(), 3, &mut m);
        assert_eq!(&m[..9], &[1.0, 2.0, 3.0, 2.0, 4.0, 5.0, 3.0, 5.0, 6.0]);
        assert_eq!(kept_states(0b1000_1010_1111)[..7], [0, 1, 2, 3, 5, 7, 11]);
    }
}

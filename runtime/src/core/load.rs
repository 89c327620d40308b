//! Loading an artifact: its bytes into [`CheckedGains`], the only form the
//! tick takes, through the container ([`artifact`]: framing, checksum,
//! signature), the body's rules ([`super::gains`]) and the load-time proof
//! of its gains on the design model it carries ([`super::proof`]); and the
//! encoding the compiler writes. Never panics on any input; no allocation.

use super::artifact::{self, ArtifactError};
use super::gains::{CheckedGains, Gains};
use super::proof::ProofError;
use super::rules::Violation;
use serde::Deserialize;

/// Why an artifact was not loaded: its container (framing, checksum,
/// signature), a rule its body breaks (the field as spelt in the subject
/// file, and the rule), or the load-time proof of its gains on its carried
/// design model ([`super::proof`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadError {
    Artifact(ArtifactError),
    Invalid(Violation),
    Unproven(ProofError),
}

impl core::fmt::Display for LoadError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Artifact(e) => write!(f, "{e}"),
            Self::Invalid(v) => write!(f, "artifact refused: {v}"),
            Self::Unproven(e) => write!(f, "artifact refused: {e}"),
        }
    }
}

impl From<ArtifactError> for LoadError {
    fn from(e: ArtifactError) -> Self {
        Self::Artifact(e)
    }
}

/// Decode and check an artifact: framing, checksum and signature (if
/// any), every rule of the body, and the load-time proof of its gains
/// ([`super::proof`]). Never panics on any input. Whether its origin is
/// trusted is the caller's decision: [`decode_trusted`].
pub fn decode(bytes: &[u8]) -> Result<CheckedGains, LoadError> {
    decode_parts(bytes).map(|d| d.gains)
}

/// [`decode`], refusing an artifact that is not signed by one of `trusted`.
pub fn decode_trusted(bytes: &[u8], trusted: &[[u8; 32]]) -> Result<CheckedGains, LoadError> {
    let d = decode_parts(bytes)?;
    d.origin.require_trusted(trusted)?;
    Ok(d.gains)
}

/// A decoded artifact with what tools show or re-encode.
#[derive(Debug, Clone)]
pub struct Decoded<'a> {
    pub gains: CheckedGains,
    /// The carried design model and certificate, as stored.
    pub proof: &'a [u8],
    pub digest: [u8; 32],
    pub origin: artifact::Origin,
}

/// [`decode`], keeping the proof section, digest and origin.
pub fn decode_parts(bytes: &[u8]) -> Result<Decoded<'_>, LoadError> {
    let opened = artifact::open(bytes)?;
    let mut slot = None;
    let proof = load_body(opened.body, &mut slot)?;
    let gains = slot.ok_or(LoadError::Artifact(ArtifactError::Malformed))?;
    Ok(Decoded { gains, proof, digest: opened.digest, origin: opened.origin })
}

/// [`decode`] into `slot`, where the gains stay (a microcontroller's
/// static): no copy of them is on the stack while the load-time proof
/// runs, so the decode's stack is the parse's or the proof's, not both.
/// On any refusal `slot` is left empty.
pub fn decode_into<'s>(bytes: &[u8], slot: &'s mut Option<CheckedGains>) -> Result<&'s CheckedGains, LoadError> {
    *slot = None;
    let opened = artifact::open(bytes)?;
    load_body(opened.body, slot)?;
    slot.as_ref().ok_or(LoadError::Artifact(ArtifactError::Malformed))
}

/// Parse, check and prove `body` into `slot`; the proof section.
fn load_body<'b>(body: &'b [u8], slot: &mut Option<CheckedGains>) -> Result<&'b [u8], LoadError> {
    let verdict = parse_into(body, slot).and_then(|proof| match slot {
        Some(gains) => super::proof::verify(gains, proof).map(|()| proof).map_err(LoadError::Unproven),
        None => Err(LoadError::Artifact(ArtifactError::Malformed)),
    });
    if verdict.is_err() {
        *slot = None;
    }
    verdict
}

/// The parse and the rules, each in a frame of its own (the slot's
/// placeholder, the parse, the rules and derived constants), so that the
/// loader's stack is the deepest of them, not their sum (the firmware's 4 KB); all have
/// returned before the proof runs.
///
/// The gains are parsed in place (serde's `deserialize_in_place`, field by
/// field into the slot): the parse holds no second `Gains` on the stack.
fn parse_into<'b>(body: &'b [u8], slot: &mut Option<CheckedGains>) -> Result<&'b [u8], LoadError> {
    let checked = placeholder(slot);
    let proof = deserialize_in_place(body, checked.gains_mut())?;
    checked.derive().map_err(LoadError::Invalid)?;
    Ok(proof)
}

/// The slot, holding placeholder gains if it was empty.
#[inline(never)]
fn placeholder(slot: &mut Option<CheckedGains>) -> &mut CheckedGains {
    slot.get_or_insert_with(CheckedGains::placeholder)
}

/// Postcard's gains over `gains`, field by field; the bytes after them (the proof section).
#[inline(never)]
fn deserialize_in_place<'b>(body: &'b [u8], gains: &mut Gains) -> Result<&'b [u8], ArtifactError> {
    let mut de = postcard::Deserializer::from_bytes(body);
    Gains::deserialize_in_place(&mut de, gains).map_err(|_| ArtifactError::Malformed)?;
    de.finalize().map_err(|_| ArtifactError::Malformed)
}

/// The provenance digest stored in a (checksum-valid) artifact's header.
pub fn digest(bytes: &[u8]) -> Result<[u8; 32], ArtifactError> {
    artifact::open(bytes).map(|o| o.digest)
}

/// Encode checked `gains`, followed by the `proof` section (postcard
/// [`super::proof::ProofHeader`] and one [`super::proof::ModeProof`] per
/// mode), with provenance `digest` into `out`; returns the length used.
/// Unsigned: [`artifact::append_signature`] signs it.
pub fn encode(gains: &CheckedGains, proof: &[u8], digest: &[u8; 32], out: &mut [u8]) -> Result<usize, ArtifactError> {
    artifact::seal(digest, out, |body| {
        let n = postcard::to_slice::<Gains>(gains, body).ok()?.len();
        let end = n.checked_add(proof.len())?;
        body.get_mut(n..end)?.copy_from_slice(proof);
        Some(end)
    })
}

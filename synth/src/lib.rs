//! exo-synth: the gain compiler.
//!
//! subject file ([`params`]) → design model ([`model`]) → structure
//! ([`structure`]) and uncertainty ([`uncertainty`]) → robust MJLS
//! regulator ([`rlqr`], Algorithm 3) → proofs ([`spectral`], [`lmi`]) →
//! artifact ([`artifact`]). [`design`] runs the whole pipeline.

pub mod dense;
pub mod lmi;
pub mod model;
pub mod params;
pub mod rlqr;
pub mod spectral;
pub mod structure;
pub mod uncertainty;

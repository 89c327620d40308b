//! exo-synth: the gain compiler.
//!
//! subject file ([`params`]) → design model ([`model`]) → structure
//! ([`structure`]) and uncertainty ([`uncertainty`]) → robust MJLS
//! regulator ([`rlqr`], Algorithm 3) → proofs ([`spectral`], [`lmi`]) →
//! artifact ([`artifact`]). [`design`] runs the whole pipeline.

pub mod artifact;
pub mod dense;
pub mod design;
pub mod lmi;
pub mod model;
pub mod params;
pub mod report;
pub mod rlqr;
pub mod spectral;
pub mod structure;
pub mod uncertainty;

/// The JSON Schema of the subject parameter file (`schemas/subject.schema.json`).
pub fn schema_json() -> String {
    let schema = schemars::schema_for!(params::Subject);
    serde_json::to_string_pretty(&schema).expect("a schema always serialises")
}

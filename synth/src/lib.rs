//! exo-synth: the gain compiler.
//!
//! subject file ([`params`]) → design model ([`model`]) → structure
//! ([`structure`]) and uncertainty ([`uncertainty`]) → robust MJLS
//! regulator ([`rlqr`], Algorithm 3) → proofs ([`spectral`], [`lmi`] on the
//! SDP plumbing of [`sdp`], first solved by [`barrier`]) → artifact ([`artifact`]). [`design`] runs the
//! whole pipeline; [`cli`] holds the commands of `exo-synth`. The compiler
//! links no simulator, plotting, parallelism or progress crate: the lab
//! (`exo-lab`) has those.

// `!(x > 0.0)` is deliberate throughout: it is true for NaN, so a NaN fails
// every check instead of passing it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Matrix code indexes several arrays with the same loop variables.
#![allow(clippy::needless_range_loop)]

pub mod artifact;
pub mod barrier;
pub mod carried;
pub mod cli;
pub mod dense;
pub mod design;
pub mod envelope;
pub mod feasibility;
pub mod image;
pub mod lmi;
pub mod model;
pub mod params;
pub mod random;
pub mod report;
pub mod rlqr;
pub mod scaffold;
pub mod sdp;
pub mod signing;
pub mod spectral;
pub mod structure;
pub mod uncertainty;

/// The JSON Schema of the subject parameter file (`schemas/subject.schema.json`).
pub fn schema_json() -> String {
    let schema = schemars::schema_for!(params::Subject);
    serde_json::to_string_pretty(&schema).expect("a schema always serialises")
}

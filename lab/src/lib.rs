//! exo-lab: the lab around the gain compiler. The paper's experiments on
//! the simulated world of exo-sim ([`simulate`]), the report folder with
//! its figures ([`plots`]), replay and gait calibration of recorded trials
//! through the runtime's estimator and detector ([`replay`]), the analysis
//! of a recorded run's MCAP log ([`analyze`]). Its commands
//! are the `exo-lab` binary; the compiler (`exo-synth`) runs them through it.

// `!(x > 0.0)` is deliberate: it is true for NaN, so a NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Per-segment tables index several arrays with one loop variable.
#![allow(clippy::needless_range_loop)]

pub mod analyze;
pub mod identify;
pub mod plots;
pub mod replay;
pub mod scenarios;
pub mod simulate;
pub mod table;

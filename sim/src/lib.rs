//! exo-sim: the simulated world the controller is judged in.
//!
//! So far: the plant physics ([`plant`]), written from the paper's equations
//! independently of exo-synth's design model, and the normative human
//! motion with its true gait phases ([`human`]). Sensors, virtual
//! CAN nodes, the experiments and their metrics are the subject of the
//! simulated-world issue.

pub mod human;
pub mod plant;

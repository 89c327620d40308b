//! exo-sim: the simulated world the controller is judged in.
//!
//! So far: the plant physics ([`plant`]), written from the paper's equations
//! independently of exo-synth's design model. Human motion, sensors, virtual
//! CAN nodes, the experiments and their metrics are the subject of the
//! simulated-world issue.

pub mod plant;

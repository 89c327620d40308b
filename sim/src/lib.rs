//! exo-sim: the simulated world the controller is judged in.
//!
//! Not yet built: the plant physics, human motion, sensors and experiments
//! are the subject of the simulated-world issue. The crate exists so the
//! workspace has its final shape (sim depends on the runtime, never back).

//! exo-sim: the simulated world the controller is judged in.
//!
//! - [`plant`]: physics of eqs. (1)–(5), written independently of exo-synth's design model;
//! - [`human`]: normative slow-walking curves and the true gait phases;
//! - [`motion`]: the wearer's intent in the paper's two experiments;
//! - [`scenario`]: a whole walk (standing, starting, speeds, trips, stopping, free movements);
//! - [`world`]: the true subject, drawn away from the design (mismatch);
//! - [`sensors`]: IMUs, F/T and encoders synthesised from the kinematics;
//! - [`imu_trial`]: a walking trial of the IMUs at any rate, with its truth (the estimator's rate test);
//! - [`bus`]: the loop over the CAN bus (sensor frames, EPOS PDOs);
//! - [`epos`]: a simulated EPOS on the CAN bus (CiA 301/402);
//! - [`setup`]: what one run is (protocol, seed, mismatch, sensors, drive, faults);
//! - [`scene`]: the person and the robot, tick by tick (sense, then act);
//! - [`experiment`]: the closed loop through the runtime's tick;
//! - [`faults`]: faults injected into it (the fault campaign);
//! - [`metrics`]: Table II's per-phase statistics and the other figures.

pub mod bench;
pub mod bus;
pub mod epos;
pub mod experiment;
pub mod faults;
pub mod human;
pub mod imu_trial;
pub mod metrics;
pub mod motion;
pub mod plant;
pub mod rng;
pub mod scenario;
pub mod scene;
pub mod sensors;
pub mod setup;
pub mod world;

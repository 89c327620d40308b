//! exo-runtime: what runs on the exoskeleton's controller.
//!
//! `#![no_std]` and free of `alloc`: every piece of state has a fixed size.
//! Three layers, each depending only on the ones before it:
//! - [`core`]: the gain artifact's format and body (written by `exo-synth`,
//!   read here through [`decode`] into [`CheckedGains`], the only form the
//!   tick takes), the runtime's settings and their rules, and the 5 ms tick
//!   of one leg: IMU estimator (Algorithm 1) → gait phase (Algorithm 2) →
//!   cascade control → supervisor;
//! - [`bus`]: CANopen frames and the EPOS's state machine, the sensor
//!   frames, one leg's bus, the identifier rules;
//! - [`host`] (feature `host`): the shell `exo-run` drives (ports, logs, loop
//!   timing); with `socketcan`, `exo-run` itself.
#![cfg_attr(not(feature = "std"), no_std)]
// The core has no unsafe code; only the Linux shell (`host::linux`, four
// libc calls) opts in.
#![cfg_attr(not(feature = "socketcan"), forbid(unsafe_code))]
#![cfg_attr(feature = "socketcan", deny(unsafe_code))]
// `!(x > 0.0)` is deliberate: it is true for NaN, so a NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small fixed-size vector code indexes several arrays with one loop variable.
#![allow(clippy::needless_range_loop)]

pub mod bus;
pub mod core;
#[cfg(feature = "host")]
pub mod host;

pub use crate::core::artifact::ArtifactError;
pub use crate::core::gains::{CheckedGains, Gains};
pub use crate::core::load::{decode, encode, LoadError};

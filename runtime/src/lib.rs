//! exo-runtime: what runs on the exoskeleton's controller.
//!
//! `#![no_std]` and free of `alloc`: every piece of state has a fixed size.
//! This crate owns the gain artifact format (see `schemas/artifact.md`):
//! the gain compiler (`exo-synth`) writes it through [`artifact::encode`],
//! the controller reads it through [`artifact::decode`]. Every 5 ms,
//! [`tick::step`] runs the IMU [`estimator`] (Algorithm 1), the [`gait`]
//! detector (Algorithm 2), the cascade [`control`] and the [`supervisor`].
//! [`canopen`] holds the bus protocol (CiA 301/402 frames), [`drive`] the
//! EPOS's start-up and state machine, [`bus`] one leg's frames in and out.
//! With feature `std`, [`host`] is the shell `exo-run` drives (ports, logs,
//! loop timing); with `socketcan`, `exo-run` itself.
#![cfg_attr(not(feature = "std"), no_std)]
// The core has no unsafe code; only the Linux shell (`host::linux`, four
// libc calls) opts in.
#![cfg_attr(not(feature = "socketcan"), forbid(unsafe_code))]
#![cfg_attr(feature = "socketcan", deny(unsafe_code))]
// `!(x > 0.0)` is deliberate: it is true for NaN, so a NaN fails the check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Small fixed-size vector code indexes several arrays with one loop variable.
#![allow(clippy::needless_range_loop)]

pub mod artifact;
pub mod bus;
pub mod canopen;
pub mod control;
pub mod drive;
pub mod estimator;
pub mod gait;
#[cfg(feature = "std")]
pub mod host;
pub mod sensors;
pub mod supervisor;
pub mod tick;

pub use artifact::{decode, encode, ArtifactError, Gains};

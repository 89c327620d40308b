//! exo-runtime: what runs on the exoskeleton's controller.
//!
//! `#![no_std]` and free of `alloc`: every piece of state has a fixed size.
//! This crate owns the gain artifact format (see `schemas/artifact.md`):
//! the gain compiler (`exo-synth`) writes it through [`artifact::encode`],
//! the controller reads it through [`artifact::decode`].
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

pub mod artifact;
pub mod control;
pub mod supervisor;

pub use artifact::{decode, encode, ArtifactError, Gains};

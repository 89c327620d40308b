//! The core: what runs on the controller every tick, pure and allocation-free.
//!
//! - [`artifact`]: the container format (header, CRC-32C) of a gain artifact;
//! - [`partition`]: an artifact in a controller's flash partition (length-prefixed);
//! - [`gains`]: its body, and [`gains::CheckedGains`], the only form the tick takes;
//! - [`load`]: an artifact's bytes into checked and proved gains (container, rules, proof), and back;
//! - [`normative`]: normative gait kinematics per speed class (Schwartz 2008), one definition for world, compiler and runtime;
//! - [`proof`]: the load-time proof of the shipped gains on the design model an artifact carries;
//! - [`actuator`]: the motor, drive, gear and F/T sensor as built, and the limits they allow;
//! - [`settings`] and [`rules`]: the runtime's settings and their rules, one definition each;
//! - [`estimator`] (Algorithm 1), [`gait`] (Algorithm 2), [`control`] (the
//!   cascade of eq. 18 and the Markovian inner loop), [`supervisor`];
//! - [`ft_check`]: the F/T reading against the link's dynamics and the attachment;
//! - [`knee_drift`]: the gyros' knee rate against the robot's knee (a gyro bias step);
//! - [`fastmath`]: the f32 sine, cosine and square root the tick uses (no f64 on the FPU-less-for-double MCU);
//! - [`predictor`]: the wearer's knee over the next ticks, learnt stride by stride (the gait feed-forward);
//! - [`tick`]: one leg's 5 ms tick, composing them.

pub mod actuator;
pub mod artifact;
pub mod control;
pub mod estimator;
pub mod fastmath;
pub mod filters;
pub mod ft_check;
pub mod gains;
pub mod gait;
pub mod kinematics;
pub mod knee_drift;
pub mod load;
pub mod normative;
pub mod partition;
pub mod predictor;
pub mod proof;
pub mod repetitive;
pub mod rules;
pub mod settings;
pub mod supervisor;
pub mod tick;

/// The committed paper artifact, for the unit tests.
#[cfg(test)]
pub(crate) fn paper() -> gains::CheckedGains {
    load::decode(include_bytes!("../../../gains/paper.gains")).expect("gains/paper.gains decodes (rebuild it after a format change)")
}

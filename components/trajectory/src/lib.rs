//! # parta-trajectory: the `parta-trajectory` process
//!
//! `motion/goal` + `robot/state` in, one jerk-limited setpoint per control cycle on
//! `robot/setpoint` and `motion/status` out ([`node`]), over the motion generator of
//! [`parta_motion`] (re-exported here). [`wire`] is the one place that maps wire types to the
//! generator's; [`bench`] measures the cycle and the process.

#![warn(missing_docs)]

pub mod bench;
pub mod node;
pub mod wire;

pub use parta_motion::*;

//! # parta-motion: jerk-limited gripper motion over Ruckig
//!
//! The motion generator: goals (sequences of gripper waypoints) in, one jerk-limited,
//! time-optimal setpoint per control cycle out. No IPC and no iceoryx2: the `parta-trajectory`
//! process calls [`MotionGenerator::update`] once per control cycle with plain data, and data
//! collection (`parta-collect`) and the in-process evaluation (`parta eval`) run the same code.
//!
//! ## Degrees of freedom and the orientation representation
//! Eight coordinates are planned with Ruckig: TCP position x, y, z (m, world frame), the
//! orientation as a rotation vector `r` (rad, world frame), and the two fingers (m). The
//! orientation is `R = exp(r) · R_anchor`, where the anchor is the orientation at which the
//! current segment started **from rest**:
//! - Re-anchoring at each segment start keeps `r` small (the target's rotation vector is the
//!   principal logarithm of `R_target · R_anchor⁻¹`, |r| ≤ π), far from |r| = 2π where the
//!   rotation vector degenerates; Euler angles (gimbal lock) and raw quaternion components
//!   (unit-norm constraint, double cover) have no such safe linear interpolation.
//! - A rest-to-rest segment is phase-synchronized by Ruckig, so `r(t) = s(t) · r_target`: a
//!   rotation about one fixed axis (a slerp), with angular velocity `ω = ṙ` exactly; the limits
//!   on `r` are then limits on ω, α and angular jerk in the world frame.
//! - A preempting goal keeps the anchor (the state is moving, re-anchoring would rotate the
//!   velocity and acceleration vectors), and takes the alias of the target's rotation vector
//!   nearest to the current `r`, so no wrap-around happens near π. Then `ω = J(r) ṙ` with `J` the
//!   left Jacobian of SO(3), whose norm is ≤ 1: the angular speed never exceeds the
//!   rotation-vector rate, |ω| ≤ √3 · the per-component velocity limit.
//!
//! ## Chaining, preemption, braking
//! Each waypoint is one Ruckig target with zero target velocity and acceleration; segments run
//! one after another, the next planned from rest the moment the previous one ends (leftover
//! cycle time carries over). A new goal is planned from the current position, velocity and
//! acceleration, so setpoints stay continuous. [`MotionGenerator::brake`] stops every DoF as
//! fast as its limits allow through Ruckig's velocity interface.
//!
//! Every plan's position extrema are checked against the workspace box and the finger range
//! before it runs; goals with non-finite values, poses outside the workspace, finger targets out
//! of range or speed scalings outside (0, 1] are refused with a [`GoalError`] that names the
//! waypoint.
//!
//! ## Real time
//! `update`, `set_goal` and `brake` allocate nothing (proved by `tests/no_alloc.rs`, which counts
//! both Rust and C/C++ heap calls). Ruckig runs as `ruckig::Ruckig<8>` (array storage) through
//! the small C shim in `cpp/shim.cpp`, not through the `ruckig` crate's Rust wrapper, which
//! copies every vector into fresh `Vec`s on each update.
//!
//! ```
//! use parta_motion::{CycleInput, Goal, GripperPose, MotionGenerator, Setpoint,
//!                        TrajectoryConfig, Waypoint};
//! let start = GripperPose { position: [0.3, 0.0, 0.5], orientation: [0.0, 0.0, 0.0, 1.0],
//!                           fingers: [0.04, 0.04] };
//! let mut generator = MotionGenerator::new(TrajectoryConfig::default(), &start)?;
//! let waypoints = [Waypoint { position: [0.4, 0.1, 0.4], fingers: [0.02, 0.02],
//!                             ..Waypoint::default() }];
//! generator.set_goal(&Goal { id: 1, stamp: 0.0, deadline: 10.0, waypoints: &waypoints }, 0.0)?;
//! let mut setpoint = Setpoint::default();
//! let mut now = 0.0;
//! loop {
//!     now += 0.001;
//!     let progress = generator.update(&CycleInput { now, contact: false }, &mut setpoint);
//!     if progress.done() { break; }
//! }
//! assert!((setpoint.position[0] - 0.4).abs() < 1e-9);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

mod config;
mod ffi;
mod generator;
mod goal;
mod rotation;

pub use config::{AxisLimits, ConfigError, FingerRange, TrajectoryConfig, Workspace};
pub use ffi::RuckigError;
pub use generator::{
    BrakeReason, CycleInput, GripperPose, InitError, MotionGenerator, MotionState, Progress,
    Setpoint, StateError,
};
pub use goal::{
    Goal, GoalError, MAX_WAYPOINTS, PlanFailure, QUATERNION_NORM_TOLERANCE, Waypoint, WaypointField,
};

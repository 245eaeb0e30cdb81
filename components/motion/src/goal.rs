//! Goals: sequences of gripper waypoints with per-segment options, and their validation.

use crate::config::TrajectoryConfig;

/// Most waypoints one goal may hold; the generator stores goals in a fixed buffer of this size.
pub const MAX_WAYPOINTS: usize = 16;

/// Accepted deviation of a waypoint quaternion's norm from 1 before it is normalized.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// One gripper waypoint, the end of one segment, with that segment's options. Plain data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Gripper (TCP) position (m, world frame).
    pub position: [f64; 3],
    /// Gripper orientation as a unit quaternion (x, y, z, w), world frame. Normalized on
    /// acceptance; its norm must be within [`QUATERNION_NORM_TOLERANCE`] of 1.
    pub orientation: [f64; 4],
    /// Target position of each finger (m from the centre plane), within the configured range.
    pub fingers: [f64; 2],
    /// Speed scaling of the segment that ends here, in (0, 1]: 1 uses the full limits, `s`
    /// makes the segment `1/s` times slower (see [`crate::AxisLimits::scaled`]).
    pub speed_scaling: f64,
    /// Stop (brake within the limits) when the cycle input reports contact during this segment;
    /// the goal then ends with [`crate::BrakeReason::Contact`].
    pub stop_on_contact: bool,
}

impl Default for Waypoint {
    fn default() -> Self {
        Self {
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            fingers: [0.0; 2],
            speed_scaling: 1.0,
            stop_on_contact: false,
        }
    }
}

/// A motion goal: waypoints followed one after another from the current state. Borrows its
/// waypoints, so a received message slice can be passed without copying it first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal<'a> {
    /// Caller's identifier, reported back in [`crate::Progress::goal_id`].
    pub id: u64,
    /// When the goal was issued (s, same clock as [`crate::CycleInput::now`]).
    pub stamp: f64,
    /// Time by which the last waypoint must be reached (s, same clock); past it the generator
    /// brakes with [`crate::BrakeReason::DeadlineMissed`].
    pub deadline: f64,
    /// 1 to [`MAX_WAYPOINTS`] waypoints.
    pub waypoints: &'a [Waypoint],
}

/// Which field of a waypoint an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaypointField {
    /// [`Waypoint::position`].
    Position,
    /// [`Waypoint::orientation`].
    Orientation,
    /// [`Waypoint::fingers`].
    Fingers,
    /// [`Waypoint::speed_scaling`].
    SpeedScaling,
}

/// Why a goal was rejected. The generator keeps its current motion when it rejects a goal.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GoalError {
    /// The goal has no waypoints.
    #[error("goal has no waypoints")]
    Empty,
    /// The goal has more waypoints than the generator stores.
    #[error("goal has {len} waypoints, at most {max} are supported")]
    TooManyWaypoints {
        /// Waypoints in the goal.
        len: usize,
        /// [`MAX_WAYPOINTS`].
        max: usize,
    },
    /// The stamp or the deadline is NaN or infinite.
    #[error("goal stamp {stamp} or deadline {deadline} is not finite")]
    NonFiniteTime {
        /// [`Goal::stamp`] (s).
        stamp: f64,
        /// [`Goal::deadline`] (s).
        deadline: f64,
    },
    /// The goal is older than the configured maximum age.
    #[error("goal is {age} s old, at most {max_age} s is accepted")]
    TooOld {
        /// now − stamp (s).
        age: f64,
        /// [`TrajectoryConfig::max_goal_age`] (s).
        max_age: f64,
    },
    /// The deadline is not after now.
    #[error("goal deadline {deadline} s is not after now ({now} s)")]
    DeadlinePassed {
        /// [`Goal::deadline`] (s).
        deadline: f64,
        /// The time the goal was offered (s).
        now: f64,
    },
    /// A waypoint field holds NaN or infinity.
    #[error("waypoint {index}: {field:?} is not finite")]
    NonFinite {
        /// Index of the waypoint in the goal.
        index: usize,
        /// The offending field.
        field: WaypointField,
    },
    /// The orientation quaternion is not of unit norm.
    #[error("waypoint {index}: orientation quaternion has norm {norm}, expected 1")]
    NotUnitQuaternion {
        /// Index of the waypoint in the goal.
        index: usize,
        /// Its norm.
        norm: f64,
    },
    /// The position is outside the workspace box.
    #[error("waypoint {index}: position {position:?} m is outside the workspace")]
    OutsideWorkspace {
        /// Index of the waypoint in the goal.
        index: usize,
        /// The position (m, world).
        position: [f64; 3],
    },
    /// A finger target is outside the finger range.
    #[error("waypoint {index}: finger {finger} target {value} m is outside the finger range")]
    FingerOutOfRange {
        /// Index of the waypoint in the goal.
        index: usize,
        /// 0 or 1.
        finger: usize,
        /// The target (m).
        value: f64,
    },
    /// The speed scaling is not in (0, 1].
    #[error("waypoint {index}: speed scaling {value} is not in (0, 1]")]
    SpeedScalingOutOfRange {
        /// Index of the waypoint in the goal.
        index: usize,
        /// The scaling.
        value: f64,
    },
    /// The generator is braking; goals are accepted again once it has stopped.
    #[error("generator is braking ({0:?}); goals are accepted once stopped")]
    Braking(crate::BrakeReason),
    /// The motion towards the first waypoint from the current state (velocity included) could
    /// not be planned inside the limits, the workspace and the finger range.
    #[error("waypoint {index}: cannot be planned from the current state: {reason}")]
    Unplannable {
        /// Index of the waypoint in the goal (0: planned on acceptance).
        index: usize,
        /// What failed.
        reason: PlanFailure,
    },
}

/// Why the planning of one segment failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanFailure {
    /// Ruckig returned an error.
    Ruckig(crate::RuckigError),
    /// The trajectory would leave the workspace box (overshoot from the current velocity).
    LeavesWorkspace,
    /// A finger trajectory would leave the finger range.
    LeavesFingerRange,
}

impl std::fmt::Display for PlanFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Ruckig(e) => write!(f, "ruckig error {e}"),
            Self::LeavesWorkspace => write!(f, "trajectory leaves the workspace"),
            Self::LeavesFingerRange => write!(f, "finger trajectory leaves the finger range"),
        }
    }
}

/// Checks a goal against the config; returns the normalized orientation of each waypoint.
pub(crate) fn validate(
    goal: &Goal<'_>,
    now: f64,
    config: &TrajectoryConfig,
    orientations: &mut [[f64; 4]; MAX_WAYPOINTS],
) -> Result<(), GoalError> {
    let len = goal.waypoints.len();
    if len == 0 {
        return Err(GoalError::Empty);
    }
    if len > MAX_WAYPOINTS {
        return Err(GoalError::TooManyWaypoints {
            len,
            max: MAX_WAYPOINTS,
        });
    }
    if !(goal.stamp.is_finite() && goal.deadline.is_finite()) {
        return Err(GoalError::NonFiniteTime {
            stamp: goal.stamp,
            deadline: goal.deadline,
        });
    }
    let age = now - goal.stamp;
    if age > config.max_goal_age {
        return Err(GoalError::TooOld {
            age,
            max_age: config.max_goal_age,
        });
    }
    if goal.deadline <= now {
        return Err(GoalError::DeadlinePassed {
            deadline: goal.deadline,
            now,
        });
    }
    for (index, wp) in goal.waypoints.iter().enumerate() {
        let non_finite = |field| GoalError::NonFinite { index, field };
        if !wp.position.iter().all(|v| v.is_finite()) {
            return Err(non_finite(WaypointField::Position));
        }
        if !wp.orientation.iter().all(|v| v.is_finite()) {
            return Err(non_finite(WaypointField::Orientation));
        }
        if !wp.fingers.iter().all(|v| v.is_finite()) {
            return Err(non_finite(WaypointField::Fingers));
        }
        if !wp.speed_scaling.is_finite() {
            return Err(non_finite(WaypointField::SpeedScaling));
        }
        let norm = wp.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(GoalError::NotUnitQuaternion { index, norm });
        }
        if !config.workspace.contains(&wp.position, 0.0) {
            return Err(GoalError::OutsideWorkspace {
                index,
                position: wp.position,
            });
        }
        for (finger, &value) in wp.fingers.iter().enumerate() {
            if value < config.finger_range.min || value > config.finger_range.max {
                return Err(GoalError::FingerOutOfRange {
                    index,
                    finger,
                    value,
                });
            }
        }
        if !(wp.speed_scaling > 0.0 && wp.speed_scaling <= 1.0) {
            return Err(GoalError::SpeedScalingOutOfRange {
                index,
                value: wp.speed_scaling,
            });
        }
        orientations[index] = wp.orientation.map(|v| v / norm);
    }
    Ok(())
}

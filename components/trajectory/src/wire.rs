//! The one place where wire types (`parta_schemas`) meet the motion core's types.
//!
//! Frames and units are the same on both sides: positions in m and orientations as unit
//! quaternions `[x, y, z, w]` in the world frame, fingers in m from the gripper's centre plane,
//! velocities in m/s and rad/s (world frame).
//!
//! Status reasons: [`MotionReason`] has fewer cases than the core's errors, so several map to
//! one; the log line at the event names the precise error.
//!
//! | core                                              | wire reason          |
//! |---------------------------------------------------|----------------------|
//! | `GoalError::NonFinite`, `NonFiniteTime`           | `NonFinite`          |
//! | `GoalError::OutsideWorkspace`, `Unplannable(LeavesWorkspace)` | `OutsideWorkspace` |
//! | `FingerOutOfRange`, `SpeedScalingOutOfRange`, `NotUnitQuaternion`, `Unplannable(LeavesFingerRange)` | `OutOfRange` |
//! | `GoalError::TooOld`, `DeadlinePassed`, start deadline passed | `Stale`      |
//! | `Empty`, `TooManyWaypoints`, `Unplannable(Ruckig)` | `Invalid`           |
//! | `GoalError::Braking(r)`                           | the brake's reason   |
//! | schema `ValidationError::NonFinite`               | `NonFinite`          |
//! | any other schema `ValidationError`                | `Invalid`            |

use parta_schemas::{
    MotionReason, Pose, RobotSetpoint, RobotState, ValidationError, segment_flags,
};

use crate::{BrakeReason, GoalError, GripperPose, PlanFailure, Setpoint, Waypoint};

/// A wire waypoint as the core's waypoint (same frames and units; flags decoded).
pub fn waypoint_from_wire(w: &parta_schemas::Waypoint) -> Waypoint {
    Waypoint {
        position: w.pose.position,
        orientation: w.pose.orientation,
        fingers: w.finger_targets,
        speed_scaling: w.speed_scale,
        stop_on_contact: w.flags & segment_flags::STOP_ON_CONTACT != 0,
    }
}

/// The measured gripper pose of a robot state, for (re)initialising the generator.
pub fn pose_from_state(s: &RobotState) -> GripperPose {
    GripperPose {
        position: s.pose.position,
        orientation: s.pose.orientation,
        fingers: s.finger_positions,
    }
}

/// The wire setpoint of one generator setpoint.
pub fn setpoint_to_wire(sp: &Setpoint) -> RobotSetpoint {
    RobotSetpoint {
        pose: Pose {
            position: sp.position,
            orientation: sp.orientation,
        },
        linear_velocity: sp.linear_velocity,
        angular_velocity: sp.angular_velocity,
        finger_positions: sp.fingers,
    }
}

/// The status reason of a brake.
pub fn reason_of_brake(r: BrakeReason) -> MotionReason {
    match r {
        BrakeReason::DeadlineMissed | BrakeReason::CycleOverrun => {
            MotionReason::CycleDeadlineMissed
        }
        BrakeReason::GoalTooOld => MotionReason::Stale,
        BrakeReason::RobotStateLost => MotionReason::RobotStateLost,
        BrakeReason::Contact => MotionReason::Contact,
        BrakeReason::GoalStreamLost => MotionReason::GoalStreamLost,
        BrakeReason::PlanningFailed => MotionReason::Invalid,
        BrakeReason::Requested => MotionReason::None,
    }
}

/// The status reason of a refused goal (see the module table).
pub fn reason_of_goal_error(e: &GoalError) -> MotionReason {
    match e {
        GoalError::NonFinite { .. } | GoalError::NonFiniteTime { .. } => MotionReason::NonFinite,
        GoalError::OutsideWorkspace { .. }
        | GoalError::Unplannable {
            reason: PlanFailure::LeavesWorkspace,
            ..
        } => MotionReason::OutsideWorkspace,
        GoalError::FingerOutOfRange { .. }
        | GoalError::SpeedScalingOutOfRange { .. }
        | GoalError::NotUnitQuaternion { .. }
        | GoalError::Unplannable {
            reason: PlanFailure::LeavesFingerRange,
            ..
        } => MotionReason::OutOfRange,
        GoalError::TooOld { .. } | GoalError::DeadlinePassed { .. } => MotionReason::Stale,
        GoalError::Empty
        | GoalError::TooManyWaypoints { .. }
        | GoalError::Unplannable {
            reason: PlanFailure::Ruckig(_),
            ..
        } => MotionReason::Invalid,
        GoalError::Braking(r) => reason_of_brake(*r),
    }
}

/// The status reason of a goal message that failed schema validation in the subscriber.
pub fn reason_of_validation(e: &ValidationError) -> MotionReason {
    match e {
        ValidationError::NonFinite { .. } => MotionReason::NonFinite,
        _ => MotionReason::Invalid,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoint_flags_and_fields_map() {
        let w = parta_schemas::Waypoint {
            pose: Pose {
                position: [0.1, 0.2, 0.3],
                orientation: [0.0, 0.0, 1.0, 0.0],
            },
            finger_targets: [0.01, 0.02],
            speed_scale: 0.5,
            flags: segment_flags::STOP_ON_CONTACT,
            reserved: 0,
        };
        let c = waypoint_from_wire(&w);
        assert_eq!(c.position, [0.1, 0.2, 0.3]);
        assert_eq!(c.orientation, [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(c.fingers, [0.01, 0.02]);
        assert_eq!(c.speed_scaling, 0.5);
        assert!(c.stop_on_contact);
        assert!(!waypoint_from_wire(&parta_schemas::Waypoint { flags: 0, ..w }).stop_on_contact);
    }

    #[test]
    fn reasons_map() {
        assert_eq!(
            reason_of_goal_error(&GoalError::OutsideWorkspace {
                index: 0,
                position: [9.0; 3]
            }),
            MotionReason::OutsideWorkspace
        );
        assert_eq!(
            reason_of_goal_error(&GoalError::Braking(BrakeReason::RobotStateLost)),
            MotionReason::RobotStateLost
        );
        let nan = ValidationError::NonFinite {
            topic: "motion/goal",
            field: "waypoint.pose.position",
            index: 0,
        };
        assert_eq!(reason_of_validation(&nan), MotionReason::NonFinite);
    }
}

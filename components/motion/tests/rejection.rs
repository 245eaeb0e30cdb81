//! Every refusal gives its typed error, names the waypoint, and leaves the current motion alone.

use parta_motion::{
    BrakeReason, CycleInput, Goal, GoalError, GripperPose, InitError, MAX_WAYPOINTS,
    MotionGenerator, MotionState, Setpoint, StateError, TrajectoryConfig, Waypoint, WaypointField,
};

fn start() -> GripperPose {
    GripperPose {
        position: [0.0, 0.0, 0.7],
        orientation: [0.0, 0.0, 0.0, 1.0],
        fingers: [0.04, 0.04],
    }
}

fn good() -> Waypoint {
    Waypoint {
        position: [0.2, 0.1, 0.6],
        fingers: [0.02, 0.02],
        ..Waypoint::default()
    }
}

fn offer(g: &mut MotionGenerator, waypoints: &[Waypoint]) -> Result<(), GoalError> {
    g.set_goal(
        &Goal {
            id: 7,
            stamp: 1.0,
            deadline: 10.0,
            waypoints,
        },
        1.0,
    )
}

/// Offers `[good, bad]` so the error must name index 1.
fn second_bad(edit: impl FnOnce(&mut Waypoint)) -> GoalError {
    let mut g = MotionGenerator::new(TrajectoryConfig::default(), &start()).expect("generator");
    let mut bad = good();
    edit(&mut bad);
    let err = offer(&mut g, &[good(), bad]).expect_err("must be refused");
    assert_eq!(
        g.progress().state,
        MotionState::Idle,
        "refusal must not start a motion"
    );
    err
}

#[test]
fn non_finite_fields_are_named() {
    assert_eq!(
        second_bad(|w| w.position[1] = f64::NAN),
        GoalError::NonFinite {
            index: 1,
            field: WaypointField::Position
        }
    );
    assert_eq!(
        second_bad(|w| w.orientation[3] = f64::INFINITY),
        GoalError::NonFinite {
            index: 1,
            field: WaypointField::Orientation
        }
    );
    assert_eq!(
        second_bad(|w| w.fingers[0] = f64::NEG_INFINITY),
        GoalError::NonFinite {
            index: 1,
            field: WaypointField::Fingers
        }
    );
    assert_eq!(
        second_bad(|w| w.speed_scaling = f64::NAN),
        GoalError::NonFinite {
            index: 1,
            field: WaypointField::SpeedScaling
        }
    );
}

#[test]
fn out_of_range_values_are_refused() {
    assert_eq!(
        second_bad(|w| w.position[2] = 2.1),
        GoalError::OutsideWorkspace {
            index: 1,
            position: [0.2, 0.1, 2.1]
        }
    );
    assert_eq!(
        second_bad(|w| w.position[0] = -2.01),
        GoalError::OutsideWorkspace {
            index: 1,
            position: [-2.01, 0.1, 0.6]
        }
    );
    assert_eq!(
        second_bad(|w| w.fingers[1] = 0.041),
        GoalError::FingerOutOfRange {
            index: 1,
            finger: 1,
            value: 0.041
        }
    );
    assert_eq!(
        second_bad(|w| w.fingers[0] = -0.001),
        GoalError::FingerOutOfRange {
            index: 1,
            finger: 0,
            value: -0.001
        }
    );
    for value in [0.0, -0.5, 1.0001] {
        assert_eq!(
            second_bad(|w| w.speed_scaling = value),
            GoalError::SpeedScalingOutOfRange { index: 1, value }
        );
    }
    assert!(matches!(
        second_bad(|w| w.orientation = [0.0, 0.0, 0.0, 0.9]),
        GoalError::NotUnitQuaternion { index: 1, norm } if (norm - 0.9).abs() < 1e-12
    ));
}

#[test]
fn goal_level_errors() {
    let mut g = MotionGenerator::new(TrajectoryConfig::default(), &start()).expect("generator");
    assert_eq!(offer(&mut g, &[]), Err(GoalError::Empty));
    let many = [good(); MAX_WAYPOINTS + 1];
    assert_eq!(
        offer(&mut g, &many),
        Err(GoalError::TooManyWaypoints {
            len: MAX_WAYPOINTS + 1,
            max: MAX_WAYPOINTS
        })
    );
    let wps = [good()];
    let goal = |stamp: f64, deadline: f64| Goal {
        id: 1,
        stamp,
        deadline,
        waypoints: &wps,
    };
    assert!(matches!(
        g.set_goal(&goal(f64::NAN, 5.0), 1.0),
        Err(GoalError::NonFiniteTime { .. })
    ));
    assert!(matches!(
        g.set_goal(&goal(0.0, f64::INFINITY), 1.0),
        Err(GoalError::NonFiniteTime { .. })
    ));
    assert_eq!(
        g.set_goal(&goal(0.0, 5.0), 1.0),
        Err(GoalError::TooOld {
            age: 1.0,
            max_age: 0.5
        })
    );
    assert_eq!(
        g.set_goal(&goal(1.0, 1.0), 1.0),
        Err(GoalError::DeadlinePassed {
            deadline: 1.0,
            now: 1.0
        })
    );
    assert_eq!(g.progress().state, MotionState::Idle);
}

#[test]
fn refusal_keeps_the_current_motion_and_braking_refuses_goals() {
    let mut g = MotionGenerator::new(TrajectoryConfig::default(), &start()).expect("generator");
    offer(&mut g, &[good()]).expect("good goal");
    let mut sp = Setpoint::default();
    let input = CycleInput {
        now: 1.1,
        contact: false,
    };
    for _ in 0..100 {
        g.update(&input, &mut sp);
    }
    let mut bad = good();
    bad.position[0] = 5.0;
    assert!(offer(&mut g, &[bad]).is_err());
    let p = g.progress();
    assert_eq!((p.goal_id, p.state), (7, MotionState::Moving));
    g.brake(BrakeReason::GoalTooOld);
    assert_eq!(
        offer(&mut g, &[good()]),
        Err(GoalError::Braking(BrakeReason::GoalTooOld))
    );
    while !matches!(g.update(&input, &mut sp).state, MotionState::Stopped(_)) {}
    offer(&mut g, &[good()]).expect("accepted again once stopped");
}

#[test]
fn bad_start_state_and_config_are_typed() {
    let mut pose = start();
    pose.position[2] = -0.1;
    assert!(matches!(
        MotionGenerator::new(TrajectoryConfig::default(), &pose),
        Err(InitError::State(StateError::OutsideWorkspace(_)))
    ));
    // A measured opening a hair outside the range (f32 rounding of 0.04 m) or a settling
    // sim's 0.6 mm is taken, clamped; one 3 mm outside is refused.
    pose = start();
    pose.fingers = [0.040_000_003, -0.000_000_5];
    assert!(MotionGenerator::new(TrajectoryConfig::default(), &pose).is_ok());
    pose.fingers = [0.0406, 0.0];
    let mut generator = MotionGenerator::new(TrajectoryConfig::default(), &pose).expect("taken");
    let mut held = Setpoint::default();
    let idle = CycleInput {
        now: 0.0,
        contact: false,
    };
    generator.update(&idle, &mut held);
    assert_eq!(held.fingers, [0.04, 0.0], "clamped into the range");
    pose.fingers = [-0.0019, 0.0];
    assert!(MotionGenerator::new(TrajectoryConfig::default(), &pose).is_ok());
    pose.fingers[0] = 0.043;
    assert!(matches!(
        MotionGenerator::new(TrajectoryConfig::default(), &pose),
        Err(InitError::State(StateError::FingerOutOfRange {
            finger: 0,
            ..
        }))
    ));
    pose = start();
    pose.fingers[0] = f64::NAN;
    assert!(matches!(
        MotionGenerator::new(TrajectoryConfig::default(), &pose),
        Err(InitError::State(StateError::NonFinite))
    ));
    let mut config = TrajectoryConfig::default();
    config.linear.max_velocity = -1.0;
    assert!(matches!(
        MotionGenerator::new(config, &start()),
        Err(InitError::Config(_))
    ));
}

#[test]
fn error_messages_name_the_waypoint() {
    let e = second_bad(|w| w.fingers[1] = 0.05);
    assert_eq!(
        e.to_string(),
        "waypoint 1: finger 1 target 0.05 m is outside the finger range"
    );
}

#[test]
fn generator_can_move_to_the_control_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<MotionGenerator>();
}

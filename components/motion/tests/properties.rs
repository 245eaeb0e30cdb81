//! Property tests of the emitted setpoint stream: random goal sequences with preemption
//! mid-motion, and brakes from random states.

mod common;

use common::{check_stream, quat, run};
use nalgebra::{UnitQuaternion, Vector3};
use parta_motion::{
    BrakeReason, Goal, GoalError, GripperPose, MotionGenerator, MotionState, Setpoint,
    TrajectoryConfig, Waypoint,
};
use proptest::prelude::*;

fn waypoint() -> impl Strategy<Value = Waypoint> {
    (
        (-0.95..0.95f64, -0.95..0.95f64, 0.05..1.45f64),
        (
            -1.0..1.0f64,
            -1.0..1.0f64,
            -1.0..1.0f64,
            0.0..std::f64::consts::PI,
        ),
        (0.0..0.04f64, 0.0..0.04f64),
        0.3..1.0f64,
    )
        .prop_map(|((x, y, z), (ax, ay, az, angle), (f1, f2), s)| {
            let axis = Vector3::new(ax, ay, az + 1e-3);
            let q = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
            let c = q.coords;
            Waypoint {
                position: [x, y, z],
                orientation: [c.x, c.y, c.z, c.w],
                fingers: [f1, f2],
                speed_scaling: s,
                stop_on_contact: false,
            }
        })
}

fn start() -> GripperPose {
    GripperPose {
        position: [0.0, 0.0, 0.7],
        orientation: [0.0, 0.0, 0.0, 1.0],
        fingers: [0.04, 0.04],
    }
}

fn goal<'a>(id: u64, now: f64, waypoints: &'a [Waypoint]) -> Goal<'a> {
    Goal {
        id,
        stamp: now,
        deadline: now + 1000.0,
        waypoints,
    }
}

fn assert_at(sp: &Setpoint, wp: &Waypoint) -> Result<(), TestCaseError> {
    for i in 0..3 {
        prop_assert!(
            (sp.position[i] - wp.position[i]).abs() < 1e-6,
            "position {:?} vs goal {:?}",
            sp.position,
            wp.position
        );
    }
    let angle = (quat(&sp.orientation) * quat(&wp.orientation).inverse()).angle();
    prop_assert!(angle < 1e-6, "orientation off by {angle} rad");
    for i in 0..2 {
        prop_assert!((sp.fingers[i] - wp.fingers[i]).abs() < 1e-6);
    }
    prop_assert!(sp.linear_velocity.iter().all(|v| v.abs() < 1e-9));
    prop_assert!(sp.coordinate_velocity.iter().all(|v| v.abs() < 1e-9));
    Ok(())
}

/// Time the limits need to stop one DoF from (v0, a0), as an upper bound: first bring the
/// acceleration to 0 (velocity grows by at most a0²/2j), then the rest-to-rest stop from there.
fn stop_time_bound(v0: f64, a0: f64, a: f64, j: f64) -> f64 {
    a0.abs() / j + (v0.abs() + a0 * a0 / (2.0 * j)) / a + a / j
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// A random goal, preempted mid-motion by another random goal: the stream stays within the
    /// limits and the workspace and ends at the goal that was accepted last.
    #[test]
    fn preempted_goal_sequences_stay_in_limits_and_arrive(
        first in prop::collection::vec(waypoint(), 1..4),
        second in prop::collection::vec(waypoint(), 1..4),
        preempt_after in 1usize..2500,
    ) {
        let config = TrajectoryConfig::default();
        let mut g = MotionGenerator::new(config, &start()).expect("generator");
        let mut stream = Vec::with_capacity(20_000);
        let mut now = 0.0;
        run(&mut g, &mut now, 3, false, &mut stream);
        g.set_goal(&goal(1, now, &first), now).expect("first goal from rest");
        let p = run(&mut g, &mut now, preempt_after, true, &mut stream);
        let mut last = first.last().copied().expect("non-empty");
        match g.set_goal(&goal(2, now, &second), now) {
            Ok(()) => last = *second.last().expect("non-empty"),
            // Refusing is allowed only for a moving state that would overshoot.
            Err(GoalError::Unplannable { index: 0, .. }) => prop_assert_eq!(p.state, MotionState::Moving),
            Err(e) => prop_assert!(false, "second goal refused: {e}"),
        }
        let p = run(&mut g, &mut now, 200_000, true, &mut stream);
        prop_assert_eq!(p.state, MotionState::Done);
        if let Err(e) = check_stream(&config, &stream) {
            prop_assert!(false, "{}", e);
        }
        let end = *stream.last().expect("stream");
        assert_at(&end, &last)?;
        // Holding afterwards: nothing moves.
        let mut hold = Vec::new();
        run(&mut g, &mut now, 5, false, &mut hold);
        prop_assert!(hold.iter().all(|s| s.coordinates == end.coordinates));
    }

    /// A brake at a random moment of a random goal stops within the time the limits allow,
    /// without a limit or workspace violation, and then holds still.
    #[test]
    fn brake_from_random_state_stops_in_time(
        waypoints in prop::collection::vec(waypoint(), 1..3),
        brake_after in 1usize..3000,
    ) {
        let config = TrajectoryConfig::default();
        let mut g = MotionGenerator::new(config, &start()).expect("generator");
        let mut stream = Vec::with_capacity(20_000);
        let mut now = 0.0;
        run(&mut g, &mut now, 3, false, &mut stream);
        g.set_goal(&goal(1, now, &waypoints), now).expect("goal");
        let p = run(&mut g, &mut now, brake_after, true, &mut stream);
        prop_assume!(p.state == MotionState::Moving);
        let at_brake = *stream.last().expect("stream");
        g.brake(BrakeReason::RobotStateLost);
        prop_assert!(g.set_goal(&goal(2, now, &waypoints), now).is_err(), "goal accepted while braking");
        let before = stream.len();
        let p = run(&mut g, &mut now, 20_000, true, &mut stream);
        prop_assert_eq!(p.state, MotionState::Stopped(BrakeReason::RobotStateLost));
        let cycles = stream.len() - before;
        let limits = [config.linear, config.linear, config.linear, config.angular,
                      config.angular, config.angular, config.finger, config.finger];
        let bound = (0..8)
            .map(|i| stop_time_bound(at_brake.coordinate_velocity[i],
                                     at_brake.coordinate_acceleration[i],
                                     limits[i].max_acceleration, limits[i].max_jerk))
            .fold(0.0, f64::max);
        let took = cycles as f64 * config.cycle_time;
        prop_assert!(took <= bound + config.cycle_time + 1e-9, "stop took {took} s, bound {bound} s");
        if let Err(e) = check_stream(&config, &stream) {
            prop_assert!(false, "{}", e);
        }
        let end = *stream.last().expect("stream");
        prop_assert!(end.coordinate_velocity.iter().all(|v| *v == 0.0));
        let mut hold = Vec::new();
        run(&mut g, &mut now, 5, false, &mut hold);
        prop_assert!(hold.iter().all(|s| s.coordinates == end.coordinates));
    }
}

/// Brake from full speed: a long x move at cruise velocity stops in v/a + a/j (the time-optimal
/// stop, 0.3 s with the defaults), over v²/2a + v·a/2j (0.15 m).
#[test]
fn brake_from_full_speed_is_time_optimal() {
    let config = TrajectoryConfig::default();
    let start = GripperPose {
        position: [-0.9, 0.0, 0.7],
        ..start()
    };
    let mut g = MotionGenerator::new(config, &start).expect("generator");
    let wp = [Waypoint {
        position: [0.9, 0.0, 0.7],
        ..Waypoint::default()
    }];
    let mut stream = Vec::new();
    let mut now = 0.0;
    run(&mut g, &mut now, 2, false, &mut stream);
    g.set_goal(&goal(1, now, &wp), now).expect("goal");
    let (v, a, j) = (
        config.linear.max_velocity,
        config.linear.max_acceleration,
        config.linear.max_jerk,
    );
    // Cruise is reached after v/a + a/j = 0.3 s; brake a little later.
    run(&mut g, &mut now, 500, false, &mut stream);
    let at = *stream.last().expect("stream");
    assert!(
        (at.linear_velocity[0] - v).abs() < 1e-9,
        "{:?}",
        at.linear_velocity
    );
    g.brake(BrakeReason::DeadlineMissed);
    let before = stream.len();
    let p = run(&mut g, &mut now, 5000, true, &mut stream);
    assert_eq!(p.state, MotionState::Stopped(BrakeReason::DeadlineMissed));
    let took = (stream.len() - before) as f64 * config.cycle_time;
    let optimal = v / a + a / j;
    assert!(
        (took - optimal).abs() <= config.cycle_time + 1e-9,
        "took {took} s, optimal {optimal} s"
    );
    let end = stream.last().expect("stream");
    let distance = end.position[0] - at.position[0];
    let expected = v * v / (2.0 * a) + v * a / (2.0 * j);
    assert!(
        (distance - expected).abs() < 1e-6,
        "{distance} vs {expected}"
    );
    check_stream(&config, &stream).expect("limits");
}

/// A slow goal preempting a fast motion near the wall would overshoot the workspace with the
/// scaled acceleration; the generator slows down with the full limits instead and stays inside.
#[test]
fn slow_preemption_near_the_wall_stays_inside() {
    let config = TrajectoryConfig::default();
    let start = GripperPose {
        position: [-0.9, 0.0, 0.7],
        ..start()
    };
    let mut g = MotionGenerator::new(config, &start).expect("generator");
    let fast = [Waypoint {
        position: [1.0, 0.0, 0.7],
        ..Waypoint::default()
    }];
    let slow = [Waypoint {
        position: [0.95, 0.0, 0.7],
        speed_scaling: 0.1,
        ..Waypoint::default()
    }];
    let mut stream = Vec::new();
    let mut now = 0.0;
    run(&mut g, &mut now, 2, false, &mut stream);
    g.set_goal(&goal(1, now, &fast), now).expect("goal");
    // Run until x > 0.7 at full speed.
    while stream.last().is_none_or(|s| s.position[0] < 0.7) {
        run(&mut g, &mut now, 1, false, &mut stream);
    }
    g.set_goal(&goal(2, now, &slow), now)
        .expect("slow goal accepted");
    let p = run(&mut g, &mut now, 200_000, true, &mut stream);
    assert_eq!(p.state, MotionState::Done);
    check_stream(&config, &stream).expect("limits and workspace");
    assert!((stream.last().expect("stream").position[0] - 0.95).abs() < 1e-6);
}

/// Fingers driven to the ends of their range (closing on nothing, opening fully), from
/// openings and speeds all over, and braked on the way: every published opening lies inside
/// the range, with no slack. Ruckig lands within float rounding of a target at the edge
/// (−1.8e-9 m was seen in the fault table); the generator clamps what it publishes.
#[test]
fn fingers_at_the_ends_of_their_range_never_publish_an_opening_outside_it() {
    let config = TrajectoryConfig::default();
    let range = config.finger_range;
    let mut outside = Vec::new();
    let mut published = 0;
    for case in 0..200u32 {
        let mut g = MotionGenerator::new(config, &start()).expect("generator");
        let mut stream = Vec::new();
        let mut now = 0.0;
        let from = 0.001 + 0.038 * f64::from(case % 20) / 19.0;
        let speed = 0.3 + 0.7 * f64::from(case / 20) / 9.0;
        let mut wp = Waypoint {
            position: [0.0, 0.0, 0.7],
            orientation: [0.0, 0.0, 0.0, 1.0],
            fingers: [from, 0.04 - from],
            speed_scaling: 1.0,
            stop_on_contact: false,
        };
        g.set_goal(&goal(1, now, &[wp]), now).expect("to the start");
        run(&mut g, &mut now, 20_000, true, &mut stream);
        wp.fingers = [range.min, range.max];
        wp.speed_scaling = speed;
        g.set_goal(&goal(2, now, &[wp]), now).expect("to the ends");
        if case % 2 == 1 {
            // Braked shortly before arriving: the stop must not carry a finger past its end.
            run(
                &mut g,
                &mut now,
                40 + (case as usize % 7) * 10,
                true,
                &mut stream,
            );
            g.brake(BrakeReason::RobotStateLost);
        }
        run(&mut g, &mut now, 20_000, true, &mut stream);
        for sp in &stream {
            published += 1;
            if sp.fingers.iter().any(|&f| f < range.min || f > range.max) {
                outside.push((case, sp.fingers));
            }
        }
    }
    assert!(
        outside.is_empty(),
        "{} of {published} setpoints outside the range, e.g. {:?}",
        outside.len(),
        &outside[..outside.len().min(3)]
    );
}

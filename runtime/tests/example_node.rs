//! The example node (`examples/minimal_node.rs`) runs: its code is compiled into this test and
//! driven over real shared memory, as a user who copies it would run it.

#[allow(dead_code)]
#[path = "../examples/minimal_node.rs"]
mod minimal_node;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use minimal_node::{HoldReport, HoldSettings};
use parta_runtime::{NodeSettings, Runtime, now_ns};
use parta_schemas::topics::{HealthTopic, RobotSetpointTopic, RobotStateTopic};
use parta_schemas::{GraphClock, HealthKind, PlainHeader, Pose, RobotState, name_from_wire};

#[test]
fn the_example_node_holds_each_measured_pose_and_counts_what_it_drops() {
    let namespace = format!("parta-test/example-node-{}", std::process::id());
    let settings = HoldSettings {
        deadline_ms: 1000.0,
        report_every_s: 0.05,
    };
    let stop = AtomicBool::new(false);
    let driver = Runtime::builder("driver")
        .namespace(&namespace)
        .create()
        .expect("runtime");
    let mut states = driver.publisher::<RobotStateTopic>().create().expect("pub");
    let setpoints = driver
        .subscriber::<RobotSetpointTopic>()
        .create()
        .expect("sub");
    let health = driver.subscriber::<HealthTopic>().create().expect("sub");

    // Health reports as they come (its queue is short; the node beats every 50 ms).
    let mut kinds = Vec::new();
    let drain_health = |kinds: &mut Vec<u8>| {
        while let Ok(Some(h)) = health.receive() {
            let h = h.payload()[0];
            assert_eq!(name_from_wire(&h.node), Ok("hold"));
            assert_eq!(h.clock, GraphClock::Lockstep as u8, "the clock it runs on");
            kinds.push(h.kind);
        }
    };
    let report: HoldReport = std::thread::scope(|scope| {
        let node = scope.spawn(|| {
            let rt = Runtime::builder("hold")
                .namespace(&namespace)
                .clock(GraphClock::Lockstep)
                .create()
                .expect("node runtime");
            minimal_node::run(&rt, &settings, Some(&stop)).expect("the node runs")
        });
        // The node subscribes once it is up; then every state is answered.
        let until = Instant::now() + Duration::from_secs(10);
        let mut held = Vec::new();
        let mut sent = 0u32;
        let mut next_send = Instant::now();
        while held.len() < 3 {
            assert!(Instant::now() < until, "no setpoints: held {held:?}");
            if Instant::now() >= next_send && sent < 50 {
                let position = [0.1 * f64::from(sent), 0.2, 0.3];
                let state = RobotState {
                    pose: Pose {
                        position,
                        ..Pose::IDENTITY
                    },
                    finger_positions: [0.01, 0.02],
                    driver_time_ns: u64::from(sent),
                    ..RobotState::default()
                };
                states
                    .publish_copy(PlainHeader::default(), &[state], now_ns())
                    .expect("send");
                sent += 1;
                next_send = Instant::now() + Duration::from_millis(20);
            }
            while let Ok(Some(s)) = setpoints.receive() {
                held.push(s.payload()[0]);
            }
            drain_health(&mut kinds);
            std::thread::sleep(Duration::from_millis(1));
        }
        for hold in &held {
            // Each setpoint is a state's pose, fingers as measured, at rest.
            let i = (hold.pose.position[0] / 0.1).round();
            assert!((hold.pose.position[0] - 0.1 * i).abs() < 1e-12, "{hold:?}");
            assert_eq!(hold.pose.position[1..], [0.2, 0.3]);
            assert_eq!(hold.finger_positions, [0.01, 0.02]);
            assert_eq!(hold.linear_velocity, [0.0; 3]);
        }
        // A state with a NaN pose: dropped and counted, never held.
        let broken = RobotState {
            pose: Pose {
                position: [f64::NAN, 0.0, 0.0],
                ..Pose::IDENTITY
            },
            ..RobotState::default()
        };
        states
            .publish_copy(PlainHeader::default(), &[broken], now_ns())
            .expect("send");
        for _ in 0..20 {
            std::thread::sleep(Duration::from_millis(10));
            drain_health(&mut kinds);
        }
        while let Ok(Some(s)) = setpoints.receive() {
            assert!(
                s.payload()[0].pose.position[0].is_finite(),
                "a NaN was held"
            );
        }
        stop.store(true, Ordering::Relaxed);
        node.join().expect("node thread")
    });
    assert!(
        report.states >= 3 && report.setpoints == report.states,
        "{report:?}"
    );
    assert_eq!(report.invalid, 1, "{report:?}");
    assert_eq!((report.deadline_misses, report.send_failures), (0, 0));

    // On health: the node announced itself with its clock, counted the invalid state, and
    // beat on its report interval.
    drain_health(&mut kinds);
    assert!(
        kinds.contains(&(HealthKind::InvalidMessage as u8)),
        "{kinds:?}"
    );
    assert!(kinds.contains(&(HealthKind::Heartbeat as u8)), "{kinds:?}");
}

#[test]
fn the_example_node_refuses_settings_that_cannot_work() {
    let bad = HoldSettings {
        deadline_ms: 0.0,
        ..HoldSettings::default()
    };
    let e = bad.check().expect_err("zero deadline");
    assert!(e.contains("deadline_ms"), "{e}");
    assert!(HoldSettings::default().check().is_ok());
}

//! Launched graphs with the sim: clouds from sim + sensor at the camera rate with true labels,
//! and the trajectory process bringing the simulated gripper to a goal.

use std::path::Path;
use std::time::{Duration, Instant};

use parta_e2e::{Launch, unique_namespace, workspace_root};
use parta_runtime::launch::LaunchFile;
use parta_runtime::{Runtime, now_ns};
use parta_schemas::topics::{CloudTopic, MotionGoalTopic, MotionStatusTopic, RobotStateTopic};
use parta_schemas::{MotionGoalHeader, MotionState, Pose as WirePose, Waypoint};
use parta_sim::{Scene, SimSettings, pose_from_wire};
use parta_world::{DepthFrame, Rotation, Vector};

/// Each test launches several processes; on a 2-core machine they must not overlap.
static ONE_GRAPH_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_graph_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The sim node's settings as the launch file gives them.
fn sim_settings(file: &str) -> SimSettings {
    let graph = LaunchFile::load(&workspace_root().join(file)).expect("launch file");
    let node = graph
        .nodes
        .iter()
        .find(|n| n.name == "sim")
        .expect("a sim node");
    node.settings.clone().try_into().expect("sim settings")
}

#[test]
fn sim_sensor_clouds_arrive_at_the_camera_rate_with_the_labels_of_the_surfaces_hit() {
    let _serial = one_graph_at_a_time();
    let file = "launch/sim-sensor.toml";
    let settings = sim_settings(file);
    let namespace = unique_namespace("sim-sensor");
    let rt = Runtime::builder("cloud-check")
        .namespace(&namespace)
        .create()
        .expect("runtime");
    let clouds = rt.subscriber::<CloudTopic>().create().expect("subscriber");
    let mut launch = Launch::start(Path::new(file), &namespace);

    // The scene the sim process renders, rebuilt here from the same settings.
    let scene = Scene::build(&settings).expect("scene");
    let mut truth = DepthFrame::new(&scene.camera.intrinsics);
    scene.camera.render(&scene.world, &mut truth);
    let camera_from_world = scene.camera.pose.inverse();

    let deadline = Instant::now() + Duration::from_secs(30);
    let mut first = None;
    let mut count = 0u32;
    let (mut labelled, mut matching) = (0usize, 0usize);
    while count < 25 {
        assert!(
            Instant::now() < deadline,
            "only {count} clouds:\n{}",
            launch.transcript()
        );
        let Some(cloud) = clouds.receive().expect("receive") else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        first.get_or_insert_with(Instant::now);
        count += 1;
        let header = cloud.header();
        assert_eq!(header.point_count, 2048);
        // The sensor's two subscribers connect one after the other: a frame or two at start-up
        // may reach it without labels. After that every cloud carries them.
        if count > 2 {
            assert_eq!(header.has_labels, 1, "cloud {count} without labels");
        }
        let pose = pose_from_wire(&header.world_from_camera);
        assert!(
            (pose.translation - scene.camera.pose.translation).length() < 1e-4,
            "same camera"
        );
        for point in cloud.payload() {
            assert!(point.position[2] > 0.004, "the floor is cropped");
            if point.label == 0 {
                continue;
            }
            labelled += 1;
            let p = camera_from_world.transform_point(Vector::from_array(point.position));
            let Some((u, v)) = scene.camera.intrinsics.project(p) else {
                continue;
            };
            if let Some((_, label)) = truth.at(u.round() as u32, v.round() as u32)
                && label == point.label
            {
                matching += 1;
            }
        }
    }
    let elapsed = first.expect("clouds").elapsed().as_secs_f64();
    let rate = (count - 1) as f64 / elapsed;
    assert!(
        rate > 0.7 * settings.camera_hz,
        "{rate:.1} clouds/s at a {} Hz camera",
        settings.camera_hz
    );
    assert!(
        labelled > 25 * 1000,
        "most points lie on labelled parts: {labelled}"
    );
    let agreement = matching as f64 / labelled as f64;
    assert!(
        agreement > 0.97,
        "labels agree with an independent render on {:.1} %",
        agreement * 100.0
    );

    launch.signal(libc::SIGINT);
    assert_eq!(
        launch.finish(Duration::from_secs(15)),
        Some(0),
        "{}",
        launch.transcript()
    );
}

#[test]
fn trajectory_brings_the_simulated_gripper_to_its_goal() {
    let _serial = one_graph_at_a_time();
    let namespace = unique_namespace("sim-trajectory");
    let rt = Runtime::builder("goal-sender")
        .namespace(&namespace)
        .create()
        .expect("runtime");
    let states = rt
        .subscriber::<RobotStateTopic>()
        .create()
        .expect("subscriber");
    let status = rt
        .subscriber::<MotionStatusTopic>()
        .create()
        .expect("subscriber");
    let mut goals = rt
        .publisher::<MotionGoalTopic>()
        .create()
        .expect("publisher");
    let mut launch = Launch::start(Path::new("launch/sim-trajectory.toml"), &namespace);

    let latest_state = |timeout: Duration| {
        let until = Instant::now() + timeout;
        let mut last = None;
        while Instant::now() < until {
            while let Some(s) = states.receive().expect("receive") {
                last = Some(s.payload()[0]);
            }
            if last.is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        last
    };
    let start = latest_state(Duration::from_secs(20)).expect("robot/state from the sim");
    // Let the trajectory process connect and initialise from the state stream.
    std::thread::sleep(Duration::from_millis(500));

    let start_pose = pose_from_wire(&start.pose);
    let target_rotation = Rotation::from_axis_angle(Vector::Z, 0.35) * start_pose.rotation;
    let target_position = start_pose.translation + Vector::new(-0.3, 0.15, -0.2);
    let target = WirePose {
        position: target_position.to_array().map(f64::from),
        orientation: target_rotation.to_array().map(f64::from),
    };
    let waypoint = Waypoint {
        pose: target,
        finger_targets: [0.02, 0.02],
        speed_scale: 0.8,
        ..Default::default()
    };
    let header = MotionGoalHeader {
        goal_id: 42,
        ..Default::default()
    };
    goals
        .publish_copy(header, &[waypoint], now_ns())
        .expect("goal");

    let until = Instant::now() + Duration::from_secs(20);
    let mut done = false;
    while !done {
        assert!(
            Instant::now() < until,
            "goal not done:\n{}",
            launch.transcript()
        );
        while let Some(s) = status.receive().expect("receive") {
            let s = s.payload()[0];
            if s.goal_id == 42 {
                let state = MotionState::try_from(s.state).expect("known state");
                assert!(
                    matches!(state, MotionState::Running | MotionState::Done),
                    "goal ended {state:?} (reason {}):\n{}",
                    s.reason,
                    launch.transcript()
                );
                done |= state == MotionState::Done;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // The palm follows its setpoint through a spring: give it a moment to settle.
    std::thread::sleep(Duration::from_millis(700));
    while states.receive().expect("drain").is_some() {}
    let reached = latest_state(Duration::from_secs(2)).expect("state after the goal");
    let pose = pose_from_wire(&reached.pose);
    let position_error = (pose.translation - target_position).length();
    let angle_error = pose.rotation.angle_between(target_rotation).to_degrees();
    println!(
        "reached the goal within {:.3} mm and {angle_error:.4}°",
        position_error * 1e3
    );
    assert!(
        position_error < 1e-3,
        "position error {:.2} mm",
        position_error * 1e3
    );
    assert!(angle_error < 0.5, "orientation error {angle_error:.3}°");
    for finger in reached.finger_positions {
        assert!((finger - 0.02).abs() < 2e-3, "finger at {finger:.4} m");
    }

    launch.signal(libc::SIGINT);
    assert_eq!(
        launch.finish(Duration::from_secs(15)),
        Some(0),
        "{}",
        launch.transcript()
    );
}

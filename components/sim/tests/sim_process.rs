//! The `parta-sim` process, driven through the graph's services as any peer would drive it:
//! a scripted grasp-and-pull opens a drawer in lockstep, two lockstep runs give identical
//! object-state streams, and in realtime frames and states flow at their rates.

use std::process::{Child, Command};
use std::time::{Duration, Instant};

use parta_runtime::{Runtime, now_ns};
use parta_schemas::GraphClock;
use parta_schemas::topics::{
    DepthTopic, LabelTopic, ObjectStateTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{PartClass, PlainHeader, RobotSetpoint};
use parta_sim::{Scene, SimSettings, pose_to_wire};
use parta_world::{
    Category, Generator, GeneratorConfig, JointKind, ObjectSpec, Pose, Rotation, Split, Vector,
};
use rapier3d::math::Mat3;

struct SimProcess(Child);

impl SimProcess {
    fn start(namespace: &str, settings: &SimSettings, clock: GraphClock) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_parta-sim"))
            .env("PARTA_NAMESPACE", namespace)
            .env("PARTA_NODE_NAME", "sim")
            .env(parta_schemas::names::CLOCK_ENV, clock.as_str())
            .env(
                "PARTA_SETTINGS",
                toml::to_string(settings).expect("settings as TOML"),
            )
            .env("RUST_LOG", "warn")
            .spawn()
            .expect("starting parta-sim");
        SimProcess(child)
    }

    fn stop(mut self) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.0.try_wait().expect("wait") {
                assert!(status.success(), "parta-sim exited with {status}");
                return;
            }
            assert!(Instant::now() < until, "parta-sim did not stop on SIGTERM");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for SimProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A train-split storage object with a drawer that has a bar handle, saved as a spec file.
fn drawer_object() -> (std::path::PathBuf, ObjectSpec) {
    let generator = Generator::new(GeneratorConfig::default()).expect("generator");
    let spec = (0..200)
        .map(|seed| generator.generate(Category::StorageFurniture, Split::Train, seed))
        .find(|spec| {
            let world = parta_world::World::from_spec(spec, Default::default()).expect("world");
            world.annotations().iter().any(|a| {
                a.class == PartClass::LineFixedHandle
                    && world
                        .link_joint(a.link)
                        .is_some_and(|j| j.kind == JointKind::Prismatic)
            })
        })
        .expect("some seed has a drawer with a bar handle");
    let path = std::env::temp_dir().join(format!("parta-sim-test-{}.json", std::process::id()));
    spec.save(&path).expect("saving spec");
    (path, spec)
}

fn lockstep_settings(spec_file: &std::path::Path) -> SimSettings {
    let mut settings = SimSettings {
        seed: 3,
        camera_hz: 10.0,
        ..Default::default()
    };
    settings.object.spec_file = Some(spec_file.to_owned());
    settings.camera.width = 160;
    settings.camera.height = 120;
    settings
}

/// Gripper waypoints (pose, finger width) of a grasp-and-pull on the drawer's bar handle, one
/// per physics step.
fn pull_script(settings: &SimSettings) -> (Vec<(Pose, f32)>, u16, f64) {
    let scene = Scene::build(settings).expect("scene");
    let world = &scene.world;
    let handle = world
        .annotations()
        .iter()
        .find(|a| {
            a.class == PartClass::LineFixedHandle
                && world
                    .link_joint(a.link)
                    .is_some_and(|j| j.kind == JointKind::Prismatic)
        })
        .expect("drawer handle");
    let joint = world.link_joint(handle.link).expect("joint");
    let (frame, _) = world.part_frame_world(handle.id).expect("handle frame");
    let out = frame.rotation * Vector::X;
    let across = frame.rotation * Vector::Y;
    let approach = -out;
    let x = across.cross(approach);
    let rotation = Rotation::from_mat3(&Mat3::from_cols(x, across, approach));
    let grasp = Pose::from_parts(frame.translation, rotation);
    let pre = Pose::from_parts(frame.translation + 0.12 * out, rotation);
    let start = world.gripper_state().pose;
    let axis = Vector::from_array(joint.axis);
    let pulled = Pose::from_parts(grasp.translation + 0.27 * axis, rotation);
    let dt = world.config().dt;

    let mut script = Vec::new();
    let mut segment = |a: Pose, b: Pose, width: f32, seconds: f32| {
        let n = (seconds / dt).ceil() as usize;
        for i in 1..=n {
            let t = i as f32 / n as f32;
            let pose = Pose::from_parts(
                a.translation.lerp(b.translation, t),
                a.rotation.slerp(b.rotation, t),
            );
            script.push((pose, width));
        }
    };
    segment(start, pre, 0.08, 1.0);
    segment(pre, grasp, 0.08, 0.5);
    segment(grasp, grasp, 0.0, 0.4);
    segment(grasp, pulled, 0.0, 1.5);
    segment(pulled, pulled, 0.0, 0.2);
    let owner = world
        .annotations()
        .iter()
        .find(|a| a.link == handle.link && a.class == PartClass::SliderDrawer)
        .map(|a| a.id)
        .unwrap_or(handle.id);
    (script, owner, joint.limits[1] as f64)
}

/// Drives a lockstep sim through `script`, one setpoint per robot/state; returns the object
/// state stream as (part id, position bits) per step, and the final position of `part`.
fn drive_lockstep(
    namespace: &str,
    settings: &SimSettings,
    script: &[(Pose, f32)],
    part: u16,
) -> (Vec<Vec<(u16, u64)>>, f64) {
    let rt = Runtime::builder("driver")
        .namespace(namespace)
        .create()
        .expect("runtime");
    let states = rt.subscriber::<RobotStateTopic>().create().expect("sub");
    let objects = rt.subscriber::<ObjectStateTopic>().create().expect("sub");
    let frames = rt.subscriber::<DepthTopic>().create().expect("sub");
    let mut setpoints = rt.publisher::<RobotSetpointTopic>().create().expect("pub");
    let sim = SimProcess::start(namespace, settings, GraphClock::Lockstep);

    let wait_state = |after_ns: Option<u64>| -> u64 {
        let until = Instant::now() + Duration::from_secs(10);
        loop {
            while let Some(s) = states.receive().expect("state") {
                let t = s.payload()[0].driver_time_ns;
                if after_ns.is_none_or(|a| t > a) {
                    return t;
                }
            }
            assert!(Instant::now() < until, "no robot/state from the sim");
            std::thread::sleep(Duration::from_micros(50));
        }
    };
    let mut time = wait_state(None);
    let mut stream = Vec::new();
    let mut last_position = 0.0;
    let mut frame_count = 0;
    for &(pose, width) in script {
        let half = width as f64 / 2.0;
        let setpoint = RobotSetpoint {
            pose: pose_to_wire(&pose),
            finger_positions: [half, half],
            ..Default::default()
        };
        setpoints
            .publish_copy(PlainHeader::default(), &[setpoint], now_ns())
            .expect("setpoint");
        time = wait_state(Some(time));
        while let Some(o) = objects.receive().expect("object state") {
            if o.header().sim_time_ns == 0 {
                continue;
            }
            let step: Vec<(u16, u64)> = o
                .payload()
                .iter()
                .map(|p| (p.part_id, p.position.to_bits()))
                .collect();
            if let Some(p) = o.payload().iter().find(|p| p.part_id == part) {
                last_position = p.position;
            }
            stream.push(step);
        }
        while frames.receive().expect("frame").is_some() {
            frame_count += 1;
        }
    }
    sim.stop();
    // 10 Hz camera over the script's simulated time, plus the first frame.
    let expected_frames = (script.len() as f64 / 24.0).floor() as usize;
    assert!(
        frame_count + 2 >= expected_frames,
        "{frame_count} frames for {} steps",
        script.len()
    );
    (stream, last_position)
}

#[test]
fn lockstep_pull_opens_the_drawer_and_repeats_bit_for_bit() {
    let (spec_file, _) = drawer_object();
    let settings = lockstep_settings(&spec_file);
    let (script, drawer, range) = pull_script(&settings);
    let ns = |run: u32| format!("parta-test/sim-lockstep-{run}-{}", std::process::id());

    let (first, opened) = drive_lockstep(&ns(1), &settings, &script, drawer);
    assert_eq!(first.len(), script.len(), "one object_state per step");
    assert!(
        opened > 0.5 * range,
        "drawer opened {opened:.3} m of {range:.3} m"
    );

    let (second, _) = drive_lockstep(&ns(2), &settings, &script, drawer);
    assert_eq!(
        first, second,
        "lockstep runs with one seed and script differ"
    );
    let _ = std::fs::remove_file(spec_file);
}

#[test]
fn realtime_publishes_frames_labels_and_states_at_their_rates() {
    let namespace = format!("parta-test/sim-realtime-{}", std::process::id());
    let mut settings = SimSettings::default();
    settings.camera.width = 160;
    settings.camera.height = 120;
    settings.camera_hz = 10.0;
    let rt = Runtime::builder("observer")
        .namespace(&namespace)
        .create()
        .expect("runtime");
    let states = rt.subscriber::<RobotStateTopic>().create().expect("sub");
    let frames = rt.subscriber::<DepthTopic>().create().expect("sub");
    let labels = rt.subscriber::<LabelTopic>().create().expect("sub");
    let sim = SimProcess::start(&namespace, &settings, GraphClock::Realtime);

    let start = Instant::now();
    let (mut state_count, mut frame_seqs, mut label_seqs) = (0u64, Vec::new(), Vec::new());
    let mut first_time = None;
    let mut last_time = 0;
    while start.elapsed() < Duration::from_secs(3) {
        while let Some(s) = states.receive().expect("state") {
            let t = s.payload()[0].driver_time_ns;
            first_time.get_or_insert(t);
            last_time = t;
            state_count += 1;
        }
        while let Some(f) = frames.receive().expect("frame") {
            assert_eq!(f.payload().len(), 160 * 120);
            assert!(
                f.payload().iter().any(|&d| d > 0.0),
                "the object is in view"
            );
            frame_seqs.push(f.header().message.sequence);
        }
        while let Some(l) = labels.receive().expect("labels") {
            assert!(l.payload().iter().any(|&id| id != 0), "labelled pixels");
            label_seqs.push(l.header().message.sequence);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    sim.stop();
    let simulated = (last_time - first_time.expect("states arrived")) as f64 * 1e-9;
    assert!(
        state_count > 400,
        "{state_count} robot states in 3 s at 240 Hz"
    );
    assert!(
        (1.5..3.5).contains(&simulated),
        "sim time advanced {simulated:.2} s in 3 s"
    );
    assert!(
        frame_seqs.len() >= 15,
        "{} frames in 3 s at 10 Hz",
        frame_seqs.len()
    );
    for seq in &frame_seqs {
        assert!(
            label_seqs.contains(seq),
            "no label frame for depth frame {seq}"
        );
    }
}

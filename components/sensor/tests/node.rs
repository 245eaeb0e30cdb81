//! (6) The node through the runtime, in one process under a unique namespace: a good frame
//! (with labels), a malformed one (all NaN) and another good one (without labels) on
//! camera/depth give two clouds with the right sequences and stamps, and the node keeps running.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use parta_runtime::{Runtime, now_ns};
use parta_schemas::topics::{CloudTopic, DepthTopic, HealthTopic, LabelTopic};
use parta_schemas::{
    DepthFrameHeader, HealthKind, LabelFrameHeader, MessageHeader, Topic, name_from_wire,
};
use parta_sensor::node::{NodeReport, SensorSettings, run};
use parta_sensor::synthetic::{Camera, Scene};

fn namespace(name: &str) -> String {
    format!("parta-test/sensor-{}-{}", name, std::process::id())
}

/// Waits until `topic`'s service in `rt`'s graph has at least one subscriber.
fn wait_for_subscriber<T: Topic>(rt: &Runtime) {
    let name = rt.service_name(T::NAME);
    let service_name = ServiceName::new(&name).expect("service name");
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let service = rt
            .node()
            .service_builder(&service_name)
            .publish_subscribe::<[T::Item]>()
            .user_header::<T::Header>()
            .open();
        if let Ok(service) = service
            && service.dynamic_config().number_of_subscribers() > 0
        {
            return;
        }
        assert!(Instant::now() < deadline, "nobody subscribed to {name}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn poll_until<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn publishes_clouds_for_good_frames_and_survives_a_bad_one() {
    let ns = namespace("roundtrip");
    let stop = Arc::new(AtomicBool::new(false));
    let node = {
        let (ns, stop) = (ns.clone(), stop.clone());
        std::thread::spawn(move || -> NodeReport {
            let rt = Runtime::builder("sensor")
                .namespace(&ns)
                .settings("points = 512\nreport_every_s = 0.05\n")
                .create()
                .expect("node runtime");
            let settings: SensorSettings = rt.settings().expect("settings");
            assert_eq!(settings.points, 512);
            run(&rt, &settings, Some(&stop)).expect("node runs")
        })
    };

    let rt = Runtime::builder("driver")
        .namespace(&ns)
        .create()
        .expect("runtime");
    let camera = Camera::looking_at([1.6, -0.9, 1.4], [0.0, 0.0, 0.45], 160, 120, 60.0);
    let scene = Scene::default()
        .with_floor(9)
        .with_box([-0.3, -0.4, 0.0], [0.3, 0.4, 0.9], 1);
    let (mut depth, mut labels) = (Vec::new(), Vec::new());
    scene.render(&camera, &mut depth, &mut labels);
    let pixels = depth.len();
    let mut depth_pub = rt
        .publisher::<DepthTopic>()
        .max_len(pixels)
        .create()
        .expect("depth publisher");
    let mut label_pub = rt
        .publisher::<LabelTopic>()
        .max_len(pixels)
        .create()
        .expect("label publisher");
    let clouds = rt.subscriber::<CloudTopic>().create().expect("cloud sub");
    let health = rt.subscriber::<HealthTopic>().create().expect("health sub");
    wait_for_subscriber::<DepthTopic>(&rt);
    wait_for_subscriber::<LabelTopic>(&rt);

    let header: DepthFrameHeader = camera.header(0, 0);
    let label_header = LabelFrameHeader {
        message: MessageHeader::default(),
        width: camera.width,
        height: camera.height,
    };
    let origin = |sequence: u64| 1_000_000 + sequence * 33_000_000;

    // Frame 0, with labels published first (the driver contract).
    label_pub
        .publish_copy(label_header, &labels, origin(0))
        .expect("labels 0");
    depth_pub
        .publish_copy(header, &depth, origin(0))
        .expect("depth 0");
    let first = poll_until("cloud 0", || clouds.receive().expect("receive"));
    let h = *first.header();
    assert_eq!(h.frame_sequence, 0);
    assert_eq!(h.message.origin_stamp_ns, origin(0));
    assert_eq!(h.point_count, 512);
    assert_eq!(h.has_labels, 1);
    assert_eq!(h.world_from_camera, camera.world_from_camera);
    assert_eq!(first.payload().len(), 512);
    assert!(first.payload().iter().all(|p| p.label == 1));
    assert!(first.payload().iter().all(|p| p.position[2] >= 0.005));
    drop(first);

    // Frame 1: schema-valid but all NaN. The node reports it on `health` and publishes nothing.
    let nan = vec![f32::NAN; pixels];
    label_pub
        .publish_copy(label_header, &labels, origin(1))
        .expect("labels 1");
    depth_pub
        .publish_copy(header, &nan, origin(1))
        .expect("depth 1");
    poll_until("the invalid-message report", || {
        while let Ok(Some(report)) = health.receive() {
            let r = report.payload()[0];
            if r.kind == HealthKind::InvalidMessage as u8 {
                assert_eq!(name_from_wire(&r.subject).expect("utf-8"), DepthTopic::NAME);
                assert_eq!(r.invalid_messages, 1);
                return Some(());
            }
        }
        None
    });

    // Frame 2, without labels.
    depth_pub
        .publish_copy(header, &depth, origin(2))
        .expect("depth 2");
    let second = poll_until("cloud 2", || clouds.receive().expect("receive"));
    let h = *second.header();
    assert_eq!(h.frame_sequence, 2);
    assert_eq!(h.message.origin_stamp_ns, origin(2));
    assert_eq!(
        h.message.sequence, 1,
        "the second cloud this node published"
    );
    assert_eq!(h.has_labels, 0);
    assert!(second.payload().iter().all(|p| p.label == 0));
    assert!(h.message.publish_stamp_ns <= now_ns());
    drop(second);

    assert!(!node.is_finished(), "the node kept running");
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        clouds.receive().expect("receive").is_none(),
        "no cloud for the bad frame"
    );
    stop.store(true, Ordering::Relaxed);
    let report = node.join().expect("node thread");
    println!("{report}");
    assert_eq!(report.frames, 3);
    assert_eq!(report.clouds, 2);
    assert_eq!(report.labelled_clouds, 1);
    assert_eq!(report.dropped, 1);
    assert_eq!(report.counts.send_failures, 0);
    assert_eq!(report.counts.compute.count, 2);
}

#[test]
fn unknown_settings_are_refused() {
    let rt = Runtime::builder("sensor-settings")
        .namespace(&namespace("settings"))
        .settings("pionts = 512\n")
        .create()
        .expect("runtime");
    let err = rt.settings::<SensorSettings>().expect_err("misspelled key");
    assert!(err.to_string().contains("pionts"), "{err}");
    let rt = Runtime::builder("sensor-settings")
        .namespace(&namespace("settings-ok"))
        .settings("voxel_size_m = 0.01\nworkspace_min_m = [-1.0, -1.0, 0.01]\n")
        .create()
        .expect("runtime");
    let s: SensorSettings = rt.settings().expect("settings");
    assert_eq!(s.voxel_size_m, 0.01);
    assert_eq!(s.workspace_min_m, [-1.0, -1.0, 0.01]);
    assert_eq!(s.points, SensorSettings::default().points);
}

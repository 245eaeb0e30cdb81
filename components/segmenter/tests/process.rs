//! The `parta-segmenter` binary as a child process under a unique namespace, with tiny random
//! weights; the test plays the sensor (publishes `perception/cloud`) and reads
//! `perception/parts` and `health`. Tests run one at a time (2 shared cores).

mod common;

use std::sync::Mutex;
use std::time::Duration;

use common::*;
use parta_runtime::{Publisher, Runtime, Subscriber};
use parta_schemas::topics::{CloudTopic, HealthTopic, PartsTopic};
use parta_schemas::{CloudHeader, CloudPoint, HealthKind, PointPart, Pose, Topic, name_from_wire};
use parta_segmenter::node::NodeReport;

static SERIAL: Mutex<()> = Mutex::new(());
const EXE: &str = env!("CARGO_BIN_EXE_parta-segmenter");
const WAIT: Duration = Duration::from_secs(30);

fn namespace(name: &str) -> String {
    format!("parta-test/seg-{}-{}", name, std::process::id())
}

struct Sensor {
    clouds: Publisher<CloudTopic>,
    parts: Subscriber<PartsTopic>,
    health: Subscriber<HealthTopic>,
    rt: Runtime,
}

impl Sensor {
    fn new(ns: &str) -> Self {
        let rt = Runtime::builder("fake-sensor")
            .namespace(ns)
            .create()
            .expect("runtime");
        Self {
            clouds: rt.publisher().max_len(8192).create().expect("cloud pub"),
            parts: rt.subscriber().create().expect("parts sub"),
            health: rt.subscriber().create().expect("health sub"),
            rt,
        }
    }

    /// Publishes a cloud; returns the sequence it carries.
    fn publish(&mut self, points: &[CloudPoint], origin: u64, driver_time_ns: u64) -> u64 {
        self.publish_seen_from(points, origin, driver_time_ns, Pose::IDENTITY)
    }

    /// [`Self::publish`] of a cloud seen by a camera at `world_from_camera`.
    fn publish_seen_from(
        &mut self,
        points: &[CloudPoint],
        origin: u64,
        driver_time_ns: u64,
        world_from_camera: Pose,
    ) -> u64 {
        let sequence = self.clouds.next_sequence();
        let header = CloudHeader {
            frame_sequence: 1000 + sequence,
            point_count: points.len() as u32,
            has_labels: points.iter().any(|p| p.label != 0) as u32,
            world_from_camera,
            driver_time_ns,
            ..CloudHeader::default()
        };
        self.clouds
            .publish_copy(header, points, origin)
            .expect("publish cloud");
        sequence
    }

    fn health_report(&self, kind: HealthKind) -> Option<parta_schemas::HealthReport> {
        while let Ok(Some(report)) = self.health.receive() {
            let r = report.payload()[0];
            if r.kind == kind as u8 {
                return Some(r);
            }
        }
        None
    }
}

fn start(dir: &TempDir, ns: &str, extra: &str) -> (NodeProcess, Sensor) {
    start_with(dir, ns, extra, tiny_weights(dir, 7))
}

fn start_with(
    dir: &TempDir,
    ns: &str,
    extra: &str,
    weights: std::path::PathBuf,
) -> (NodeProcess, Sensor) {
    let mut node = start_perception_node(EXE, dir, ns, "segmenter", extra, &weights);
    let sensor = Sensor::new(ns);
    wait_for_subscribers::<CloudTopic>(&sensor.rt, 1, &mut node);
    (node, sensor)
}

#[test]
fn parts_carry_the_clouds_stamps_and_validate() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("seg-roundtrip");
    let ns = namespace("roundtrip");
    let (mut node, mut sensor) = start(&dir, &ns, "");

    // Two clouds, so cloud_sequence is not trivially 0 and the frame sequence (1000+) differs.
    let mut seen = Vec::new();
    for (k, n) in [(0u64, 512usize), (1, 700)] {
        let cloud = front_cloud(n, false, k);
        let (origin, driver) = (5_000_000 + k * 33_000_000, 77_000 + k);
        let sequence = sensor.publish(&cloud, origin, driver);
        let parts = poll_until("parts", WAIT, || sensor.parts.receive().expect("receive"));
        let h = *parts.header();
        assert_eq!(h.message.origin_stamp_ns, origin);
        assert_eq!(h.cloud_sequence, sequence);
        assert_eq!(h.driver_time_ns, driver);
        assert_eq!(h.oracle, 0);
        assert_eq!(parts.payload().len(), n);
        PartsTopic::validate(&h, parts.payload()).expect("valid parts message");
        for (i, part) in h.parts[..h.part_count as usize].iter().enumerate() {
            assert_eq!(part.instance as usize, i);
            let members = parts
                .payload()
                .iter()
                .filter(|p| p.instance == i as i16)
                .count();
            assert_eq!(part.point_count as usize, members);
            assert!(part.scale > 0.0);
        }
        seen.push(h.part_count);
    }
    println!("part counts: {seen:?}");

    // Malformed clouds never reach the model; the node reports them and goes on.
    let mut nan = front_cloud(300, false, 3);
    nan[17].position[1] = f32::NAN;
    sensor.publish(&nan, 9_000_000_000, 1);
    let r = poll_until("invalid report", WAIT, || {
        sensor.health_report(HealthKind::InvalidMessage)
    });
    assert_eq!(name_from_wire(&r.subject).expect("utf-8"), CloudTopic::NAME);
    sensor.publish(&[], 9_100_000_000, 1);
    poll_until("second invalid report", WAIT, || {
        sensor
            .health_report(HealthKind::InvalidMessage)
            .filter(|r| r.invalid_messages == 2)
    });
    let good = sensor.publish(&front_cloud(256, false, 4), 9_200_000_000, 2);
    let parts = poll_until("parts after bad clouds", WAIT, || {
        sensor.parts.receive().expect("receive")
    });
    assert_eq!(parts.header().cloud_sequence, good);
    drop(parts);
    node.assert_running();

    wait_for_log(&node, "segmenter summary");
    let (report, stderr): (NodeReport, String) = node.stop();
    println!("{report}");
    assert_eq!(report.published, 3);
    assert_eq!(report.counts.invalid, 2);
    assert!(!report.oracle);
    assert!(stderr.contains("segmenter summary"), "{stderr}");
}

#[test]
fn a_camera_frame_segmenter_reads_the_camera_from_the_clouds_header() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("seg-camera");
    let ns = namespace("camera");
    let weights = tiny_camera_frame_weights(&dir, 7);
    let (mut node, mut sensor) = start_with(&dir, &ns, "", weights);
    let camera_at = |position: [f64; 3]| Pose {
        position,
        ..Pose::IDENTITY
    };
    let mut segment = |points: &[CloudPoint], camera: [f64; 3], origin: u64| {
        let sequence = sensor.publish_seen_from(points, origin, 1, camera_at(camera));
        let parts = poll_until("parts", WAIT, || sensor.parts.receive().expect("receive"));
        assert_eq!(parts.header().cloud_sequence, sequence);
        parts.payload().to_vec()
    };
    let front = front_cloud(400, false, 5);
    // A quarter turn about the vertical axis, camera and all: (x, y) → (−y, x).
    let quarter = |v: [f32; 3]| [-v[1], v[0], v[2]];
    let turned: Vec<CloudPoint> = front
        .iter()
        .map(|p| CloudPoint {
            position: quarter(p.position),
            normal: quarter(p.normal),
            ..*p
        })
        .collect();
    let seen = segment(&front, [2.0, 0.0, 1.0], 1_000_000);
    let seen_turned = segment(&turned, [0.0, 2.0, 1.0], 2_000_000);
    let seen_from_aside = segment(&front, [0.0, 2.0, 1.0], 3_000_000);
    node.assert_running();
    let npcs_gap = |a: &[PointPart], b: &[PointPart]| {
        a.iter()
            .zip(b)
            .flat_map(|(p, q)| (0..3).map(move |k| (p.npcs[k] - q.npcs[k]).abs()))
            .fold(0f32, f32::max)
    };
    for (p, q) in seen.iter().zip(&seen_turned) {
        assert_eq!((p.class, p.instance), (q.class, q.instance));
    }
    assert!(npcs_gap(&seen, &seen_turned) < 1e-4);
    // The same cloud from a camera a quarter turn away is another view of it.
    assert!(npcs_gap(&seen, &seen_from_aside) > 1e-3);
    let (report, _): (NodeReport, String) = node.stop();
    assert_eq!(report.published, 3);
}

#[test]
fn a_burst_of_clouds_processes_the_newest_and_skips_the_rest() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("seg-burst");
    let ns = namespace("burst");
    let (node, mut sensor) = start(&dir, &ns, "");

    // A large cloud keeps the model busy while three more queue behind it (the queue holds 4,
    // so none is lost to overflow).
    let mut sequences = vec![sensor.publish(&front_cloud(4096, false, 0), 1_000, 1)];
    for k in 1..4u64 {
        sequences.push(sensor.publish(&front_cloud(512, false, k), 1_000 + k, 1 + k));
    }
    let newest = *sequences.last().expect("burst");
    let mut got = Vec::new();
    poll_until("parts of the newest cloud", WAIT, || {
        while let Some(p) = sensor.parts.receive().expect("receive") {
            got.push(p.header().cloud_sequence);
        }
        got.contains(&newest).then_some(())
    });
    // Nothing else arrives once the newest is out.
    std::thread::sleep(Duration::from_millis(300));
    while let Some(p) = sensor.parts.receive().expect("receive") {
        got.push(p.header().cloud_sequence);
    }
    println!("processed clouds {got:?} of {sequences:?}");
    assert_eq!(
        got.last(),
        Some(&newest),
        "the newest cloud is processed last"
    );
    assert!(
        got.windows(2).all(|w| w[0] < w[1]),
        "never out of order: {got:?}"
    );
    assert!(
        got.len() < sequences.len(),
        "stale clouds were skipped: {got:?}"
    );

    wait_for_log(&node, "segmenter summary");
    let (report, stderr): (NodeReport, String) = node.stop();
    println!("{report}");
    assert_eq!(report.counts.lost, 0);
    assert_eq!(report.published as usize, got.len());
    assert_eq!(
        (report.clouds + report.counts.skipped) as usize,
        sequences.len()
    );
    assert!(report.counts.skipped >= 1);
    assert!(
        stderr.contains("skipped="),
        "summary names skipped clouds: {stderr}"
    );
}

#[test]
fn oracle_instances_follow_labels_and_unlabelled_clouds_are_dropped() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("seg-oracle");
    let ns = namespace("oracle");
    let (mut node, mut sensor) = start(&dir, &ns, "oracle = true\n");

    let check = |sensor: &mut Sensor, cloud: &[CloudPoint], origin: u64| {
        let sequence = sensor.publish(cloud, origin, 5);
        let parts = poll_until("oracle parts", WAIT, || {
            sensor.parts.receive().expect("receive")
        });
        let h = *parts.header();
        assert_eq!(h.cloud_sequence, sequence);
        assert_eq!(h.oracle, 1, "oracle parts are flagged as oracle");
        PartsTopic::validate(&h, parts.payload()).expect("valid");
        assert!(h.part_count >= 1, "some labelled band is a part");
        let mut labels_of_parts = Vec::new();
        for i in 0..h.part_count as i16 {
            let mut labels: Vec<u16> = parts
                .payload()
                .iter()
                .zip(cloud)
                .filter(|(p, _)| p.instance == i)
                .map(|(_, c)| c.label)
                .collect();
            labels.dedup();
            assert_eq!(labels.len(), 1, "instance {i} spans labels {labels:?}");
            labels_of_parts.push(labels[0]);
        }
        labels_of_parts.sort();
        let n = labels_of_parts.len();
        labels_of_parts.dedup();
        assert_eq!(labels_of_parts.len(), n, "one instance per label");
        h.part_count
    };

    let labelled = front_cloud(600, true, 11);
    let first = check(&mut sensor, &labelled, 1_000_000);

    // Without labels the oracle has nothing to go on: dropped, logged, counted; no output.
    sensor.publish(&front_cloud(600, false, 12), 2_000_000, 6);
    let r = poll_until("oracle drop report", WAIT, || {
        sensor.health_report(HealthKind::InvalidMessage)
    });
    assert_eq!(name_from_wire(&r.subject).expect("utf-8"), CloudTopic::NAME);
    node.assert_running();
    assert!(sensor.parts.receive().expect("receive").is_none());

    let second = check(&mut sensor, &front_cloud(600, true, 13), 3_000_000);
    println!("oracle part counts {first} {second}");

    wait_for_log(&node, "segmenter summary");
    let (report, stderr): (NodeReport, String) = node.stop();
    println!("{report}");
    assert!(report.oracle);
    assert_eq!(report.unlabelled, 1);
    assert_eq!(report.published, 2);
    assert!(
        stderr.contains("perception/cloud") && stderr.contains("without labels"),
        "the drop is logged naming the topic: {stderr}"
    );
    assert!(stderr.contains("ORACLE"), "{stderr}");
}

#[test]
fn missing_or_corrupt_weights_exit_non_zero_naming_the_file() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("seg-weights");
    let ns = namespace("weights");

    let missing = dir.path("no-such-model.safetensors");
    let settings = format!("weights = {:?}\n", path_str(&missing));
    let mut node = NodeProcess::start(EXE, &dir, &ns, "segmenter", &settings);
    let status = node.wait_exit(WAIT).expect("exits by itself");
    assert!(!status.success());
    let stderr = node.stderr();
    assert!(stderr.contains("no-such-model"), "{stderr}");

    // A sidecar that parses but weights that do not: the error names the weights file.
    let weights = tiny_weights(&dir, 1);
    std::fs::write(&weights, b"not safetensors").expect("corrupt");
    let settings = format!("weights = {:?}\n", path_str(&weights));
    let mut node = NodeProcess::start(EXE, &dir, &ns, "segmenter2", &settings);
    let status = node.wait_exit(WAIT).expect("exits by itself");
    assert!(!status.success());
    let stderr = node.stderr();
    assert!(stderr.contains(&path_str(&weights)), "{stderr}");
    assert!(stderr.contains("corrupt"), "{stderr}");

    // No weights at all is a settings error, not a crash.
    let mut node = NodeProcess::start(EXE, &dir, &ns, "segmenter3", "oracle = true\n");
    let status = node.wait_exit(WAIT).expect("exits by itself");
    assert!(!status.success());
    assert!(node.stderr().contains("weights"), "{}", node.stderr());
}

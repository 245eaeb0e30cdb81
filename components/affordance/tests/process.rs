//! The `parta-affordance` binary as a child process under a unique namespace, with tiny random
//! weights; the test plays sensor and segmenter (publishes `perception/cloud` and
//! `perception/parts`) and reads `perception/affordance` and `health`. Tests run one at a time.

// The segmenter's process-test harness (spawning, settings, weights, health), shared as is.
#[path = "../../segmenter/tests/common/mod.rs"]
mod common;

use std::sync::Mutex;
use std::time::Duration;

use common::*;
use parta_affordance::node::NodeReport;
use parta_runtime::{Publisher, Runtime, Subscriber};
use parta_schemas::topics::{AffordanceTopic, CloudTopic, HealthTopic, PartsTopic};
use parta_schemas::{
    CloudHeader, CloudPoint, HealthKind, PartClass, PartInstance, PartsHeader, PointPart, Pose,
    Primitive, Topic, name_from_wire,
};

static SERIAL: Mutex<()> = Mutex::new(());
const EXE: &str = env!("CARGO_BIN_EXE_parta-affordance");
const WAIT: Duration = Duration::from_secs(30);

fn namespace(name: &str) -> String {
    format!("parta-test/aff-{}-{}", name, std::process::id())
}

struct Upstream {
    clouds: Publisher<CloudTopic>,
    parts: Publisher<PartsTopic>,
    out: Subscriber<AffordanceTopic>,
    health: Subscriber<HealthTopic>,
    rt: Runtime,
}

/// A door (instance 0: y < 0) and a handle (instance 1: the band 0.1 < y < 0.2) on
/// [`front_cloud`], with a rotated, scaled pose each.
fn parts_for(cloud: &[CloudPoint]) -> (PartsHeader, Vec<PointPart>) {
    let door = Pose {
        position: [0.6, -0.2, 0.6],
        orientation: [0.0, 0.0, (0.25f64).sin(), (0.25f64).cos()],
    };
    let handle = Pose {
        position: [0.63, 0.15, 0.6],
        orientation: [(0.5f64).sin(), 0.0, 0.0, (0.5f64).cos()],
    };
    let mut header = PartsHeader {
        part_count: 2,
        oracle: 1,
        ..PartsHeader::default()
    };
    let items: Vec<PointPart> = cloud
        .iter()
        .map(|p| {
            let (instance, class) = if p.position[1] < 0.0 {
                (0, PartClass::HingeDoor)
            } else if (0.1..0.2).contains(&p.position[1]) {
                (1, PartClass::LineFixedHandle)
            } else {
                (-1, PartClass::Other)
            };
            PointPart {
                instance,
                class: class as u8,
                reserved: 0,
                npcs: [
                    p.position[0] - 0.6,
                    p.position[1] * 0.5,
                    p.position[2] - 0.6,
                ],
            }
        })
        .collect();
    for (i, (class, pose, scale)) in [
        (PartClass::HingeDoor, door, 0.9f32),
        (PartClass::LineFixedHandle, handle, 0.2),
    ]
    .into_iter()
    .enumerate()
    {
        header.parts[i] = PartInstance {
            instance: i as u16,
            class: class as u8,
            point_count: items.iter().filter(|p| p.instance == i as i16).count() as u32,
            confidence: 0.9,
            scale,
            world_from_part: pose,
            ..PartInstance::default()
        };
    }
    (header, items)
}

impl Upstream {
    fn new(ns: &str) -> Self {
        let rt = Runtime::builder("fake-upstream")
            .namespace(ns)
            .create()
            .expect("runtime");
        Self {
            clouds: rt.publisher().max_len(8192).create().expect("cloud pub"),
            parts: rt.publisher().max_len(8192).create().expect("parts pub"),
            out: rt.subscriber().create().expect("affordance sub"),
            health: rt.subscriber().create().expect("health sub"),
            rt,
        }
    }

    fn cloud(&mut self, points: &[CloudPoint], origin: u64, driver_time_ns: u64) -> u64 {
        self.cloud_seen_from(points, origin, driver_time_ns, Pose::IDENTITY)
    }

    /// [`Self::cloud`] seen by a camera at `world_from_camera`.
    fn cloud_seen_from(
        &mut self,
        points: &[CloudPoint],
        origin: u64,
        driver_time_ns: u64,
        world_from_camera: Pose,
    ) -> u64 {
        let sequence = self.clouds.next_sequence();
        let header = CloudHeader {
            frame_sequence: sequence,
            point_count: points.len() as u32,
            has_labels: 0,
            world_from_camera,
            driver_time_ns,
            ..CloudHeader::default()
        };
        self.clouds
            .publish_copy(header, points, origin)
            .expect("publish cloud");
        sequence
    }

    fn parts(
        &mut self,
        mut header: PartsHeader,
        items: &[PointPart],
        cloud_sequence: u64,
        origin: u64,
        driver_time_ns: u64,
    ) {
        header.cloud_sequence = cloud_sequence;
        header.driver_time_ns = driver_time_ns;
        self.parts
            .publish_copy(header, items, origin)
            .expect("publish parts");
    }
}

fn start(dir: &TempDir, ns: &str, extra: &str) -> (NodeProcess, Upstream) {
    start_with(dir, ns, extra, tiny_weights(dir, 3))
}

fn start_with(
    dir: &TempDir,
    ns: &str,
    extra: &str,
    weights: std::path::PathBuf,
) -> (NodeProcess, Upstream) {
    let mut node = start_perception_node(EXE, dir, ns, "affordance", extra, &weights);
    let up = Upstream::new(ns);
    wait_for_subscribers::<CloudTopic>(&up.rt, 1, &mut node);
    wait_for_subscribers::<PartsTopic>(&up.rt, 1, &mut node);
    (node, up)
}

#[test]
fn affordance_pairs_parts_with_their_cloud_and_drops_unpaired_parts() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("aff-pair");
    let ns = namespace("pair");
    let (mut node, mut up) = start(&dir, &ns, "");

    // Two clouds in the ring; parts for the older one must pair with it, not the newest.
    let cloud_a = front_cloud(640, false, 1);
    let cloud_b = front_cloud(500, false, 2);
    let seq_a = up.cloud(&cloud_a, 10_000_000, 111);
    let seq_b = up.cloud(&cloud_b, 43_000_000, 222);
    let (header, items) = parts_for(&cloud_a);
    up.parts(header, &items, seq_a, 10_000_000, 111);
    let out = poll_until("affordance", WAIT, || up.out.receive().expect("receive"));
    let h = *out.header();
    AffordanceTopic::validate(&h, out.payload()).expect("valid affordance message");
    assert_eq!(h.message.origin_stamp_ns, 10_000_000);
    assert_eq!(h.cloud_sequence, seq_a);
    assert_eq!(h.driver_time_ns, 111);
    assert_eq!(h.oracle, 1, "the oracle flag is carried");
    assert_eq!(h.part_count, 2);
    assert_eq!(out.payload().len(), cloud_a.len());
    for (i, part) in h.parts[..2].iter().enumerate() {
        assert_eq!(part.instance as usize, i);
        assert_eq!(part.class, header.parts[i].class);
        assert_eq!(part.world_from_part, header.parts[i].world_from_part);
        assert_eq!(part.scale, header.parts[i].scale);
        Primitive::try_from(part.primitive).expect("primitive");
        assert!(
            (0.0..=1.0).contains(&part.score),
            "part score {}",
            part.score
        );
        assert_eq!(
            out.payload()[part.best_point as usize].instance,
            i as i16,
            "part {i}'s best point lies on the part"
        );
    }
    for ((a, c), p) in out.payload().iter().zip(&cloud_a).zip(&items) {
        assert_eq!(a.position, c.position);
        assert_eq!(a.normal, c.normal);
        assert_eq!(a.instance, p.instance);
        assert!(a.score.is_finite() && a.score_pre.is_finite());
        if a.instance >= 0 {
            let norm = a.direction.iter().map(|d| d * d).sum::<f32>().sqrt();
            assert!((norm - 1.0).abs() < 1e-3, "unit direction on parts: {norm}");
        }
    }
    drop(out);

    // Parts for a cloud never seen (older than the newest cloud: dropped at once), and for
    // cloud B's sequence with a newer origin stamp (its cloud might still come, so it waits
    // until the next parts message supersedes it): each dropped with a log line.
    let unpaired_logged = |node: &NodeProcess, n: usize| {
        poll_until("unpaired log line", WAIT, || {
            (node.stderr().matches("not in the ring").count() >= n).then_some(())
        })
    };
    let (hb, ib) = parts_for(&cloud_b);
    up.parts(hb, &ib, 999, 43_000_000, 222);
    unpaired_logged(&node, 1);
    up.parts(hb, &ib, seq_b, 44_000_000, 222);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(
        node.stderr().matches("not in the ring").count(),
        1,
        "parts newer than every cloud wait for theirs"
    );
    up.parts(hb, &ib, seq_b, 43_000_000, 222);
    unpaired_logged(&node, 2);
    let out = poll_until("affordance for B", WAIT, || {
        up.out.receive().expect("receive")
    });
    assert_eq!(out.header().cloud_sequence, seq_b);
    assert_eq!(out.header().driver_time_ns, 222);
    assert_eq!(out.payload().len(), cloud_b.len());
    drop(out);
    node.assert_running();

    // Cloud A is gone (everything up to B left the ring once B was paired): parts for it now
    // are unpaired, and the next cloud still pairs.
    let (ha, ia) = parts_for(&cloud_a);
    up.parts(ha, &ia, seq_a, 10_000_000, 111);
    unpaired_logged(&node, 3);
    let seq_c = up.cloud(&cloud_a, 80_000_000, 333);
    up.parts(ha, &ia, seq_c, 80_000_000, 333);
    let out = poll_until("affordance for C", WAIT, || {
        up.out.receive().expect("receive")
    });
    assert_eq!(out.header().cloud_sequence, seq_c);
    assert!(
        up.out.receive().expect("receive").is_none(),
        "unpaired parts publish nothing"
    );
    drop(out);

    // Parts that arrive before their cloud (a restarted affordance node is handed both
    // upstreams' newest messages in either order) are computed once the cloud comes.
    let seq_d = seq_c + 1;
    up.parts(ha, &ia, seq_d, 90_000_000, 444);
    std::thread::sleep(Duration::from_millis(200));
    assert!(
        up.out.receive().expect("receive").is_none(),
        "nothing before the cloud"
    );
    assert_eq!(up.cloud(&cloud_a, 90_000_000, 444), seq_d);
    let out = poll_until("affordance for D", WAIT, || {
        up.out.receive().expect("receive")
    });
    assert_eq!(out.header().cloud_sequence, seq_d);
    assert_eq!(out.header().driver_time_ns, 444);
    drop(out);

    // Parts waiting for a cloud that a newer cloud overtook: their own will not come.
    let seq_e = seq_d + 1;
    up.parts(ha, &ia, seq_e, 95_000_000, 555);
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(node.stderr().matches("not in the ring").count(), 3);
    // The sequence the parts named, but a later capture: not their cloud.
    assert_eq!(up.cloud(&cloud_a, 99_000_000, 666), seq_e);
    unpaired_logged(&node, 4);
    assert!(
        node.stderr().contains("a newer cloud came instead"),
        "{}",
        node.stderr()
    );
    assert!(up.out.receive().expect("receive").is_none());

    wait_for_log(&node, "affordance summary");
    let (report, stderr): (NodeReport, String) = node.stop();
    println!("{report}");
    assert_eq!(report.parts, 8, "every parts message counted: {report}");
    assert_eq!(report.published, 4);
    assert_eq!(report.oracle, 4);
    assert_eq!(report.unpaired, 4, "{report}");
    assert_eq!(report.counts.skipped, 0, "{report}");
    assert!(stderr.contains("not in the ring"), "{stderr}");
    assert!(stderr.contains("affordance summary"), "{stderr}");
}

#[test]
fn a_camera_frame_residual_reads_the_camera_from_the_clouds_header() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("aff-camera");
    let ns = namespace("camera");
    let weights = tiny_camera_frame_weights(&dir, 3);
    let (mut node, mut up) = start_with(&dir, &ns, "", weights);
    let cloud = front_cloud(400, false, 6);
    let (header, items) = parts_for(&cloud);
    let mut scores_from = |camera: [f64; 3], origin: u64| {
        let world_from_camera = Pose {
            position: camera,
            ..Pose::IDENTITY
        };
        let sequence = up.cloud_seen_from(&cloud, origin, 1, world_from_camera);
        up.parts(header, &items, sequence, origin, 1);
        let out = poll_until("affordance", WAIT, || up.out.receive().expect("receive"));
        assert_eq!(out.header().cloud_sequence, sequence);
        out.payload()
            .iter()
            .map(|p| (p.primitive, p.score_pre, p.score))
            .collect::<Vec<_>>()
    };
    let ahead = scores_from([2.0, 0.0, 1.0], 1_000_000);
    let aside = scores_from([0.0, 2.0, 1.0], 2_000_000);
    node.assert_running();
    // The part heads read canonical coordinates, which no camera changes (a point's reported
    // primitive is the one its final score prefers, so compare where both chose the same);
    // the residual over the whole cloud reads it in the camera's frame.
    let same_primitive: Vec<_> = ahead
        .iter()
        .zip(&aside)
        .filter(|(a, b)| a.0 == b.0)
        .collect();
    assert!(same_primitive.len() > ahead.len() / 2);
    assert!(same_primitive.iter().all(|(a, b)| a.1 == b.1));
    let gap = ahead
        .iter()
        .zip(&aside)
        .map(|(a, b)| (a.2 - b.2).abs())
        .fold(0f32, f32::max);
    assert!(
        gap > 1e-4,
        "the residual did not see the camera move: {gap}"
    );
    let (report, _): (NodeReport, String) = node.stop();
    assert_eq!(report.published, 2);
}

#[test]
fn extra_latency_over_the_deadline_shows_on_health() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("aff-deadline");
    let ns = namespace("deadline");
    let (node, mut up) = start(&dir, &ns, "deadline_ms = 20\nextra_latency_ms = 60\n");

    let cloud = front_cloud(300, false, 5);
    let (header, items) = parts_for(&cloud);
    for k in 0..2u64 {
        let origin = 1_000_000 + k;
        let seq = up.cloud(&cloud, origin, k);
        up.parts(header, &items, seq, origin, k);
        let report = poll_until("deadline miss on health", WAIT, || {
            while let Ok(Some(r)) = up.health.receive() {
                let r = r.payload()[0];
                if r.kind == HealthKind::DeadlineMiss as u8 {
                    return Some(r);
                }
            }
            None
        });
        assert_eq!(name_from_wire(&report.node).expect("utf-8"), "affordance");
        assert_eq!(
            name_from_wire(&report.subject).expect("utf-8"),
            AffordanceTopic::NAME
        );
        assert_eq!(report.deadline_misses, k + 1);
        // The late result is still published.
        let out = poll_until("late affordance", WAIT, || {
            up.out.receive().expect("receive")
        });
        assert_eq!(out.header().cloud_sequence, seq);
    }
    wait_for_log(&node, "affordance summary");
    let (report, stderr): (NodeReport, String) = node.stop();
    println!("{report}");
    assert_eq!(report.counts.deadline_misses, 2);
    assert!(report.counts.compute.p50_ns >= 60_000_000);
    assert!(stderr.contains("fault injection"), "{stderr}");
}

#[test]
fn missing_weights_exit_non_zero_naming_the_file() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new("aff-weights");
    let ns = namespace("weights");
    let missing = dir.path("absent-weights.safetensors");
    let settings = format!("weights = {:?}\n", path_str(&missing));
    let mut node = NodeProcess::start(EXE, &dir, &ns, "affordance", &settings);
    let status = node.wait_exit(WAIT).expect("exits by itself");
    assert!(!status.success());
    assert!(
        node.stderr().contains("absent-weights"),
        "{}",
        node.stderr()
    );

    let settings = format!(
        "weights = {:?}\nextra_latency_ms = -1\n",
        path_str(&tiny_weights(&dir, 0))
    );
    let mut node = NodeProcess::start(EXE, &dir, &ns, "affordance2", &settings);
    let status = node.wait_exit(WAIT).expect("exits by itself");
    assert!(!status.success());
    assert!(
        node.stderr().contains("extra_latency_ms"),
        "{}",
        node.stderr()
    );
}

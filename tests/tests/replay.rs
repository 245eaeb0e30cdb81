//! Record and replay: `parta record` on the launched main graph writes an MCAP file that the
//! `mcap` crate reads back with the expected channels and schemas; `launch/replay.toml` swaps
//! the sim for `parta-replay` on that file, and perception on the replay reproduces the live
//! run's clouds, parts and affordance bit for bit, for every frame both runs processed; and
//! `parta driver-check` passes for the replay driver on that file.

use std::collections::HashMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use parta_e2e::{Launch, binary, unique_namespace};
use parta_record::reader::Recording;
use parta_schemas::topics::{AffordanceTopic, CloudTopic, PartsTopic};

fn record(namespace: &str, out: &Path, topics: &str, duration_s: Option<&str>) -> Child {
    let mut cmd = Command::new(binary("parta"));
    cmd.args([
        "record",
        "--namespace",
        namespace,
        "--topics",
        topics,
        "--no-depth-image",
    ])
    .arg("--out")
    .arg(out)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    if let Some(d) = duration_s {
        cmd.args(["--duration-s", d]);
    }
    // The graph's services appear a moment after its launch.
    let started = Instant::now();
    loop {
        let probe = Command::new(binary("parta"))
            .args(["topics", "--namespace", namespace, "--window-s", "0.1"])
            .output()
            .expect("parta topics");
        if probe.status.success() {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "graph {namespace} never appeared"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    cmd.spawn().expect("parta record")
}

fn finish(child: Child, what: &str) -> String {
    let out = child.wait_with_output().expect("wait");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{what} failed:\n{text}");
    text
}

#[test]
fn replay_of_a_recording_reproduces_live_perception_bit_for_bit() {
    let dir = parta_e2e::scratch_file("e2e-replay", "x");
    let dir = dir.parent().expect("scratch dir");
    let live = dir.join("live.mcap");
    let replayed = dir.join("replayed.mcap");
    for f in [&live, &replayed] {
        let _ = std::fs::remove_file(f);
    }

    // Live: the main graph, recorded for 6 s from its start.
    let live_ns = unique_namespace("replay-live");
    let summary = parta_e2e::scratch_file("e2e-replay", "summary.json");
    let live_file =
        parta_e2e::write_launch_doc("e2e-replay", &parta_e2e::sim_launch(&summary), "sim.toml");
    let mut live_graph = Launch::start(&live_file, &live_ns);
    let recorder = record(
        &live_ns,
        &live,
        "camera/depth,camera/labels,robot/state,perception/cloud,perception/parts,perception/affordance",
        Some("6"),
    );
    let report = finish(recorder, "recording the live graph");
    live_graph.signal(libc::SIGTERM);
    live_graph.finish(Duration::from_secs(30));
    assert!(report.contains("camera/depth"), "{report}");

    // The file re-reads with the mcap crate: raw channels and Foxglove's schemas.
    let recording = Recording::open(&live).expect("live recording");
    let channel = |topic: &str| {
        recording
            .channels
            .iter()
            .find(|(t, _, _)| t == topic)
            .unwrap_or_else(|| panic!("no channel {topic}: {:?}", recording.channels))
            .clone()
    };
    assert_eq!(channel("/perception/cloud").2, "foxglove.PointCloud");
    assert_eq!(channel("/perception/affordance").2, "foxglove.PointCloud");
    assert_eq!(channel("/tf").2, "foxglove.FrameTransforms");
    assert_eq!(channel("/robot/gripper").2, "foxglove.JointStates");
    for raw in ["parta/camera/depth", "parta/perception/parts"] {
        assert_eq!(channel(raw).1, "parta-repr-c", "{raw}");
    }
    let live_clouds = recording.decoded::<CloudTopic>().expect("clouds");
    let live_parts = recording.decoded::<PartsTopic>().expect("parts");
    let live_affordance = recording.decoded::<AffordanceTopic>().expect("affordance");
    assert!(
        live_parts.len() >= 10,
        "{} parts messages",
        live_parts.len()
    );

    // Replay: launch/replay.toml on that file, its perception recorded.
    let text = std::fs::read_to_string(parta_e2e::workspace_root().join("launch/replay.toml"))
        .expect("launch/replay.toml");
    let mut doc: toml::Table = toml::from_str(&text).expect("TOML");
    parta_e2e::node_settings(&mut doc, "replay")
        .insert("file".into(), live.display().to_string().into());
    parta_e2e::absolute_weights(&mut doc);
    let replay_file = parta_e2e::write_launch_doc("e2e-replay", &doc, "replay.toml");
    let replay_ns = unique_namespace("replay");
    let mut replay_graph = Launch::start(&replay_file, &replay_ns);
    let recorder = record(
        &replay_ns,
        &replayed,
        "perception/cloud,perception/parts,perception/affordance",
        None,
    );
    let code = replay_graph.finish(Duration::from_secs(120));
    assert_eq!(code, Some(0), "{}", replay_graph.transcript());
    finish(recorder, "recording the replay");

    let again = Recording::open(&replayed).expect("replayed recording");
    let mut compared = [0usize; 3];
    let live_clouds: HashMap<u64, _> = live_clouds
        .iter()
        .map(|(_, h, p)| (h.driver_time_ns, (h, p)))
        .collect();
    for (_, h, points) in again.decoded::<CloudTopic>().expect("replayed clouds") {
        if let Some((lh, lp)) = live_clouds.get(&h.driver_time_ns) {
            assert_eq!(&points, *lp, "cloud at {}", h.driver_time_ns);
            assert_eq!(
                (h.point_count, h.has_labels, h.world_from_camera),
                (lh.point_count, lh.has_labels, lh.world_from_camera)
            );
            compared[0] += 1;
        }
    }
    let live_parts: HashMap<u64, _> = live_parts
        .iter()
        .map(|(_, h, p)| (h.driver_time_ns, (h, p)))
        .collect();
    for (_, h, points) in again.decoded::<PartsTopic>().expect("replayed parts") {
        if let Some((lh, lp)) = live_parts.get(&h.driver_time_ns) {
            assert_eq!(&points, *lp, "parts at {}", h.driver_time_ns);
            assert_eq!(
                (h.part_count, h.oracle, h.parts),
                (lh.part_count, lh.oracle, lh.parts)
            );
            compared[1] += 1;
        }
    }
    let live_affordance: HashMap<u64, _> = live_affordance
        .iter()
        .map(|(_, h, p)| (h.driver_time_ns, (h, p)))
        .collect();
    for (_, h, points) in again
        .decoded::<AffordanceTopic>()
        .expect("replayed affordance")
    {
        if let Some((lh, lp)) = live_affordance.get(&h.driver_time_ns) {
            assert_eq!(&points, *lp, "affordance at {}", h.driver_time_ns);
            assert_eq!((h.part_count, h.parts), (lh.part_count, lh.parts));
            compared[2] += 1;
        }
    }
    eprintln!("frames compared (clouds, parts, affordance): {compared:?}");
    // The live graph skips frames while busy (newest only), the replay's too; most frames go
    // through both.
    for (what, n) in ["clouds", "parts", "affordance"].iter().zip(compared) {
        assert!(n >= 10, "only {n} {what} seen in both runs");
    }

    // The replay driver keeps the driver contract; it follows no setpoints (a recording cannot
    // be pushed), and its states come at the recorded run's rate: a lockstep run's idle
    // heartbeat is 10 Hz, so the realtime 50 Hz floor (for drivers a trajectory follows) is
    // lowered to what a sensor-only driver owes its peers.
    let out = Command::new(binary("parta"))
        .args(["driver-check", "--min-state-hz", "5", "--launch"])
        .arg(&replay_file)
        .current_dir(parta_e2e::workspace_root())
        .output()
        .expect("parta driver-check");
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "driver-check of the replay:\n{report}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for rule in ["services", "schema-version", "payload", "rates", "stamps"] {
        assert!(
            report
                .lines()
                .any(|l| l.starts_with("ok ") && l.split_whitespace().nth(1) == Some(rule)),
            "{rule}:\n{report}"
        );
    }
    assert!(report.contains("skip  follows-setpoints"), "{report}");

    for f in [&live, &replayed] {
        let _ = std::fs::remove_file(f);
    }
}

//! `parta topics`, `parta nodes` and `parta profile` (and its `--trace`) against the launched main graph
//! (`launch/sim.toml`, lockstep, shipped weights): what a user sees of a running graph.

use std::process::Command;
use std::time::{Duration, Instant};

use parta_e2e::{Launch, binary, unique_namespace};

fn parta_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(binary("parta"))
        .args(args)
        .output()
        .expect("run parta");
    assert!(
        out.status.success(),
        "parta {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "parta {args:?}: not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn rate(topics: &serde_json::Value, topic: &str) -> f64 {
    topics
        .as_array()
        .and_then(|rows| rows.iter().find(|r| r["topic"] == topic))
        .unwrap_or_else(|| panic!("{topic} not listed: {topics:#}"))["rate_hz"]
        .as_f64()
        .expect("rate_hz")
}

#[test]
fn topics_nodes_and_profile_see_the_running_main_graph() {
    let namespace = unique_namespace("introspect");
    let summary = parta_e2e::scratch_file("e2e-introspect", "summary.json");
    let launch_file = parta_e2e::write_launch_doc(
        "e2e-introspect",
        &parta_e2e::keep_acting(parta_e2e::sim_launch(&summary), 20),
        "sim.toml",
    );
    let mut graph = Launch::start(&launch_file, &namespace);
    // Wait until perception flows: the policy logs each step it takes.
    let started = Instant::now();
    assert!(
        graph
            .wait_for(Duration::from_secs(120), |l| l.contains("acting step=1"))
            .is_some(),
        "the graph never took a step:\n{}",
        graph.transcript()
    );

    let topics = parta_json(&[
        "topics",
        "--namespace",
        &namespace,
        "--window-s",
        "3",
        "--json",
    ]);
    let rows = &topics[0]["topics"];
    for row in rows.as_array().expect("rows") {
        assert!(
            row["publishers"].as_u64() >= Some(1),
            "{} has no publisher: {row}",
            row["topic"]
        );
    }
    // Lockstep: the camera runs at 10 Hz of sim time, the sim steps as fast as the graph
    // answers; on 2 loaded cores that is 2–100 frames per wall second.
    let depth = rate(rows, "camera/depth");
    assert!((1.0..200.0).contains(&depth), "camera/depth at {depth} Hz");
    for topic in [
        "perception/cloud",
        "perception/parts",
        "perception/affordance",
    ] {
        let r = rate(rows, topic);
        assert!(
            r > 0.5 && r <= depth * 1.5,
            "{topic} at {r} Hz, camera at {depth} Hz"
        );
    }
    assert!(
        rate(rows, "robot/state") > depth,
        "the sim publishes state every step"
    );
    assert!(rate(rows, "health") > 0.0, "nobody reported on health");

    let nodes = parta_json(&[
        "nodes",
        "--namespace",
        &namespace,
        "--window-s",
        "6",
        "--json",
    ]);
    let mut names: Vec<&str> = nodes[0]["nodes"]
        .as_array()
        .expect("nodes")
        .iter()
        .map(|n| {
            assert_eq!(n["alive"], true, "{n}");
            n["node"].as_str().expect("name")
        })
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "affordance",
            "policy",
            "segmenter",
            "sensor",
            "sim",
            "trajectory"
        ]
    );

    let profile_file = parta_e2e::scratch_file("e2e-introspect", "profile.json");
    let trace_file = parta_e2e::scratch_file("e2e-introspect", "trace.json");
    let out = Command::new(binary("parta"))
        .args([
            "profile",
            "--namespace",
            &namespace,
            "--window-s",
            "15",
            "--json",
        ])
        .arg(&profile_file)
        .arg("--trace")
        .arg(&trace_file)
        .output()
        .expect("parta profile");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("camera/depth → perception/cloud [sensor]"),
        "{text}"
    );
    let profile: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&profile_file).expect("profile JSON"))
            .expect("JSON");
    let hops = profile["hops"].as_array().expect("hops");
    assert_eq!(hops.len(), 6);
    for hop in &hops[..3] {
        assert!(hop["latency"]["count"].as_u64() > Some(3), "{hop}");
        let p50 = hop["latency"]["p50_ns"].as_u64().expect("p50");
        assert!(p50 > 0 && p50 < 10_000_000_000, "{hop}");
    }
    // A step takes ~5 s: the window holds at least one decision, its acceptance and the
    // first setpoint of its motion.
    for hop in &hops[3..] {
        assert!(hop["latency"]["count"].as_u64() >= Some(1), "{hop}\n{text}");
    }
    let e2e = profile["end_to_end"].as_array().expect("end_to_end");
    let to_goal = e2e
        .iter()
        .find(|s| s[0] == "motion/goal")
        .expect("motion/goal stage");
    assert!(to_goal[1]["count"].as_u64() >= Some(1), "{to_goal}");
    for node in ["sensor", "segmenter", "affordance"] {
        let row = profile["nodes"]
            .as_array()
            .and_then(|n| n.iter().find(|r| r["node"] == node))
            .unwrap_or_else(|| panic!("no {node} in the profile:\n{text}"));
        assert!(row["intervals"].as_u64() >= Some(2), "{row}");
        let compute = row["compute"].as_object().expect("compute");
        assert!(
            compute.values().any(|q| q["count"].as_u64() > Some(0)),
            "{node} reported no compute: {row}"
        );
    }
    let share = profile["ipc_share"].as_f64().expect("ipc share");
    assert!(share > 0.0 && share < 1.0, "{share}");

    // The merged trace: a process per node, and a frame that was decided on followed by one
    // flow id from the camera through the sensor, segmenter, affordance and policy to the
    // trajectory's first setpoint.
    let trace: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&trace_file).expect("trace JSON"))
            .expect("JSON");
    let events = trace["traceEvents"].as_array().expect("traceEvents");
    let process = |pid: &serde_json::Value| {
        events
            .iter()
            .find(|e| e["ph"] == "M" && e["name"] == "process_name" && &e["pid"] == pid)
            .and_then(|e| e["args"]["name"].as_str())
            .map(|n| n.split(' ').next().unwrap_or(n).to_owned())
            .unwrap_or_default()
    };
    let decided = events
        .iter()
        .find(|e| {
            e["ph"] == "X"
                && e["name"] == "motion/status (goal accepted) → robot/setpoint (first after)"
        })
        .unwrap_or_else(|| panic!("no frame went through to a setpoint in the trace"));
    let frame = &decided["args"]["origin_ns"];
    let mut through: Vec<String> = events
        .iter()
        .filter(|e| e["ph"] == "X" && &e["args"]["origin_ns"] == frame)
        .map(|e| process(&e["pid"]))
        .collect();
    through.dedup();
    assert_eq!(
        through,
        [
            "driver",
            "sensor",
            "segmenter",
            "affordance",
            "policy",
            "trajectory"
        ],
        "{frame}"
    );
    let arrows = events
        .iter()
        .filter(|e| e["ph"] == "f" && &e["id"] == frame)
        .count();
    assert_eq!(arrows, 6, "one arrow per process boundary of frame {frame}");

    graph.signal(libc::SIGTERM);
    graph.finish(Duration::from_secs(30));
    assert!(started.elapsed() < Duration::from_secs(300));
}

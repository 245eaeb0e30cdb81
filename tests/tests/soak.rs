//! A soak of the realtime main graph: the policy restarted after every episode (`restart =
//! "always"`), so one long-lived sim, sensor, segmenter, affordance and trajectory serve
//! episode after episode for `PARTA_SOAK_S` seconds (default 120: CI's bounded run; the
//! documented run is 3600). Asserted: episodes keep ending with an outcome; no long-lived node
//! restarts; what each holds live on its heap (its `health` heartbeats, counted by its
//! allocator) is flat, last against the first after warm-up within 2 MiB or 5 %; their
//! resident memory is bounded (within a quarter or 16 MB: allocators keep pages, touched
//! buffers and shared-memory pools fill in, none of which is a leak);
//! the perception nodes' compute time and their input hop's latency (medians of the report
//! windows in the last sixth of the run against the first sixth) are not above by more than
//! load noise; and nothing is lost or invalid beyond the counted overflow.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use parta_e2e::{
    Launch, launch_node, make_realtime, node_settings, scratch_file, sim_launch, unique_namespace,
    write_launch_doc,
};
use parta_runtime::heap::Resident;
use parta_schemas::topics::HealthTopic;

const LONG_LIVED: [&str; 5] = ["sim", "sensor", "segmenter", "affordance", "trajectory"];
const PERCEPTION: [&str; 3] = ["sensor", "segmenter", "affordance"];
/// Memory sampled before this is warm-up (weights, first frames, allocator pools).
const WARM_UP: Duration = Duration::from_secs(30);
const SAMPLE_EVERY: Duration = Duration::from_secs(5);
const MIB: f64 = 1024.0 * 1024.0;

fn soak_seconds() -> u64 {
    parta_e2e::env_count("PARTA_SOAK_S", 120)
}

fn field(line: &str, key: &str) -> Option<f64> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
}

/// One sample of a node's memory.
#[derive(Debug, Clone, Copy)]
struct Memory {
    at: Duration,
    resident: Resident,
    /// From the node's newest heartbeat: (live, peak) bytes.
    heap: Option<(u64, u64)>,
}

impl Memory {
    fn resident_bytes(&self) -> u64 {
        self.resident.anonymous_bytes + self.resident.shared_bytes + self.resident.file_bytes
    }
}

/// Medians of the first and the last sixth of `windows` (at least one window each): the
/// first and last 10 minutes of the hour-long run.
fn first_and_last_sixth(windows: &[f64]) -> Option<(f64, f64)> {
    if windows.is_empty() {
        return None;
    }
    let n = (windows.len() / 6).max(1);
    let median = |part: &[f64]| {
        let mut v = part.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Some((median(&windows[..n]), median(&windows[windows.len() - n..])))
}

fn mib(bytes: u64) -> String {
    format!("{:.1}", bytes as f64 / MIB)
}

#[test]
fn realtime_graph_soak_serves_episode_after_episode_with_flat_memory_and_stable_latency() {
    let summary = scratch_file("e2e-soak", "summary.json");
    let mut doc = sim_launch(&summary);
    make_realtime(&mut doc);
    let policy = launch_node(&mut doc, "policy");
    policy.insert("restart".into(), "always".into());
    policy.insert("max_restarts".into(), 100_000.into());
    policy.insert("backoff_ms".into(), 200.into());
    node_settings(&mut doc, "policy").insert("step_budget".into(), 3.into());
    let file = write_launch_doc("e2e-soak", &doc, "soak");
    let duration = Duration::from_secs(soak_seconds());
    let namespace = unique_namespace("soak");
    let mut launch = Launch::start(&file, &namespace);

    let started = Instant::now();
    let mut pids = BTreeMap::new();
    for node in LONG_LIVED {
        let pid = launch
            .pid_of(node, Duration::from_secs(20))
            .unwrap_or_else(|| panic!("no pid for {node}:\n{}", launch.transcript()));
        pids.insert(node, pid);
    }
    // Every node's heartbeats carry its heap counters; the newest per node is kept.
    let observer = parta_runtime::Runtime::builder("soak-observer")
        .namespace(&namespace)
        .create()
        .expect("observer runtime");
    let health = observer
        .subscriber::<HealthTopic>()
        .polling()
        .create()
        .expect("health subscriber");
    let mut newest_heap: BTreeMap<String, (u64, u64)> = BTreeMap::new();
    let mut quiet = parta_runtime::DeadlineMonitor::new(None);
    let mut memory: BTreeMap<&str, Vec<Memory>> = BTreeMap::new();
    while started.elapsed() < duration {
        // Reading the output as it comes keeps the pipes drained.
        launch.wait_for(SAMPLE_EVERY, |_| false);
        if launch.seen.iter().any(|l| l.contains("graph stopped")) {
            break;
        }
        while let Some(sample) = health.try_next_valid(&mut quiet).expect("health") {
            let report = sample.payload()[0];
            let node = parta_schemas::name_from_wire(&report.node)
                .expect("validated")
                .to_owned();
            newest_heap.insert(node, (report.heap_live_bytes, report.heap_peak_bytes));
        }
        let at = started.elapsed();
        for (node, pid) in &pids {
            if let Some(resident) = Resident::of(*pid as u32) {
                memory.entry(node).or_default().push(Memory {
                    at,
                    resident,
                    heap: newest_heap.get(*node).copied(),
                });
            }
        }
    }
    launch.signal(libc::SIGINT);
    let exit = launch.finish(Duration::from_secs(30));
    let transcript = launch.transcript();

    let episodes: Vec<&String> = launch
        .seen
        .iter()
        .filter(|l| l.starts_with("[policy] policy episode:"))
        .collect();
    println!(
        "soak {} s: {} episodes ({} succeeded), launcher exit {exit:?}",
        duration.as_secs(),
        episodes.len(),
        episodes.iter().filter(|l| l.contains("SUCCESS")).count()
    );
    assert!(
        episodes.len() >= 2,
        "fewer than two episodes ended in {duration:?}:\n{transcript}"
    );
    for node in LONG_LIVED {
        assert!(
            !launch
                .seen
                .iter()
                .any(|l| l.contains("restarting") && l.contains(&format!("node={node} "))),
            "{node} restarted during the soak:\n{transcript}"
        );
    }

    println!(
        "| node | heap live after warm-up / at the end (MiB) | heap peak (MiB) | RSS after warm-up / at the end (MiB) | of which private at the end | compute p50, first / last sixth (ms) | input hop p50, first / last sixth (ms) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for node in LONG_LIVED {
        let samples = memory.get(node).cloned().unwrap_or_default();
        let first = samples.iter().find(|m| m.at >= WARM_UP).copied();
        let last = samples.last().copied();
        // Each summary line with work in it: (compute p50, pacing input's hop p50), ms.
        let windows: Vec<(f64, f64)> = launch
            .seen
            .iter()
            .filter(|l| {
                l.starts_with(&format!("[{node}] ")) && l.contains(&format!("{node} summary"))
            })
            .filter(|l| {
                field(l, "clouds")
                    .or(field(l, "parts"))
                    .or(field(l, "frames"))
                    .unwrap_or(0.0)
                    > 0.0
            })
            .filter_map(|l| Some((field(l, "compute_p50_ms")?, field(l, "hop_p50_ms")?)))
            .filter(|&(compute, _)| compute > 0.0)
            .collect();
        let compute = first_and_last_sixth(&windows.iter().map(|w| w.0).collect::<Vec<_>>());
        let hop = first_and_last_sixth(&windows.iter().map(|w| w.1).collect::<Vec<_>>());
        let heaps = (first.and_then(|m| m.heap), last.and_then(|m| m.heap));
        println!(
            "| {node} | {} | {} | {} | {} | {} | {} |",
            match heaps {
                (Some(a), Some(b)) => format!("{} / {}", mib(a.0), mib(b.0)),
                _ => "-".into(),
            },
            heaps.1.map_or("-".into(), |h| mib(h.1)),
            match (first, last) {
                (Some(a), Some(b)) =>
                    format!("{} / {}", mib(a.resident_bytes()), mib(b.resident_bytes())),
                _ => "-".into(),
            },
            last.map_or("-".into(), |m| mib(m.resident.anonymous_bytes)),
            compute.map_or("-".into(), |(a, b)| format!("{a:.1} / {b:.1}")),
            hop.map_or("-".into(), |(a, b)| format!("{a:.2} / {b:.2}")),
        );
        match heaps {
            // The leak check: live bytes do not depend on what the allocator keeps. Between
            // frames a node holds its buffers and the last frame's results, which vary a
            // little with the scene.
            (Some((first, _)), Some((last, _))) if first > 0 => {
                let allowed = first + (first / 20).max(2 << 20);
                if last > allowed {
                    failures.push(format!(
                        "{node}: heap live grew from {first} B to {last} B (allowed {allowed})"
                    ));
                }
            }
            _ => failures.push(format!(
                "{node}: no heap counters on health after warm-up ({heaps:?})"
            )),
        }
        if let (Some(first), Some(last)) = (first, last) {
            // Bounded, not flat: glibc and mimalloc keep freed pages (mimalloc purges what
            // stays unused for a second), the sensor's reserved buffers are touched as far
            // as the largest frame so far, and iceoryx2's pools as far as its queues filled.
            let (first, last) = (first.resident_bytes(), last.resident_bytes());
            let allowed = first + (first / 4).max(16 << 20);
            if last > allowed {
                failures.push(format!("{node}: RSS grew from {first} B to {last} B"));
            }
        }
        if PERCEPTION.contains(&node) {
            for (what, ends) in [("compute", compute), ("input hop", hop)] {
                match ends {
                    Some((a, b)) if b > 2.0 * a + 5.0 => failures.push(format!(
                        "{node}: {what} p50 {a:.2} ms in the first sixth, {b:.2} ms in the last"
                    )),
                    None => failures.push(format!("{node}: no summary with work in it")),
                    _ => {}
                }
            }
            let stop = launch.seen.iter().find(|l| {
                l.starts_with(&format!("[{node}] ")) && l.contains(&format!("{node} stopping:"))
            });
            match stop {
                Some(line) => {
                    for key in ["lost", "invalid"] {
                        if field(line, key) != Some(0.0) {
                            failures.push(format!("{node}: {key} is not 0: {line}"));
                        }
                    }
                }
                None => failures.push(format!("{node}: no stop summary")),
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}\n{transcript}");
}

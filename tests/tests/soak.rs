//! A soak of the realtime main graph: the policy restarted after every episode (`restart =
//! "always"`), so one long-lived sim, sensor, segmenter, affordance and trajectory serve
//! episode after episode for `PARTA_SOAK_S` seconds (default 120: CI's bounded run; the
//! documented run is 3600). Asserted: episodes keep ending with an outcome; no long-lived node
//! restarts; their resident memory is flat (last sample against the first after warm-up,
//! within a quarter or 16 MB);
//! the perception nodes' compute time in the last report window is not above the first's
//! by more than load noise; and nothing is lost or invalid beyond the counted overflow.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use parta_e2e::{
    Launch, launch_node, make_realtime, node_settings, scratch_file, sim_launch, unique_namespace,
    write_launch_doc,
};

const LONG_LIVED: [&str; 5] = ["sim", "sensor", "segmenter", "affordance", "trajectory"];
const PERCEPTION: [&str; 3] = ["sensor", "segmenter", "affordance"];
/// Memory sampled before this is warm-up (weights, first frames, allocator pools).
const WARM_UP: Duration = Duration::from_secs(30);
const SAMPLE_EVERY: Duration = Duration::from_secs(5);

fn soak_seconds() -> u64 {
    parta_e2e::env_count("PARTA_SOAK_S", 120)
}

/// Resident set size of `pid` in kB.
fn rss_kb(pid: i32) -> Option<u64> {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
}

fn field(line: &str, key: &str) -> Option<f64> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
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
    let mut launch = Launch::start(&file, &unique_namespace("soak"));

    let started = Instant::now();
    let mut pids = BTreeMap::new();
    for node in LONG_LIVED {
        let pid = launch
            .pid_of(node, Duration::from_secs(20))
            .unwrap_or_else(|| panic!("no pid for {node}:\n{}", launch.transcript()));
        pids.insert(node, pid);
    }
    let mut rss: BTreeMap<&str, Vec<(Duration, u64)>> = BTreeMap::new();
    while started.elapsed() < duration {
        // Reading the output as it comes keeps the pipes drained.
        launch.wait_for(SAMPLE_EVERY, |_| false);
        if launch.seen.iter().any(|l| l.contains("graph stopped")) {
            break;
        }
        let at = started.elapsed();
        for (node, pid) in &pids {
            if let Some(kb) = rss_kb(*pid) {
                rss.entry(node).or_default().push((at, kb));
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
        "| node | RSS after warm-up (MB) | RSS at the end (MB) | compute p50 first / last window (ms) |"
    );
    println!("|---|---|---|---|");
    let mut failures = Vec::new();
    for node in LONG_LIVED {
        let samples = rss.get(node).cloned().unwrap_or_default();
        let first = samples.iter().find(|(t, _)| *t >= WARM_UP).map(|s| s.1);
        let last = samples.last().map(|s| s.1);
        let windows: Vec<f64> = launch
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
            .filter_map(|l| field(l, "compute_p50_ms"))
            .filter(|&p| p > 0.0)
            .collect();
        println!(
            "| {node} | {} | {} | {} |",
            first.map_or("-".into(), |k| format!("{:.1}", k as f64 / 1024.0)),
            last.map_or("-".into(), |k| format!("{:.1}", k as f64 / 1024.0)),
            match (windows.first(), windows.last()) {
                (Some(a), Some(b)) => format!("{a:.1} / {b:.1}"),
                _ => "-".into(),
            }
        );
        if let (Some(first), Some(last)) = (first, last) {
            // Flat: allocator pools and caches settle after warm-up; a leak grows with the
            // frames served. The bound is loose (a quarter, at least 16 MB) because the CI
            // window is short and the first minutes still grow (the affordance node: +8 MB
            // in the first 2 minutes); a slow leak shows in the documented 1-hour run, where
            // the same bound applies (docs/reliability.md).
            let allowed = first + (first / 4).max(16 * 1024);
            if last > allowed {
                failures.push(format!("{node}: RSS grew from {first} kB to {last} kB"));
            }
        }
        if PERCEPTION.contains(&node) {
            match (windows.first(), windows.last()) {
                (Some(&a), Some(&b)) if b > 2.0 * a + 5.0 => failures.push(format!(
                    "{node}: compute p50 {a:.1} ms in the first window, {b:.1} ms in the last"
                )),
                (None, _) => failures.push(format!("{node}: no summary with work in it")),
                _ => {}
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

//! The supervisor with real child processes: restart on failure, give-up limits, stop-graph
//! exits, killing what ignores SIGTERM.

use std::time::{Duration, Instant};

use parta_e2e::{Launch, process_alive, started_pid, unique_namespace};

fn write_launch(name: &str, text: &str) -> std::path::PathBuf {
    parta_e2e::write_launch("e2e", name, text)
}

#[test]
fn killed_node_comes_back_within_a_second_and_data_flows_again() {
    let mut launch = Launch::start(
        "launch/runtime-test.toml".as_ref(),
        &unique_namespace("restart"),
    );
    let flowing = launch.wait_for(Duration::from_secs(20), |l| {
        l.starts_with("[sink] camera/depth: frames=") && !l.contains("frames=0 ")
    });
    assert!(flowing.is_some(), "no frames:\n{}", launch.transcript());
    let source = launch
        .pid_of("source", Duration::from_secs(5))
        .expect("source pid logged");

    let killed_at = Instant::now();
    // SAFETY: signalling a process this test's graph started.
    unsafe { libc::kill(source, libc::SIGKILL) };
    let restarted = launch.wait_for(Duration::from_secs(5), |l| {
        started_pid(l, "source").is_some_and(|pid| pid != source)
    });
    let restart_delay = killed_at.elapsed();
    assert!(
        restarted.is_some(),
        "source not restarted:\n{}",
        launch.transcript()
    );
    assert!(
        restart_delay < Duration::from_secs(1),
        "restart took {restart_delay:?}"
    );
    assert!(
        launch.seen.iter().any(|l| l.contains("killed by signal 9")),
        "exit not logged with its status:\n{}",
        launch.transcript()
    );

    // Frames flow again: a report after the restart shows a frame count higher than before.
    let frames = |line: &str| -> u64 {
        line.split("frames=")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    let before = frames(flowing.as_deref().unwrap_or_default());
    let flowing_again = launch.wait_for(Duration::from_secs(10), |l| {
        l.starts_with("[sink] camera/depth: frames=") && frames(l) > before + 15
    });
    assert!(
        flowing_again.is_some(),
        "no frames after restart:\n{}",
        launch.transcript()
    );
    launch.signal(libc::SIGTERM);
    assert_eq!(
        launch.finish(Duration::from_secs(10)),
        Some(0),
        "{}",
        launch.transcript()
    );
}

#[test]
fn node_that_ignores_sigterm_is_killed_after_its_stop_timeout() {
    let file = write_launch(
        "stubborn",
        r#"
[graph]
name = "stubborn"
shutdown_timeout_ms = 5000

[[node]]
name = "stubborn"
executable = "/bin/sh"
args = ["-c", "trap '' TERM; echo up; while true; do sleep 0.05; done"]
stop_timeout_ms = 300
"#,
    );
    let mut launch = Launch::start(&file, &unique_namespace("stubborn"));
    assert!(
        launch
            .wait_for(Duration::from_secs(10), |l| l == "[stubborn] up")
            .is_some(),
        "{}",
        launch.transcript()
    );
    let pid = launch
        .pid_of("stubborn", Duration::from_secs(10))
        .expect("pid");
    let asked = Instant::now();
    launch.signal(libc::SIGINT);
    let code = launch.finish(Duration::from_secs(10));
    assert!(
        asked.elapsed() < Duration::from_secs(3),
        "took {:?}",
        asked.elapsed()
    );
    assert_eq!(
        code,
        Some(1),
        "a node that had to be killed fails the graph:\n{}",
        launch.transcript()
    );
    assert!(
        launch
            .seen
            .iter()
            .any(|l| l.contains("did not stop in time")),
        "{}",
        launch.transcript()
    );
    assert!(!process_alive(pid));
}

#[test]
fn failing_node_is_restarted_up_to_its_limit_then_fails_the_graph() {
    let file = write_launch(
        "flaky",
        r#"
[graph]
name = "flaky"

[[node]]
name = "flaky"
executable = "/bin/sh"
args = ["-c", "echo attempt; exit 3"]
restart = "on-failure"
max_restarts = 2
backoff_ms = 10
"#,
    );
    let mut launch = Launch::start(&file, &unique_namespace("flaky"));
    let code = launch.finish(Duration::from_secs(10));
    assert_eq!(code, Some(1), "{}", launch.transcript());
    let attempts = launch
        .seen
        .iter()
        .filter(|l| *l == "[flaky] attempt")
        .count();
    assert_eq!(
        attempts,
        3,
        "first run + 2 restarts:\n{}",
        launch.transcript()
    );
    assert!(launch.seen.iter().any(|l| l.contains("exit code 3")));
    assert!(
        launch
            .seen
            .iter()
            .any(|l| l.contains("restart limit reached"))
    );
}

/// Restarts are budgeted per window, not per life: a node failing every 0.3 s with a 0.2 s
/// window is restarted past `max_restarts`, and its backoff never doubles, since no earlier
/// failure is still in the window. The same node with the default minute-long window is given
/// up after its budget.
#[test]
fn failures_older_than_the_restart_window_neither_spend_the_budget_nor_double_the_backoff() {
    let flaky = |window: &str| {
        format!(
            r#"
[graph]
name = "flaky-window"

[[node]]
name = "flaky"
executable = "/bin/sh"
args = ["-c", "echo attempt; sleep 0.3; exit 3"]
restart = "on-failure"
max_restarts = 2
backoff_ms = 10
{window}
"#
        )
    };
    let file = write_launch("flaky-window", &flaky("restart_window_ms = 200"));
    let mut launch = Launch::start(&file, &unique_namespace("flaky-window"));
    let attempts = |launch: &Launch| {
        launch
            .seen
            .iter()
            .filter(|l| *l == "[flaky] attempt")
            .count()
    };
    let counted = std::cell::Cell::new(0);
    let enough = launch.wait_for(Duration::from_secs(20), |line| {
        counted.set(counted.get() + usize::from(line == "[flaky] attempt"));
        counted.get() >= 6
    });
    assert!(
        enough.is_some(),
        "fewer than 6 attempts:\n{}",
        launch.transcript()
    );
    launch.signal(libc::SIGINT);
    launch.finish(Duration::from_secs(10));
    assert!(attempts(&launch) >= 6);
    let transcript = launch.transcript();
    assert!(
        !transcript.contains("restart limit reached"),
        "gave up although every earlier failure had left the window:\n{transcript}"
    );
    let scheduled: Vec<&String> = launch
        .seen
        .iter()
        .filter(|l| l.contains("restart scheduled"))
        .collect();
    assert!(scheduled.len() >= 5, "{transcript}");
    for line in &scheduled {
        assert!(
            line.contains("delay_ms=10 ") && line.contains("recent=1"),
            "the backoff grew or a failure stayed in the window: {line}"
        );
    }

    let file = write_launch("flaky-minute", &flaky(""));
    let mut launch = Launch::start(&file, &unique_namespace("flaky-minute"));
    assert_eq!(launch.finish(Duration::from_secs(20)), Some(1));
    assert_eq!(attempts(&launch), 3, "{}", launch.transcript());
    let delays: Vec<bool> = launch
        .seen
        .iter()
        .filter(|l| l.contains("restart scheduled"))
        .map(|l| l.contains("delay_ms=20 "))
        .collect();
    assert_eq!(
        delays,
        [false, true],
        "10 ms, then doubled:\n{}",
        launch.transcript()
    );
}

#[test]
fn node_finishing_cleanly_stops_the_graph_with_success() {
    let file = write_launch(
        "finisher",
        r#"
[graph]
name = "finisher"

[[node]]
name = "server"
executable = "/bin/sh"
args = ["-c", "echo serving; while true; do sleep 0.05; done"]

[[node]]
name = "job"
executable = "/bin/sh"
args = ["-c", "sleep 0.2; echo done"]
after = ["server"]
"#,
    );
    let mut launch = Launch::start(&file, &unique_namespace("finisher"));
    let code = launch.finish(Duration::from_secs(10));
    assert_eq!(code, Some(0), "{}", launch.transcript());
    assert!(launch.seen.iter().any(|l| l == "[job] done"));
    // The server was stopped by the shutdown (sh dies of SIGTERM: an orderly stop).
    let server = launch
        .seen
        .iter()
        .find_map(|l| started_pid(l, "server"))
        .expect("pid");
    assert!(!process_alive(server));
}

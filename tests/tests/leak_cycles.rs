//! Leaks over many launches: launch → SIGKILL the launcher → relaunch, and launch → SIGINT,
//! `PARTA_LEAK_CYCLES` times each (default 10: CI's bounded run; the documented run is 100).
//! After every cycle no process of the graph is left, and the host's iceoryx2 files never
//! grow from one cycle to the next: a relaunch removes what the killed graph left, and a clean
//! stop removes its own. Alone in its test binary: it compares host-wide file listings.

use std::process::Command;
use std::time::{Duration, Instant};

use parta_e2e::{
    binary, iceoryx2_files, process_alive, runtime_test_graph_flowing, warm_up_iceoryx2,
    workspace_root,
};

/// The two tests compare host-wide listings: one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn cycles() -> usize {
    parta_e2e::env_count("PARTA_LEAK_CYCLES", 10) as usize
}

fn all_dead(pids: &[i32]) -> bool {
    let deadline = Instant::now() + Duration::from_secs(5);
    while pids.iter().any(|&p| process_alive(p)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    pids.iter().all(|&p| !process_alive(p))
}

#[test]
fn killed_and_relaunched_graphs_never_accumulate_files_or_processes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    warm_up_iceoryx2("leak-kill");
    let before = iceoryx2_files();
    let n = cycles();
    let mut running_counts = Vec::with_capacity(n);
    for cycle in 0..n {
        let (mut launch, pids) = runtime_test_graph_flowing(&format!("leak-kill-{cycle}"));
        // While running: this graph's files plus whatever the previous killed graph left,
        // which this launch removed at its start.
        running_counts.push(iceoryx2_files().len());
        launch.signal(libc::SIGKILL);
        launch.finish(Duration::from_secs(10));
        assert!(
            all_dead(&pids),
            "cycle {cycle}: a node outlived its SIGKILLed launcher ({pids:?})"
        );
    }
    println!("files while running, per cycle: {running_counts:?}");
    assert!(
        running_counts.iter().all(|&c| c == running_counts[0]),
        "iceoryx2 files grew across kill-relaunch cycles: {running_counts:?}"
    );
    let out = Command::new(binary("parta"))
        .current_dir(workspace_root())
        .arg("clean")
        .output()
        .expect("parta clean");
    assert!(out.status.success());
    assert_eq!(
        iceoryx2_files(),
        before,
        "files left after {n} cycles and parta clean"
    );
}

#[test]
fn clean_runs_leave_nothing_every_time() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    warm_up_iceoryx2("leak-clean");
    let before = iceoryx2_files();
    for cycle in 0..cycles() {
        let (mut launch, pids) = runtime_test_graph_flowing(&format!("leak-clean-{cycle}"));
        launch.signal(libc::SIGINT);
        assert_eq!(
            launch.finish(Duration::from_secs(10)),
            Some(0),
            "cycle {cycle}:\n{}",
            launch.transcript()
        );
        assert!(all_dead(&pids), "cycle {cycle}: a node survived ({pids:?})");
        assert_eq!(iceoryx2_files(), before, "cycle {cycle}: files left");
    }
}

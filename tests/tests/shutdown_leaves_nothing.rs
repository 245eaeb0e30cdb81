//! Ctrl-C on a launched graph leaves no child process and no iceoryx2 file behind.
//! Alone in its test binary: it compares host-wide file listings, which other graphs running
//! at the same time would change.

use std::time::Duration;

use parta_e2e::{iceoryx2_files, process_alive, runtime_test_graph_flowing, warm_up_iceoryx2};

#[test]
fn sigint_stops_every_node_and_removes_shared_memory() {
    warm_up_iceoryx2("sigint");
    let before = iceoryx2_files();
    let (mut launch, pids) = runtime_test_graph_flowing("sigint");
    assert!(pids.iter().all(|&p| process_alive(p)));

    launch.signal(libc::SIGINT);
    let code = launch.finish(Duration::from_secs(10));
    assert_eq!(
        code,
        Some(0),
        "launcher exit code:\n{}",
        launch.transcript()
    );
    for pid in pids {
        assert!(!process_alive(pid), "node pid {pid} survived the shutdown");
    }
    // Reverse start order: the source (started last) stops first.
    let stopped: Vec<&String> = launch
        .seen
        .iter()
        .filter(|l| l.contains(" stopped node="))
        .collect();
    assert_eq!(stopped.len(), 2, "{}", launch.transcript());
    assert!(
        stopped[0].contains("node=source") && stopped[1].contains("node=sink"),
        "{stopped:?}"
    );

    let after = iceoryx2_files();
    assert_eq!(
        before, after,
        "iceoryx2 files differ after the graph stopped"
    );
}

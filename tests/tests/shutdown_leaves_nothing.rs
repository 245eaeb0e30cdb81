//! Ctrl-C on a launched graph leaves no child process and no iceoryx2 file behind.
//! Alone in its test binary: it compares host-wide file listings, which other graphs running
//! at the same time would change.

use std::time::Duration;

use parta_e2e::{Launch, iceoryx2_files, process_alive, unique_namespace};

#[test]
fn sigint_stops_every_node_and_removes_shared_memory() {
    // iceoryx2 keeps one host-wide management segment for as long as the host runs; create it
    // before the "before" snapshot so only the graph's own files are compared.
    drop(
        parta_runtime::Runtime::builder("snapshot-warmup")
            .namespace(&unique_namespace("warmup"))
            .create()
            .expect("runtime"),
    );
    let before = iceoryx2_files();

    let mut launch = Launch::start(
        "launch/runtime-test.toml".as_ref(),
        &unique_namespace("sigint"),
    );
    let flowing = launch.wait_for(Duration::from_secs(20), |l| {
        l.starts_with("[sink] camera/depth: frames=") && !l.contains("frames=0 ")
    });
    assert!(
        flowing.is_some(),
        "no frames reported:\n{}",
        launch.transcript()
    );
    let pids: Vec<i32> = ["sink", "source"]
        .iter()
        .map(|node| {
            launch
                .pid_of(node, Duration::from_secs(5))
                .unwrap_or_else(|| panic!("no pid logged for {node}:\n{}", launch.transcript()))
        })
        .collect();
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

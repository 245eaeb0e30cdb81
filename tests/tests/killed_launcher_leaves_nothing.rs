//! A SIGKILLed launcher cannot clean up: its children die with it (`PR_SET_PDEATHSIG`), and
//! `parta clean` then removes every iceoryx2 file they left. Alone in its test binary: it
//! compares host-wide file listings, which other graphs running at the same time would change.

use std::process::Command;
use std::time::{Duration, Instant};

use parta_e2e::{
    binary, iceoryx2_files, process_alive, runtime_test_graph_flowing, warm_up_iceoryx2,
    workspace_root,
};

#[test]
fn parta_clean_removes_what_a_sigkilled_launchers_graph_left() {
    warm_up_iceoryx2("sigkill");
    let before = iceoryx2_files();
    let (mut launch, pids) = runtime_test_graph_flowing("sigkill");
    assert_ne!(
        iceoryx2_files(),
        before,
        "the graph has shared memory while it runs"
    );

    launch.signal(libc::SIGKILL);
    launch.finish(Duration::from_secs(10));
    let deadline = Instant::now() + Duration::from_secs(5);
    while pids.iter().any(|&p| process_alive(p)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    for pid in &pids {
        assert!(!process_alive(*pid), "node {pid} outlived its launcher");
    }
    assert_ne!(
        iceoryx2_files(),
        before,
        "nothing cleaned the killed graph's files yet"
    );

    let out = Command::new(binary("parta"))
        .current_dir(workspace_root())
        .arg("clean")
        .output()
        .expect("parta clean");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("after"));
    assert_eq!(iceoryx2_files(), before, "files left after parta clean");
}

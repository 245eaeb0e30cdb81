//! `parta bench ipc` and `parta bench trajectory` run end to end (tiny runs: this checks that
//! they work and report every row, not how fast anything is; the figures live in
//! docs/benchmarks.md).

use std::process::Command;

#[test]
fn bench_ipc_reports_every_transport_and_wait_mode() {
    let out = Command::new(env!("CARGO_BIN_EXE_parta"))
        .args([
            "bench",
            "ipc",
            "--messages",
            "40",
            "--throughput-messages",
            "40",
        ])
        .args(["--sizes", "64,65536"])
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<&str> = stdout.lines().filter(|l| l.starts_with("| 64")).collect();
    assert_eq!(rows.len(), 10, "5 cases x 2 sizes:\n{stdout}");
    for wanted in [
        "| parta | event |",
        "| raw | event |",
        "| socket | blocking read |",
        "| parta | busy-poll |",
        "| raw | busy-poll |",
    ] {
        assert_eq!(
            rows.iter().filter(|r| r.contains(wanted)).count(),
            2,
            "{wanted}:\n{stdout}"
        );
    }
    for row in rows {
        let p50: f64 = row
            .split('|')
            .nth(4)
            .and_then(|c| c.trim().parse().ok())
            .expect("p50 column");
        assert!(p50 > 0.0, "{row}");
    }
}

#[test]
fn bench_trajectory_runs_the_real_process() {
    let out = Command::new(env!("CARGO_BIN_EXE_parta"))
        .args(["bench", "trajectory", "--seconds", "1"])
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("cycle compute") && stdout.contains("cycle jitter"),
        "{stdout}"
    );
    let setpoints: u64 = stdout
        .split_whitespace()
        .find_map(|w| w.strip_prefix("setpoints="))
        .and_then(|n| n.parse().ok())
        .expect("setpoint count");
    assert!(
        setpoints > 500,
        "{setpoints} setpoints in 1 s at 1 kHz:\n{stdout}"
    );
}

//! A node's settings are checked with the node's own settings type before anything starts:
//! `parta launch --check` asks every parta node binary (`--check-settings`), and a node
//! started with wrong settings exits with the configuration-error code, which the supervisor
//! does not restart.

use std::process::Command;
use std::time::Duration;

use parta_e2e::{Launch, binary, unique_namespace, workspace_root};

fn write_launch(name: &str, text: &str) -> std::path::PathBuf {
    parta_e2e::write_launch("settings", name, text)
}

/// Three nodes, each with one wrong setting: an unknown enum value (sim), a negative count
/// (sensor), a value only the node's own check refuses (policy).
const WRONG: &str = r#"[graph]
name = "sim"

[[node]]
name = "sim"
executable = "parta-sim"
[node.settings]
seed = 0
[node.settings.object]
split = "tset"

[[node]]
name = "sensor"
executable = "parta-sensor"
[node.settings]
points = -5

[[node]]
name = "policy"
executable = "parta-policy"
[node.settings]
step_budget = 0
"#;

/// `parta launch --check FILE`: exit code, stdout, stderr.
fn check(file: &std::path::Path) -> (Option<i32>, String, String) {
    let out = Command::new(binary("parta"))
        .current_dir(workspace_root())
        .args(["launch", "--check"])
        .arg(file)
        .output()
        .expect("parta launch --check");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

#[test]
fn the_clock_is_the_graphs_and_a_lockstep_rate_follows_from_the_sim() {
    // A node that sets a clock of its own is refused at that node.
    let per_node = "[graph]\nname = \"c\"\nclock = \"lockstep\"\n\n[[node]]\nname = \"sim\"\n\
                    executable = \"parta-sim\"\n[node.settings]\nclock = \"realtime\"\n";
    let (code, _, stderr) = check(&write_launch("clock-per-node", per_node));
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("node[0].settings.clock") && stderr.contains("[graph]"),
        "{stderr}"
    );

    // A lockstep trajectory at 1 kHz beside a sim that steps at 240 Hz: refused at the key.
    let graph = |trajectory: &str| {
        format!(
            "[graph]\nname = \"c\"\nclock = \"lockstep\"\n\n[[node]]\nname = \"sim\"\n\
             executable = \"parta-sim\"\n[node.settings]\nphysics_hz = 240\n\n[[node]]\n\
             name = \"trajectory\"\nexecutable = \"parta-trajectory\"\n[node.settings]\n\
             {trajectory}\n"
        )
    };
    let (code, _, stderr) = check(&write_launch(
        "clock-rate",
        &graph("control_rate_hz = 1000"),
    ));
    assert_eq!(code, Some(2), "{stderr}");
    let line = stderr
        .lines()
        .find(|l| l.contains("node \"trajectory\""))
        .unwrap_or_else(|| panic!("no trajectory line in {stderr}"));
    assert!(
        line.contains(":15: ") && line.contains("control_rate_hz = 1000") && line.contains("240"),
        "{line}"
    );
    // Left out, it is derived (and the trajectory's own check, which needs it in lockstep,
    // passes).
    let (code, stdout, stderr) = check(&write_launch(
        "clock-derived",
        &graph("lockstep_settle_s = 0.3"),
    ));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("clock lockstep"), "{stdout}");
    // A trajectory started in lockstep without the rate (by hand, not by `parta launch`) is
    // refused by its own check, naming the key.
    let out = Command::new(binary("parta-trajectory"))
        .arg(parta_runtime::CHECK_SETTINGS_ARG)
        .env(parta_schemas::names::SETTINGS_ENV, "")
        .env(parta_schemas::names::CLOCK_ENV, "lockstep")
        .output()
        .expect("parta-trajectory --check-settings");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(stderr.contains("control_rate_hz"), "{stderr}");
}

#[test]
fn check_names_file_line_node_and_key_of_every_wrong_setting() {
    let file = write_launch("wrong", WRONG);
    let (code, _, stderr) = check(&file);
    assert_eq!(code, Some(2), "{stderr}");
    let at = |line: usize| format!("{}:{line}: ", file.display());
    let line_of = |needle: &str| {
        stderr
            .lines()
            .find(|l| l.contains(needle))
            .unwrap_or_else(|| panic!("no line with {needle:?} in:\n{stderr}"))
            .to_owned()
    };
    let sim = line_of("node \"sim\"");
    assert!(
        sim.contains(&at(10)) && sim.contains("split") && sim.contains("tset"),
        "{sim}"
    );
    let sensor = line_of("node \"sensor\"");
    assert!(
        sensor.contains(&at(16)) && sensor.contains("points"),
        "{sensor}"
    );
    let policy = line_of("node \"policy\"");
    assert!(
        policy.contains(&at(22)) && policy.contains("step_budget"),
        "{policy}"
    );
    assert!(!stderr.contains("backtrace"), "{stderr}");

    // The shipped graph passes, every node asked.
    let (code, _, stderr) = check(std::path::Path::new("launch/sim.toml"));
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn a_node_with_wrong_settings_exits_with_the_config_code_once_and_is_not_restarted() {
    let file = write_launch(
        "not-restarted",
        r#"[graph]
name = "not-restarted"
[graph.env]
RUST_BACKTRACE = "1"

[[node]]
name = "sensor"
executable = "parta-sensor"
restart = "on-failure"
max_restarts = 5
backoff_ms = 10
[node.settings]
points = -5
"#,
    );
    let mut launch = Launch::start(&file, &unique_namespace("not-restarted"));
    let code = launch.finish(Duration::from_secs(20));
    let transcript = launch.transcript();
    assert_eq!(code, Some(1), "{transcript}");
    assert!(transcript.contains("exit code 78"), "{transcript}");
    assert!(transcript.contains("not restarted"), "{transcript}");
    assert!(!transcript.contains("restarting"), "{transcript}");
    let refusals = launch
        .seen
        .iter()
        .filter(|l| l.starts_with("[sensor] error:") && l.contains("points"))
        .count();
    assert_eq!(refusals, 1, "one start, one line:\n{transcript}");
    assert!(!transcript.contains("stack backtrace"), "{transcript}");
}

#[test]
fn a_node_binary_checks_its_settings_alone_and_starts_nothing() {
    let run = |settings: &str| {
        Command::new(binary("parta-trajectory"))
            .arg(parta_runtime::CHECK_SETTINGS_ARG)
            .env("PARTA_SETTINGS", settings)
            .env("PARTA_NODE_NAME", "trajectory")
            .output()
            .expect("parta-trajectory --check-settings")
    };
    let ok = run("control_rate_hz = 240.0");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("settings ok"));
    let bad = run("control_rate_hz = -1.0");
    assert_eq!(bad.status.code(), Some(78));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(stderr.contains("control_rate_hz"), "{stderr}");
}

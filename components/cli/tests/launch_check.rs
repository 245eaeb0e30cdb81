//! `parta launch --check` through the real binary: every launch file in launch/ passes (with
//! every parta node's settings), and each kind of mistake is rejected with a message naming
//! the file, line and field.

use std::path::{Path, PathBuf};
use std::process::Command;

fn parta() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parta"))
}

fn launch_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../launch")
}

#[test]
fn every_shipped_launch_file_validates() {
    let mut checked = 0;
    for entry in std::fs::read_dir(launch_dir()).expect("launch/ exists") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            // From the repository root, as the README runs them: node settings such as the
            // weights path are relative to the working directory.
            let out = parta()
                .current_dir(launch_dir().join(".."))
                .arg("launch")
                .arg("--check")
                .arg(&path)
                .output()
                .expect("run");
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            checked += 1;
        }
    }
    assert!(checked >= 1);
}

const GOOD: &str = r#"[graph]
name = "t"

[[node]]
name = "a"
executable = "/bin/sh"
restart = "on-failure"
backoff_ms = 100

[[node]]
name = "b"
executable = "/bin/sh"
"#;

fn check(text: &str) -> (i32, String) {
    let dir = std::env::temp_dir().join(format!("parta-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!(
        "case-{:x}.toml",
        text.len() * 31 + text.bytes().map(|b| b as usize).sum::<usize>()
    ));
    std::fs::write(&path, text).expect("write");
    let out = parta()
        .arg("launch")
        .arg("--check")
        .arg(&path)
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        stderr.contains(&*path.to_string_lossy()),
        "error must name the file: {stderr}"
    );
    (out.status.code().unwrap_or(-1), stderr)
}

#[test]
fn check_accepts_a_good_file_and_starts_nothing() {
    let dir = std::env::temp_dir().join(format!("parta-check-good-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("good.toml");
    std::fs::write(&path, GOOD).expect("write");
    let out = parta()
        .arg("launch")
        .arg("--check")
        .arg(&path)
        .output()
        .expect("run");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("2 nodes in start order: a, b"));
}

#[test]
fn unknown_key() {
    let (code, err) = check(&GOOD.replace("backoff_ms = 100", "backof_ms = 100"));
    assert_eq!(code, 2);
    assert!(err.contains(":8:") && err.contains("backof_ms"), "{err}");
}

#[test]
fn duplicate_node_name() {
    let (code, err) = check(&GOOD.replace("name = \"b\"", "name = \"a\""));
    assert_eq!(code, 2);
    assert!(
        err.contains(":11:") && err.contains("node[1].name") && err.contains("duplicate"),
        "{err}"
    );
}

#[test]
fn missing_executable() {
    let (code, err) = check(&GOOD.replacen("/bin/sh", "/no/such/exe", 1));
    assert_eq!(code, 2);
    assert!(
        err.contains(":6:") && err.contains("node[0].executable") && err.contains("/no/such/exe"),
        "{err}"
    );
}

#[test]
fn misspelled_restart_policy() {
    let (code, err) = check(&GOOD.replace("on-failure", "on_failure"));
    assert_eq!(code, 2);
    assert!(
        err.contains(":7:") && err.contains("restart") && err.contains("on_failure"),
        "{err}"
    );
}

#[test]
fn negative_backoff() {
    let (code, err) = check(&GOOD.replace("backoff_ms = 100", "backoff_ms = -100"));
    assert_eq!(code, 2);
    assert!(
        err.contains(":8:") && err.contains("node[0].backoff_ms") && err.contains("non-negative"),
        "{err}"
    );
}

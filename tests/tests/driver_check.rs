//! `parta driver-check` on the drivers parta ships: the sim on either clock and the hardware
//! template pass every rule (the replay driver is checked in `replay.rs`, on the recording it
//! makes there), and a node that is no driver fails with the reason, exit 1.

use std::process::Command;

use parta_e2e::{binary, workspace_root};

fn driver_check(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(binary("parta"))
        .arg("driver-check")
        .args(args)
        .current_dir(workspace_root())
        .output()
        .expect("parta driver-check");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code(), text)
}

/// The report's line for `rule`.
fn line<'a>(report: &'a str, rule: &str) -> &'a str {
    report
        .lines()
        .find(|l| l.split_whitespace().nth(1) == Some(rule))
        .unwrap_or_else(|| panic!("no line for {rule}:\n{report}"))
}

#[test]
fn driver_check_passes_for_the_sim_on_either_clock_and_for_the_hardware_template() {
    for (file, clock, labels) in [
        ("launch/sim.toml", "lockstep", true),
        ("launch/sim-sensor.toml", "realtime", true),
        ("launch/driver-template.toml", "realtime", false),
    ] {
        let (code, report) = driver_check(&["--launch", file]);
        assert_eq!(code, Some(0), "{file}:\n{report}");
        assert!(report.contains(&format!("({clock} clock)")), "{report}");
        for rule in [
            "services",
            "schema-version",
            "payload",
            "rates",
            "stamps",
            "follows-setpoints",
            "holds-when-setpoints-stop",
        ] {
            assert!(line(&report, rule).starts_with("ok "), "{file}:\n{report}");
        }
        assert_eq!(
            line(&report, "services").contains("camera/labels"),
            labels,
            "only the sim publishes labels:\n{report}"
        );
    }
}

#[test]
fn driver_check_fails_with_the_reason_for_a_node_that_is_not_a_driver() {
    let (code, report) = driver_check(&[
        "--launch",
        "launch/sim-sensor.toml",
        "--node",
        "sensor",
        "--service-timeout-s",
        "3",
    ]);
    assert_eq!(code, Some(1), "{report}");
    let services = line(&report, "services");
    assert!(
        services.starts_with("FAIL") && services.contains("camera/depth, robot/state"),
        "{report}"
    );
    let (code, report) = driver_check(&["--launch", "launch/sim.toml", "--node", "nope"]);
    assert_eq!(code, Some(2), "{report}");
    assert!(
        report.contains("no node named \"nope\"") && report.contains("sim, sensor"),
        "{report}"
    );
}

//! `parta eval episodes --clock realtime` runs every node of the graph on the realtime clock:
//! each node's own word for it, from its reports on `health`, not the launch file's.

use std::process::Command;

use parta_e2e::{binary, scratch_file, workspace_root};

#[test]
fn eval_episodes_on_the_realtime_clock_runs_every_node_in_realtime() {
    let json = scratch_file("eval-clock", "report.json");
    let work = scratch_file("eval-clock", "work");
    let out = Command::new(binary("parta"))
        .current_dir(workspace_root())
        .args(["eval", "episodes", "--episodes", "1", "--clock", "realtime"])
        .args(["--timeout-s", "150", "--json"])
        .arg(&json)
        .arg("--work-dir")
        .arg(&work)
        // One step is enough to see every node run; realtime motions take seconds.
        .args(["--set", "policy.step_budget=1"])
        .args(["--set", "policy.motion_deadline_s=10.0"])
        .output()
        .expect("parta eval episodes");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let text = std::fs::read_to_string(&json)
        .unwrap_or_else(|e| panic!("no report at {}: {e}\n{stderr}", json.display()));
    let report: serde_json::Value = serde_json::from_str(&text).expect("report JSON");
    assert_eq!(report["clock"], "realtime", "{report:#}");
    let episode = &report["episodes"][0];
    assert_eq!(episode["timed_out"], false, "{episode:#}");
    let clocks = episode["truth"]["node_clocks"]
        .as_object()
        .unwrap_or_else(|| panic!("no node clocks: {episode:#}"));
    for node in [
        "sim",
        "sensor",
        "segmenter",
        "affordance",
        "trajectory",
        "policy",
    ] {
        assert_eq!(
            clocks.get(node).and_then(|c| c.as_str()),
            Some("realtime"),
            "{node} on {clocks:?}"
        );
    }
    assert_eq!(clocks.len(), 6, "{clocks:?}");
    // The policy's summary was read back typed: its step count is the row's.
    let steps = episode["summary"]["steps"].as_u64();
    assert!(steps.is_some_and(|s| s <= 1), "{episode:#}");
    assert_eq!(episode["steps"].as_u64(), steps);
    // The episode's launch file says so once, in [graph]; no node has a clock of its own.
    let episode_launch = std::fs::read_dir(&work)
        .expect("work dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "toml"))
        .expect("the episode's launch file");
    let doc: toml::Table =
        toml::from_str(&std::fs::read_to_string(&episode_launch).expect("read")).expect("TOML");
    assert_eq!(doc["graph"]["clock"].as_str(), Some("realtime"));
    let no_node_clock = doc["node"]
        .as_array()
        .expect("nodes")
        .iter()
        .all(|n| n.get("settings").and_then(|s| s.get("clock")).is_none());
    assert!(no_node_clock, "a node with a clock of its own: {doc:#?}");
}

//! The launched main graph on a mesh asset (`launch/mesh-cabinet.toml`: the sim loads
//! `assets/mesh-cabinet`, a PartNet-Mobility style URDF of OBJ and STL meshes with a
//! `package://` URI): the six processes run an episode on it end to end — perception sees the
//! asset's parts and the policy acts on them — with no node restarted. Whether the shipped
//! weights open this unseen object is not asserted (they have not been trained on it); that the
//! graph runs on it is.

use std::time::Duration;

use parta_e2e::{Launch, launch_node, node_settings, unique_namespace, workspace_root};

const MESH_LAUNCH_FILE: &str = "launch/mesh-cabinet.toml";

#[test]
fn the_launched_graph_runs_an_episode_on_a_mesh_asset() {
    let root = workspace_root();
    let text = std::fs::read_to_string(root.join(MESH_LAUNCH_FILE)).expect(MESH_LAUNCH_FILE);
    let mut doc: toml::Table = toml::from_str(&text).expect("launch TOML");
    // A test's working directory is not the repository root: every path made absolute.
    let weights = parta_e2e::shipped_weights().display().to_string();
    for node in ["segmenter", "affordance"] {
        node_settings(&mut doc, node).insert("weights".into(), weights.clone().into());
    }
    let object = node_settings(&mut doc, "sim")
        .get_mut("object")
        .and_then(toml::Value::as_table_mut)
        .expect("the sim's object settings");
    let urdf = root.join(object["urdf_file"].as_str().expect("urdf_file"));
    let packages: Vec<toml::Value> = object["package_path"]
        .as_array()
        .expect("package_path")
        .iter()
        .map(|p| {
            root.join(p.as_str().expect("a path"))
                .display()
                .to_string()
                .into()
        })
        .collect();
    object.insert("urdf_file".into(), urdf.display().to_string().into());
    object.insert("package_path".into(), packages.into());
    // Two steps are enough to see the policy act on the asset's parts.
    let summary = parta_e2e::scratch_file("e2e-mesh-asset", "summary.json");
    let policy = node_settings(&mut doc, "policy");
    policy.insert("step_budget".into(), 2.into());
    policy.insert("summary_file".into(), summary.display().to_string().into());
    assert!(launch_node(&mut doc, "sim").contains_key("executable"));
    let file = parta_e2e::write_launch_doc("e2e-mesh-asset", &doc, "mesh-cabinet.toml");

    let mut launch = Launch::start(&file, &unique_namespace("mesh-asset"));
    let exit = launch.finish(Duration::from_secs(240));
    let transcript = launch.transcript();
    assert!(
        matches!(exit, Some(0 | 1)),
        "the graph ends with the policy's verdict (0 opened, 1 not), not a crash: {exit:?}\n{transcript}"
    );
    assert!(
        transcript.contains("sim up object=") && transcript.contains("mobility.urdf"),
        "the sim loaded the mesh asset:\n{transcript}"
    );
    assert!(
        !transcript.contains("restarting"),
        "no node restarted:\n{transcript}"
    );
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary)
            .unwrap_or_else(|e| panic!("no policy summary: {e}\n{transcript}")),
    )
    .expect("summary JSON");
    assert_eq!(summary["steps"], 2, "{summary}");
    let records = summary["step_records"].as_array().expect("step records");
    assert_eq!(records.len(), 2, "{summary}");
    println!(
        "mesh asset: launcher exit {exit:?}, {} ({}), progress {}",
        summary["outcome"], summary["reason"], summary["progress"]
    );
}

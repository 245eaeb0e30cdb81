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
    parta_e2e::absolute_weights(&mut doc);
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
    // One step when the first one opens a part, else the whole budget.
    let steps = summary["steps"].as_u64().expect("steps");
    assert!((1..=2).contains(&steps), "{summary}");
    let records = summary["step_records"].as_array().expect("step records");
    assert_eq!(records.len() as u64, steps, "{summary}");
    assert!(
        steps == 2 || summary["success"] == true,
        "an episode that stopped early was a perceived success: {summary}"
    );
    println!(
        "mesh asset: launcher exit {exit:?}, {} ({}), progress {}",
        summary["outcome"], summary["reason"], summary["progress"]
    );
}

fn parta_eval(args: &[&str], json: &std::path::Path) -> (bool, serde_json::Value, String) {
    let (status, doc, text) = parta_e2e::parta_eval(args, json);
    (status.success(), doc, text)
}

/// The row of `part` in a `parta eval --urdf` result.
fn part_row<'a>(doc: &'a serde_json::Value, part: &str) -> &'a serde_json::Value {
    doc["parts"]
        .as_array()
        .and_then(|rows| rows.iter().find(|r| r["part"] == part))
        .unwrap_or_else(|| panic!("no row for {part}: {doc}"))
}

/// `parta eval --urdf` on a mesh asset the test writes (a `package://` door, an STL drawer,
/// handles drawn into their meshes): the scripted expert opens each part alone, the learned
/// policy's episodes are reported per part, and the same episode through the launched graph
/// decides as in process (the URDF and its package path reach the sim process).
#[test]
fn parta_eval_urdf_reports_each_part_of_a_mesh_asset() {
    let dir = std::env::temp_dir().join(format!("parta-eval-urdf-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let urdf = parta_world::mesh_fixture::write_mesh_fixture(&dir).expect("the asset");
    let packages = dir.join("packages");
    let (urdf, packages) = (urdf.to_str().unwrap(), packages.to_str().unwrap());

    // Without the package path its door's mesh is not found: the error names the URI.
    let (ok, _, text) = parta_eval(
        &["--method", "scripted-expert", "--urdf", urdf],
        &dir.join("refused.json"),
    );
    assert!(
        !ok && text.contains("package://cabinet_meshes/meshes/door.obj"),
        "{text}"
    );

    // Nothing to open: refused, naming the file.
    let fixed = dir.join("shelf.urdf");
    std::fs::write(
        &fixed,
        r#"<robot name="shelf"><link name="base"><collision><geometry><box size="0.4 0.6 0.8"/></geometry></collision></link></robot>"#,
    )
    .unwrap();
    let (ok, _, text) = parta_eval(
        &["--method", "ours", "--urdf", fixed.to_str().unwrap()],
        &dir.join("fixed.json"),
    );
    assert!(
        !ok && text.contains("shelf.urdf") && text.contains("no door or drawer"),
        "{text}"
    );

    let (ok, doc, text) = parta_eval(
        &[
            "--method",
            "scripted-expert",
            "--urdf",
            urdf,
            "--package-path",
            packages,
        ],
        &dir.join("expert.json"),
    );
    assert!(ok, "{text}");
    for part in ["link_door", "link_drawer"] {
        let row = part_row(&doc, part);
        assert_eq!(row["opened"], 1, "the expert opens {part}: {row}\n{text}");
        assert_eq!(row["episodes"], 1, "{row}");
    }
    assert_eq!(part_row(&doc, "every task")["opened"], 2, "{text}");

    let (ok, doc, text) = parta_eval(
        &[
            "--method",
            "ours",
            "--urdf",
            urdf,
            "--package-path",
            packages,
            "--launch",
            "launch/mesh-cabinet.toml",
            "--objects",
            "2",
            "--threads",
            "1",
            "--set",
            "policy.step_budget=2",
            "--through-graph",
            "1",
            "--work-dir",
            dir.join("graph").to_str().unwrap(),
        ],
        &dir.join("ours.json"),
    );
    assert!(ok, "in process and through the graph agree:\n{text}");
    let episodes = doc["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 2, "{text}");
    for e in episodes {
        assert_eq!(e["object"], "urdf", "{e}");
        assert_eq!(e["tasks"].as_array().map(Vec::len), Some(2), "{e}");
        assert!(
            e["steps"].as_u64().is_some_and(|s| (1..=2).contains(&s)),
            "{e}"
        );
    }
    for part in ["link_door", "link_drawer", "any part"] {
        let row = part_row(&doc, part);
        assert_eq!(
            row["episodes"], 2,
            "{part} was a task of both episodes: {row}"
        );
        let opened = row["opened"].as_u64().unwrap();
        let rate = row["rate"].as_f64().unwrap();
        assert!((rate - opened as f64 / 2.0).abs() < 1e-9, "{row}");
    }
    assert_eq!(doc["through_graph"][0]["same"], true, "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

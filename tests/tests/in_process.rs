//! `parta eval --method ...` runs episodes in one process with the libraries the graph's
//! processes run; these tests check that it decides as the launched graph does, on the main
//! job's object, by running the same episode both ways (`--through-graph`).

use parta_e2e::parta_eval as eval;

/// Runs `ours` on one object of `category` and `split` in process and through the launched
/// graph (`--through-graph 1`, one worker, `settings` as `--set`); asserts the command
/// succeeded and both ways made the same steps and outcome; returns the in-process episode.
fn one_object_both_ways(
    name: &str,
    split: &str,
    category: &str,
    settings: &[&str],
) -> serde_json::Value {
    method_both_ways("ours", name, split, category, settings)
}

/// [`one_object_both_ways`] for any learned `method`.
fn method_both_ways(
    method: &str,
    name: &str,
    split: &str,
    category: &str,
    settings: &[&str],
) -> serde_json::Value {
    let dir = std::env::temp_dir().join(format!("parta-in-process-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("episodes.json");
    let work = dir.join("graph");
    let mut args = vec![
        "--method",
        method,
        "--objects",
        "1",
        "--split",
        split,
        "--category",
        category,
        "--threads",
        "1",
        "--through-graph",
        "1",
        "--work-dir",
        work.to_str().unwrap(),
    ];
    for s in settings {
        args.extend(["--set", s]);
    }
    let (status, doc, text) = eval(&args, &json);
    assert!(status.success(), "parta eval failed:\n{text}");
    let comparison = &doc["through_graph"][0];
    assert_eq!(comparison["same"], true, "{comparison}\n{text}");
    std::fs::remove_dir_all(&dir).ok();
    doc["episodes"][0].clone()
}

/// The main job's object (storage furniture, train split, seed 0) in process and through the
/// launched graph: the same steps and outcome, and in process the door really opens.
#[test]
fn in_process_episode_decides_as_the_launched_graph_on_the_main_jobs_object() {
    let episode = one_object_both_ways("main", "train", "storage_furniture", &[]);
    let steps = episode["records"].as_array().expect("step records");
    assert!(!steps.is_empty(), "{episode}");
    // What the sim says, not what the policy perceived: a door ends open by half its range.
    assert_eq!(episode["success"], true, "{episode}");
    let last = episode["parts"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|p| p["last"].as_f64())
        .fold(0.0, f64::max);
    assert!(last >= 0.5, "{episode}");
}

/// The main job's object turned a quarter about the vertical axis (its front along +y, the
/// camera and the gripper turned with it) with the camera-frame weights, which turn each
/// cloud by the camera's bearing from it: the door opens, and the launched graph, whose
/// segmenter and affordance processes read the camera from each cloud's header, decides the
/// same. (The world-frame weights of the launch file open 73 of 224 test episodes so turned,
/// against 193 unturned: docs/benchmarks.md "The frame from the camera".)
#[test]
fn camera_frame_weights_open_the_main_jobs_object_turned_a_quarter() {
    let episode = one_object_both_ways(
        "turned",
        "train",
        "storage_furniture",
        &[
            "segmenter.weights=\"weights/parta-scenes-camera.safetensors\"",
            "affordance.weights=\"weights/parta-affordance-camera.safetensors\"",
            "sim.object.yaw=1.5707964",
        ],
    );
    assert_eq!(episode["success"], true, "{episode}");
}

/// The first shipped weights (`parta-small`) in place of the launch file's: with them the table
/// below takes the steps these tests are about (a park between two steps, a hook on a drawer
/// whose handle the segmentation misses), where the newer weights see the handle and open the
/// drawer in one pull. The policy is the launch file's informed one.
const ON_PARTA_SMALL: [&str; 2] = [
    "segmenter.weights=\"weights/parta-small.safetensors\"",
    "affordance.weights=\"weights/parta-small.safetensors\"",
];

/// The informed policy on an object where parking once went elsewhere in the graph than in
/// process (the park's target was the first robot state each side happened to see): the same
/// steps both ways.
#[test]
fn parking_informed_policy_decides_as_the_launched_graph() {
    // Without hooks: the park is what is compared.
    let mut settings = ON_PARTA_SMALL.to_vec();
    settings.push("policy.hook_handleless_parts=false");
    let episode = one_object_both_ways("park", "test", "table", &settings);
    let steps = episode["records"].as_array().expect("step records");
    assert!(steps.len() >= 2, "parks happen between steps: {steps:?}");
}

/// The same table with hooks: the segmentation sees no handle on the drawer, so the closed
/// fingers come down behind the top of its front and draw it out, the same way both ways,
/// and the sim says it opened.
#[test]
fn a_hooked_drawer_opens_as_the_launched_graph_decides() {
    let episode = one_object_both_ways("hook", "test", "table", &ON_PARTA_SMALL);
    let first = &episode["records"][0];
    assert_eq!(first["primitive"], "push", "a hook: {first}");
    assert_eq!(first["class"], "slider_drawer", "{first}");
    assert_eq!(episode["success"], true, "{episode}");
}

/// The M-Where2Act baseline swaps the affordance process's weights for the point-level
/// network's and gives it the sim's part masks: the graph, launched with the same
/// overrides, decides as the episode in process; every step acts on a point of a part the
/// sim labelled. Weights that are not there are named before any episode.
#[test]
fn m_where2act_decides_as_the_launched_graph() {
    let episode = method_both_ways("m-where2act", "w2a", "test", "microwave", &[]);
    let steps = episode["records"].as_array().expect("step records");
    assert!(!steps.is_empty(), "{episode}");
    for step in steps {
        assert!(step["instance"].as_i64().unwrap_or(-1) >= 0, "{step}");
    }
    let dir = std::env::temp_dir().join(format!("parta-in-process-w2a-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (status, _, text) = eval(
        &[
            "--method",
            "m-where2act",
            "--objects",
            "1",
            "--set",
            "affordance.weights=\"weights/none.safetensors\"",
        ],
        &dir.join("missing.json"),
    );
    assert!(!status.success(), "{text}");
    assert!(text.contains("none.safetensors"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The same seeds give the same episodes, whatever the number of workers.
#[test]
fn in_process_episodes_do_not_depend_on_the_number_of_workers() {
    let dir = std::env::temp_dir().join(format!("parta-in-process-w-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |threads: &str| {
        let json = dir.join(format!("w{threads}.json"));
        let (status, doc, text) = eval(
            &[
                "--method",
                "random",
                "--objects",
                "2",
                "--split",
                "test",
                "--category",
                "safe",
                "--threads",
                threads,
            ],
            &json,
        );
        assert!(status.success(), "{text}");
        doc["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["seed"].clone(), e["records"].clone(), e["parts"].clone()))
            .collect::<Vec<_>>()
    };
    let (one, two) = (run("1"), run("2"));
    assert_eq!(one.len(), 2);
    // Wall-clock fields differ; decisions and truth may not.
    let strip = |v: &[(serde_json::Value, serde_json::Value, serde_json::Value)]| {
        v.iter()
            .map(|(seed, records, parts)| {
                let steps: Vec<_> = records
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|r| {
                        (
                            r["instance"].clone(),
                            r["primitive"].clone(),
                            r["point_index"].clone(),
                            r["result"].clone(),
                            r["progress_after"].clone(),
                        )
                    })
                    .collect();
                (seed.clone(), steps, parts.clone())
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&one), strip(&two));
    std::fs::remove_dir_all(&dir).ok();
}

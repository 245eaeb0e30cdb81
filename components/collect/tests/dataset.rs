//! Datasets: determinism, resuming, mismatch and corruption errors, stats and show.

use std::path::{Path, PathBuf};

use parta_collect::collect::{MANIFEST_FILE, shard_file};
use parta_collect::show::show_scene;
use parta_collect::stats::dataset_stats;
use parta_collect::{CollectConfig, CollectError, Preset, RunOptions, collect};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parta-collect-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn tiny() -> CollectConfig {
    CollectConfig {
        seed: 7,
        ..CollectConfig::preset(Preset::Tiny)
    }
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| {
            let e = e.expect("entry");
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).expect("read"),
            )
        })
        .collect();
    out.sort();
    out
}

fn opts(threads: usize, max_shards: Option<usize>) -> RunOptions {
    RunOptions {
        threads: Some(threads),
        max_shards,
        progress: false,
    }
}

#[test]
fn same_seed_same_bytes_and_resume_matches() {
    let config = tiny();
    let a = temp_dir("a");
    let s = collect(&a, &config, &opts(2, None)).expect("run a");
    assert!(s.complete && s.shards_written == config.shard_count());
    assert!(s.trials > 0, "the tiny dataset must hold trials");

    // One thread, killed after one shard, then resumed on two threads.
    let b = temp_dir("b");
    let s1 = collect(&b, &config, &opts(1, Some(1))).expect("run b, part 1");
    assert_eq!(s1.shards_written, 1);
    assert!(!s1.complete);
    let s2 = collect(&b, &config, &opts(2, None)).expect("run b, part 2");
    assert_eq!(s2.shards_skipped, 1);
    assert!(s2.complete);

    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(
        fa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        fb.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs between the runs");
    }

    // Another seed gives other data.
    let c = temp_dir("c");
    collect(
        &c,
        &CollectConfig {
            seed: 8,
            ..config.clone()
        },
        &opts(2, None),
    )
    .expect("run c");
    let shard = shard_file(0);
    assert_ne!(
        std::fs::read(a.join(&shard)).expect("a"),
        std::fs::read(c.join(&shard)).expect("c")
    );

    // Resuming with other parameters is refused, naming the field.
    let other = CollectConfig {
        directions: config.directions + 1,
        ..config.clone()
    };
    match collect(&a, &other, &opts(2, None)) {
        Err(CollectError::Mismatch { field, .. }) => assert_eq!(field, "config.directions"),
        other => panic!("expected a mismatch, got {other:?}"),
    }

    // A corrupt shard is an error naming the file.
    std::fs::write(c.join(&shard), b"not a shard").expect("corrupt");
    let err = dataset_stats(&c).expect_err("corrupt shard").to_string();
    assert!(err.contains(&shard), "{err}");
    // A corrupt manifest too, with the position.
    std::fs::write(c.join(MANIFEST_FILE), b"{\"schema\": 3}").expect("corrupt");
    let err = dataset_stats(&c).expect_err("corrupt manifest").to_string();
    assert!(err.contains(MANIFEST_FILE), "{err}");

    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn stats_and_show_describe_a_small_dataset() {
    let config = CollectConfig {
        scenes: 3,
        seed: 3,
        ..tiny()
    };
    let dir = temp_dir("stats");
    collect(&dir, &config, &opts(2, None)).expect("collect");
    let stats = dataset_stats(&dir).expect("stats");
    assert_eq!(stats.scenes, 3);
    assert!(stats.total.samples > 0);
    let text = stats.to_string();
    eprintln!("{text}");
    // Scenes 0, 1, 2 are storage furniture, a table and a dishwasher.
    for needle in [
        "storage_furniture",
        "table",
        "dishwasher",
        "pull",
        "push",
        "part class",
    ] {
        assert!(text.contains(needle), "missing `{needle}` in\n{text}");
    }
    let sf = &stats.categories[0].1;
    assert_eq!(sf.scenes, 1);
    let trials: usize = stats.status.iter().flatten().sum();
    assert_eq!(trials, stats.total.samples * 2 * config.directions);

    // Labels are consistent: NPCS inside the unit cube's half, classes match instances, scores
    // are ratios, best directions unit (or zero when nothing succeeded).
    let shard = parta_collect::Shard::read(&dir.join(shard_file(0))).expect("shard");
    let inst0 = shard.instance_offsets[0] as usize;
    for row in 0..shard.point_count() {
        let inst = shard.instance[row];
        if inst < 0 {
            assert!(shard.npcs[3 * row..3 * row + 3].iter().all(|v| *v == 0.0));
            continue;
        }
        for v in &shard.npcs[3 * row..3 * row + 3] {
            assert!(v.abs() <= 0.5 + 1e-3, "npcs {v} of row {row}");
        }
        assert_eq!(
            shard.class[row],
            shard.instance_class[inst0 + inst as usize]
        );
    }
    for k in 0..shard.sample_count() {
        for p in 0..2 {
            let s = shard.sample_score[2 * k + p];
            assert!((0.0..=1.0).contains(&s));
            let d = &shard.sample_best_dir[6 * k + 3 * p..6 * k + 3 * p + 3];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if s > 0.0 {
                assert!((len - 1.0).abs() < 1e-4, "best direction length {len}");
            } else {
                assert_eq!(len, 0.0);
            }
        }
    }

    let out = dir.join("show");
    let written = show_scene(&dir, 1, &out).expect("show");
    assert_eq!(written.len(), 4);
    for f in &written {
        assert!(
            std::fs::metadata(f).expect("file").len() > 100,
            "{}",
            f.display()
        );
    }
    let ply = std::fs::read_to_string(out.join("scene-1.ply")).expect("ply");
    assert!(ply.starts_with("ply\nformat ascii 1.0"));
    assert!(matches!(
        show_scene(&dir, 99, &out),
        Err(CollectError::NoSuchScene { scene: 99, .. })
    ));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn scene_only_and_test_split_datasets() {
    let dir = temp_dir("scene-only");
    let config = CollectConfig {
        points_per_scene: 0,
        scenes: 3,
        split: parta_world::Split::Test,
        ..tiny()
    };
    let summary = collect(&dir, &config, &opts(2, None)).expect("collect");
    assert!(summary.complete);
    assert_eq!(summary.trials, 0, "a scene-only dataset runs no trial");
    let manifest = parta_collect::Manifest::read(&dir.join(MANIFEST_FILE)).expect("manifest");
    assert!(
        manifest
            .scenes
            .iter()
            .all(|r| r.split == parta_world::Split::Test)
    );
    assert!(manifest.scenes.iter().all(|r| {
        r.object
            .as_ref()
            .is_some_and(|o| o.split == parta_world::Split::Test)
    }));
    let shard = parta_collect::Shard::read(&dir.join(shard_file(0))).expect("shard");
    assert_eq!(shard.sample_count(), 0);
    assert!(
        shard.point_count() > 0,
        "the clouds and their labels are there"
    );
    assert!(
        shard.instance.iter().any(|&i| i >= 0),
        "instances are labelled"
    );
    // The same seed on the training split gives other objects.
    let train_dir = temp_dir("scene-only-train");
    collect(
        &train_dir,
        &CollectConfig {
            split: parta_world::Split::Train,
            ..config.clone()
        },
        &opts(2, None),
    )
    .expect("collect train");
    let train = parta_collect::Manifest::read(&train_dir.join(MANIFEST_FILE)).expect("manifest");
    assert_ne!(train.scenes[0].object, manifest.scenes[0].object);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&train_dir);
}

#[test]
fn initial_open_draws_each_scenes_joint_state_from_its_interval() {
    let dir = temp_dir("initial-open");
    let mut config = CollectConfig {
        points_per_scene: 0,
        scenes: 7,
        ..tiny()
    };
    config.sim.object.initial_open = [0.6, 0.9];
    collect(&dir, &config, &opts(2, None)).expect("collect");
    let manifest = parta_collect::Manifest::read(&dir.join(MANIFEST_FILE)).expect("manifest");
    let mut joints = 0;
    for record in &manifest.scenes {
        let object = record.object.as_ref().expect("generated");
        for joint in object.links.iter().filter_map(|l| l.joint.as_ref()) {
            let fraction = joint.initial / joint.limits[1];
            assert!(
                (0.6 - 1e-4..=0.9 + 1e-4).contains(&fraction),
                "scene {}: {fraction}",
                record.index
            );
            joints += 1;
        }
    }
    assert!(joints >= 7, "every category has a joint");
    // The interval is a dataset parameter: a resume with another one is refused.
    config.sim.object.initial_open = [0.0, 0.3];
    let err = collect(&dir, &config, &opts(2, None))
        .expect_err("another interval")
        .to_string();
    assert!(err.contains("sim.object.initial_open"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_viewpoint_that_sees_nothing_in_the_workspace_is_an_empty_scene_not_an_error() {
    let dir = temp_dir("empty-workspace");
    let mut config = CollectConfig {
        scenes: 2,
        ..tiny()
    };
    // A workspace box far from every object: no pixel lands in it.
    config.sensor.workspace_min_m = [50.0, 50.0, 50.0];
    config.sensor.workspace_max_m = [51.0, 51.0, 51.0];
    let summary = collect(&dir, &config, &opts(2, None)).expect("collect");
    assert!(summary.complete);
    assert_eq!(summary.trials, 0);
    let manifest = parta_collect::Manifest::read(&dir.join(MANIFEST_FILE)).expect("manifest");
    assert_eq!(manifest.scenes.len(), 2, "the records stay");
    for entry in &manifest.shards {
        let shard = parta_collect::Shard::read(&dir.join(&entry.file)).expect("shard");
        assert_eq!(shard.point_count(), 0);
        assert_eq!(shard.sample_count(), 0);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `parta collect --urdf`: scenes on a mesh URDF (written here: OBJ and STL meshes, a
/// `package://` door, handles drawn into the meshes), deterministic and resumable like any
/// dataset, with the URDF's parts labelled (its handles found as parts) and trials that open
/// them; `dataset show` re-renders a URDF scene from the manifest alone.
#[test]
fn a_dataset_on_a_users_urdf() {
    use parta_world::PartClass;
    let assets = temp_dir("urdf-assets");
    let urdf = parta_world::mesh_fixture::write_mesh_fixture(assets.join("cabinet")).unwrap();
    let mut config = tiny();
    config.scenes = 3;
    config.urdf = parta_collect::scene::urdf_files(std::slice::from_ref(&assets)).unwrap();
    assert_eq!(config.urdf, [std::path::absolute(&urdf).unwrap()]);
    config.sim.object.package_path = vec![assets.join("cabinet/packages")];

    let a = temp_dir("urdf-a");
    let s = collect(&a, &config, &opts(2, None)).expect("collects on the URDF");
    assert!(s.complete, "{s:?}");
    let b = temp_dir("urdf-b");
    collect(&b, &config, &opts(1, Some(1))).unwrap();
    let resumed = collect(&b, &config, &opts(2, None)).unwrap();
    assert_eq!(resumed.shards_skipped, 1);
    assert_eq!(files(&a), files(&b), "same bytes, resumed or not");

    let manifest = parta_collect::Manifest::read(&a.join(MANIFEST_FILE)).unwrap();
    let mut states = Vec::new();
    for record in &manifest.scenes {
        assert!(record.object.is_none(), "{record:?}");
        let scene = record.urdf.as_ref().expect("a URDF scene");
        assert_eq!(scene.file, config.urdf[0]);
        let names: Vec<&str> = scene.joints.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["link_door", "link_drawer"]);
        // Ajar by at most 0.3 of the range (door 1.57 rad, drawer 0.3 m), as generated objects.
        let (door, drawer) = (scene.joints[0].1, scene.joints[1].1);
        assert!((0.0..=0.3 * 1.57).contains(&door), "{door}");
        assert!((0.0..=0.3 * 0.3).contains(&drawer), "{drawer}");
        states.push(door);
    }
    assert!(states[0] != states[1], "each scene draws its own state");

    let mut classes = std::collections::BTreeSet::new();
    let mut successes = 0;
    for entry in &manifest.shards {
        let shard = parta_collect::shard::Shard::read(&a.join(&entry.file)).unwrap();
        classes.extend(shard.instance_class.iter().copied());
        successes += entry.successes[0] + entry.successes[1];
    }
    for class in [
        PartClass::HingeDoor,
        PartClass::SliderDrawer,
        PartClass::LineFixedHandle,
    ] {
        assert!(
            classes.contains(&class.index()),
            "{class:?} labelled: {classes:?}"
        );
    }
    assert!(successes > 0, "some trial opened a part of the URDF");

    // The scene is rebuilt from the manifest (file, joint state, camera seed): the picture of
    // the depth the shard's cloud came from.
    let shown = show_scene(&a, 1, &temp_dir("urdf-show")).expect("show");
    assert!(!shown.is_empty());

    // A path that is not there, and a directory without URDFs, are named.
    let missing = assets.join("nothing-here");
    let err = parta_collect::scene::urdf_files(&[missing])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("nothing-here") && err.contains("no such file"),
        "{err}"
    );
    let empty = temp_dir("urdf-empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = parta_collect::scene::urdf_files(std::slice::from_ref(&empty))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no .urdf file"), "{err}");
}

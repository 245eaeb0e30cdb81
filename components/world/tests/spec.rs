//! Object specs: generation, splits, annotations, JSON, typed errors.

use parta_world::{
    Category, Generator, GeneratorConfig, HandleStyle, JointKind, ObjectSpec, PartClass, Split,
    World, WorldConfig, WorldError,
};

fn generator() -> Generator {
    Generator::new(GeneratorConfig::default()).unwrap()
}

#[test]
fn same_seed_gives_the_same_spec_and_every_spec_is_valid() {
    let g = generator();
    for category in Category::ALL {
        for split in [Split::Train, Split::Test] {
            for seed in 0..25 {
                let a = g.generate(category, split, seed);
                assert_eq!(a, g.generate(category, split, seed));
                a.validate().unwrap_or_else(|e| panic!("{}: {e}", a.name));
                assert_eq!(a.category, category);
                let ids: Vec<u16> = a.parts().map(|(_, p)| p.id).collect();
                let mut sorted = ids.clone();
                sorted.sort_unstable();
                sorted.dedup();
                assert_eq!(sorted.len(), ids.len(), "ids unique");
                assert_eq!(sorted.first(), Some(&1), "ids start at 1");
                assert!(
                    a.links.iter().any(|l| l.joint.is_some()),
                    "{} has a moving part",
                    a.name
                );
            }
            assert_ne!(
                g.generate(category, split, 1),
                g.generate(category, split, 2)
            );
        }
    }
}

#[test]
fn splits_differ_in_shape_ranges_and_hold_out_a_handle_style_per_category() {
    let g = generator();
    let mut train_styles = std::collections::HashSet::new();
    let mut test_pairings = std::collections::HashSet::new();
    for category in Category::ALL {
        let held = g.held_out_handle(category);
        for seed in 0..40 {
            let train = g.layout(category, Split::Train, seed);
            let test = g.layout(category, Split::Test, seed);
            for (layout, split) in [(&train, Split::Train), (&test, Split::Test)] {
                let r = match split {
                    Split::Train => &g.config().train,
                    Split::Test => &g.config().test,
                };
                for cell in &layout.cells {
                    let handle = match &cell.front {
                        parta_world::Front::Door { handle, .. }
                        | parta_world::Front::Drawer { handle, .. } => handle,
                        parta_world::Front::Panel => continue,
                    };
                    if split == Split::Train {
                        assert_ne!(
                            Some(handle.style),
                            held,
                            "{category:?}'s train split must not use {held:?}"
                        );
                        train_styles.insert(handle.style);
                    } else {
                        test_pairings.insert((category, handle.style));
                    }
                    assert!((r.bar_thickness[0]..=r.bar_thickness[1]).contains(&handle.thickness));
                    assert!((r.standoff[0]..=r.standoff[1]).contains(&handle.standoff));
                }
            }
        }
    }
    for category in Category::ALL {
        let held = g
            .held_out_handle(category)
            .expect("every category holds a style out");
        assert!(
            test_pairings.contains(&(category, held)),
            "{category:?}'s test split uses its held-out {held:?}"
        );
        assert!(!g.handle_styles(category, Split::Train).contains(&held));
        assert_eq!(g.handle_styles(category, Split::Test), HandleStyle::ALL);
    }
    // No style is held out everywhere: the segmenter is taught every part class it is tested on.
    for style in HandleStyle::ALL {
        assert!(
            train_styles.contains(&style),
            "{style:?} never in the train split"
        );
    }
    let (tr, te) = (&g.config().train, &g.config().test);
    assert!(tr.size_scale[1] <= te.size_scale[0]);
    assert!(tr.bar_thickness[1] <= te.bar_thickness[0]);
}

#[test]
fn a_category_listed_twice_among_held_out_handles_is_refused() {
    let mut config = GeneratorConfig::default();
    config
        .held_out_handles
        .push((Category::Safe, HandleStyle::Bar));
    let err = Generator::new(config).expect_err("safe twice").to_string();
    assert!(
        err.contains("held_out_handles") && err.contains("safe"),
        "{err}"
    );
    let mut config = GeneratorConfig::default();
    config.held_out_handles.clear();
    let open = Generator::new(config).expect("nothing held out is a valid config");
    assert_eq!(
        open.handle_styles(Category::Safe, Split::Train),
        HandleStyle::ALL
    );
}

#[test]
fn annotations_give_classes_canonical_frames_and_joints() {
    let g = generator();
    let mut seen = std::collections::HashSet::new();
    for category in Category::ALL {
        for seed in 0..10 {
            let spec = g.generate(category, Split::Test, seed);
            for a in spec.annotations() {
                seen.insert(a.class);
                let part = spec.parts().find(|(_, p)| p.id == a.id).unwrap().1;
                // Every shape corner lies in the NPCS cube [-0.5, 0.5]^3.
                for s in &part.shapes {
                    let (lo, hi) = s.aabb();
                    for c in 0..8 {
                        let p = [
                            if c & 1 == 0 { lo[0] } else { hi[0] },
                            if c & 2 == 0 { lo[1] } else { hi[1] },
                            if c & 4 == 0 { lo[2] } else { hi[2] },
                        ];
                        assert!(a.frame.to_npcs(p).iter().all(|x| x.abs() <= 0.5 + 1e-5));
                    }
                }
                let h = a.frame.half_extents;
                let diag = 2.0 * (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
                assert!((a.frame.scale - diag).abs() < 1e-5);
                match a.class {
                    PartClass::LineFixedHandle => {
                        // z runs along the bar: the longest extent.
                        assert!(h[2] >= h[1] && h[2] >= h[0]);
                        assert!(a.joint.is_some(), "handles move with their door/drawer");
                    }
                    PartClass::HingeDoor => {
                        assert_eq!(a.joint.as_ref().unwrap().kind, JointKind::Revolute)
                    }
                    PartClass::SliderDrawer => {
                        assert_eq!(a.joint.as_ref().unwrap().kind, JointKind::Prismatic)
                    }
                    _ => {}
                }
            }
        }
    }
    for class in [
        PartClass::LineFixedHandle,
        PartClass::RoundFixedHandle,
        PartClass::HingeDoor,
        PartClass::SliderDrawer,
        PartClass::Other,
    ] {
        assert!(seen.contains(&class), "{class:?} appears in the set");
    }
}

#[test]
fn json_round_trip_reproduces_the_object() {
    let spec = generator().generate(Category::Oven, Split::Train, 9);
    let dir = std::env::temp_dir().join(format!("parta-world-spec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("oven.json");
    spec.save(&path).unwrap();
    let loaded = ObjectSpec::load(&path).unwrap();
    assert_eq!(loaded, spec);
    let run = |s: &ObjectSpec| {
        let mut w = World::from_spec(s, WorldConfig::default()).unwrap();
        for _ in 0..50 {
            w.step();
        }
        w.joint_positions()
    };
    assert_eq!(run(&spec), run(&loaded));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_specs_give_typed_errors_naming_the_field_or_file() {
    let spec = generator().generate(Category::StorageFurniture, Split::Train, 4);
    let mut bad = spec.clone();
    bad.links[1].joint.as_mut().unwrap().limits = [1.0, -1.0];
    match bad.validate() {
        Err(WorldError::InvalidSpec { field, .. }) => assert_eq!(field, "links[1].joint.limits"),
        other => panic!("expected InvalidSpec, got {other:?}"),
    }
    let mut bad = spec.clone();
    bad.links[0].parts[0].id = 0;
    let err = World::from_spec(&bad, WorldConfig::default())
        .err()
        .unwrap();
    assert!(err.to_string().contains("links[0].parts[0].id"), "{err}");
    let mut bad = spec.clone();
    bad.links[1].joint.as_mut().unwrap().axis = [0.0, 0.0, 2.0];
    assert!(
        matches!(bad.validate(), Err(WorldError::InvalidSpec { field, .. }) if field == "links[1].joint.axis")
    );

    // JSON with a missing field: a Json error naming the file, with the serde message.
    let dir = std::env::temp_dir().join(format!("parta-world-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.json");
    let text = spec.to_json().replacen("\"mass\"", "\"weight\"", 1);
    std::fs::write(&path, text).unwrap();
    match ObjectSpec::load(&path) {
        Err(e @ WorldError::Json { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("broken.json") && msg.contains("mass"), "{msg}");
        }
        other => panic!("expected Json error, got {other:?}"),
    }
    // Out-of-range value in valid JSON: the validator names the field.
    let text = spec
        .to_json()
        .replacen("\"format_version\": 1", "\"format_version\": 99", 1);
    assert!(matches!(
        ObjectSpec::from_json(&text),
        Err(WorldError::InvalidSpec { field, .. }) if field == "format_version"
    ));
    match ObjectSpec::load(dir.join("missing.json")) {
        Err(WorldError::Io { path, .. }) => assert!(path.ends_with("missing.json")),
        other => panic!("expected Io error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).ok();

    let cfg = WorldConfig {
        dt: 0.0,
        ..WorldConfig::default()
    };
    assert!(matches!(
        World::from_spec(&spec, cfg),
        Err(WorldError::InvalidConfig { field, .. }) if field == "dt"
    ));
}

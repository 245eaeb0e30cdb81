//! URDF loading through rapier3d-urdf: the crate's fixture loads, simulates and renders;
//! malformed files give typed errors naming the file.

mod common;

use std::path::PathBuf;

use parta_world::{DepthFrame, JointKind, PartClass, Vector, World, WorldConfig, WorldError, urdf};

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/cabinet/cabinet.urdf")
}

#[test]
fn fixture_files_are_what_the_crate_writes() {
    let dir = fixture().parent().unwrap().to_path_buf();
    let urdf_text = std::fs::read_to_string(fixture()).unwrap();
    assert_eq!(
        urdf_text,
        urdf::fixture_cabinet_urdf(),
        "rerun `--example write_fixture`"
    );
    let ann = std::fs::read_to_string(dir.join("link_annotation_gapartnet.json")).unwrap();
    assert_eq!(ann, urdf::fixture_cabinet_annotation());
}

#[test]
fn fixture_loads_with_parts_joints_and_classes() {
    let world = World::from_urdf(fixture(), WorldConfig::default()).unwrap();
    assert_eq!(world.link_count(), 3);
    let class_of = |name: &str| {
        world
            .annotations()
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.class)
    };
    assert_eq!(class_of("base"), Some(PartClass::Other));
    assert_eq!(class_of("link_door"), Some(PartClass::HingeDoor));
    assert_eq!(class_of("link_drawer"), Some(PartClass::SliderDrawer));
    let door = world
        .annotations()
        .iter()
        .find(|a| a.name == "link_door")
        .unwrap();
    let j = door.joint.as_ref().unwrap();
    assert_eq!(j.kind, JointKind::Revolute);
    assert!((Vector::from_array(j.axis) - Vector::new(0.0, 0.0, -1.0)).length() < 1e-5);
    assert!((Vector::from_array(j.origin) - Vector::new(0.225, -0.298, 0.6)).length() < 1e-5);
    assert!((j.limits[1] - 1.57).abs() < 1e-6);
    let drawer = world
        .annotations()
        .iter()
        .find(|a| a.name == "link_drawer")
        .unwrap();
    let j = drawer.joint.as_ref().unwrap();
    assert_eq!(j.kind, JointKind::Prismatic);
    assert_eq!(j.limits, [0.0, 0.3]);
    // The drawer's box ends at its front face (x = 0.225 + 0.02); the bar standing out of it
    // (to x = 0.225 + 0.067) is a part of its own, found from the geometry: the fixture's
    // classes name no handle.
    let f = &drawer.frame;
    assert!(
        (f.center[0] + f.half_extents[0] - 0.245).abs() < 1e-4,
        "{f:?}"
    );
    for (link, name) in [
        ("link_drawer", "link_drawer/handle"),
        ("link_door", "link_door/handle"),
    ] {
        let part = world.annotations().iter().find(|a| a.name == link).unwrap();
        let handle = world
            .annotations()
            .iter()
            .find(|a| a.name == name)
            .unwrap_or_else(|| panic!("{name} found"));
        assert_eq!(handle.class, PartClass::LineFixedHandle, "{name}");
        assert_eq!(handle.link, part.link, "{name} rides on its part's link");
        assert_ne!(handle.id, part.id);
        // The frame's centre and extent along the front normal (object +x; the bar's canonical
        // x is the object's x at rest).
        let (c, h) = (handle.frame.center[0], handle.frame.half_extents[0]);
        assert!(
            (c - h - 0.245).abs() < 1e-4 && (c + h - 0.292).abs() < 1e-4,
            "{name}: {:?}",
            handle.frame
        );
    }
    assert_eq!(
        world.annotations().len(),
        5,
        "base, door, drawer and two handles"
    );
}

#[test]
fn fixture_simulates_the_drawer_opens_and_stays() {
    let mut world = World::from_urdf(fixture(), WorldConfig::default()).unwrap();
    let drawer = world
        .annotations()
        .iter()
        .find(|a| a.name == "link_drawer")
        .unwrap();
    let (link, id) = (drawer.link, drawer.id);
    for _ in 0..60 {
        world.step();
    }
    assert!(
        world.joint_position(link).unwrap().abs() < 1e-3,
        "drawer at rest stays shut"
    );
    let q = common::pull_fixture_drawer_bar(&mut world, link, id);
    println!("urdf drawer: q = {q:.4} m of 0.3 m");
    assert!(q > 0.15, "drawer opened {q} m");
    world.set_joint_position(link, 0.1).unwrap();
    assert!((world.joint_position(link).unwrap() - 0.1).abs() < 1e-4);
}

#[test]
fn fixture_renders_every_part() {
    let world = World::from_urdf(fixture(), WorldConfig::default()).unwrap();
    let (camera, k) = common::front_right_camera();
    let mut frame = DepthFrame::new(&k);
    camera.render(&world, &mut frame);
    for a in world.annotations() {
        let n = frame.labels.iter().filter(|l| **l == a.id).count();
        println!("{} ({:?}): {n} pixels", a.name, a.class);
        // A bar 12 mm across is a few pixels wide in this 200×200 view.
        let handle = matches!(
            a.class,
            PartClass::LineFixedHandle | PartClass::RoundFixedHandle
        );
        let least = if handle { 5 } else { 50 };
        assert!(n > least, "{} covers {n} pixels", a.name);
    }
    let (d, _) = frame.at(100, 100).unwrap();
    assert!(d > 1.0 && d < 2.5, "centre depth {d}");
}

#[test]
fn malformed_urdf_gives_typed_errors_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("parta-world-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let broken = dir.join("broken.urdf");
    std::fs::write(&broken, "<robot name=\"x\"><link name=\"a\"></robot>").unwrap();
    match World::from_urdf(&broken, WorldConfig::default()) {
        Err(e @ WorldError::Urdf { .. }) => assert!(e.to_string().contains("broken.urdf"), "{e}"),
        other => panic!("expected Urdf error, got {:?}", other.err()),
    }
    let dangling = dir.join("dangling.urdf");
    std::fs::write(
        &dangling,
        "<robot name=\"x\"><link name=\"a\"/><joint name=\"j\" type=\"fixed\"><parent link=\"a\"/><child link=\"ghost\"/></joint></robot>",
    )
    .unwrap();
    match World::from_urdf(&dangling, WorldConfig::default()) {
        Err(e @ WorldError::Urdf { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("dangling.urdf") && msg.contains("ghost"),
                "{msg}"
            );
        }
        other => panic!("expected Urdf error, got {:?}", other.err()),
    }
    match World::from_urdf(dir.join("missing.urdf"), WorldConfig::default()) {
        Err(WorldError::Io { path, .. }) => assert!(path.ends_with("missing.urdf")),
        other => panic!("expected Io error, got {:?}", other.err()),
    }
    std::fs::remove_dir_all(&dir).ok();
}

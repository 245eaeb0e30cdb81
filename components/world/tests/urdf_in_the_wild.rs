//! URDFs as they are found in the wild. Placement: the crate's z-up fixture cabinet is wrapped
//! into a y-up asset centred on its origin (a fixed joint from a new root), loaded with
//! `up_axis = +y`, `front_axis = +z` and `place_on_floor`, and must come out as the fixture
//! itself placed on the floor: the same parts, frames and joints; a scale shrinks frames, joint
//! origins and prismatic limits alike. Kinematics: a knob on a door (a chain of joints) and a
//! handle on a fixed joint follow their door; joint ranges that exclude 0 start at their
//! nearest end; mimic joints are refused by name.

use parta_world::mesh::AssetAxis;
use parta_world::{AssetOptions, PartAnnotation, Rotation, Vector, World, WorldConfig, urdf};
use rapier3d::glamx::EulerRot;
use rapier3d::math::Mat3;

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "parta-urdf-placement-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn load(path: &std::path::Path, assets: &AssetOptions) -> World {
    World::from_urdf_with(path, WorldConfig::default(), assets).unwrap_or_else(|e| panic!("{e}"))
}

fn by_name<'a>(world: &'a World, name: &str) -> &'a PartAnnotation {
    world
        .annotations()
        .iter()
        .find(|a| a.name == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

fn close(a: [f32; 3], b: [f32; 3], what: &str) {
    let d = (Vector::from_array(a) - Vector::from_array(b)).length();
    assert!(d < 1e-4, "{what}: {a:?} against {b:?}");
}

#[test]
fn a_y_up_asset_centred_on_its_origin_stands_as_its_z_up_twin() {
    let dir = scratch("y-up");
    let z_up = urdf::write_fixture(dir.join("z-up")).unwrap();
    let on_floor = AssetOptions {
        place_on_floor: true,
        ..AssetOptions::default()
    };
    let twin = load(&z_up, &on_floor);
    // The fixture's bounding box centre (its handles stick out in front): where the y-up
    // author would have put the origin.
    let (lo, hi) = twin.annotations().iter().fold(
        (
            Vector::splat(f32::INFINITY),
            Vector::splat(f32::NEG_INFINITY),
        ),
        |(lo, hi), a| {
            let (c, h) = (
                Vector::from_array(a.frame.center),
                Vector::from_array(a.frame.half_extents),
            );
            (lo.min(c - h), hi.max(c + h))
        },
    );
    assert!(lo.z.abs() < 1e-5, "on the floor: {lo}");
    assert!(
        (lo.x + hi.x).abs() < 1e-5 && (lo.y + hi.y).abs() < 1e-5,
        "centred"
    );
    let centre_z = 0.5 * (hi.z - lo.z);

    // Object x (front) → asset z, object y → asset x, object z (up) → asset y.
    let asset_from_object = Rotation::from_mat3(&Mat3::from_cols(Vector::Z, Vector::X, Vector::Y));
    let (yaw, pitch, roll) = asset_from_object.to_euler(EulerRot::ZYX);
    let offset = asset_from_object * Vector::new(0.0, 0.0, -centre_z);
    let text = urdf::fixture_cabinet_urdf().replacen(
        "  <link name=\"base\">",
        &format!(
            "  <link name=\"asset_root\"/>\n  <joint name=\"to_y_up\" type=\"fixed\">\n    <origin xyz=\"{} {} {}\" rpy=\"{roll} {pitch} {yaw}\"/>\n    <parent link=\"asset_root\"/>\n    <child link=\"base\"/>\n  </joint>\n  <link name=\"base\">",
            offset.x, offset.y, offset.z
        ),
        1,
    );
    let y_up_dir = dir.join("y-up");
    std::fs::create_dir_all(&y_up_dir).unwrap();
    std::fs::write(
        y_up_dir.join("link_annotation_gapartnet.json"),
        urdf::fixture_cabinet_annotation(),
    )
    .unwrap();
    let y_up = y_up_dir.join("cabinet.urdf");
    std::fs::write(&y_up, text).unwrap();
    let options = AssetOptions {
        up_axis: AssetAxis::PosY,
        front_axis: AssetAxis::PosZ,
        place_on_floor: true,
        ..AssetOptions::default()
    };
    let world = load(&y_up, &options);
    for name in ["base", "link_door", "link_drawer"] {
        let (a, b) = (by_name(&world, name), by_name(&twin, name));
        assert_eq!(a.class, b.class, "{name}");
        close(a.frame.center, b.frame.center, &format!("{name} centre"));
        close(
            a.frame.half_extents,
            b.frame.half_extents,
            &format!("{name} extents"),
        );
        if let (Some(ja), Some(jb)) = (&a.joint, &b.joint) {
            close(ja.origin, jb.origin, &format!("{name} joint origin"));
            close(ja.axis, jb.axis, &format!("{name} joint axis"));
            assert_eq!(ja.limits, jb.limits, "{name}");
        } else {
            assert!(a.joint.is_none() && b.joint.is_none(), "{name}");
        }
    }
    // Without the axes the same file lies on its back.
    let as_authored = load(
        &y_up,
        &AssetOptions {
            place_on_floor: true,
            ..AssetOptions::default()
        },
    );
    let door = by_name(&as_authored, "link_door").joint.clone().unwrap();
    assert!(
        (Vector::from_array(door.axis).z).abs() < 0.1,
        "a y-up door's hinge is horizontal in a z-up world: {door:?}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_scale_shrinks_frames_joints_and_prismatic_limits() {
    let dir = scratch("scale");
    let fixture = urdf::write_fixture(&dir).unwrap();
    let full = load(&fixture, &AssetOptions::default());
    let half = load(
        &fixture,
        &AssetOptions {
            scale: 0.5,
            ..AssetOptions::default()
        },
    );
    for name in ["base", "link_door", "link_drawer"] {
        let (a, b) = (by_name(&half, name), by_name(&full, name));
        close(
            a.frame.half_extents,
            (Vector::from_array(b.frame.half_extents) * 0.5).to_array(),
            name,
        );
        if let (Some(ja), Some(jb)) = (&a.joint, &b.joint) {
            close(
                ja.origin,
                (Vector::from_array(jb.origin) * 0.5).to_array(),
                name,
            );
        }
    }
    let drawer = by_name(&half, "link_drawer").joint.clone().unwrap();
    assert!((drawer.limits[1] - 0.15).abs() < 1e-6, "{drawer:?}");
    let door = by_name(&half, "link_door").joint.clone().unwrap();
    assert!((door.limits[1] - 1.57).abs() < 1e-6, "angles do not scale");
    for bad in [0.0, -1.0, f32::NAN] {
        let err = World::from_urdf_with(
            &fixture,
            WorldConfig::default(),
            &AssetOptions {
                scale: bad,
                ..AssetOptions::default()
            },
        )
        .err()
        .expect("refused");
        assert!(err.to_string().contains("scale"), "{err}");
    }
    let err = World::from_urdf_with(
        &fixture,
        WorldConfig::default(),
        &AssetOptions {
            up_axis: AssetAxis::PosZ,
            front_axis: AssetAxis::NegZ,
            ..AssetOptions::default()
        },
    )
    .err()
    .expect("refused");
    assert!(err.to_string().contains("perpendicular"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

/// The fixture with `extra` links and joints added before `</robot>`, and `edit` applied.
fn fixture_with(
    dir: &std::path::Path,
    extra: &str,
    edit: impl Fn(String) -> String,
) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let text = edit(urdf::fixture_cabinet_urdf()).replace("</robot>", &format!("{extra}</robot>"));
    let path = dir.join("cabinet.urdf");
    std::fs::write(&path, text).unwrap();
    path
}

const KNOB_AND_HANDLE: &str = r#"  <link name="link_knob">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <collision><origin xyz="0.015 0 0" rpy="0 0 0"/><geometry><box size="0.03 0.04 0.04"/></geometry></collision>
  </link>
  <joint name="joint_knob" type="continuous">
    <origin xyz="0.02 0.45 -0.12" rpy="0 0 0"/>
    <parent link="link_door"/>
    <child link="link_knob"/>
    <axis xyz="1 0 0"/>
  </joint>
  <link name="link_plate">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <collision><origin xyz="0.005 0 0" rpy="0 0 0"/><geometry><box size="0.01 0.1 0.05"/></geometry></collision>
  </link>
  <joint name="joint_plate" type="fixed">
    <origin xyz="0.02 0.3 0.12" rpy="0 0 0"/>
    <parent link="link_door"/>
    <child link="link_plate"/>
  </joint>
"#;

#[test]
fn a_knob_on_a_door_and_a_plate_on_a_fixed_joint_follow_the_door() {
    let dir = scratch("chain");
    let path = fixture_with(&dir, KNOB_AND_HANDLE, |t| t);
    let mut world = load(&path, &AssetOptions::default());
    let knob = by_name(&world, "link_knob").clone();
    let joint = knob.joint.clone().expect("the knob's joint");
    assert_eq!(joint.kind, parta_world::JointKind::Revolute);
    // Its axis and origin in the object frame: the door's hinge plus the knob's offset.
    close(
        joint.origin,
        [0.225 + 0.02, -0.298 + 0.45, 0.6 - 0.12],
        "knob origin",
    );
    close(joint.axis, [1.0, 0.0, 0.0], "knob axis");
    assert!(
        (joint.limits[1] - std::f32::consts::PI).abs() < 1e-6,
        "continuous: ±π"
    );
    let door = by_name(&world, "link_door").link;
    let plate = by_name(&world, "link_plate").clone();
    assert!(
        plate.joint.is_none(),
        "a fixed joint is no joint of the part"
    );
    // What moves as one body with the door: itself and the welded plate, not the knob on its
    // own joint, not the drawer; and the door does not move with its plate.
    let drawer = by_name(&world, "link_drawer").link;
    assert!(world.moves_with(door, door) && world.moves_with(plate.link, door));
    assert!(!world.moves_with(knob.link, door));
    assert!(!world.moves_with(drawer, door) && !world.moves_with(door, plate.link));
    assert!(!world.moves_with(99, door) && !world.moves_with(door, 99));
    let centre_of = |world: &World, id: u16| {
        world
            .part_frame_world(id)
            .expect("part frame")
            .0
            .translation
    };
    let plate_before = centre_of(&world, plate.id);
    world.set_joint_position(door, 1.0).unwrap();
    let q_knob = world.joint_position(knob.link).unwrap();
    assert!(
        q_knob.abs() < 1e-3,
        "the knob rides along at 0, not wrenched: {q_knob}"
    );
    let moved = (centre_of(&world, plate.id) - plate_before).length();
    assert!(moved > 0.1, "the plate swung with the door: {moved} m");
    for _ in 0..120 {
        world.step();
    }
    let (q_door, q_knob) = (
        world.joint_position(door).unwrap(),
        world.joint_position(knob.link).unwrap(),
    );
    assert!((q_door - 1.0).abs() < 0.02, "door at {q_door}");
    assert!(q_knob.abs() < 0.02, "knob at {q_knob}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn joint_ranges_without_zero_start_at_their_nearest_end() {
    let dir = scratch("ranges");
    let path = fixture_with(&dir, "", |t| {
        t.replace(
            r#"<limit lower="0" upper="0.3""#,
            r#"<limit lower="0.05" upper="0.3""#,
        )
        .replace(
            r#"<limit lower="0" upper="1.57""#,
            r#"<limit lower="-1.57" upper="-0.2""#,
        )
    });
    let mut world = load(&path, &AssetOptions::default());
    let (door, drawer) = (
        by_name(&world, "link_door").link,
        by_name(&world, "link_drawer").link,
    );
    assert!((world.joint_position(drawer).unwrap() - 0.05).abs() < 1e-4);
    assert!((world.joint_position(door).unwrap() + 0.2).abs() < 1e-4);
    for _ in 0..120 {
        world.step();
    }
    assert!(
        (world.joint_position(drawer).unwrap() - 0.05).abs() < 5e-3,
        "no jump into range"
    );
    assert!((world.joint_position(door).unwrap() + 0.2).abs() < 5e-3);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn mimic_joints_are_refused_by_name() {
    let dir = scratch("mimic");
    let path = fixture_with(&dir, "", |t| {
        t.replace(
            r#"<child link="link_drawer"/>"#,
            r#"<child link="link_drawer"/>
    <mimic joint="joint_door" multiplier="0.2"/>"#,
        )
    });
    let err = World::from_urdf_with(&path, WorldConfig::default(), &AssetOptions::default())
        .err()
        .expect("refused")
        .to_string();
    for part in [
        "cabinet.urdf",
        "joint_drawer",
        "mimics `joint_door`",
        "not simulated",
    ] {
        assert!(err.contains(part), "{part}: {err}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// The classes of the URDF's links (not of the handles found on them: `LINK/handle`).
fn classes(world: &World) -> Vec<(String, parta_world::PartClass)> {
    let mut found: Vec<_> = world
        .annotations()
        .iter()
        .filter(|a| !a.name.ends_with("/handle"))
        .map(|a| (a.name.clone(), a.class))
        .collect();
    found.sort_by(|a, b| a.0.cmp(&b.0));
    found
}

#[test]
fn without_annotations_classes_come_from_names_then_joints_and_a_json_overrides() {
    use parta_world::PartClass::*;
    let dir = scratch("classes");
    // Neutral names: only the joints tell (revolute, prismatic, continuous).
    let path = fixture_with(&dir, KNOB_AND_HANDLE, |t| t);
    let mut text = std::fs::read_to_string(&path).unwrap();
    for (from, to) in [
        ("link_door", "link_1"),
        ("link_drawer", "link_2"),
        ("link_knob", "link_3"),
        ("link_plate", "link_4"),
        ("joint_door", "joint_1"),
        ("joint_drawer", "joint_2"),
        ("joint_knob", "joint_3"),
        ("joint_plate", "joint_4"),
    ] {
        text = text.replace(from, to);
    }
    std::fs::write(&path, text).unwrap();
    let world = load(&path, &AssetOptions::default());
    let found: Vec<&str> = world
        .annotations()
        .iter()
        .filter(|a| a.name.ends_with("/handle"))
        .map(|a| a.name.as_str())
        .collect();
    assert_eq!(
        found,
        ["link_1/handle", "link_2/handle"],
        "the bars are found on the door and the drawer, none on the knob"
    );
    let from_joints = classes(&world);
    assert_eq!(
        from_joints,
        [
            ("base".to_string(), Other),
            ("link_1".into(), HingeDoor),
            ("link_2".into(), SliderDrawer),
            ("link_3".into(), HingeKnob),
            ("link_4".into(), Other),
        ]
    );
    // PartNet-Mobility's mobility_v2.json names each link_<id>.
    std::fs::write(
        dir.join("mobility_v2.json"),
        r#"[{"id": 1, "parent": -1, "joint": "hinge", "name": "rotation_door"},
            {"id": 2, "parent": -1, "joint": "slider", "name": "drawer"},
            {"id": 4, "parent": 1, "joint": "static", "name": "handle"}]"#,
    )
    .unwrap();
    let world = load(&path, &AssetOptions::default());
    assert!(
        !world
            .annotations()
            .iter()
            .any(|a| a.name == "link_1/handle"),
        "a door whose handle the file names (link_4, fixed to it) gets no other"
    );
    assert!(
        world
            .annotations()
            .iter()
            .any(|a| a.name == "link_2/handle")
    );
    let from_mobility = classes(&world);
    assert_eq!(from_mobility[4], ("link_4".into(), LineFixedHandle));
    assert_eq!(from_mobility[3], ("link_3".into(), Other), "not listed");
    // classes.json overrides, by GAPartNet's class names.
    std::fs::write(
        dir.join("classes.json"),
        r#"{"link_1": "hinge_lid", "link_3": "hinge_knob"}"#,
    )
    .unwrap();
    let overridden = classes(&load(&path, &AssetOptions::default()));
    assert_eq!(overridden[1], ("link_1".into(), HingeLid));
    assert_eq!(overridden[3], ("link_3".into(), HingeKnob));
    assert_eq!(overridden[2], ("link_2".into(), SliderDrawer), "kept");
    for (json, reason) in [
        (r#"{"link_1": "hinge_flap"}"#, "unknown class `hinge_flap`"),
        (r#"{"link_9": "hinge_door"}"#, "link `link_9` is not in"),
        (r#"{"link_1": 3}"#, "classes.json"),
    ] {
        std::fs::write(dir.join("classes.json"), json).unwrap();
        let err = World::from_urdf_with(&path, WorldConfig::default(), &AssetOptions::default())
            .err()
            .expect("refused")
            .to_string();
        assert!(
            err.contains(reason) && err.contains("classes.json"),
            "{reason}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

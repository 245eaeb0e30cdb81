//! URDF objects described with meshes, as assets ship them: the crate's fixture cabinet rebuilt
//! from OBJ and STL files this test writes (the root as one OBJ in centimetres with a `scale`,
//! the door as an OBJ of several objects behind a `package://` URI, the drawer as one binary
//! STL of unshared triangles), with PartNet-Mobility's `semantics.txt` for the classes. It
//! loads with the right classes and joints, renders every link as its primitive twin does, its
//! drawer and door open under a scripted pull; a concave moving mesh is decomposed once and
//! cached; bad meshes fail naming the URDF, the link and the URI.

mod common;

use std::path::{Path, PathBuf};

use common::{hold, move_to, rotate_about};
use parta_world::{
    AssetOptions, Camera, DepthFrame, Intrinsics, JointKind, PartClass, Pose, Rotation, Vector,
    World, WorldConfig, WorldError, look_at,
};
use rapier3d::math::Mat3;

/// An axis-aligned box: centre and size, m.
type Cuboid = ([f32; 3], [f32; 3]);

/// The fixture cabinet's boxes (`parta_world::urdf::fixture_cabinet_urdf`), per link, in the
/// link's frame.
fn base_boxes() -> Vec<Cuboid> {
    let (d, w, h, t) = (0.45f32, 0.6f32, 0.8f32, 0.018f32);
    vec![
        ([-0.5 * d + 0.5 * t, 0.0, 0.5 * h], [t, w, h]),
        ([0.0, -0.5 * w + 0.5 * t, 0.5 * h], [d, t, h]),
        ([0.0, 0.5 * w - 0.5 * t, 0.5 * h], [d, t, h]),
        ([0.0, 0.0, 0.5 * t], [d, w - 2.0 * t, t]),
        ([0.0, 0.0, h - 0.5 * t], [d, w - 2.0 * t, t]),
        ([0.0, 0.0, 0.4], [d, w - 2.0 * t, t]),
    ]
}

fn door_boxes() -> Vec<Cuboid> {
    vec![
        ([0.01, 0.298, 0.0], [0.02, 0.592, 0.392]),
        ([0.0610, 0.548, 0.0], [0.012, 0.012, 0.14]),
        ([0.0375, 0.548, 0.063], [0.035, 0.01, 0.01]),
        ([0.0375, 0.548, -0.063], [0.035, 0.01, 0.01]),
    ]
}

fn drawer_boxes() -> Vec<Cuboid> {
    vec![
        ([0.01, 0.0, 0.0], [0.02, 0.592, 0.392]),
        ([-0.18, 0.0, -0.16], [0.36, 0.54, 0.01]),
        ([-0.18, 0.265, -0.05], [0.36, 0.01, 0.22]),
        ([-0.18, -0.265, -0.05], [0.36, 0.01, 0.22]),
        ([-0.355, 0.0, -0.05], [0.01, 0.52, 0.22]),
        ([0.0610, 0.0, 0.0], [0.012, 0.16, 0.012]),
        ([0.0375, 0.073, 0.0], [0.035, 0.01, 0.01]),
        ([0.0375, -0.073, 0.0], [0.035, 0.01, 0.01]),
    ]
}

/// A box's 8 corners and 12 outward triangles (indices from `first`), scaled by `unit`.
fn box_mesh((c, s): &Cuboid, unit: f32, first: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let corner = |i: u32| {
        let sign = |bit: u32| if i & bit == 0 { -0.5 } else { 0.5 };
        [
            (c[0] + sign(1) * s[0]) / unit,
            (c[1] + sign(2) * s[1]) / unit,
            (c[2] + sign(4) * s[2]) / unit,
        ]
    };
    let faces = [
        [0, 2, 6, 4], // -x
        [1, 5, 7, 3], // +x
        [0, 4, 5, 1], // -y
        [2, 3, 7, 6], // +y
        [0, 1, 3, 2], // -z
        [4, 6, 7, 5], // +z
    ];
    let triangles = faces
        .iter()
        .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
        .map(|t| t.map(|v| v + first))
        .collect();
    ((0..8).map(corner).collect(), triangles)
}

/// An OBJ file: one object per group of boxes.
fn obj(groups: &[(&str, Vec<Cuboid>)], unit: f32) -> String {
    let mut text = String::from("# written by parta's tests\n");
    let mut first = 1; // OBJ indices start at 1
    for (name, boxes) in groups {
        text += &format!("o {name}\n");
        for b in boxes {
            let (vertices, triangles) = box_mesh(b, unit, first);
            for v in &vertices {
                text += &format!("v {} {} {}\n", v[0], v[1], v[2]);
            }
            for t in &triangles {
                text += &format!("f {} {} {}\n", t[0], t[1], t[2]);
            }
            first += vertices.len() as u32;
        }
    }
    text
}

/// A binary STL of all `boxes` as one mesh.
fn stl(boxes: &[Cuboid]) -> Vec<u8> {
    let mut triangles = Vec::new();
    for b in boxes {
        let (vertices, faces) = box_mesh(b, 1.0, 0);
        triangles.extend(faces.iter().map(|f| f.map(|i| vertices[i as usize])));
    }
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(triangles.len() as u32).to_le_bytes());
    for t in &triangles {
        let (a, b, c) = (
            Vector::from_array(t[0]),
            Vector::from_array(t[1]),
            Vector::from_array(t[2]),
        );
        let n = (b - a).cross(c - a).normalize_or_zero();
        for v in [n, a, b, c] {
            for x in v.to_array() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

/// The fixture's URDF with every `<collision>` replaced by the given geometry elements.
fn urdf_text(base: &str, door: &str, drawer: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="mesh_cabinet">
  <link name="base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="20"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    {base}
  </link>
  <link name="link_door">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    {door}
  </link>
  <joint name="joint_door" type="revolute">
    <origin xyz="0.225 -0.298 0.6" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link_door"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="1.57" effort="10" velocity="2"/>
    <dynamics damping="0" friction="0.5"/>
  </joint>
  <link name="link_drawer">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
    {drawer}
  </link>
  <joint name="joint_drawer" type="prismatic">
    <origin xyz="0.225 0 0.2" rpy="0 0 0"/>
    <parent link="base"/>
    <child link="link_drawer"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="10" velocity="1"/>
    <dynamics damping="0" friction="2"/>
  </joint>
</robot>
"#
    )
}

fn collision(filename: &str, scale: Option<f32>) -> String {
    let scale = scale.map_or(String::new(), |s| format!(r#" scale="{s} {s} {s}""#));
    format!(
        r#"<collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="{filename}"{scale}/></geometry></collision>"#
    )
}

/// A scratch directory of this test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parta-urdf-mesh-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The asset, PartNet-Mobility style: `mobility.urdf`, `semantics.txt`, meshes in a folder of
/// their own; the door's mesh in a ROS package elsewhere (`packages/cabinet_meshes`).
struct Asset {
    urdf: PathBuf,
    assets: AssetOptions,
    cache: PathBuf,
}

fn write_asset(name: &str) -> Asset {
    let dir = scratch(name);
    let meshes = dir.join("textured_objs");
    let package = dir.join("packages/cabinet_meshes/meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::create_dir_all(&package).unwrap();
    // The base in centimetres: the URDF's scale brings it to metres.
    std::fs::write(
        meshes.join("base.obj"),
        obj(&[("body", base_boxes())], 0.01),
    )
    .unwrap();
    // The door as its own convex pieces: panel, bar, two stems.
    let door = door_boxes();
    std::fs::write(
        package.join("door.obj"),
        obj(
            &[
                ("panel", vec![door[0]]),
                ("bar", vec![door[1]]),
                ("stem_top", vec![door[2]]),
                ("stem_bottom", vec![door[3]]),
            ],
            1.0,
        ),
    )
    .unwrap();
    std::fs::write(meshes.join("drawer.stl"), stl(&drawer_boxes())).unwrap();
    let urdf = dir.join("mobility.urdf");
    std::fs::write(
        &urdf,
        urdf_text(
            &collision("textured_objs/base.obj", Some(0.01)),
            &collision("package://cabinet_meshes/meshes/door.obj", None),
            &collision("textured_objs/drawer.stl", None),
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join("semantics.txt"),
        "link_door hinge door\nlink_drawer slider drawer\nbase static cabinet_body\n",
    )
    .unwrap();
    let cache = dir.join("cache");
    Asset {
        urdf,
        assets: AssetOptions {
            package_path: vec![dir.join("packages")],
            decomposition_cache: Some(cache.clone()),
            ..AssetOptions::default()
        },
        cache,
    }
}

fn load(asset: &Asset) -> World {
    World::from_urdf_with(&asset.urdf, WorldConfig::default(), &asset.assets)
        .unwrap_or_else(|e| panic!("{e}"))
}

fn part<'a>(world: &'a World, name: &str) -> &'a parta_world::PartAnnotation {
    world
        .annotations()
        .iter()
        .find(|a| a.name == name)
        .unwrap_or_else(|| panic!("no part {name}"))
}

#[test]
fn a_mesh_asset_loads_with_its_classes_and_joints_and_every_link_renders() {
    let asset = write_asset("loads");
    let world = load(&asset);
    assert_eq!(world.link_count(), 3);
    assert_eq!(world.annotations().len(), 3, "every link has colliders");
    assert_eq!(part(&world, "base").class, PartClass::Other);
    assert_eq!(part(&world, "link_door").class, PartClass::HingeDoor);
    assert_eq!(part(&world, "link_drawer").class, PartClass::SliderDrawer);
    let door = part(&world, "link_door").joint.clone().expect("door joint");
    assert_eq!(door.kind, JointKind::Revolute);
    assert!((door.limits[1] - 1.57).abs() < 1e-6);
    let drawer = part(&world, "link_drawer")
        .joint
        .clone()
        .expect("drawer joint");
    assert_eq!(drawer.kind, JointKind::Prismatic);
    assert_eq!(drawer.limits, [0.0, 0.3]);

    // The meshes' bounds are the primitive fixture's: the scale and the pieces are right.
    let fixture_dir = scratch("fixture");
    let primitive = World::from_urdf_with(
        parta_world::urdf::write_fixture(&fixture_dir).unwrap(),
        WorldConfig::default(),
        &AssetOptions::default(),
    )
    .unwrap();
    for name in ["base", "link_door", "link_drawer"] {
        let (m, p) = (&part(&world, name).frame, &part(&primitive, name).frame);
        for axis in 0..3 {
            for (a, b, what) in [
                (m.center[axis], p.center[axis], "centre"),
                (m.half_extents[axis], p.half_extents[axis], "half extent"),
            ] {
                assert!(
                    (a - b).abs() < 2e-3,
                    "{name} {what}[{axis}]: mesh {a}, primitives {b}"
                );
            }
        }
    }

    let k = Intrinsics {
        width: 200,
        height: 200,
        fx: 180.0,
        fy: 180.0,
        cx: 99.5,
        cy: 99.5,
    };
    let pose = look_at(
        Vector::new(1.8, 0.3, 0.9),
        Vector::new(0.0, 0.0, 0.4),
        Vector::Z,
    );
    let mut camera = Camera::new(k, pose);
    camera.include_gripper = false;
    let mut frame = DepthFrame::new(&k);
    camera.render(&world, &mut frame);
    let mut reference = DepthFrame::new(&k);
    camera.render(&primitive, &mut reference);
    for a in world.annotations() {
        let n = frame.labels.iter().filter(|l| **l == a.id).count();
        let m = reference.labels.iter().filter(|l| **l == a.id).count();
        assert!(n > 50, "{} covers {n} pixels", a.name);
        assert!(
            (n as f32 - m as f32).abs() < 0.1 * m as f32,
            "{}: {n} pixels from meshes, {m} from primitives",
            a.name
        );
    }
    let _ = std::fs::remove_dir_all(fixture_dir);
}

#[test]
fn a_scripted_pull_opens_the_mesh_drawer() {
    let asset = write_asset("drawer");
    let mut world = load(&asset);
    let drawer = part(&world, "link_drawer");
    let (link, id) = (drawer.link, drawer.id);
    for _ in 0..60 {
        world.step();
    }
    assert!(
        world.joint_position(link).unwrap().abs() < 1e-3,
        "shut at rest"
    );
    let bar = Vector::new(0.286, 0.0, 0.2);
    let rot = Rotation::from_mat3(&Mat3::from_cols(Vector::Y, -Vector::Z, -Vector::X));
    let grasp = Pose::from_parts(bar, rot);
    let pre = Pose::from_parts(bar + Vector::X * 0.12, rot);
    world.reset_gripper(pre, 0.08);
    move_to(&mut world, pre, grasp, 0.08, 0.5);
    hold(&mut world, 0.0, 0.4);
    assert!(
        world.touched_parts().contains(&id),
        "touching {:?}",
        world.touched_parts()
    );
    let out = Pose::from_parts(bar + Vector::X * 0.2, rot);
    move_to(&mut world, grasp, out, 0.0, 1.2);
    hold(&mut world, 0.0, 0.2);
    let q = world.joint_position(link).unwrap();
    println!("mesh drawer: q = {q:.4} m of 0.3 m");
    assert!(q > 0.15, "drawer opened {q} m");
}

#[test]
fn a_pull_along_the_arc_opens_the_mesh_door() {
    let asset = write_asset("door");
    let mut world = load(&asset);
    let door = part(&world, "link_door");
    let (link, id) = (door.link, door.id);
    let joint = world.link_joint(link).unwrap();
    // The vertical bar: centre at the hinge + (0.061, 0.548, 0); fingers close along y.
    let bar = Vector::new(0.225 + 0.061, -0.298 + 0.548, 0.6);
    let rot = Rotation::from_mat3(&Mat3::from_cols(Vector::Z, Vector::Y, -Vector::X));
    let grasp = Pose::from_parts(bar, rot);
    let pre = Pose::from_parts(bar + Vector::X * 0.12, rot);
    world.reset_gripper(pre, 0.08);
    move_to(&mut world, pre, grasp, 0.08, 0.5);
    hold(&mut world, 0.0, 0.4);
    assert!(
        world.touched_parts().contains(&id),
        "touching {:?}",
        world.touched_parts()
    );
    let (origin, axis) = (
        Vector::from_array(joint.origin),
        Vector::from_array(joint.axis),
    );
    let n = (2.0 / world.config().dt) as usize;
    for i in 1..=n {
        let angle = 1.0 * i as f32 / n as f32;
        world.set_gripper_target(rotate_about(grasp, origin, axis, angle), 0.0);
        world.step();
    }
    hold(&mut world, 0.0, 0.2);
    let q = world.joint_position(link).unwrap();
    println!("mesh door: q = {q:.3} rad of 1.57");
    assert!(q > 0.6, "door opened {q} rad");
}

fn cached_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.sort();
    files
}

/// A closed L-shaped prism: the L (legs `leg` long, `t` thick) in x–z, `width` along y.
fn l_prism(leg: f32, t: f32, width: f32) -> Vec<u8> {
    let outline = [
        [0.0, 0.0],
        [leg, 0.0],
        [leg, t],
        [t, t],
        [t, leg],
        [0.0, leg],
    ];
    let at = |i: usize, y: f32| [outline[i][0], y, outline[i][1]];
    let (y0, y1) = (-0.5 * width, 0.5 * width);
    let mut triangles: Vec<[[f32; 3]; 3]> = Vec::new();
    // Caps: a fan around the inner corner (3), which sees every other corner.
    for (a, b) in [(4, 5), (5, 0), (0, 1), (1, 2)] {
        triangles.push([at(3, y0), at(a, y0), at(b, y0)]);
        triangles.push([at(3, y1), at(b, y1), at(a, y1)]);
    }
    for i in 0..6 {
        let j = (i + 1) % 6;
        triangles.push([at(i, y0), at(j, y0), at(j, y1)]);
        triangles.push([at(i, y0), at(j, y1), at(i, y1)]);
    }
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(triangles.len() as u32).to_le_bytes());
    for tri in &triangles {
        for v in [[0.0; 3], tri[0], tri[1], tri[2]] {
            for x in v {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
        out.extend_from_slice(&0u16.to_le_bytes());
    }
    out
}

#[test]
fn a_concave_moving_mesh_is_decomposed_once_and_cached() {
    let dir = scratch("concave");
    std::fs::write(dir.join("bracket.stl"), l_prism(0.3, 0.05, 0.4)).unwrap();
    let urdf = dir.join("slider.urdf");
    std::fs::write(
        &urdf,
        r#"<?xml version="1.0"?>
<robot name="slider">
  <link name="base"><collision><origin xyz="-0.3 0 0.25" rpy="0 0 0"/><geometry><box size="0.1 0.6 0.5"/></geometry></collision></link>
  <link name="bracket">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="bracket.stl"/></geometry></collision>
  </link>
  <joint name="slide" type="prismatic">
    <origin xyz="0 0 0.1" rpy="0 0 0"/><parent link="base"/><child link="bracket"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.2" effort="10" velocity="1"/>
  </joint>
</robot>
"#,
    )
    .unwrap();
    let cache = dir.join("cache");
    let assets = AssetOptions {
        package_path: vec![],
        decomposition_cache: Some(cache.clone()),
        ..AssetOptions::default()
    };
    let load = || World::from_urdf_with(&urdf, WorldConfig::default(), &assets).unwrap();
    let first = load();
    let files = cached_files(&cache);
    assert_eq!(files.len(), 1, "one concave piece, one entry: {files:?}");
    let entry = std::fs::read(&files[0]).unwrap();

    // The pieces fill the L and leave its notch empty; in world, the link sits at z = 0.1.
    let bracket = part(&first, "bracket").id;
    let pieces: Vec<_> = first
        .physics()
        .colliders
        .iter()
        .filter(|(_, c)| c.user_data == bracket as u128)
        .map(|(_, c)| (c.shape(), *c.position()))
        .collect();
    assert!(pieces.len() >= 2, "{} convex pieces", pieces.len());
    let inside = |p: Vector| pieces.iter().any(|(s, pose)| s.contains_point(pose, p));
    let lift = Vector::new(0.0, 0.0, 0.1);
    for p in [[0.025, 0.0, 0.2], [0.2, 0.1, 0.025], [0.025, -0.15, 0.025]] {
        assert!(inside(Vector::from_array(p) + lift), "{p:?} is in the L");
    }
    for p in [[0.2, 0.0, 0.2], [0.15, 0.1, 0.15], [0.28, 0.0, 0.1]] {
        assert!(
            !inside(Vector::from_array(p) + lift),
            "{p:?} is in the notch"
        );
    }
    let frame = part(&first, "bracket").frame.clone();
    for (axis, extent) in [0.3f32, 0.4, 0.3].into_iter().enumerate() {
        assert!(
            (2.0 * frame.half_extents[axis] - extent).abs() < 2e-3,
            "{frame:?}"
        );
    }

    let second = load();
    assert_eq!(
        std::fs::read(&files[0]).unwrap(),
        entry,
        "read, not rewritten"
    );
    assert_eq!(part(&second, "bracket").frame, frame, "the same pieces");
    std::fs::write(&files[0], b"parta-convex 1\n\x05\0\0\0garbage").unwrap();
    let third = load();
    assert_eq!(part(&third, "bracket").frame, frame, "decomposed again");
    assert_eq!(std::fs::read(&files[0]).unwrap(), entry, "and cached again");
    // A changed mesh is another entry.
    std::fs::write(dir.join("bracket.stl"), l_prism(0.3, 0.06, 0.4)).unwrap();
    load();
    assert_eq!(cached_files(&cache).len(), 2);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn convex_pieces_are_not_decomposed() {
    // The door's OBJ objects and the drawer's STL boxes are convex pieces already.
    let asset = write_asset("pieces");
    load(&asset);
    assert_eq!(cached_files(&asset.cache), Vec::<PathBuf>::new());
}

fn load_error(name: &str, door_geometry: &str, files: &[(&str, &[u8])]) -> String {
    let asset = write_asset(name);
    let dir = asset.urdf.parent().unwrap().to_path_buf();
    for (file, bytes) in files {
        std::fs::write(dir.join(file), bytes).unwrap();
    }
    std::fs::write(
        &asset.urdf,
        urdf_text(
            &collision("textured_objs/base.obj", Some(0.01)),
            door_geometry,
            &collision("textured_objs/drawer.stl", None),
        ),
    )
    .unwrap();
    match World::from_urdf_with(&asset.urdf, WorldConfig::default(), &asset.assets) {
        Err(e @ WorldError::Mesh { .. }) => e.to_string(),
        Err(other) => panic!("{name}: not a mesh error: {other}"),
        Ok(_) => panic!("{name}: loaded"),
    }
}

/// A case of a bad door mesh: name, geometry element, files beside the URDF, expected reason.
type BadMesh<'a> = (&'a str, String, Vec<(&'a str, &'a [u8])>, &'a str);

#[test]
fn bad_meshes_fail_naming_the_urdf_the_link_and_the_uri() {
    let flat = obj(&[("sheet", vec![([0.0, 0.3, 0.0], [0.0, 0.6, 0.4])])], 1.0);
    let cases: [BadMesh; 6] = [
        (
            "missing",
            collision("textured_objs/door.stl", None),
            vec![],
            "textured_objs/door.stl does not exist",
        ),
        (
            "package",
            collision("package://no_such_package/door.obj", None),
            vec![],
            "package `no_such_package` has no door.obj",
        ),
        (
            "collada",
            collision("door.dae", None),
            vec![("door.dae", b"<COLLADA/>")],
            "COLLADA (.dae) is not read",
        ),
        (
            "empty",
            collision("door.obj", None),
            vec![("door.obj", b"# nothing\n")],
            "no triangles",
        ),
        (
            "flat",
            collision("door.obj", None),
            vec![("door.obj", flat.as_bytes())],
            "flat or degenerate",
        ),
        (
            "scale",
            collision("package://cabinet_meshes/meshes/door.obj", Some(0.0)),
            vec![],
            "must be finite and > 0",
        ),
    ];
    for (name, geometry, files, reason) in cases {
        let err = load_error(name, &geometry, &files);
        assert!(err.contains("mobility.urdf"), "{name}: {err}");
        assert!(err.contains("link `link_door`"), "{name}: {err}");
        assert!(err.contains(reason), "{name}: {err}");
        let uri = geometry.split('"').nth(5).unwrap_or_default();
        assert!(err.contains(uri), "{name}: {uri} in {err}");
    }
}

#[test]
fn a_visual_only_mesh_in_an_unread_format_is_skipped_not_fatal() {
    let asset = write_asset("visual");
    let dir = asset.urdf.parent().unwrap();
    std::fs::write(dir.join("door.dae"), b"<COLLADA/>").unwrap();
    std::fs::write(
        &asset.urdf,
        urdf_text(
            &collision("textured_objs/base.obj", Some(0.01)),
            r#"<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="door.dae"/></geometry></visual>"#,
            &collision("textured_objs/drawer.stl", None),
        ),
    )
    .unwrap();
    let world = load(&asset);
    assert!(
        world.annotations().iter().all(|a| a.name != "link_door"),
        "the door has no geometry left, so it is no part"
    );
    assert_eq!(world.annotations().len(), 2);
    // A visual OBJ stands in for missing collision geometry.
    std::fs::write(
        &asset.urdf,
        urdf_text(
            &collision("textured_objs/base.obj", Some(0.01)),
            r#"<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://cabinet_meshes/meshes/door.obj"/></geometry></visual>"#,
            &collision("textured_objs/drawer.stl", None),
        ),
    )
    .unwrap();
    let world = load(&asset);
    assert_eq!(part(&world, "link_door").class, PartClass::HingeDoor);
}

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
use parta_world::mesh_fixture;
use parta_world::{
    AssetOptions, DepthFrame, JointKind, PartClass, Pose, Rotation, Vector, World, WorldConfig,
    WorldError,
};
use rapier3d::math::Mat3;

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

/// The crate's mesh fixture (`parta_world::mesh_fixture`), PartNet-Mobility style, with the
/// door's mesh in a ROS package elsewhere.
struct Asset {
    urdf: PathBuf,
    assets: AssetOptions,
    cache: PathBuf,
}

fn write_asset(name: &str) -> Asset {
    let dir = scratch(name);
    let urdf = mesh_fixture::write_mesh_fixture(&dir).unwrap();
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

/// The asset's URDF with the door's geometry element replaced.
fn with_door(asset: &Asset, door: &str) {
    let text = std::fs::read_to_string(&asset.urdf).unwrap();
    assert!(text.contains(mesh_fixture::DOOR_GEOMETRY));
    std::fs::write(&asset.urdf, text.replace(mesh_fixture::DOOR_GEOMETRY, door)).unwrap();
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
fn the_shipped_mesh_asset_is_what_the_crate_writes() {
    let shipped = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/mesh-cabinet");
    let written = scratch("shipped");
    mesh_fixture::write_mesh_fixture(&written).unwrap();
    for file in [
        "mobility.urdf",
        "semantics.txt",
        "textured_objs/base.obj",
        "textured_objs/drawer.stl",
        "packages/cabinet_meshes/meshes/door.obj",
    ] {
        assert_eq!(
            std::fs::read(shipped.join(file)).unwrap_or_default(),
            std::fs::read(written.join(file)).unwrap(),
            "assets/mesh-cabinet/{file}: rerun `cargo run -p parta-world --example write_fixture`"
        );
    }
}

#[test]
fn a_mesh_asset_loads_with_its_classes_and_joints_and_every_link_renders() {
    let asset = write_asset("loads");
    let world = load(&asset);
    assert_eq!(world.link_count(), 3);
    assert_eq!(
        world.annotations().len(),
        5,
        "every link has colliders, and the bars standing out of the door and the drawer are \
         their handles"
    );
    for name in ["link_door/handle", "link_drawer/handle"] {
        assert_eq!(
            part(&world, name).class,
            PartClass::LineFixedHandle,
            "{name}"
        );
    }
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
    for name in [
        "base",
        "link_door",
        "link_drawer",
        "link_door/handle",
        "link_drawer/handle",
    ] {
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

    let (camera, k) = common::front_right_camera();
    let mut frame = DepthFrame::new(&k);
    camera.render(&world, &mut frame);
    let mut reference = DepthFrame::new(&k);
    camera.render(&primitive, &mut reference);
    for a in world.annotations() {
        let n = frame.labels.iter().filter(|l| **l == a.id).count();
        let m = reference.labels.iter().filter(|l| **l == a.id).count();
        let handle = matches!(
            a.class,
            PartClass::LineFixedHandle | PartClass::RoundFixedHandle
        );
        assert!(
            n > if handle { 5 } else { 50 },
            "{} covers {n} pixels",
            a.name
        );
        // Within 10 %, or a few pixels of a silhouette edge for a part this small.
        assert!(
            (n as f32 - m as f32).abs() < (0.1 * m as f32).max(4.0),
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
    let q = common::pull_fixture_drawer_bar(&mut world, link, id);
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
    mesh_fixture::stl(&triangles)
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
    // Each load as a new process would do it: from the files and the decomposition cache,
    // not from the shapes this process has read.
    let load = || {
        parta_world::mesh::forget_loaded_meshes();
        World::from_urdf_with(&urdf, WorldConfig::default(), &assets).unwrap()
    };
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
    with_door(&asset, door_geometry);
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
    let flat = mesh_fixture::obj(&[("sheet", vec![([0.0, 0.3, 0.0], [0.0, 0.6, 0.4])])], 1.0);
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
    with_door(
        &asset,
        r#"<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="door.dae"/></geometry></visual>"#,
    );
    let world = load(&asset);
    assert!(
        world.annotations().iter().all(|a| a.name != "link_door"),
        "the door has no geometry left, so it is no part"
    );
    assert_eq!(world.annotations().len(), 3, "base, drawer and its handle");
    // A visual OBJ stands in for missing collision geometry.
    let asset = write_asset("visual-obj");
    with_door(
        &asset,
        r#"<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://cabinet_meshes/meshes/door.obj"/></geometry></visual>"#,
    );
    let world = load(&asset);
    assert_eq!(part(&world, "link_door").class, PartClass::HingeDoor);
}

/// The camera rasterises triangle meshes and convex pieces instead of casting rays at them:
/// the image must be the ray cast's (depth to floating-point precision, labels but for a few
/// silhouette pixels), with the ray-cast gripper in front of it, and the same bytes on any
/// number of threads.
#[test]
fn rasterised_meshes_render_as_their_ray_casts() {
    let asset = write_asset("raster");
    let mut world = load(&asset);
    let door = part(&world, "link_door").link;
    world.set_joint_position(door, 0.6).unwrap();
    // The gripper (boxes, ray cast) in front of the door's handle.
    let rot = rapier3d::math::Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2);
    world.reset_gripper(
        rapier3d::math::Pose::from_parts(Vector::new(0.45, 0.1, 0.6), rot),
        0.04,
    );
    let k = parta_world::Intrinsics::default();
    let mut camera = parta_world::Camera::new(
        k,
        parta_world::look_at(
            Vector::new(1.6, 0.4, 1.0),
            Vector::new(0.0, 0.0, 0.4),
            Vector::Z,
        ),
    );
    let render = |camera: &parta_world::Camera| {
        let mut frame = DepthFrame::new(&k);
        camera.render(&world, &mut frame);
        frame
    };
    let raster = render(&camera);
    camera.rasterize_meshes = false;
    let rays = render(&camera);
    camera.rasterize_meshes = true;

    let (mut worst, mut off, mut differ, mut hits) = (0.0f32, 0usize, 0usize, 0usize);
    for i in 0..raster.depth.len() {
        let (a, b) = (raster.depth[i], rays.depth[i]);
        if a > 0.0 || b > 0.0 {
            hits += 1;
        }
        if raster.labels[i] != rays.labels[i] || (a > 0.0) != (b > 0.0) {
            differ += 1;
        } else if a > 0.0 {
            worst = worst.max((a - b).abs());
            off += usize::from((a - b).abs() > 1e-4);
        }
    }
    let labels = |f: &DepthFrame| {
        let mut l: Vec<u16> = f.labels.clone();
        l.sort_unstable();
        l.dedup();
        l
    };
    assert_eq!(labels(&raster), labels(&rays), "the same parts in view");
    assert!(
        labels(&raster).contains(&parta_world::GRIPPER_LABEL),
        "the gripper is in view"
    );
    assert!(hits > 100_000, "{hits} pixels hit");
    // The ray cast of a convex piece (GJK) is the less exact of the two where a ray grazes an
    // edge: there it errs by millimetres (seen: 8 mm along a handle's stem that points at the
    // camera, where the piece's own triangles give the raster's depth). Elsewhere both agree
    // to a tenth of a millimetre.
    assert!(worst < 0.03, "depth differs by {worst} m");
    assert!(
        (off as f64) < 0.005 * hits as f64,
        "{off} of {hits} pixels differ in depth by more than 0.1 mm"
    );
    assert!(
        (differ as f64) < 0.002 * hits as f64,
        "{differ} of {hits} pixels differ in what they hit"
    );
    println!(
        "raster vs rays: {differ} of {hits} pixels differ in what they hit, {off} in depth by > \
         0.1 mm (at most {worst} m)"
    );

    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| render(&camera));
    assert_eq!(one_thread, raster, "the same image on one thread");
    let _ = std::fs::remove_dir_all(&asset.cache);
}

/// A process that builds a world from the same URDF again (every trial of a collection, every
/// episode of an evaluation) shares the mesh shapes it has read, until a file changes.
#[test]
fn a_second_load_shares_the_shapes_until_a_mesh_changes() {
    let asset = write_asset("memory");
    let door_shapes = |world: &World| -> Vec<rapier3d::parry::shape::SharedShape> {
        let id = part(world, "link_door").id;
        world
            .physics()
            .colliders
            .iter()
            .filter(|(_, c)| c.user_data == id as u128)
            .map(|(_, c)| c.shared_shape().clone())
            .collect()
    };
    let same = |a: &[rapier3d::parry::shape::SharedShape],
                b: &[rapier3d::parry::shape::SharedShape]| {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| std::sync::Arc::ptr_eq(&x.0, &y.0))
    };
    let first = door_shapes(&load(&asset));
    let second = door_shapes(&load(&asset));
    assert!(!first.is_empty());
    assert!(
        same(&first, &second),
        "the second world shares the first's shapes"
    );
    // A rewritten mesh is read again.
    let door = asset
        .urdf
        .parent()
        .unwrap()
        .join("packages/cabinet_meshes/meshes/door.obj");
    let text = std::fs::read_to_string(&door).unwrap();
    std::fs::write(&door, format!("{text}\n# touched\n")).unwrap();
    let third = door_shapes(&load(&asset));
    assert!(!same(&second, &third), "a changed file is read again");
    assert_eq!(third.len(), second.len(), "into the same pieces");
}

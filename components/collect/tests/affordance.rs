//! Trial physics: handles beat panel edges for pull; locked joints score 0.

use parta_collect::directions::directions;
use parta_collect::labels::point_score;
use parta_collect::{Primitive, TrialConfig, TrialSpec, run_trial};
use parta_world::{
    CabinetLayout, Category, Cell, Front, FrontJoint, HandleParams, HandleStyle, ObjectSpec,
    PartClass, Split, Vector, World, WorldConfig,
};

/// A 0.45 × 0.6 × 0.4 m cabinet with one drawer (bar handle) of travel `upper` (m) and joint
/// friction `friction` (N).
fn drawer_cabinet(upper: f32, friction: f32) -> ObjectSpec {
    let handle = HandleParams {
        style: HandleStyle::Bar,
        length: 0.14,
        thickness: 0.012,
        standoff: 0.035,
        knob_radius: 0.016,
        inset: 0.06,
    };
    CabinetLayout {
        width: 0.6,
        height: 0.4,
        depth: 0.45,
        z_base: 0.0,
        wall: 0.018,
        front_thickness: 0.02,
        gap: 0.004,
        extra_body_shapes: vec![],
        cells: vec![Cell {
            y: [-0.3, 0.3],
            z: [0.0, 0.4],
            front: Front::Drawer {
                handle,
                joint: FrontJoint {
                    upper,
                    friction,
                    initial: 0.0,
                    mass: 1.5,
                },
            },
        }],
    }
    .build("drawer", Category::StorageFurniture, Split::Train, 0)
}

/// A point on the front face of part `class` at canonical offset `(y, z)` (m) from its centre,
/// with its outward normal and part id.
fn front_point(world: &World, class: PartClass, y: f32, z: f32) -> (Vector, Vector, u16) {
    let a = world
        .annotations()
        .iter()
        .find(|a| a.class == class)
        .expect("part of that class");
    let (pose, frame) = world.part_frame_world(a.id).expect("frame");
    let local = Vector::new(frame.half_extents[0], y, z);
    (pose * local, pose.rotation * Vector::X, a.id)
}

/// The pull and push scores of a point over `d` directions.
fn scores(
    spec: &ObjectSpec,
    config: &WorldConfig,
    point: (Vector, Vector, u16),
    d: usize,
) -> [f32; 2] {
    let trial = TrialConfig::default();
    let (p, n, id) = point;
    let mut out = [0.0; 2];
    for prim in Primitive::ALL {
        let success: Vec<bool> = directions(n, d, prim)
            .into_iter()
            .enumerate()
            .map(|(i, dir)| {
                let spec_t = TrialSpec {
                    point: p,
                    normal: n,
                    direction: dir,
                    primitive: prim,
                    part_id: id,
                    seed: i as u64,
                };
                run_trial(spec, config, &trial, &spec_t)
                    .expect("trial")
                    .success()
            })
            .collect();
        out[prim as usize] = point_score(&success);
    }
    out
}

#[test]
fn handle_points_beat_panel_edges_for_pull() {
    let spec = drawer_cabinet(0.3, 2.0);
    let world = World::from_spec(&spec, WorldConfig::default()).expect("world");
    let handle = front_point(&world, PartClass::LineFixedHandle, 0.0, 0.0);
    let (_, frame_edge, _) = {
        let a = world
            .annotations()
            .iter()
            .find(|a| a.class == PartClass::SliderDrawer)
            .expect("drawer");
        world
            .part_frame_world(a.id)
            .map(|(p, f)| (p, f, a.id))
            .expect("frame")
    };
    // 1 cm inside the drawer front's side edge, at mid height.
    let edge = front_point(
        &world,
        PartClass::SliderDrawer,
        frame_edge.half_extents[1] - 0.01,
        0.0,
    );
    let d = 8;
    let h = scores(&spec, &WorldConfig::default(), handle, d);
    let e = scores(&spec, &WorldConfig::default(), edge, d);
    eprintln!("handle pull/push {h:?}, panel edge pull/push {e:?}");
    assert!(
        h[0] >= 0.5,
        "a bar handle should be pullable in most directions: {h:?}"
    );
    assert!(h[0] > e[0], "handle {h:?} vs panel edge {e:?}");
}

#[test]
fn locked_joints_score_zero() {
    // The world's joint friction is a velocity motor (gain `joint_friction_factor`, force capped
    // at the joint's friction): with the default gain (1e3 N·s/m) a 150 N pull still slides a
    // drawer at 0.15 m/s, so "huge friction" needs a stiff gain as well.
    let stiff = WorldConfig {
        joint_friction_factor: 1.0e7,
        ..WorldConfig::default()
    };
    for (what, spec, config) in [
        (
            "limits [0, 0]",
            drawer_cabinet(0.0, 2.0),
            WorldConfig::default(),
        ),
        ("huge friction", drawer_cabinet(0.3, 1.0e5), stiff),
    ] {
        let world = World::from_spec(&spec, config.clone()).expect("world");
        let handle = front_point(&world, PartClass::LineFixedHandle, 0.0, 0.0);
        let s = scores(&spec, &config, handle, 6);
        assert_eq!(s, [0.0, 0.0], "{what}");
    }
}

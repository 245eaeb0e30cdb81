//! Shared helpers of the integration tests: a fixed test cabinet and scripted gripper motions.
#![allow(dead_code)]

use parta_world::{
    CabinetLayout, Category, Cell, Front, FrontJoint, HandleParams, HandleStyle, HingeSide,
    JointKind, ObjectSpec, PartClass, Pose, Rotation, Split, Vector, World,
};
use rapier3d::math::Mat3;

/// A 0.45 × 0.6 × 0.8 m cabinet: a drawer (0.3 m) below a left-hinged door (1.6 rad), bar
/// handles; `door_initial` is the door's starting angle (rad).
pub fn test_cabinet(door_initial: f32) -> ObjectSpec {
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
        height: 0.8,
        depth: 0.45,
        z_base: 0.0,
        wall: 0.018,
        front_thickness: 0.02,
        gap: 0.004,
        extra_body_shapes: vec![],
        cells: vec![
            Cell {
                y: [-0.3, 0.3],
                z: [0.0, 0.4],
                front: Front::Drawer {
                    handle: handle.clone(),
                    joint: FrontJoint {
                        upper: 0.3,
                        friction: 2.0,
                        initial: 0.0,
                        mass: 1.5,
                    },
                },
            },
            Cell {
                y: [-0.3, 0.3],
                z: [0.4, 0.8],
                front: Front::Door {
                    hinge: HingeSide::Left,
                    handle,
                    joint: FrontJoint {
                        upper: 1.6,
                        friction: 0.5,
                        initial: door_initial,
                        mass: 2.0,
                    },
                },
            },
        ],
    }
    .build("test_cabinet", Category::StorageFurniture, Split::Train, 0)
}

/// Index of the first link whose joint is of `kind`.
pub fn link_of_kind(spec: &ObjectSpec, kind: JointKind) -> usize {
    spec.links
        .iter()
        .position(|l| l.joint.as_ref().is_some_and(|j| j.kind == kind))
        .expect("link of that kind")
}

/// Id of the line handle on `link`.
pub fn handle_on(world: &World, link: usize) -> u16 {
    world
        .annotations()
        .iter()
        .find(|a| a.link == link && a.class == PartClass::LineFixedHandle)
        .map(|a| a.id)
        .expect("bar handle")
}

/// TCP pose grasping a bar handle at its centre: approach against the front normal, fingers
/// closing across the bar.
pub fn grasp_pose(world: &World, handle: u16, standoff: f32) -> Pose {
    let (frame, _) = world.part_frame_world(handle).expect("handle frame");
    let xc = frame.rotation * Vector::X;
    let yc = frame.rotation * Vector::Y;
    let z = -xc;
    let y = yc;
    let x = y.cross(z);
    Pose::from_parts(
        frame.translation + standoff * xc,
        Rotation::from_mat3(&Mat3::from_cols(x, y, z)),
    )
}

/// Moves the TCP setpoint linearly (slerp for rotation) from `a` to `b` over `secs`.
pub fn move_to(world: &mut World, a: Pose, b: Pose, width: f32, secs: f32) {
    let n = (secs / world.config().dt).ceil().max(1.0) as usize;
    for i in 1..=n {
        let t = i as f32 / n as f32;
        let p = Pose::from_parts(
            a.translation.lerp(b.translation, t),
            a.rotation.slerp(b.rotation, t),
        );
        world.set_gripper_target(p, width);
        world.step();
    }
}

/// Holds the current setpoint pose with finger width `width` for `secs`.
pub fn hold(world: &mut World, width: f32, secs: f32) {
    let pose = world.gripper_state().target_pose;
    let n = (secs / world.config().dt).ceil() as usize;
    for _ in 0..n {
        world.set_gripper_target(pose, width);
        world.step();
    }
}

/// Rotates a pose by `angle` (rad) about the world axis through `origin` along `axis`.
pub fn rotate_about(p: Pose, origin: Vector, axis: Vector, angle: f32) -> Pose {
    let r = Rotation::from_axis_angle(axis, angle);
    Pose::from_parts(origin + r * (p.translation - origin), r * p.rotation)
}

/// A 200 × 200 view of a cabinet at the origin from its front right, without the gripper.
pub fn front_right_camera() -> (parta_world::Camera, parta_world::Intrinsics) {
    let k = parta_world::Intrinsics {
        width: 200,
        height: 200,
        fx: 180.0,
        fy: 180.0,
        cx: 99.5,
        cy: 99.5,
    };
    let pose = parta_world::look_at(
        Vector::new(1.8, 0.3, 0.9),
        Vector::new(0.0, 0.0, 0.4),
        Vector::Z,
    );
    let mut camera = parta_world::Camera::new(k, pose);
    camera.include_gripper = false;
    (camera, k)
}

/// Grasps the fixture cabinet's drawer bar (centre x = 0.225 + 0.061, z = 0.2; fingers closing
/// along z), asserts the fingers touch part `id`, pulls 0.2 m out and returns the drawer's
/// joint position (`link`).
pub fn pull_fixture_drawer_bar(world: &mut World, link: usize, id: u16) -> f32 {
    let bar = Vector::new(0.286, 0.0, 0.2);
    let rot = Rotation::from_mat3(&Mat3::from_cols(Vector::Y, -Vector::Z, -Vector::X));
    let grasp = Pose::from_parts(bar, rot);
    let pre = Pose::from_parts(bar + Vector::X * 0.12, rot);
    world.reset_gripper(pre, 0.08);
    move_to(world, pre, grasp, 0.08, 0.5);
    hold(world, 0.0, 0.4);
    assert!(
        world.touched_parts().contains(&id),
        "touching {:?}",
        world.touched_parts()
    );
    let out = Pose::from_parts(bar + Vector::X * 0.2, rot);
    move_to(world, grasp, out, 0.0, 1.2);
    hold(world, 0.0, 0.2);
    world.joint_position(link).unwrap()
}

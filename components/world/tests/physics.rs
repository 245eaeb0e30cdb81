//! Real physics (run in release): grasp-and-pull a drawer and a door, push a door shut,
//! determinism of stepped trajectories.

mod common;

use common::*;
use parta_world::{JointKind, Vector, World, WorldConfig};

#[test]
fn pulling_the_bar_handle_opens_the_drawer() {
    let spec = test_cabinet(0.0);
    let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
    let link = link_of_kind(&spec, JointKind::Prismatic);
    let handle = handle_on(&world, link);
    let range = world.link_joint(link).unwrap().limits[1];
    let grasp = grasp_pose(&world, handle, 0.0);
    let pre = grasp_pose(&world, handle, 0.12);
    world.reset_gripper(pre, 0.08);
    move_to(&mut world, pre, grasp, 0.08, 0.5);
    hold(&mut world, 0.0, 0.4);
    assert!(
        world.touched_parts().contains(&handle),
        "fingers should touch the handle, touching {:?}",
        world.touched_parts()
    );
    let width = world.gripper_state().finger_width;
    assert!(
        (0.008..0.016).contains(&width),
        "fingers should close on the 12 mm bar, width {width}"
    );
    let axis = Vector::from_array(world.link_joint(link).unwrap().axis);
    let mut pulled = grasp;
    pulled.translation += axis * 0.27;
    move_to(&mut world, grasp, pulled, 0.0, 1.5);
    hold(&mut world, 0.0, 0.2);
    let q = world.joint_position(link).unwrap();
    println!("drawer: q = {q:.4} m of {range} m, grip width {width:.4} m");
    assert!(q > 0.5 * range, "drawer opened {q} m of {range} m");
    assert!(world.touched_parts().contains(&handle), "handle still held");
    // Released, the drawer stays where it was left (joint friction).
    let q_left = q;
    let release = world.gripper_state().target_pose;
    let mut back = release;
    back.translation += axis * 0.1;
    hold(&mut world, 0.08, 0.3);
    move_to(&mut world, release, back, 0.08, 0.3);
    hold(&mut world, 0.08, 0.5);
    let q_after = world.joint_position(link).unwrap();
    assert!(
        (q_after - q_left).abs() < 0.01,
        "drawer drifted {q_left} -> {q_after}"
    );
}

#[test]
fn pulling_along_the_hinge_arc_opens_the_door() {
    let spec = test_cabinet(0.0);
    let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
    let link = link_of_kind(&spec, JointKind::Revolute);
    let handle = handle_on(&world, link);
    let joint = world.link_joint(link).unwrap();
    let range = joint.limits[1];
    let grasp = grasp_pose(&world, handle, 0.0);
    let pre = grasp_pose(&world, handle, 0.12);
    world.reset_gripper(pre, 0.08);
    move_to(&mut world, pre, grasp, 0.08, 0.5);
    hold(&mut world, 0.0, 0.4);
    assert!(world.touched_parts().contains(&handle));
    let (origin, axis) = (
        Vector::from_array(joint.origin),
        Vector::from_array(joint.axis),
    );
    let target = 1.2;
    let n = (2.0 / world.config().dt) as usize;
    for i in 1..=n {
        let angle = target * i as f32 / n as f32;
        world.set_gripper_target(rotate_about(grasp, origin, axis, angle), 0.0);
        world.step();
    }
    hold(&mut world, 0.0, 0.2);
    let q = world.joint_position(link).unwrap();
    println!("door: q = {q:.4} rad of {range} rad (commanded {target})");
    assert!(q > 0.5 * range, "door opened {q} rad of {range} rad");
    let frac = world.part_open_fraction(handle).unwrap();
    assert!((frac - q / range).abs() < 1e-5);
}

#[test]
fn pushing_the_door_face_closes_the_door() {
    let initial = 1.0;
    let spec = test_cabinet(initial);
    let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
    let link = link_of_kind(&spec, JointKind::Revolute);
    assert!((world.joint_position(link).unwrap() - initial).abs() < 1e-4);
    let joint = world.link_joint(link).unwrap();
    let (origin, axis) = (
        Vector::from_array(joint.origin),
        Vector::from_array(joint.axis),
    );
    // A point on the door's outer face at rest, 0.4 m from the hinge, mid-height; the fingers
    // are closed and their tips push against the face.
    let door_id = world
        .annotations()
        .iter()
        .find(|a| a.link == link && a.class == parta_world::PartClass::HingeDoor)
        .unwrap()
        .id;
    let f = world.annotation(door_id).unwrap().frame.clone();
    let face = Vector::new(f.center[0] + f.half_extents[0], origin.y + 0.4, f.center[2]);
    let tip = world.config().gripper.pad_half_extents[2];
    let at = |angle: f32, standoff: f32| {
        let rest = parta_world::Pose::from_parts(
            face + Vector::X * (tip + standoff),
            parta_world::Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2),
        );
        rotate_about(rest, origin, axis, angle)
    };
    world.reset_gripper(at(initial, 0.08), 0.0);
    move_to(&mut world, at(initial, 0.08), at(initial, 0.0), 0.0, 0.4);
    let n = (2.0 / world.config().dt) as usize;
    for i in 1..=n {
        let angle = initial - (initial - 0.05) * i as f32 / n as f32;
        world.set_gripper_target(at(angle, -0.01), 0.0);
        world.step();
    }
    let q = world.joint_position(link).unwrap();
    println!("push: q = {q:.4} rad from {initial} rad");
    assert!(
        q < 0.5 * initial,
        "door only closed to {q} rad from {initial} rad"
    );
    assert!(q >= -1e-3, "door pushed through its limit: {q}");
}

fn drawer_trajectory(steps: usize) -> Vec<Vec<f32>> {
    let spec = test_cabinet(0.3);
    let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
    let link = link_of_kind(&spec, JointKind::Prismatic);
    let handle = handle_on(&world, link);
    let grasp = grasp_pose(&world, handle, 0.0);
    let pre = grasp_pose(&world, handle, 0.12);
    world.reset_gripper(pre, 0.08);
    let mut out = Vec::with_capacity(steps);
    for i in 0..steps {
        let t = (i as f32 / 120.0).min(1.0);
        let mut p = pre;
        p.translation = pre.translation.lerp(grasp.translation, t);
        if i > 160 {
            p.translation.x += 0.001 * (i - 160) as f32;
        }
        world.set_gripper_target(p, if i > 120 { 0.0 } else { 0.08 });
        world.step();
        let mut row = world.joint_positions();
        let g = world.gripper_state();
        row.extend(g.pose.translation.to_array());
        row.push(g.finger_width);
        out.push(row);
    }
    out
}

#[test]
fn same_spec_and_commands_give_identical_trajectories() {
    let a = drawer_trajectory(400);
    let b = drawer_trajectory(400);
    assert_eq!(a.len(), b.len());
    for (i, (ra, rb)) in a.iter().zip(&b).enumerate() {
        assert!(
            ra.iter().zip(rb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "step {i} differs: {ra:?} vs {rb:?}"
        );
    }
    // The script did move things (not a trivially static trajectory).
    let last = a.last().unwrap();
    assert!(last.iter().zip(&a[0]).any(|(x, y)| (x - y).abs() > 1e-3));
}

#[test]
fn worlds_can_move_to_worker_threads() {
    fn assert_send<T: Send>() {}
    assert_send::<World>();
    let spec = test_cabinet(0.0);
    let handles: Vec<_> = (0..2)
        .map(|_| {
            let spec = spec.clone();
            std::thread::spawn(move || {
                let mut w = World::from_spec(&spec, WorldConfig::default()).unwrap();
                for _ in 0..20 {
                    w.step();
                }
                w.joint_positions()
            })
        })
        .collect();
    let results: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert_eq!(results[0], results[1]);
}

//! The camera: analytic depth of a known box, labels against rapier's own ray casts.

use parta_world::{
    Camera, Category, DepthFrame, Generator, GeneratorConfig, Intrinsics, LinkSpec, ObjectSpec,
    PartClass, PartSpec, ShapeSpec, Split, Vector, ViewSampler, World, WorldConfig, look_at,
    rng::Rng, spec::SPEC_FORMAT_VERSION,
};
use rapier3d::prelude::{QueryFilter, Ray};

/// One fixed box: front face at `x = 0.1`, spanning `y, z ∈ [-0.5, 0.5] × [0, 1]`.
fn box_world() -> World {
    let spec = ObjectSpec {
        format_version: SPEC_FORMAT_VERSION,
        name: "box".into(),
        category: Category::StorageFurniture,
        split: Split::Train,
        seed: 0,
        links: vec![LinkSpec {
            name: "body".into(),
            joint: None,
            mass: 10.0,
            parts: vec![PartSpec {
                id: 7,
                name: "body".into(),
                class: PartClass::Other,
                shapes: vec![ShapeSpec::Box {
                    center: [0.0, 0.0, 0.5],
                    half_extents: [0.1, 0.5, 0.5],
                }],
            }],
        }],
    };
    let config = WorldConfig {
        floor: false,
        ..WorldConfig::default()
    };
    World::from_spec(&spec, config).unwrap()
}

#[test]
fn depth_of_a_box_face_matches_the_analytic_plane() {
    let world = box_world();
    let k = Intrinsics::default();
    let mut frame = DepthFrame::new(&k);
    // Camera 2 m in front of the face, turned 20° and raised, so depth varies over the face.
    let eye = Vector::new(2.1, 0.4, 0.7);
    let pose = look_at(eye, Vector::new(0.1, -0.1, 0.5), Vector::Z);
    let mut camera = Camera::new(k, pose);
    camera.include_gripper = false;
    camera.render(&world, &mut frame);
    let (mut checked, mut worst) = (0usize, 0.0f32);
    for v in 0..k.height {
        for u in 0..k.width {
            // Analytic: the ray through (u, v) meets the plane x = 0.1 at depth t (dir z_cam = 1).
            let dir = pose.rotation * k.deproject(u as f32, v as f32, 1.0);
            let t = (0.1 - eye.x) / dir.x;
            let hit = eye + dir * t;
            let inside = hit.y.abs() < 0.49 && hit.z > 0.01 && hit.z < 0.99;
            let (d, label) = frame.at(u, v).unwrap();
            if inside {
                assert_eq!(label, 7, "pixel ({u}, {v}) should see the box");
                worst = worst.max((d - t).abs());
                checked += 1;
            } else if hit.y.abs() > 0.51 || hit.z < -0.01 || hit.z > 1.01 {
                // Outside the face: either the box's side/top (label 7) or nothing (depth 0).
                assert!(label == 7 || (label == 0 && d == 0.0));
            }
        }
    }
    assert!(checked > 100_000, "face covers {checked} pixels");
    assert!(worst < 1e-3, "worst depth error {worst} m");
}

#[test]
fn depth_of_a_fronto_parallel_face_is_constant() {
    let world = box_world();
    let k = Intrinsics {
        width: 200,
        height: 160,
        fx: 180.0,
        fy: 180.0,
        cx: 99.5,
        cy: 79.5,
    };
    let mut frame = DepthFrame::new(&k);
    let pose = look_at(
        Vector::new(1.6, 0.0, 0.5),
        Vector::new(0.0, 0.0, 0.5),
        Vector::Z,
    );
    let mut camera = Camera::new(k, pose);
    camera.include_gripper = false;
    camera.render(&world, &mut frame);
    let (d, label) = frame.at(100, 80).unwrap();
    assert_eq!(label, 7);
    assert!((d - 1.5).abs() < 1e-4, "centre depth {d}");
    // Corners look past the 1 m box: nothing there.
    assert_eq!(frame.at(0, 0).unwrap(), (0.0, 0));
    let face: Vec<f32> = frame
        .depth
        .iter()
        .zip(&frame.labels)
        .filter(|(_, l)| **l == 7)
        .map(|(d, _)| *d)
        .collect();
    assert!(face.iter().all(|d| (d - 1.5).abs() < 1e-3));
}

#[test]
fn labels_match_the_link_rapier_ray_casts_hit() {
    let generator = Generator::new(GeneratorConfig::default()).unwrap();
    let k = Intrinsics {
        width: 160,
        height: 160,
        fx: 140.0,
        fy: 140.0,
        cx: 79.5,
        cy: 79.5,
    };
    let mut frame = DepthFrame::new(&k);
    let mut rng = Rng::new_mixed(3);
    for (i, category) in Category::ALL.into_iter().enumerate() {
        let spec = generator.generate(category, Split::Test, 40 + i as u64);
        let mut world = World::from_spec(&spec, WorldConfig::default()).unwrap();
        world.step(); // builds rapier's broad phase for its query pipeline
        let pose = ViewSampler::default().sample(&mut rng, &world);
        let mut camera = Camera::new(k, pose);
        camera.include_gripper = false;
        camera.render(&world, &mut frame);
        let phys = world.physics();
        let gripper = world.gripper_colliders();
        let skip = |h, _: &rapier3d::prelude::Collider| !gripper.contains(&h);
        let filter = QueryFilter::default().predicate(&skip);
        let qp = phys.query_pipeline_with_filter(filter);
        let bodies = world.link_bodies();
        let (mut agree, mut total, mut object_pixels) = (0, 0, 0);
        for v in (0..k.height).step_by(3) {
            for u in (0..k.width).step_by(3) {
                let dir = pose.rotation * k.deproject(u as f32, v as f32, 1.0);
                let ray = Ray::new(pose.translation, dir);
                let (d, label) = frame.at(u, v).unwrap();
                total += 1;
                match qp.cast_ray(&ray, camera.max_depth, true) {
                    Some((h, toi)) => {
                        let co = &phys.colliders[h];
                        let expected = co.user_data as u16;
                        if expected == label && (toi - d).abs() < 1e-3 {
                            agree += 1;
                        }
                        if label != 0 {
                            object_pixels += 1;
                            // The label names a part of the link whose body the ray hit.
                            let a = world.annotation(label).expect("label is a part id");
                            if expected == label {
                                assert_eq!(co.parent(), Some(bodies[a.link]));
                            }
                        }
                    }
                    None => {
                        if label == 0 && d == 0.0 {
                            agree += 1;
                        }
                    }
                }
            }
        }
        assert!(object_pixels > 100, "{}: object barely visible", spec.name);
        assert!(
            agree as f32 >= 0.995 * total as f32,
            "{}: {agree}/{total} pixels agree with rapier",
            spec.name
        );
    }
}

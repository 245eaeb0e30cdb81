//! The pipeline on exactly rendered synthetic scenes: deprojection, crop, normals, voxel + FPS,
//! labels, and every malformed-frame error.

use parta_schemas::{CloudPoint, DepthFrameHeader};
use parta_sensor::synthetic::{Camera, LabelledBox, Scene};
use parta_sensor::{CloudInfo, ConfigError, FrameError, LabelImage, Sensor, SensorConfig};

const BOX: LabelledBox = LabelledBox {
    min: [-0.3, -0.4, 0.0],
    max: [0.3, 0.4, 0.9],
    label: 1,
};

fn camera(width: u32, height: u32) -> Camera {
    // Oblique, so that a wrong sign or axis in deprojection lands points off the surfaces.
    Camera::looking_at([1.6, -0.9, 1.4], [0.0, 0.0, 0.45], width, height, 60.0)
}

struct Frame {
    header: DepthFrameHeader,
    depth: Vec<f32>,
    labels: Vec<u16>,
}

fn render(camera: &Camera, scene: &Scene) -> Frame {
    let (mut depth, mut labels) = (Vec::new(), Vec::new());
    scene.render(camera, &mut depth, &mut labels);
    Frame {
        header: camera.header(7, 123),
        depth,
        labels,
    }
}

fn box_scene() -> Scene {
    Scene {
        floor: Some(9),
        boxes: vec![BOX],
    }
}

fn run(config: SensorConfig, frame: &Frame, labels: bool) -> (CloudInfo, Vec<CloudPoint>) {
    let mut sensor = Sensor::new(config).expect("valid config");
    let mut cloud = Vec::new();
    let label_image = labels.then(|| LabelImage {
        width: frame.header.width,
        height: frame.header.height,
        ids: &frame.labels,
    });
    let info = sensor
        .process(&frame.header, &frame.depth, label_image, &mut cloud)
        .expect("a good frame");
    (info, cloud)
}

fn f64s(p: [f32; 3]) -> [f64; 3] {
    p.map(f64::from)
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// The outward normal of the face of `b` that `p` lies on (within `tol`), if exactly one.
fn face_normal(b: &LabelledBox, p: [f64; 3], tol: f64) -> Option<[f64; 3]> {
    let inside = (0..3).all(|a| p[a] >= b.min[a] - tol && p[a] <= b.max[a] + tol);
    if !inside {
        return None;
    }
    let mut face = None;
    for a in 0..3 {
        for (bound, sign) in [(b.min[a], -1.0), (b.max[a], 1.0)] {
            if (p[a] - bound).abs() <= tol {
                if face.is_some() {
                    return None; // on an edge
                }
                let mut n = [0.0; 3];
                n[a] = sign;
                face = Some(n);
            }
        }
    }
    face
}

fn distance_to_box_surface(b: &LabelledBox, p: [f64; 3]) -> f64 {
    // Inside or on: distance to the nearest face; outside: distance to the box.
    let outside = (0..3)
        .map(|a| (b.min[a] - p[a]).max(p[a] - b.max[a]).max(0.0).powi(2))
        .sum::<f64>()
        .sqrt();
    if outside > 0.0 {
        return outside;
    }
    (0..3)
        .map(|a| (p[a] - b.min[a]).min(b.max[a] - p[a]))
        .fold(f64::INFINITY, f64::min)
}

/// (1) Every output point is a pixel's exact world point, on the box, with a unit normal that
/// faces the camera and equals the face normal away from edges.
#[test]
fn deprojects_a_known_box_to_its_world_points_with_normals_facing_the_camera() {
    // 80×60 at ~2 m: a pixel spans ~3 cm, far more than a 5 mm voxel, so every pixel is its
    // own voxel and, with `points` above the pixel count, every valid pixel is output.
    let camera = camera(80, 60);
    let scene = Scene::default().with_box(BOX.min, BOX.max, BOX.label);
    let frame = render(&camera, &scene);
    let config = SensorConfig {
        points: 100_000,
        normal_step_px: 1,
        // The box stands on z = 0: keep its lowest 5 mm too.
        workspace_min_m: [-1.5, -1.5, -0.1],
        ..SensorConfig::default()
    };
    let (info, cloud) = run(config, &frame, false);
    let hits = frame.depth.iter().filter(|d| d.is_finite()).count();
    assert_eq!(info.valid_pixels, hits);
    assert_eq!(
        info.in_workspace, hits,
        "the whole box is inside the workspace"
    );
    assert_eq!(
        info.voxels, info.with_normals,
        "one pixel per voxel at this resolution"
    );
    assert_eq!(cloud.len(), info.with_normals);
    assert!(
        cloud.len() * 10 >= hits * 9,
        "{} of {hits} pixels kept",
        cloud.len()
    );

    // Expected world points, independently in f64: eye + depth · ray.
    let eye = camera.world_from_camera.position;
    let mut expected = Vec::new();
    for v in 0..camera.height {
        for u in 0..camera.width {
            let d = frame.depth[(v * camera.width + u) as usize] as f64;
            if d.is_finite() {
                let r = camera.ray(u, v);
                expected.push(std::array::from_fn::<f64, 3, _>(|a| eye[a] + d * r[a]));
            }
        }
    }
    let mut on_faces = 0;
    let mut face_aligned = 0;
    for p in &cloud {
        let pos = f64s(p.position);
        let nearest = expected
            .iter()
            .map(|e| dist(*e, pos))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 1e-4,
            "{pos:?} is {nearest} m from every pixel's point"
        );
        assert!(
            distance_to_box_surface(&BOX, pos) < 1e-4,
            "{pos:?} is off the box"
        );

        let n = f64s(p.normal);
        let len = dist(n, [0.0; 3]);
        assert!((len - 1.0).abs() < 1e-5, "normal {n:?} has length {len}");
        let to_camera: [f64; 3] = std::array::from_fn(|a| eye[a] - pos[a]);
        let facing = (0..3).map(|a| n[a] * to_camera[a]).sum::<f64>();
        assert!(
            facing > 0.0,
            "normal {n:?} at {pos:?} faces away from the camera"
        );

        if let Some(face) = face_normal(&BOX, pos, 1e-4) {
            on_faces += 1;
            let cos = (0..3).map(|a| n[a] * face[a]).sum::<f64>();
            if cos > 1.0f64.to_radians().cos() {
                face_aligned += 1;
            }
        }
    }
    // Away from the box's edges the normal is the face's; within a step of an edge the central
    // difference straddles two faces.
    assert!(on_faces * 10 >= cloud.len() * 9);
    assert!(
        face_aligned * 10 >= on_faces * 8,
        "{face_aligned} of {on_faces} normals within 1° of their face's"
    );
}

/// (2) The default workspace drops the floor at z = 0; a box reaching below z = 0 keeps it.
#[test]
fn crop_removes_the_floor() {
    let frame = render(&camera(160, 120), &box_scene());
    let floor_pixels = frame.labels.iter().filter(|&&l| l == 9).count();
    assert!(
        floor_pixels > 1000,
        "the floor is in view: {floor_pixels} pixels"
    );

    let (info, cloud) = run(SensorConfig::default(), &frame, true);
    assert!(info.in_workspace < info.valid_pixels);
    assert!(
        cloud.iter().all(|p| p.position[2] >= 0.005),
        "a floor point survived the crop"
    );
    assert!(cloud.iter().all(|p| p.label == 1));

    let keep_floor = SensorConfig {
        workspace_min_m: [-1.5, -1.5, -0.01],
        ..SensorConfig::default()
    };
    let (_, cloud) = run(keep_floor, &frame, true);
    let floor = cloud.iter().filter(|p| p.label == 9).count();
    assert!(
        floor > 100,
        "with the floor inside the box, {floor} floor points"
    );
    let floor_points = || cloud.iter().filter(|p| p.label == 9);
    assert!(floor_points().all(|p| p.position[2].abs() < 1e-4));
    // Up, except along the box's foot, where the tangents straddle floor and box.
    let up = floor_points().filter(|p| p.normal[2] > 0.999).count();
    assert!(
        up * 10 >= floor * 9,
        "{up} of {floor} floor normals point up"
    );

    // A box that cuts the object in half keeps only that half.
    let half = SensorConfig {
        workspace_min_m: [0.0, -1.5, 0.005],
        ..SensorConfig::default()
    };
    let (_, cloud) = run(half, &frame, true);
    assert!(!cloud.is_empty() && cloud.iter().all(|p| p.position[0] >= 0.0));
}

/// (3) Voxel + FPS gives exactly N points, deterministically, and spread like FPS must be:
/// no representative is farther from the sample than the sample's closest pair.
#[test]
fn voxel_then_fps_gives_exactly_n_well_spread_points_deterministically() {
    let frame = render(&camera(320, 240), &box_scene());
    let config = SensorConfig::default();
    let (info, cloud) = run(config, &frame, false);
    assert_eq!(info.points, 2048);
    assert_eq!(cloud.len(), 2048);
    assert!(
        info.voxels > 2048 && info.voxels < info.with_normals,
        "{info:?}"
    );

    // Deterministic: the same sensor again, and a fresh one.
    let mut sensor = Sensor::new(config).expect("config");
    let mut again = Vec::new();
    for _ in 0..2 {
        sensor
            .process(&frame.header, &frame.depth, None, &mut again)
            .expect("good frame");
        assert_eq!(again, cloud);
    }

    let mut min_pair = f64::INFINITY;
    for (i, a) in cloud.iter().enumerate() {
        for b in &cloud[i + 1..] {
            min_pair = min_pair.min(dist(f64s(a.position), f64s(b.position)));
        }
    }
    // All representatives: the same pipeline with no FPS reduction.
    let all = SensorConfig {
        points: usize::MAX,
        ..config
    };
    let (all_info, reps) = run(all, &frame, false);
    assert_eq!(reps.len(), all_info.voxels);
    let covering = reps
        .iter()
        .map(|r| {
            cloud
                .iter()
                .map(|c| dist(f64s(r.position), f64s(c.position)))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    println!(
        "voxels={} min pair distance={:.4} m covering radius={:.4} m",
        info.voxels, min_pair, covering
    );
    // The FPS invariant (the last pick's distance bounds both).
    assert!(
        covering <= min_pair + 1e-6,
        "covering {covering} > min pair {min_pair}"
    );
    // ~1.7 m² of visible box over 2048 points: spacing ≈ 29 mm.
    assert!(min_pair > 0.012, "min pairwise distance {min_pair} m");
}

/// (4) Labels travel with their points through voxelization and sampling.
#[test]
fn labels_are_carried_through_downsampling() {
    // Two touching parts of different heights: voxels at the seam hold both labels.
    let left = LabelledBox {
        min: [-0.3, -0.5, 0.0],
        max: [0.3, 0.0, 0.7],
        label: 1,
    };
    let right = LabelledBox {
        min: [-0.3, 0.0, 0.0],
        max: [0.3, 0.5, 0.9],
        label: 2,
    };
    let scene = Scene {
        floor: Some(9),
        boxes: vec![left, right],
    };
    let frame = render(&camera(320, 240), &scene);
    let (info, cloud) = run(SensorConfig::default(), &frame, true);
    assert!(info.has_labels);
    let count = |l| cloud.iter().filter(|p| p.label == l).count();
    let (ones, twos) = (count(1), count(2));
    assert_eq!(
        ones + twos,
        cloud.len(),
        "only the two parts are in the workspace"
    );
    assert!(ones > 300 && twos > 300, "{ones} / {twos}");
    for p in &cloud {
        let pos = f64s(p.position);
        let on = |b: &LabelledBox| distance_to_box_surface(b, pos) < 1e-4;
        let expected = match (on(&left), on(&right)) {
            (true, false) => 1,
            (false, true) => 2,
            _ => continue, // on the shared face
        };
        assert_eq!(p.label, expected, "point {pos:?}");
    }

    let (info, cloud) = run(SensorConfig::default(), &frame, false);
    assert!(!info.has_labels);
    assert!(cloud.iter().all(|p| p.label == 0));
}

/// (5) Every malformed frame gives its own error, and the sensor goes on working afterwards.
#[test]
fn malformed_frames_give_their_errors() {
    let good = render(&camera(64, 48), &box_scene());
    let mut sensor = Sensor::new(SensorConfig::default()).expect("config");
    let mut cloud = vec![CloudPoint::default(); 3];
    let mut check = |header: &DepthFrameHeader, depth: &[f32], labels: Option<LabelImage<'_>>| {
        let result = sensor.process(header, depth, labels, &mut cloud);
        if result.is_err() {
            assert!(cloud.is_empty(), "a refused frame leaves no points behind");
        }
        result
    };

    for (fx, fy, cx, reason) in [
        (0.0, 50.0, 30.0, "focal length not positive"),
        (50.0, -1.0, 30.0, "focal length not positive"),
        (f64::NAN, 50.0, 30.0, "focal length not finite"),
        (f64::INFINITY, 50.0, 30.0, "focal length not finite"),
        (50.0, 50.0, f64::NAN, "principal point not finite"),
    ] {
        let mut header = good.header;
        header.intrinsics.fx = fx;
        header.intrinsics.fy = fy;
        header.intrinsics.cx = cx;
        let err = check(&header, &good.depth, None).expect_err("bad intrinsics");
        assert!(
            matches!(err, FrameError::BadIntrinsics { reason: r, .. } if r == reason),
            "{err}"
        );
    }

    let err = check(&good.header, &good.depth[1..], None).expect_err("short");
    assert_eq!(
        err,
        FrameError::WrongLength {
            width: 64,
            height: 48,
            expected: 64 * 48,
            actual: 64 * 48 - 1
        }
    );
    let mut empty = good.header;
    empty.width = 0;
    assert!(matches!(
        check(&empty, &[], None),
        Err(FrameError::EmptyImage { width: 0, .. })
    ));

    for value in [f32::NAN, 0.0, -1.0, f32::INFINITY] {
        let err = check(&good.header, &vec![value; good.depth.len()], None).expect_err("no depth");
        assert_eq!(
            err,
            FrameError::NoDepth { pixels: 64 * 48 },
            "depth {value}"
        );
    }

    let far = SensorConfig {
        max_depth_m: 0.5,
        ..SensorConfig::default()
    };
    let err = Sensor::new(far)
        .expect("config")
        .process(&good.header, &good.depth, None, &mut Vec::new())
        .expect_err("everything beyond max depth");
    assert!(matches!(err, FrameError::EmptyWorkspace { valid_pixels, .. } if valid_pixels > 0));
    let elsewhere = SensorConfig {
        workspace_min_m: [5.0, 5.0, 0.0],
        workspace_max_m: [6.0, 6.0, 1.0],
        ..SensorConfig::default()
    };
    let err = Sensor::new(elsewhere)
        .expect("config")
        .process(&good.header, &good.depth, None, &mut Vec::new())
        .expect_err("nothing in the box");
    assert!(matches!(err, FrameError::EmptyWorkspace { .. }), "{err}");

    // Isolated returns (every other pixel of every other row) have no neighbours at 1 px.
    let sparse: Vec<f32> = good
        .depth
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            if (i % 64) % 2 == 0 && (i / 64) % 2 == 0 {
                d
            } else {
                f32::NAN
            }
        })
        .collect();
    let mut one_px = Sensor::new(SensorConfig {
        normal_step_px: 1,
        ..SensorConfig::default()
    })
    .expect("config");
    let err = one_px
        .process(&good.header, &sparse, None, &mut Vec::new())
        .expect_err("no normals");
    assert!(matches!(err, FrameError::NoNormals { in_workspace } if in_workspace > 0));

    let short_labels = LabelImage {
        width: 64,
        height: 48,
        ids: &good.labels[..100],
    };
    let other_shape = LabelImage {
        width: 48,
        height: 64,
        ids: &good.labels,
    };
    for labels in [short_labels, other_shape] {
        let err = check(&good.header, &good.depth, Some(labels)).expect_err("label size");
        assert!(matches!(err, FrameError::LabelSizeMismatch { .. }), "{err}");
    }

    let mut tilted = good.header;
    tilted.world_from_camera.orientation = [0.0, 0.0, 0.0, 2.0];
    assert!(matches!(
        check(&tilted, &good.depth, None),
        Err(FrameError::BadPose { .. })
    ));
    tilted.world_from_camera.position[1] = f64::NAN;
    assert!(matches!(
        check(&tilted, &good.depth, None),
        Err(FrameError::BadPose { .. })
    ));

    // Still fine afterwards.
    let info = check(&good.header, &good.depth, None).expect("good frame");
    assert!(info.points > 0);
}

#[test]
fn invalid_configs_are_refused_naming_the_key() {
    let bad = |c: SensorConfig| Sensor::new(c).expect_err("invalid config");
    let d = SensorConfig::default();
    assert_eq!(bad(SensorConfig { points: 0, ..d }), ConfigError::NoPoints);
    assert!(matches!(
        bad(SensorConfig {
            voxel_size_m: 0.0,
            ..d
        }),
        ConfigError::OutOfRange {
            key: "voxel_size_m",
            ..
        }
    ));
    assert!(matches!(
        bad(SensorConfig {
            min_depth_m: 3.0,
            max_depth_m: 2.0,
            ..d
        }),
        ConfigError::EmptyRange { .. }
    ));
    assert!(matches!(
        bad(SensorConfig {
            workspace_max_m: [1.5, -2.0, 2.5],
            ..d
        }),
        ConfigError::EmptyRange {
            key: "workspace y",
            ..
        }
    ));
    assert!(matches!(
        bad(SensorConfig {
            voxel_size_m: 1e-6,
            ..d
        }),
        ConfigError::VoxelGridTooFine { .. }
    ));
    assert!(matches!(
        bad(SensorConfig {
            max_incidence_deg: 90.0,
            ..d
        }),
        ConfigError::OutOfRange {
            key: "max_incidence_deg",
            ..
        }
    ));
}

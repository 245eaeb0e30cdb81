//! Times rendering (800 × 800) and physics, and optionally writes PNG previews.
//!
//! `CARGO_TARGET_DIR=/work/target-world cargo run --release -p parta-world --example render_bench [-- OUT_DIR]`

use std::time::Instant;

use parta_world::{
    Camera, Category, DepthFrame, Generator, GeneratorConfig, Intrinsics, JointKind, PartClass,
    Pose, Rotation, Split, Vector, ViewSampler, World, WorldConfig, rng::Rng,
};
use rapier3d::math::Mat3;

fn save_png(frame: &DepthFrame, path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let (w, h) = (frame.width, frame.height);
    let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
    for d in frame.depth.iter().filter(|d| **d > 0.0) {
        lo = lo.min(*d);
        hi = hi.max(*d);
    }
    let mut img = image::RgbImage::new(w * 2, h);
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            let d = frame.depth[i];
            let g = if d > 0.0 {
                (255.0 * (1.0 - (d - lo) / (hi - lo + 1e-6))) as u8
            } else {
                0
            };
            img.put_pixel(u, v, image::Rgb([g, g, g]));
            let l = frame.labels[i] as u32;
            let c = if l == 0 {
                [0, 0, 0]
            } else {
                let x = l.wrapping_mul(2654435761);
                [
                    (x >> 8) as u8 | 64,
                    (x >> 16) as u8 | 64,
                    (x >> 24) as u8 | 64,
                ]
            };
            img.put_pixel(w + u, v, image::Rgb(c));
        }
    }
    img.save(path)?;
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).map(std::path::PathBuf::from);
    let generator = Generator::new(GeneratorConfig::default())?;
    let intrinsics = Intrinsics::default();
    let mut frame = DepthFrame::new(&intrinsics);
    let sampler = ViewSampler::default();
    let mut rng = Rng::new_mixed(7);
    let mut total_ms = 0.0;
    let mut n = 0;
    for (ci, category) in Category::ALL.into_iter().enumerate() {
        let split = if ci % 2 == 0 {
            Split::Train
        } else {
            Split::Test
        };
        let spec = generator.generate(category, split, 100 + ci as u64);
        let world = World::from_spec(&spec, WorldConfig::default())?;
        let camera = Camera::new(intrinsics, sampler.sample(&mut rng, &world));
        camera.render(&world, &mut frame); // warm-up
        let reps = 10;
        let t0 = Instant::now();
        for _ in 0..reps {
            camera.render(&world, &mut frame);
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / reps as f64;
        total_ms += ms;
        n += 1;
        let hit = frame.depth.iter().filter(|d| **d > 0.0).count();
        println!(
            "{:<28} {:>2} links {:>3} colliders: render {:6.2} ms/frame ({} hit pixels)",
            spec.name,
            spec.links.len(),
            world.physics().colliders.len(),
            ms,
            hit
        );
        if let Some(dir) = &out {
            std::fs::create_dir_all(dir)?;
            save_png(&frame, &dir.join(format!("{}.png", spec.name)))?;
        }
    }
    println!(
        "mean render: {:.2} ms per 800x800 frame ({} threads)",
        total_ms / n as f64,
        rayon::current_num_threads()
    );

    // Physics: ms of wall time per simulated second while grasping and pulling a drawer handle.
    for seed in 0..200u64 {
        let spec = generator.generate(Category::StorageFurniture, Split::Train, seed);
        let mut world = World::from_spec(&spec, WorldConfig::default())?;
        let Some((handle, link)) = world.annotations().iter().find_map(|a| {
            let joint = a.joint.as_ref()?;
            (a.class == PartClass::LineFixedHandle && joint.kind == JointKind::Prismatic)
                .then_some((a.id, a.link))
        }) else {
            continue;
        };
        let Some((frame, _)) = world.part_frame_world(handle) else {
            continue;
        };
        let (xc, yc) = (frame.rotation * Vector::X, frame.rotation * Vector::Y);
        let rot = Rotation::from_mat3(&Mat3::from_cols(yc.cross(-xc), yc, -xc));
        let grasp = Pose::from_parts(frame.translation, rot);
        let pre = Pose::from_parts(frame.translation + 0.12 * xc, rot);
        world.reset_gripper(pre, 0.08);
        let dt = world.config().dt;
        let steps = (2.0 / dt) as usize;
        let t0 = Instant::now();
        for i in 0..steps {
            let t = i as f32 * dt;
            let mut p = grasp;
            if t < 0.5 {
                p.translation = pre.translation.lerp(grasp.translation, t / 0.5);
            } else if t > 0.9 {
                p.translation += xc * (0.2 * (t - 0.9) / 1.1);
            }
            world.set_gripper_target(p, if t < 0.5 { 0.08 } else { 0.0 });
            world.step();
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / 2.0;
        println!(
            "physics ({}, grasp + pull): {ms:.2} ms per simulated second (dt {dt:.5} s), drawer q = {:.3} m",
            spec.name,
            world.joint_position(link).unwrap_or(0.0)
        );
        break;
    }
    Ok(())
}

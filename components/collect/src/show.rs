//! `dataset show`: one scene's labels as images and a point cloud.
//!
//! Writes into the output directory, for scene `K`:
//! - `scene-K-pull.png`, `scene-K-push.png`: the scene's depth image (re-rendered from the
//!   manifest's object and camera, grey: near = light), with every sampled point drawn as a
//!   5×5 square coloured by its score (blue 0 → red 1);
//! - `scene-K-segmentation.png`: the depth image with every cloud point coloured by class;
//! - `scene-K.ply`: the cloud (ASCII PLY, world frame) with normals, coloured by pull score
//!   for sampled points (grey for the others), plus `class`, `instance`, `score_pull`,
//!   `score_push` properties (−1 where a point was not tried).

use std::io::Write;
use std::path::{Path, PathBuf};

use parta_world::{DepthFrame, Pose, Rotation, Vector};

use crate::collect::{MANIFEST_FILE, Manifest};
use crate::error::{CollectError, Result, io_err};
use crate::shard::Shard;

/// Colour of a score in `[0, 1]`: blue → cyan → green → yellow → red.
pub fn score_colour(s: f32) -> [u8; 3] {
    let s = s.clamp(0.0, 1.0);
    let stops: [[f32; 3]; 5] = [
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
    ];
    let x = s * 4.0;
    let i = (x.floor() as usize).min(3);
    let t = x - i as f32;
    std::array::from_fn(|c| ((stops[i][c] * (1.0 - t) + stops[i + 1][c] * t) * 255.0) as u8)
}

fn class_colour(class: u8) -> [u8; 3] {
    const C: [[u8; 3]; 10] = [
        [128, 128, 128],
        [230, 25, 75],
        [245, 130, 48],
        [255, 225, 25],
        [60, 180, 75],
        [0, 130, 200],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
    ];
    C[class as usize % C.len()]
}

/// Writes scene `scene`'s pictures and cloud into `out`; returns the files written.
pub fn show_scene(dir: &Path, scene: usize, out: &Path) -> Result<Vec<PathBuf>> {
    let manifest = Manifest::read(&dir.join(MANIFEST_FILE))?;
    let count = manifest.scenes.len();
    let record = manifest
        .scenes
        .get(scene)
        .ok_or(CollectError::NoSuchScene { scene, count })?;
    let entry = manifest
        .shards
        .iter()
        .find(|e| (e.first_scene..e.first_scene + e.scenes).contains(&scene))
        .ok_or(CollectError::NoSuchScene { scene, count })?;
    let shard = Shard::read(&dir.join(&entry.file))?;
    let s = scene - entry.first_scene;
    std::fs::create_dir_all(out).map_err(io_err(out))?;

    // Re-render the depth image: the manifest describes the scene completely.
    let sim = record.sim_scene(&manifest.config.sim)?;
    let k = sim.camera.intrinsics;
    let mut frame = DepthFrame::new(&k);
    sim.camera.render(&sim.world, &mut frame);
    let c = &shard.camera_pose[7 * s..7 * s + 7];
    let camera = Pose::from_parts(
        Vector::new(c[0], c[1], c[2]),
        Rotation::from_xyzw(c[3], c[4], c[5], c[6]).normalize(),
    );
    let (w, h) = (k.width, k.height);
    let (dmin, dmax) = frame
        .depth
        .iter()
        .filter(|d| **d > 0.0)
        .fold((f32::INFINITY, 0.0f32), |(a, b), d| (a.min(*d), b.max(*d)));
    let background = || {
        let mut img = image::RgbImage::new(w, h);
        for (i, d) in frame.depth.iter().enumerate() {
            let g = if *d > 0.0 && dmax > dmin {
                (230.0 - 180.0 * (d - dmin) / (dmax - dmin)) as u8
            } else {
                20
            };
            img.put_pixel(i as u32 % w, i as u32 / w, image::Rgb([g, g, g]));
        }
        img
    };
    let project = |p: &[f32]| -> Option<(i64, i64)> {
        let pc = camera.inverse() * Vector::new(p[0], p[1], p[2]);
        if pc.z <= 0.0 {
            return None;
        }
        let u = k.fx * pc.x / pc.z + k.cx;
        let v = k.fy * pc.y / pc.z + k.cy;
        Some((u.round() as i64, v.round() as i64))
    };
    let dot = |img: &mut image::RgbImage, (u, v): (i64, i64), r: i64, colour: [u8; 3]| {
        for y in v - r..=v + r {
            for x in u - r..=u + r {
                if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                    img.put_pixel(x as u32, y as u32, image::Rgb(colour));
                }
            }
        }
    };
    let points = Shard::range(&shard.point_offsets, s);
    let samples = Shard::range(&shard.sample_offsets, s);
    let mut written = Vec::new();
    let save = |img: image::RgbImage, name: String, written: &mut Vec<PathBuf>| -> Result<()> {
        let path = out.join(name);
        img.save_with_format(&path, image::ImageFormat::Png)
            .map_err(|e| CollectError::Io {
                path: path.clone(),
                source: std::io::Error::other(e.to_string()),
            })?;
        written.push(path);
        Ok(())
    };
    for (p, name) in [(0, "pull"), (1, "push")] {
        let mut img = background();
        for k in samples.clone() {
            let row = points.start + shard.sample_point[k] as usize;
            if let Some(uv) = project(&shard.points[3 * row..3 * row + 3]) {
                dot(&mut img, uv, 2, score_colour(shard.sample_score[2 * k + p]));
            }
        }
        save(img, format!("scene-{scene}-{name}.png"), &mut written)?;
    }
    let mut img = background();
    for row in points.clone() {
        if let Some(uv) = project(&shard.points[3 * row..3 * row + 3]) {
            dot(&mut img, uv, 1, class_colour(shard.class[row]));
        }
    }
    save(img, format!("scene-{scene}-segmentation.png"), &mut written)?;

    // PLY.
    let mut score = vec![[-1.0f32; 2]; points.len()];
    for k in samples {
        let local = shard.sample_point[k] as usize;
        score[local] = [shard.sample_score[2 * k], shard.sample_score[2 * k + 1]];
    }
    let mut text = String::new();
    text.push_str(&format!(
        "ply\nformat ascii 1.0\ncomment parta-collect scene {scene}, world frame (m)\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\n\
         property float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
         property uchar class\nproperty short instance\nproperty float score_pull\n\
         property float score_push\nend_header\n",
        points.len()
    ));
    for (local, row) in points.enumerate() {
        let p = &shard.points[3 * row..3 * row + 3];
        let n = &shard.normals[3 * row..3 * row + 3];
        let [sp, su] = score[local];
        let col = if sp >= 0.0 {
            score_colour(sp)
        } else {
            [160, 160, 160]
        };
        text.push_str(&format!(
            "{} {} {} {} {} {} {} {} {} {} {} {} {}\n",
            p[0],
            p[1],
            p[2],
            n[0],
            n[1],
            n[2],
            col[0],
            col[1],
            col[2],
            shard.class[row],
            shard.instance[row],
            sp,
            su
        ));
    }
    let path = out.join(format!("scene-{scene}.ply"));
    let mut f = std::fs::File::create(&path).map_err(io_err(&path))?;
    f.write_all(text.as_bytes()).map_err(io_err(&path))?;
    written.push(path);
    Ok(written)
}

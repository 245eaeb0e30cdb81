//! `parta eval --pictures DIR`: one PNG per step of each in-process episode, what the policy
//! saw and did: the frame's depth in grey, the cloud's points where the camera sees them,
//! coloured by their affordance score (blue 0 → green → red 1), the acted part's points
//! ringed in white, the acted point in yellow and the direction acted along (0.15 m; cyan for a
//! pull, magenta for a push).

use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage};
use parta_policy::summary::StepRecord;
use parta_schemas::{PointAffordance, Primitive};
use parta_world::{Camera, Vector};

/// What one observation showed: the depth frame and the perception result.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Driver time of the frame (ns).
    pub driver_time_ns: u64,
    /// Depth, m, row-major (0 = no return).
    pub depth: Vec<f32>,
    /// The `perception/affordance` points.
    pub points: Vec<PointAffordance>,
}

/// Length of the drawn direction (m).
const ARROW_M: f32 = 0.15;

/// Blue (0) → green (0.5) → red (1).
fn heat(score: f32) -> Rgb<u8> {
    let s = if score.is_finite() {
        score.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (r, g, b) = if s < 0.5 {
        (0.0, 2.0 * s, 1.0 - 2.0 * s)
    } else {
        (2.0 * s - 1.0, 2.0 - 2.0 * s, 0.0)
    };
    Rgb([(255.0 * r) as u8, (255.0 * g) as u8, (255.0 * b) as u8])
}

fn project(camera: &Camera, p: [f32; 3]) -> Option<(i64, i64)> {
    let c = camera.pose.inverse() * Vector::new(p[0], p[1], p[2]);
    let (u, v) = camera.intrinsics.project(c)?;
    Some((u.round() as i64, v.round() as i64))
}

fn square(img: &mut RgbImage, (u, v): (i64, i64), half: i64, colour: Rgb<u8>) {
    for y in v - half..=v + half {
        for x in u - half..=u + half {
            if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
                img.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

fn line(img: &mut RgbImage, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>) {
    let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).max(1);
    for k in 0..=steps {
        let t = k as f64 / steps as f64;
        let x = a.0 as f64 + t * (b.0 - a.0) as f64;
        let y = a.1 as f64 + t * (b.1 - a.1) as f64;
        square(img, (x.round() as i64, y.round() as i64), 1, colour);
    }
}

/// The picture of one step (see the module docs).
pub fn step_picture(camera: &Camera, frame: &Frame, record: &StepRecord) -> RgbImage {
    let k = camera.intrinsics;
    let (w, h) = (k.width, k.height);
    let valid = frame
        .depth
        .iter()
        .copied()
        .filter(|d| *d > 0.0 && d.is_finite());
    let (near, far) = valid.fold((f32::MAX, 0.0f32), |(n, f), d| (n.min(d), f.max(d)));
    let span = (far - near).max(1e-3);
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let d = frame.depth[(y * w + x) as usize];
        if d > 0.0 && d.is_finite() {
            let g = (200.0 - 150.0 * (d - near) / span) as u8;
            Rgb([g, g, g])
        } else {
            Rgb([20, 20, 20])
        }
    });
    let acted = record.instance.map(|i| i as i16);
    for p in &frame.points {
        if let Some(px) = project(camera, p.position)
            && acted == Some(p.instance)
        {
            square(&mut img, px, 3, Rgb([255, 255, 255]));
        }
    }
    for p in &frame.points {
        if let Some(px) = project(camera, p.position) {
            square(&mut img, px, 1, heat(p.score));
        }
    }
    if let Some(point) = record.point {
        let at = point.map(|v| v as f32);
        if let (Some(d), Some(a)) = (record.direction, project(camera, at)) {
            let tip = [
                at[0] + ARROW_M * d[0] as f32,
                at[1] + ARROW_M * d[1] as f32,
                at[2] + ARROW_M * d[2] as f32,
            ];
            let colour = match record.primitive {
                Some(Primitive::Push) => Rgb([255, 0, 255]),
                _ => Rgb([0, 255, 255]),
            };
            if let Some(b) = project(camera, tip) {
                line(&mut img, a, b, colour);
            }
        }
        if let Some(a) = project(camera, at) {
            square(&mut img, a, 6, Rgb([0, 0, 0]));
            square(&mut img, a, 4, Rgb([255, 230, 0]));
        }
    }
    img
}

/// Writes `DIR/step-K.png` for each step of an episode whose observation is in `frames`.
pub fn write_episode(
    dir: &Path,
    camera: &Camera,
    frames: &[Frame],
    records: &[StepRecord],
) -> Result<usize> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = 0;
    for r in records {
        let Some(frame) = frames
            .iter()
            .find(|f| f.driver_time_ns == r.observation_driver_time_ns)
        else {
            continue;
        };
        let path = dir.join(format!("step-{}.png", r.index));
        step_picture(camera, frame, r)
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        written += 1;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_world::{Intrinsics, Pose};

    #[test]
    fn heat_runs_blue_green_red_and_clamps() {
        assert_eq!(heat(0.0), Rgb([0, 0, 255]));
        assert_eq!(heat(0.5), Rgb([0, 255, 0]));
        assert_eq!(heat(1.0), Rgb([255, 0, 0]));
        assert_eq!(heat(7.0), heat(1.0));
        assert_eq!(heat(f32::NAN), heat(0.0));
    }

    #[test]
    fn a_step_picture_marks_the_acted_point_and_its_part_where_the_camera_sees_them() {
        let k = Intrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        };
        // Identity pose: camera frame = world frame, looking along +z.
        let camera = Camera::new(k, Pose::IDENTITY);
        let point = |x: f32, instance: i16, score: f32| PointAffordance {
            position: [x, 0.0, 1.0],
            instance,
            score,
            ..Default::default()
        };
        let frame = Frame {
            driver_time_ns: 5,
            depth: vec![1.0; 64 * 48],
            points: vec![point(-0.4, 1, 1.0), point(0.3, 2, 0.0)],
        };
        let record = StepRecord {
            index: 1,
            instance: Some(2),
            class: None,
            primitive: Some(Primitive::Pull),
            point_index: Some(1),
            point: Some([0.0, 0.0, 1.0]),
            direction: Some([0.0, -1.0, 0.0]),
            score: None,
            result: "done".into(),
            progress_after: None,
            observation_driver_time_ns: 5,
            perception_age_ms: 0.0,
            perception_wait_ms: 0.0,
            motion_ms: 0.0,
            goals: vec![],
        };
        let img = step_picture(&camera, &frame, &record);
        assert_eq!(*img.get_pixel(32, 24), Rgb([255, 230, 0]), "acted point");
        // Point 0 (u = 12): red, not ringed; point 1 (u = 47): blue, ringed in white.
        assert_eq!(*img.get_pixel(12, 24), Rgb([255, 0, 0]));
        assert_ne!(*img.get_pixel(12 + 3, 24), Rgb([255, 255, 255]));
        assert_eq!(*img.get_pixel(47, 24), Rgb([0, 0, 255]));
        assert_eq!(*img.get_pixel(47 + 3, 24), Rgb([255, 255, 255]));
        // The pull goes up the image (−y): cyan between v = 24 − 7.5 and the point's marker.
        assert_eq!(*img.get_pixel(32, 24 - 8), Rgb([0, 255, 255]));
        // Background: depth in grey.
        let Rgb([r, g, b]) = *img.get_pixel(2, 2);
        assert!(r == g && g == b && r > 20);
        let dir = std::env::temp_dir().join(format!("parta-pictures-{}", std::process::id()));
        let other = StepRecord {
            index: 2,
            observation_driver_time_ns: 6,
            ..record.clone()
        };
        assert_eq!(
            write_episode(&dir, &camera, &[frame], &[record, other]).unwrap(),
            1,
            "a step whose frame is missing gets no picture"
        );
        assert!(dir.join("step-1.png").exists() && !dir.join("step-2.png").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}

//! `parta dataset views`: where a dataset's cameras stand, seen from each cloud, and how far
//! a frame read off the cloud itself (its mean horizontal normal) strays from the camera's
//! bearing as the scenes' joints open. The model's camera view frame
//! (`parta_model::infer::view_yaw`) turns each cloud by the bearing from its centroid to its
//! camera; these figures are why it is taken from the camera and not from the normals.
//!
//! Bearings are angles about the vertical axis, 0 along +x, in degrees. Differences are wrapped
//! into [−180°, 180°) and reported as magnitudes.

use std::fmt;
use std::path::Path;

use rapier3d::na::{Quaternion, UnitQuaternion, Vector3};

use crate::collect::{MANIFEST_FILE, Manifest};
use crate::error::Result;
use crate::shard::Shard;

/// One scene's view, as the statistics read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneView {
    /// Largest |joint position| of the scene's instances (rad or m; 0 without joints).
    pub opening: f32,
    /// Bearing of the camera from the cloud's centroid.
    pub camera_bearing_deg: f64,
    /// Bearing of the reversed optical axis (from what the camera looks at back to it).
    pub optical_bearing_deg: f64,
    /// Elevation of the optical axis (negative: looking down).
    pub pitch_deg: f64,
    /// Bearing of the cloud's mean horizontal normal; `None` when it is under 0.01 per point.
    pub normal_bearing_deg: Option<f64>,
}

/// The views of a dataset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewStats {
    /// Per scene, in dataset order.
    pub scenes: Vec<SceneView>,
}

/// Reads every shard of the dataset at `dir` (manifest first; errors name the file).
pub fn dataset_views(dir: &Path) -> Result<ViewStats> {
    let manifest = Manifest::read(&dir.join(MANIFEST_FILE))?;
    let mut stats = ViewStats::default();
    for entry in &manifest.shards {
        let shard = Shard::read(&dir.join(&entry.file))?;
        stats.scenes.extend(shard_views(&shard));
    }
    Ok(stats)
}

/// The views of one shard's scenes (scenes without points are left out).
pub fn shard_views(shard: &Shard) -> Vec<SceneView> {
    let mut out = Vec::with_capacity(shard.scene_count());
    for s in 0..shard.scene_count() {
        let points = Shard::range(&shard.point_offsets, s);
        if points.is_empty() {
            continue;
        }
        let n = points.len() as f64;
        let (mut centroid, mut normal) = ([0f64; 2], [0f64; 2]);
        for i in points {
            for a in 0..2 {
                centroid[a] += f64::from(shard.points[3 * i + a]) / n;
                normal[a] += f64::from(shard.normals[3 * i + a]);
            }
        }
        let c = &shard.camera_pose[7 * s..7 * s + 7];
        let [qx, qy, qz, qw] = [c[3], c[4], c[5], c[6]].map(f64::from);
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz));
        // OpenCV camera: the optical axis is +z.
        let forward = orientation * Vector3::z();
        let opening = Shard::range(&shard.instance_offsets, s)
            .map(|k| shard.instance_joint_position[k].abs())
            .fold(0f32, f32::max);
        out.push(SceneView {
            opening,
            camera_bearing_deg: bearing(
                f64::from(c[0]) - centroid[0],
                f64::from(c[1]) - centroid[1],
            ),
            optical_bearing_deg: bearing(-forward.x, -forward.y),
            pitch_deg: forward.z.clamp(-1.0, 1.0).asin().to_degrees(),
            normal_bearing_deg: (normal[0].hypot(normal[1]) >= 0.01 * n)
                .then(|| bearing(normal[0], normal[1])),
        });
    }
    out
}

fn bearing(x: f64, y: f64) -> f64 {
    y.atan2(x).to_degrees()
}

/// `a − b` wrapped into [−180°, 180°), as a magnitude.
pub fn angle_between_deg(a: f64, b: f64) -> f64 {
    ((a - b + 180.0).rem_euclid(360.0) - 180.0).abs()
}

/// Median and 90th percentile (nearest rank) of `values`; `None` when empty.
fn median_p90(values: &mut [f64]) -> Option<(f64, f64)> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let rank =
        |q: f64| values[((q * values.len() as f64).ceil() as usize).clamp(1, values.len()) - 1];
    Some((rank(0.5), rank(0.9)))
}

impl fmt::Display for ViewStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line =
            |f: &mut fmt::Formatter<'_>, what: &str, mut v: Vec<f64>| match median_p90(&mut v) {
                Some((m, p)) => writeln!(f, "| {what} | {} | {m:.1} | {p:.1} |", v.len()),
                None => writeln!(f, "| {what} | 0 | – | – |"),
            };
        writeln!(f, "| over the scenes (degrees) | scenes | median | 90 % |")?;
        writeln!(f, "|---|---|---|---|")?;
        let s = &self.scenes;
        line(
            f,
            "camera bearing from the centroid, magnitude",
            s.iter().map(|v| v.camera_bearing_deg.abs()).collect(),
        )?;
        line(
            f,
            "optical-axis pitch below the horizontal",
            s.iter().map(|v| -v.pitch_deg).collect(),
        )?;
        line(
            f,
            "camera bearing from the centroid − reversed optical axis's",
            s.iter()
                .map(|v| angle_between_deg(v.camera_bearing_deg, v.optical_bearing_deg))
                .collect(),
        )?;
        // Terciles by opening: the frame read off the normals against the camera's.
        let mut by_opening: Vec<&SceneView> = s.iter().collect();
        by_opening.sort_by(|a, b| a.opening.total_cmp(&b.opening));
        let third = by_opening.len().div_ceil(3).max(1);
        for (k, group) in by_opening.chunks(third).enumerate() {
            let top = group.last().map_or(0.0, |v| v.opening);
            let what = format!(
                "mean-normal bearing − camera bearing, opening tercile {} (joints ≤ {top:.2})",
                k + 1
            );
            let gaps = group
                .iter()
                .filter_map(|v| {
                    Some(angle_between_deg(
                        v.normal_bearing_deg?,
                        v.camera_bearing_deg,
                    ))
                })
                .collect();
            line(f, &what, gaps)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_and_percentiles_take_the_nearest_rank() {
        assert_eq!(angle_between_deg(170.0, -170.0), 20.0);
        assert_eq!(angle_between_deg(-170.0, 170.0), 20.0);
        assert_eq!(angle_between_deg(10.0, 40.0), 30.0);
        assert_eq!(angle_between_deg(0.0, 180.0), 180.0);
        let mut v: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        assert_eq!(median_p90(&mut v), Some((5.0, 9.0)));
        assert_eq!(median_p90(&mut [3.0]), Some((3.0, 3.0)));
        assert_eq!(median_p90(&mut []), None);
    }

    /// A shard of one scene: a plate facing `normal` at x = 0, a camera at `camera` looking
    /// down −x and 30° down, a joint at `opening`.
    fn one_scene(normal: [f32; 3], camera: [f32; 3], opening: f32) -> Shard {
        let mut shard = Shard {
            scene_index: vec![0],
            scene_category: vec![0],
            point_offsets: vec![0, 4],
            instance_offsets: vec![0, 1],
            sample_offsets: vec![0, 0],
            instance_joint_position: vec![-opening],
            ..Shard::default()
        };
        for p in [
            [0.0, 1.0, 0.5],
            [0.0, 1.2, 0.5],
            [0.0, 1.0, 0.7],
            [0.0, 1.2, 0.7],
        ] {
            shard.points.extend(p);
            shard.normals.extend(normal);
        }
        // Optical axis along −x, pitched 30° down: turn +z to −x (about y by −90°), then −30°
        // about the world's y axis (which tips −x toward −z).
        let look = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -30f64.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -90f64.to_radians());
        let q = look.quaternion();
        shard.camera_pose = vec![
            camera[0], camera[1], camera[2], q.i as f32, q.j as f32, q.k as f32, q.w as f32,
        ];
        shard
    }

    #[test]
    fn a_view_is_read_from_the_centroid_the_camera_and_the_normals() {
        let view = shard_views(&one_scene([1.0, 0.0, 0.0], [2.0, 3.1, 1.5], 0.4))[0];
        // Centroid (0, 1.1): the camera is 2 m along +x and 2 m along +y of it.
        assert!((view.camera_bearing_deg - 45.0).abs() < 1e-4, "{view:?}");
        assert!(view.optical_bearing_deg.abs() < 1e-4, "{view:?}");
        assert!((view.pitch_deg + 30.0).abs() < 1e-4, "{view:?}");
        assert_eq!(view.normal_bearing_deg, Some(0.0));
        assert_eq!(view.opening, 0.4);
        let turned = shard_views(&one_scene([0.0, -1.0, 0.0], [2.0, 3.1, 1.5], 0.0))[0];
        assert!((turned.normal_bearing_deg.unwrap() + 90.0).abs() < 1e-9);
        // Normals straight up: no direction.
        let up = shard_views(&one_scene([0.0, 0.0, 1.0], [2.0, 3.1, 1.5], 0.0))[0];
        assert_eq!(up.normal_bearing_deg, None);
        let table = ViewStats {
            scenes: vec![view, turned, up],
        }
        .to_string();
        assert!(
            table.contains("| camera bearing from the centroid, magnitude | 3 | 45.0 | 45.0 |"),
            "{table}"
        );
        assert!(
            table.contains("opening tercile 3 (joints ≤ 0.40) | 1 | 45.0 | 45.0 |"),
            "{table}"
        );
        assert!(
            table.contains("opening tercile 2 (joints ≤ 0.00) | 0 | – | – |"),
            "{table}"
        );
        // The plate turned to face −y, seen from 45°: the normals' frame is 135° off.
        assert!(
            table.contains("opening tercile 1 (joints ≤ 0.00) | 1 | 135.0 | 135.0 |"),
            "{table}"
        );
    }
}

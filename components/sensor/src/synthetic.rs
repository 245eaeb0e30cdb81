//! Synthetic depth and label images of boxes on a floor, rendered exactly (ray casting, f64),
//! for tests, benchmarks and examples of code that consumes `camera/depth`.
//!
//! ```
//! use parta_sensor::synthetic::{Camera, Scene};
//! let camera = Camera::looking_at([1.5, 0.0, 1.0], [0.0, 0.0, 0.4], 64, 48, 60.0);
//! let scene = Scene::default().with_floor(0).with_box([-0.3, -0.3, 0.0], [0.3, 0.3, 0.8], 1);
//! let (mut depth, mut labels) = (Vec::new(), Vec::new());
//! scene.render(&camera, &mut depth, &mut labels);
//! assert_eq!(depth.len(), 64 * 48);
//! assert!(labels.contains(&1));
//! ```

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use parta_schemas::{DepthFrameHeader, Intrinsics, MessageHeader, Pose};

/// A pinhole camera: image size, intrinsics and pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Intrinsics, pixels; pixel centres at integer coordinates.
    pub intrinsics: Intrinsics,
    /// Camera → world (camera frame OpenCV: x right, y down, z forward).
    pub world_from_camera: Pose,
}

impl Camera {
    /// A camera at `eye` looking at `target` (m, world frame, z up; the image's x axis stays
    /// horizontal), with a horizontal field of view of `fov_x_deg`, square pixels and the
    /// principal point at the image centre.
    pub fn looking_at(
        eye: [f64; 3],
        target: [f64; 3],
        width: u32,
        height: u32,
        fov_x_deg: f64,
    ) -> Self {
        let forward = (Vector3::from(target) - Vector3::from(eye)).normalize();
        let mut right = forward.cross(&Vector3::z());
        if right.norm() < 1e-9 {
            right = Vector3::x();
        }
        let right = right.normalize();
        let down = forward.cross(&right);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
        let q = UnitQuaternion::from_rotation_matrix(&r);
        let f = width as f64 / 2.0 / (fov_x_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            intrinsics: Intrinsics {
                fx: f,
                fy: f,
                cx: (width as f64 - 1.0) / 2.0,
                cy: (height as f64 - 1.0) / 2.0,
            },
            world_from_camera: Pose {
                position: eye,
                orientation: [q.i, q.j, q.k, q.w],
            },
        }
    }

    /// A `camera/depth` header for this camera (`sequence` and `origin_stamp_ns` filled in,
    /// publish stamp 0).
    pub fn header(&self, sequence: u64, origin_stamp_ns: u64) -> DepthFrameHeader {
        DepthFrameHeader {
            message: MessageHeader::new(sequence, origin_stamp_ns, 0),
            width: self.width,
            height: self.height,
            intrinsics: self.intrinsics,
            world_from_camera: self.world_from_camera,
            sim_time_ns: 0,
        }
    }

    /// The ray of pixel `(u, v)`, world frame, scaled so that its camera-frame z is 1: a point
    /// at depth `d` is `eye + d * ray`.
    pub fn ray(&self, u: u32, v: u32) -> [f64; 3] {
        let k = self.intrinsics;
        let [x, y, z, w] = self.world_from_camera.orientation;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let d = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
        (q * d).into()
    }
}

/// An axis-aligned box with a part id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledBox {
    /// Lower corner, m, world frame.
    pub min: [f64; 3],
    /// Upper corner, m, world frame.
    pub max: [f64; 3],
    /// Part id written to the label image.
    pub label: u16,
}

/// Boxes and an optional floor (the plane z = 0, seen from above).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// The floor's part id, or `None` for no floor.
    pub floor: Option<u16>,
    /// The boxes.
    pub boxes: Vec<LabelledBox>,
}

impl Scene {
    /// Adds the floor with part id `label`.
    pub fn with_floor(mut self, label: u16) -> Self {
        self.floor = Some(label);
        self
    }

    /// Adds a box.
    pub fn with_box(mut self, min: [f64; 3], max: [f64; 3], label: u16) -> Self {
        self.boxes.push(LabelledBox { min, max, label });
        self
    }

    /// Renders `camera`'s depth (m along its +z; NaN = nothing hit) and label images into the
    /// given buffers (resized to `width * height`).
    pub fn render(&self, camera: &Camera, depth: &mut Vec<f32>, labels: &mut Vec<u16>) {
        let (w, h) = (camera.width, camera.height);
        depth.clear();
        labels.clear();
        let eye = camera.world_from_camera.position;
        for v in 0..h {
            for u in 0..w {
                let ray = camera.ray(u, v);
                let (t, label) = self.cast(eye, ray).unwrap_or((f64::NAN, 0));
                depth.push(t as f32);
                labels.push(label);
            }
        }
    }

    /// The nearest hit along `origin + t * dir` (t > 0) and its part id.
    pub fn cast(&self, origin: [f64; 3], dir: [f64; 3]) -> Option<(f64, u16)> {
        let mut best: Option<(f64, u16)> = None;
        let mut consider = |t: f64, label| {
            if t > 0.0 && best.is_none_or(|(b, _)| t < b) {
                best = Some((t, label));
            }
        };
        if let Some(label) = self.floor
            && dir[2] < 0.0
        {
            consider(-origin[2] / dir[2], label);
        }
        for b in &self.boxes {
            let (mut t_in, mut t_out) = (f64::NEG_INFINITY, f64::INFINITY);
            for a in 0..3 {
                let (t1, t2) = (
                    (b.min[a] - origin[a]) / dir[a],
                    (b.max[a] - origin[a]) / dir[a],
                );
                t_in = t_in.max(t1.min(t2));
                t_out = t_out.min(t1.max(t2));
            }
            if t_in <= t_out {
                consider(t_in, b.label);
            }
        }
        best
    }
}

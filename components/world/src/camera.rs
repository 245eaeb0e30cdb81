//! A virtual depth camera with per-pixel part labels.
//!
//! # Conventions
//! - **Camera frame** (OpenCV): `+x` right in the image, `+y` down, `+z` along the optical axis
//!   (the camera looks along `+z`). [`Camera::pose`] maps camera coordinates to the world.
//! - **Pixels**: `(u, v)` = (column, row), row-major from the top-left; integer coordinates are
//!   pixel centres, so the ray of pixel `(u, v)` goes through camera point
//!   `((u - cx) / fx, (v - cy) / fy, 1)`.
//! - **Depth** ([`DepthFrame::depth`]): `f32` metres along the optical axis (camera `z`, not ray
//!   length). Pixels where nothing is hit within [`Camera::max_depth`] hold `0.0` (and label 0).
//! - **Labels** ([`DepthFrame::labels`]): `u16` part ids (see [`crate::spec`]): 0 for background
//!   (floor, nothing hit), [`GRIPPER_LABEL`] for the gripper.
//!
//! Rendering rasterises triangle meshes and convex pieces (`crate::raster`: the same image as
//! their ray casts, several times faster), then casts one ray per pixel against each other
//! collider's exact shape (parry ray casts), culled per row by the collider's projected bounding
//! box and sorted by nearest possible depth, with rows spread over rayon's thread pool. It reads
//! body poses directly, so it is exact right after a step or a teleport.
//!
//! ```
//! use parta_world::{Camera, Category, DepthFrame, Generator, GeneratorConfig, Intrinsics, Split,
//!     ViewSampler, World, WorldConfig, rng::Rng};
//! let spec = Generator::new(GeneratorConfig::default()).unwrap()
//!     .generate(Category::Safe, Split::Train, 3);
//! let world = World::from_spec(&spec, WorldConfig::default()).unwrap();
//! let intrinsics = Intrinsics { width: 64, height: 64, fx: 56.0, fy: 56.0, cx: 31.5, cy: 31.5 };
//! let pose = ViewSampler::default().sample(&mut Rng::new_mixed(1), &world);
//! let camera = Camera::new(intrinsics, pose);
//! let mut frame = DepthFrame::new(&intrinsics);
//! camera.render(&world, &mut frame);
//! assert!(frame.labels.iter().any(|l| *l != 0));
//! ```

use rapier3d::math::{Mat3, Pose, Rotation, Vector};
use rapier3d::parry::query::Ray;
use rapier3d::parry::shape::Shape;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, config_err};
use crate::rng::Rng;
use crate::spec::GRIPPER_LABEL;
use crate::world::World;

/// Pinhole intrinsics (pixels).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Focal length along `u` (pixels).
    pub fx: f32,
    /// Focal length along `v` (pixels).
    pub fy: f32,
    /// Principal point column (pixels).
    pub cx: f32,
    /// Principal point row (pixels).
    pub cy: f32,
}

impl Default for Intrinsics {
    /// 800 × 800, about 60° field of view, principal point at the image centre.
    fn default() -> Self {
        Self {
            width: 800,
            height: 800,
            fx: 700.0,
            fy: 700.0,
            cx: 399.5,
            cy: 399.5,
        }
    }
}

impl Intrinsics {
    /// Checks the fields; the error names the offending one.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(config_err(
                "intrinsics.width/height",
                "image must not be empty",
            ));
        }
        for (name, v) in [("intrinsics.fx", self.fx), ("intrinsics.fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(name, format!("{v} must be positive")));
            }
        }
        for (name, v) in [("intrinsics.cx", self.cx), ("intrinsics.cy", self.cy)] {
            if !v.is_finite() {
                return Err(config_err(name, "must be finite"));
            }
        }
        Ok(())
    }

    /// Pixel coordinates `(u, v)` of a camera-frame point (m); `None` behind the camera.
    pub fn project(&self, p: Vector) -> Option<(f32, f32)> {
        (p.z > 0.0).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The camera-frame point at depth `depth` (m) seen at pixel `(u, v)`.
    pub fn deproject(&self, u: f32, v: f32, depth: f32) -> Vector {
        Vector::new(
            (u - self.cx) / self.fx * depth,
            (v - self.cy) / self.fy * depth,
            depth,
        )
    }
}

/// A rendered frame: depth (m along camera `z`, 0 = no hit) and part labels, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthFrame {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Depth per pixel (m); 0.0 where nothing was hit.
    pub depth: Vec<f32>,
    /// Part id per pixel; 0 = background, [`GRIPPER_LABEL`] = gripper.
    pub labels: Vec<u16>,
}

impl DepthFrame {
    /// A zeroed frame of the intrinsics' size, to be reused across renders.
    pub fn new(intrinsics: &Intrinsics) -> Self {
        let n = intrinsics.width as usize * intrinsics.height as usize;
        Self {
            width: intrinsics.width,
            height: intrinsics.height,
            depth: vec![0.0; n],
            labels: vec![0; n],
        }
    }

    /// Depth (m) and label at pixel `(u, v)`; `None` outside the image.
    pub fn at(&self, u: u32, v: u32) -> Option<(f32, u16)> {
        (u < self.width && v < self.height).then(|| {
            let i = (v * self.width + u) as usize;
            (self.depth[i], self.labels[i])
        })
    }
}

/// A posed pinhole depth camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Camera-to-world pose (camera frame: x right, y down, z forward).
    pub pose: Pose,
    /// Farthest depth reported (m); farther hits read as 0.
    pub max_depth: f32,
    /// Whether the gripper is rendered (label [`GRIPPER_LABEL`]) or invisible.
    pub include_gripper: bool,
    /// Whether triangle meshes and convex pieces (mesh URDFs) are rasterised rather than ray
    /// cast: the same image, several times faster for large meshes (`crate::raster`).
    pub rasterize_meshes: bool,
}

struct Prim<'a> {
    shape: &'a dyn Shape,
    pose: Pose,
    label: u16,
    /// Smallest camera `z` of the world AABB: no hit can be nearer.
    z_min: f32,
    u: [i32; 2],
    v: [i32; 2],
}

impl Camera {
    /// A camera with the given intrinsics and pose, 10 m range, rendering the gripper.
    pub fn new(intrinsics: Intrinsics, pose: Pose) -> Self {
        Self {
            intrinsics,
            pose,
            max_depth: 10.0,
            include_gripper: true,
            rasterize_meshes: true,
        }
    }

    /// Renders `world` into `frame` (resized if its size differs from the intrinsics).
    pub fn render(&self, world: &World, frame: &mut DepthFrame) {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        if frame.width != k.width || frame.height != k.height || frame.depth.len() != w * h {
            *frame = DepthFrame::new(&k);
        }
        self.render_into(world, &mut frame.depth, &mut frame.labels);
    }

    /// Renders `world` into caller-owned buffers (e.g. shared memory loaned from a publisher),
    /// row-major, `width * height` each: depth (m along camera `z`, 0 = no hit) and labels.
    /// Every element is written.
    ///
    /// # Panics
    /// If a buffer's length is not `width * height`: callers size them from the intrinsics.
    pub fn render_into(&self, world: &World, depth: &mut [f32], labels: &mut [u16]) {
        let k = self.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        assert_eq!(depth.len(), w * h, "depth buffer size");
        assert_eq!(labels.len(), w * h, "label buffer size");
        let phys = world.physics();
        let cam_inv = self.pose.inverse();
        let mut prims: Vec<Prim> = Vec::with_capacity(phys.colliders.len());
        let mut raster = crate::raster::Raster::new(&k, self.max_depth);
        for (_, co) in phys.colliders.iter() {
            if !co.is_enabled() || co.is_sensor() {
                continue;
            }
            let label = co.user_data as u16;
            if label == GRIPPER_LABEL && !self.include_gripper {
                continue;
            }
            let pose = match (co.parent(), co.position_wrt_parent()) {
                (Some(b), Some(local)) => match phys.bodies.get(b) {
                    Some(body) => body.position() * *local,
                    None => *co.position(),
                },
                _ => *co.position(),
            };
            let aabb = co.shape().compute_aabb(&pose);
            let (mut z_min, mut behind) = (f32::INFINITY, false);
            let (mut u0, mut u1, mut v0, mut v1) = (
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
            );
            for c in 0..8 {
                let p = Vector::new(
                    if c & 1 == 0 { aabb.mins.x } else { aabb.maxs.x },
                    if c & 2 == 0 { aabb.mins.y } else { aabb.maxs.y },
                    if c & 4 == 0 { aabb.mins.z } else { aabb.maxs.z },
                );
                let pc = cam_inv.transform_point(p);
                z_min = z_min.min(pc.z);
                match k.project(pc) {
                    Some((u, v)) if pc.z > 1e-3 => {
                        u0 = u0.min(u);
                        u1 = u1.max(u);
                        v0 = v0.min(v);
                        v1 = v1.max(v);
                    }
                    _ => behind = true,
                }
            }
            if z_min >= self.max_depth {
                continue;
            }
            let (u, v) = if behind {
                ([0, w as i32 - 1], [0, h as i32 - 1])
            } else {
                (
                    [
                        (u0.floor() as i32 - 1).max(0),
                        (u1.ceil() as i32 + 1).min(w as i32 - 1),
                    ],
                    [
                        (v0.floor() as i32 - 1).max(0),
                        (v1.ceil() as i32 + 1).min(h as i32 - 1),
                    ],
                )
            };
            if u[0] > u[1] || v[0] > v[1] {
                continue;
            }
            if self.rasterize_meshes
                && !behind
                && z_min >= crate::raster::NEAR
                && crate::raster::rasterisable(co.shape())
            {
                raster.add(&k, &cam_inv, co.shape(), &pose, label);
                continue;
            }
            prims.push(Prim {
                shape: co.shape(),
                pose,
                label,
                z_min,
                u,
                v,
            });
        }
        prims.sort_by(|a, b| a.z_min.total_cmp(&b.z_min));
        let origin = self.pose.translation;
        let rot = self.pose.rotation;
        let (ax, ay, az) = (rot * Vector::X, rot * Vector::Y, rot * Vector::Z);
        let max_depth = self.max_depth;
        depth.fill(max_depth);
        labels.fill(0);
        if !raster.is_empty() {
            raster.draw(depth, labels);
        }
        depth
            .par_chunks_mut(w)
            .zip(labels.par_chunks_mut(w))
            .enumerate()
            .for_each_init(Vec::new, |cand: &mut Vec<usize>, (row, (depth, labels))| {
                let vi = row as i32;
                cand.clear();
                cand.extend(
                    prims
                        .iter()
                        .enumerate()
                        .filter(|(_, p)| p.v[0] <= vi && vi <= p.v[1])
                        .map(|(i, _)| i),
                );
                let y = (row as f32 - k.cy) / k.fy;
                let row_dir = ay * y + az;
                for (ui, (d, l)) in depth.iter_mut().zip(labels.iter_mut()).enumerate() {
                    let x = (ui as f32 - k.cx) / k.fx;
                    let ray = Ray::new(origin, ax * x + row_dir);
                    // What the rasterised meshes left here.
                    let (mut best, mut label) = (*d, *l);
                    let uu = ui as i32;
                    for &i in cand.iter() {
                        let p = &prims[i];
                        if p.z_min >= best {
                            break;
                        }
                        if uu < p.u[0] || uu > p.u[1] {
                            continue;
                        }
                        if let Some(t) = p.shape.cast_ray(&p.pose, &ray, best, true)
                            && t < best
                        {
                            best = t;
                            label = p.label;
                        }
                    }
                    if label == 0 && best >= max_depth {
                        *d = 0.0;
                    } else {
                        *d = best;
                    }
                    *l = label;
                }
            });
    }
}

/// Camera-to-world pose of a camera at `eye` looking at `target` (world, m), image "up"
/// closest to `up`; OpenCV axes (x right, y down, z forward).
pub fn look_at(eye: Vector, target: Vector, up: Vector) -> Pose {
    let z = (target - eye).normalize_or(Vector::X);
    let mut x = z.cross(up);
    if x.length_squared() < 1e-8 {
        x = z.cross(Vector::Y);
    }
    let x = x.normalize();
    let y = z.cross(x);
    Pose::from_parts(eye, Rotation::from_mat3(&Mat3::from_cols(x, y, z)))
}

/// Samples camera poses in front of the object, looking at its centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewSampler {
    /// Distance from the object's centre (m).
    pub distance: [f32; 2],
    /// Azimuth about world `z`, relative to the object's front normal (rad).
    pub azimuth: [f32; 2],
    /// Elevation above the horizontal (rad).
    pub elevation: [f32; 2],
    /// Uniform jitter of the look-at point per axis (m).
    pub target_jitter: f32,
    /// Smallest field of view of the camera (rad); with `keep_in_view`, the distance grows so
    /// that the object's bounding sphere fits in it.
    pub fov: f32,
    /// Whether to push the camera back until the whole object is in view.
    pub keep_in_view: bool,
}

impl Default for ViewSampler {
    fn default() -> Self {
        Self {
            distance: [1.4, 2.2],
            azimuth: [-0.6, 0.6],
            elevation: [0.1, 0.6],
            target_jitter: 0.05,
            // The field of view of `Intrinsics::default()`: 2 atan(400 / 700).
            fov: 1.039,
            keep_in_view: true,
        }
    }
}

impl ViewSampler {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        let [d0, d1] = self.distance;
        if !(d0.is_finite() && d0 > 0.0 && d0 <= d1) {
            return Err(config_err("view.distance", "must be a positive interval"));
        }
        for (name, [a, b]) in [
            ("view.azimuth", self.azimuth),
            ("view.elevation", self.elevation),
        ] {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(config_err(name, "must be an interval"));
            }
        }
        if !(self.fov.is_finite() && self.fov > 0.0 && self.fov < std::f32::consts::PI) {
            return Err(config_err("view.fov", "must be in (0, π)"));
        }
        if self.elevation[1] >= std::f32::consts::FRAC_PI_2 {
            return Err(config_err("view.elevation", "must stay below π/2"));
        }
        Ok(())
    }

    /// A camera pose (camera-to-world) looking at `target` from in front of an object whose
    /// front normal points along world azimuth `yaw` (rad).
    /// With `keep_in_view`, the distance is at least what fits a sphere of `radius` (m).
    pub fn sample_around(&self, rng: &mut Rng, target: Vector, yaw: f32, radius: f32) -> Pose {
        let mut d = rng.range(self.distance);
        if self.keep_in_view && self.fov > 0.0 {
            d = d.max(radius / (0.5 * self.fov).sin());
        }
        let az = yaw + rng.range(self.azimuth);
        let el = rng.range(self.elevation);
        let j = self.target_jitter;
        let t = target + Vector::new(rng.range([-j, j]), rng.range([-j, j]), rng.range([-j, j]));
        let eye = t + d * Vector::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        look_at(eye, t, Vector::Z)
    }

    /// A camera pose in front of `world`'s object, looking at the centre of its bounds.
    /// Drawn in the world turned back by the object's yaw ([`crate::WorldConfig::object_yaw`])
    /// and turned with it, so a turned object is seen as the same scene (its bounding box, the
    /// target's jitter and all) from a turned world. At yaw 0 the turn is the identity and
    /// leaves every earlier viewpoint as it was.
    pub fn sample(&self, rng: &mut Rng, world: &World) -> Pose {
        let turn = Pose::from_rotation(Rotation::from_rotation_z(world.config().object_yaw));
        let (lo, hi) = world.object_bounds_in(&turn);
        let radius = 0.5 * (hi - lo).length();
        turn * self.sample_around(rng, 0.5 * (lo + hi), 0.0, radius)
    }
}

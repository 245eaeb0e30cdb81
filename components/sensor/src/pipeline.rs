//! The depth-to-cloud pipeline: [`Sensor`].

use std::time::Instant;

use nalgebra::{Quaternion, UnitQuaternion};
use parta_schemas::{CloudPoint, DepthFrameHeader, LabelFrameHeader, Pose};

use crate::fps::FarthestPointSampler;
use crate::sort::{bits_for, morton3, radix_sort_bits};
use crate::{ConfigError, FrameError, SensorConfig};

/// Most pixels one frame may have: pixel indices take 24 bits of the voxel sort key.
pub const MAX_PIXELS: u64 = 1 << 24;
/// Edge of the farthest-point sampler's acceleration cells, in voxels (fastest of 2..12 on an
/// 800×800 frame of a cabinet: `examples/process_timing.rs`).
const FPS_CELL_VOXELS: f32 = 6.0;

/// A per-pixel part-id image matching a depth frame (privileged sim truth): `width * height`
/// ids, row-major from the top-left pixel, 0 = background or no part.
#[derive(Debug, Clone, Copy)]
pub struct LabelImage<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Part ids.
    pub ids: &'a [u16],
}

impl<'a> LabelImage<'a> {
    /// The label image of a `camera/labels` message.
    pub fn new(header: &LabelFrameHeader, ids: &'a [u16]) -> Self {
        Self {
            width: header.width,
            height: header.height,
            ids,
        }
    }
}

/// What one [`Sensor::process`] call kept at each stage, and how long the stages took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CloudInfo {
    /// Pixels with a depth return (finite and > 0).
    pub valid_pixels: usize,
    /// Of those, points within the depth range and inside the workspace box.
    pub in_workspace: usize,
    /// Of those, points with a valid normal (the others are dropped).
    pub with_normals: usize,
    /// Occupied voxels: one representative point each.
    pub voxels: usize,
    /// Points written to the output: `min(points, voxels)`.
    pub points: usize,
    /// Whether the points carry labels from a [`LabelImage`].
    pub has_labels: bool,
    /// Deprojection, crop and normals, ns.
    pub deproject_ns: u64,
    /// Voxel grid reduction, ns.
    pub voxel_ns: u64,
    /// Farthest-point sampling and output, ns.
    pub sample_ns: u64,
}

impl CloudInfo {
    /// Time of the whole call, ns.
    pub fn total_ns(&self) -> u64 {
        self.deproject_ns + self.voxel_ns + self.sample_ns
    }
}

/// A point that passed crop and normal estimation, world frame.
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    position: [f32; 3],
    normal: [f32; 3],
    label: u16,
}

/// Turns depth frames into world-frame clouds: deproject → crop → normals → voxel grid →
/// farthest-point sampling. Create once, call [`process`](Self::process) per frame: all buffers
/// are kept and reused, so once they are sized for the frame size nothing is allocated.
#[derive(Debug)]
pub struct Sensor {
    config: SensorConfig,
    voxel_counts: [u64; 3],
    voxel_bits: u32,
    /// Sized for this many pixels.
    sized_for: usize,
    /// `(u - cx) / fx` per column and `(v - cy) / fy` per row.
    column_ray: Vec<f32>,
    row_ray: Vec<f32>,
    candidates: Vec<Candidate>,
    keys: Vec<u64>,
    scratch: Vec<u64>,
    representatives: Vec<u32>,
    rep_positions: Vec<[f32; 3]>,
    sampler: FarthestPointSampler,
}

impl Sensor {
    /// A sensor with a validated `config`.
    pub fn new(config: SensorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let voxel_counts = config.voxel_counts();
        let voxel_bits = 3 * voxel_counts.iter().map(|&n| bits_for(n)).max().unwrap_or(1);
        Ok(Self {
            config,
            voxel_counts,
            voxel_bits,
            sized_for: 0,
            column_ray: Vec::new(),
            row_ray: Vec::new(),
            candidates: Vec::new(),
            keys: Vec::new(),
            scratch: Vec::new(),
            representatives: Vec::new(),
            rep_positions: Vec::new(),
            sampler: FarthestPointSampler::default(),
        })
    }

    /// The config this sensor runs with.
    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// Reserves every buffer for frames of up to `pixels` pixels (done by `process` on the
    /// first frame of a new, larger size; call it ahead to keep even that frame allocation-free).
    pub fn reserve(&mut self, width: u32, height: u32) {
        let pixels = width as usize * height as usize;
        if pixels > self.sized_for {
            // Upper bounds: every pixel a candidate, every candidate its own voxel. Reserved,
            // not touched: pages are only faulted in as far as a frame uses them.
            self.keys.clear();
            self.keys.reserve(pixels);
            self.scratch.clear();
            self.scratch.reserve(pixels);
            self.candidates.clear();
            self.candidates.reserve(pixels);
            self.representatives.clear();
            self.representatives.reserve(pixels);
            self.rep_positions.clear();
            self.rep_positions.reserve(pixels);
            self.sampler.reserve(pixels);
            self.sized_for = pixels;
        }
        self.column_ray.clear();
        self.column_ray.reserve(width as usize);
        self.row_ray.clear();
        self.row_ray.reserve(height as usize);
    }

    /// Turns one depth frame into a cloud in `out` (cleared first).
    ///
    /// - `header`: size, intrinsics (pixels; pixel `(u, v)` has its centre at integer
    ///   coordinates) and `world_from_camera` (camera → world; camera frame OpenCV: x right,
    ///   y down, z forward).
    /// - `depth`: `width * height` depths, m along the camera's +z, row-major from the top-left
    ///   pixel; NaN, infinite, 0 or negative = no return.
    /// - `labels`: the label image of the same frame, if any; each output point then carries
    ///   its pixel's part id.
    ///
    /// Output points are in the world frame with unit normals pointing toward the camera, in
    /// the order farthest-point sampling picked them. There are exactly `config.points` of them
    /// when at least that many voxels are occupied, otherwise one per occupied voxel.
    pub fn process(
        &mut self,
        header: &DepthFrameHeader,
        depth: &[f32],
        labels: Option<LabelImage<'_>>,
        out: &mut Vec<CloudPoint>,
    ) -> Result<CloudInfo, FrameError> {
        out.clear();
        let t0 = Instant::now();
        let (width, height) = (header.width, header.height);
        check_frame(header, depth.len(), labels.as_ref())?;
        let rotation = rotation(&header.world_from_camera)?;
        self.reserve(width, height);
        let k = header.intrinsics;
        self.column_ray
            .extend((0..width).map(|u| ((u as f64 - k.cx) / k.fx) as f32));
        self.row_ray
            .extend((0..height).map(|v| ((v as f64 - k.cy) / k.fy) as f32));

        let mut info = CloudInfo {
            has_labels: labels.is_some(),
            ..CloudInfo::default()
        };
        self.deproject(header, depth, labels.map(|l| l.ids), rotation, &mut info);
        if info.valid_pixels == 0 {
            return Err(FrameError::NoDepth {
                pixels: depth.len(),
            });
        }
        if info.in_workspace == 0 {
            return Err(FrameError::EmptyWorkspace {
                valid_pixels: info.valid_pixels,
                min_depth_m: self.config.min_depth_m,
                max_depth_m: self.config.max_depth_m,
            });
        }
        if info.with_normals == 0 {
            return Err(FrameError::NoNormals {
                in_workspace: info.in_workspace,
            });
        }
        let t1 = Instant::now();
        info.deproject_ns = (t1 - t0).as_nanos() as u64;

        self.voxelize(depth.len());
        info.voxels = self.representatives.len();
        let t2 = Instant::now();
        info.voxel_ns = (t2 - t1).as_nanos() as u64;

        let cell = self.config.voxel_size_m * FPS_CELL_VOXELS;
        // Start at the representative of the lowest voxel key (deterministic).
        let picked = self
            .sampler
            .sample(&self.rep_positions, self.config.points, 0, cell);
        out.extend(picked.iter().map(|&r| {
            let c = self.candidates[self.representatives[r as usize] as usize];
            CloudPoint {
                position: c.position,
                normal: c.normal,
                label: c.label,
                reserved: 0,
            }
        }));
        info.points = out.len();
        info.sample_ns = t2.elapsed().as_nanos() as u64;
        Ok(info)
    }

    /// Deprojects every pixel, keeps those in the depth range and the workspace box, estimates
    /// their normals and fills `candidates` and `keys` (voxel key above the candidate index).
    fn deproject(
        &mut self,
        header: &DepthFrameHeader,
        depth: &[f32],
        labels: Option<&[u16]>,
        r: [[f32; 3]; 3],
        info: &mut CloudInfo,
    ) {
        let c = &self.config;
        let (w, h) = (header.width as usize, header.height as usize);
        let t = header.world_from_camera.position.map(|x| x as f32);
        let (lo, hi) = (c.workspace_min_m, c.workspace_max_m);
        let (min_depth, max_depth) = (c.min_depth_m, c.max_depth_m);
        let inv_voxel = 1.0 / c.voxel_size_m;
        let counts = self.voxel_counts;
        let idx_bits = bits_for(depth.len() as u64);
        let step = c.normal_step_px as usize;
        let tan = c.max_incidence_deg.to_radians().tan();
        let k = header.intrinsics;
        let jump_x = (step as f64 / k.fx) as f32 * tan;
        let jump_y = (step as f64 / k.fy) as f32 * tan;
        let (cols, rows) = (&self.column_ray, &self.row_ray);
        self.candidates.clear();
        self.keys.clear();

        for v in 0..h {
            let ry = rows[v];
            let row = &depth[v * w..(v + 1) * w];
            for u in 0..w {
                let d = row[u];
                if !(d > 0.0 && d.is_finite()) {
                    continue;
                }
                info.valid_pixels += 1;
                if d < min_depth || d > max_depth {
                    continue;
                }
                let pc = [cols[u] * d, ry * d, d];
                let pw = transform(&r, t, pc);
                if !(0..3).all(|a| pw[a] >= lo[a] && pw[a] <= hi[a]) {
                    continue;
                }
                info.in_workspace += 1;

                // Neighbour at pixel (uu, vv) when it is on the same surface.
                let neighbour = |uu: usize, vv: usize, max_jump: f32| {
                    let dn = depth[vv * w + uu];
                    (dn > 0.0 && dn.is_finite() && (dn - d).abs() <= max_jump)
                        .then(|| [cols[uu] * dn, rows[vv] * dn, dn])
                };
                let (jx, jy) = (d * jump_x, d * jump_y);
                let right = (u + step < w).then(|| neighbour(u + step, v, jx)).flatten();
                let left = (u >= step).then(|| neighbour(u - step, v, jx)).flatten();
                let down = (v + step < h).then(|| neighbour(u, v + step, jy)).flatten();
                let up = (v >= step).then(|| neighbour(u, v - step, jy)).flatten();
                let (Some(tx), Some(ty)) = (tangent(left, pc, right), tangent(up, pc, down)) else {
                    continue;
                };
                let mut n = cross(tx, ty);
                let len2 = dot(n, n);
                if !(len2 > 0.0 && len2.is_finite()) {
                    continue;
                }
                // The camera is at the origin of its frame: face it.
                let scale = if dot(n, pc) > 0.0 { -1.0 } else { 1.0 } / len2.sqrt();
                n = n.map(|x| x * scale);
                let normal = transform(&r, [0.0; 3], n);

                let voxel = |a: usize| (((pw[a] - lo[a]) * inv_voxel) as u64).min(counts[a] - 1);
                let key = morton3(voxel(0), voxel(1), voxel(2));
                self.keys
                    .push((key << idx_bits) | self.candidates.len() as u64);
                self.candidates.push(Candidate {
                    position: pw,
                    normal,
                    label: labels.map_or(0, |l| l[v * w + u]),
                });
            }
        }
        info.with_normals = self.candidates.len();
    }

    /// Groups the candidates by voxel and keeps, per voxel, the candidate nearest the voxel's
    /// centroid (ties: the first in pixel order) with its own position, normal and label.
    fn voxelize(&mut self, pixels: usize) {
        let idx_bits = bits_for(pixels as u64);
        radix_sort_bits(
            &mut self.keys,
            &mut self.scratch,
            idx_bits,
            idx_bits + self.voxel_bits,
        );
        let mask = (1u64 << idx_bits) - 1;
        self.representatives.clear();
        self.rep_positions.clear();
        let keys = &self.keys;
        let mut start = 0;
        while start < keys.len() {
            let voxel = keys[start] >> idx_bits;
            let end = keys[start..]
                .iter()
                .position(|&k| k >> idx_bits != voxel)
                .map_or(keys.len(), |n| start + n);
            let run = &keys[start..end];
            let mut sum = [0.0f32; 3];
            for &k in run {
                let p = self.candidates[(k & mask) as usize].position;
                (0..3).for_each(|a| sum[a] += p[a]);
            }
            let inv = 1.0 / run.len() as f32;
            let centroid = sum.map(|s| s * inv);
            let mut best = (f32::INFINITY, 0u32);
            for &k in run {
                let i = (k & mask) as u32;
                let p = self.candidates[i as usize].position;
                let d = (0..3).map(|a| (p[a] - centroid[a]).powi(2)).sum::<f32>();
                if d < best.0 {
                    best = (d, i);
                }
            }
            self.representatives.push(best.1);
            self.rep_positions
                .push(self.candidates[best.1 as usize].position);
            start = end;
        }
    }
}

/// Checks sizes and intrinsics before anything is computed.
fn check_frame(
    header: &DepthFrameHeader,
    depth_len: usize,
    labels: Option<&LabelImage<'_>>,
) -> Result<(), FrameError> {
    let (width, height) = (header.width, header.height);
    if width == 0 || height == 0 {
        return Err(FrameError::EmptyImage { width, height });
    }
    let pixels = width as u64 * height as u64;
    if pixels > MAX_PIXELS {
        return Err(FrameError::ImageTooLarge {
            width,
            height,
            max: MAX_PIXELS,
        });
    }
    if depth_len as u64 != pixels {
        return Err(FrameError::WrongLength {
            width,
            height,
            expected: pixels,
            actual: depth_len,
        });
    }
    if let Some(l) = labels
        && (l.width != width || l.height != height || l.ids.len() as u64 != pixels)
    {
        return Err(FrameError::LabelSizeMismatch {
            depth_width: width,
            depth_height: height,
            label_width: l.width,
            label_height: l.height,
            label_len: l.ids.len(),
        });
    }
    let k = header.intrinsics;
    let bad = |reason| FrameError::BadIntrinsics {
        reason,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
    };
    if !(k.fx.is_finite() && k.fy.is_finite()) {
        return Err(bad("focal length not finite"));
    }
    if !(k.fx > 0.0 && k.fy > 0.0) {
        return Err(bad("focal length not positive"));
    }
    if !(k.cx.is_finite() && k.cy.is_finite()) {
        return Err(bad("principal point not finite"));
    }
    Ok(())
}

/// The rotation of `pose` as a row-major matrix (camera → world), after checking the pose.
fn rotation(pose: &Pose) -> Result<[[f32; 3]; 3], FrameError> {
    if !pose
        .position
        .iter()
        .chain(&pose.orientation)
        .all(|x| x.is_finite())
    {
        return Err(FrameError::BadPose {
            reason: "not finite",
        });
    }
    let [x, y, z, w] = pose.orientation;
    let q = Quaternion::new(w, x, y, z);
    if (q.norm() - 1.0).abs() >= 1e-3 {
        return Err(FrameError::BadPose {
            reason: "quaternion norm not within 1e-3 of 1",
        });
    }
    let m = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(std::array::from_fn(|i| {
        std::array::from_fn(|j| m.matrix()[(i, j)] as f32)
    }))
}

fn transform(r: &[[f32; 3]; 3], t: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i])
}

/// Tangent through `p` from its neighbours before and after it along one image axis: the
/// central difference when both are there, else one-sided.
fn tangent(before: Option<[f32; 3]>, p: [f32; 3], after: Option<[f32; 3]>) -> Option<[f32; 3]> {
    let (a, b) = match (before, after) {
        (Some(a), Some(b)) => (a, b),
        (None, Some(b)) => (p, b),
        (Some(a), None) => (a, p),
        (None, None) => return None,
    };
    Some([b[0] - a[0], b[1] - a[1], b[2] - a[2]])
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

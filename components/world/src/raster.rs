//! Depth rasterisation of the polyhedral colliders (triangle meshes and convex pieces: what mesh
//! URDFs load as) for [`crate::Camera`].
//!
//! A ray per pixel against a 100 k-triangle mesh walks its BVH, and against a convex piece runs
//! GJK; projecting the triangles once and filling the pixels they cover costs a fraction of
//! that. The result is the ray cast's: a pixel's sample point is its centre (integer
//! coordinates, as the camera's rays), its depth the camera `z` of the triangle's plane there
//! (`1/z` is affine in the image for a plane, so it is interpolated exactly), the nearest
//! triangle wins, and a triangle is drawn from either side (a ray cast hits back faces too).
//!
//! Triangles are binned by bands of rows; bands are filled in parallel, each by one thread in
//! a fixed order, so the image does not depend on the thread count.

use rapier3d::math::{Pose, Vector};
use rapier3d::parry::shape::Shape;
use rayon::prelude::*;

use crate::camera::Intrinsics;

/// Rows per band: small enough to spread 800 rows over the cores, large enough that most
/// triangles fall in one band.
const BAND_ROWS: usize = 8;

/// Camera depths nearer than this are not rasterised (the ray cast handles shapes reaching
/// behind the camera).
pub(crate) const NEAR: f32 = 1e-3;

/// One projected triangle.
struct ScreenTriangle {
    /// Pixel coordinates of the corners.
    u: [f32; 3],
    v: [f32; 3],
    /// `1 / z` at the corners.
    inv_z: [f32; 3],
    /// Twice the signed area in the image (non-zero).
    area: f32,
    /// Pixel bounds, inclusive, inside the image.
    cols: [i32; 2],
    rows: [i32; 2],
    label: u16,
}

/// The projected triangles of a frame, binned by bands of rows.
pub(crate) struct Raster {
    triangles: Vec<ScreenTriangle>,
    bands: Vec<Vec<u32>>,
    width: usize,
    height: usize,
    max_depth: f32,
}

/// Whether the camera rasterises `shape` (else it casts rays at it).
pub(crate) fn rasterisable(shape: &dyn Shape) -> bool {
    shape.as_trimesh().is_some() || shape.as_convex_polyhedron().is_some()
}

impl Raster {
    pub(crate) fn new(k: &Intrinsics, max_depth: f32) -> Self {
        let (width, height) = (k.width as usize, k.height as usize);
        Self {
            triangles: Vec::new(),
            bands: (0..height.div_ceil(BAND_ROWS))
                .map(|_| Vec::new())
                .collect(),
            width,
            height,
            max_depth,
        }
    }

    /// Adds the triangles of `shape` at world pose `pose`, seen by a camera whose
    /// world-to-camera transform is `cam_inv`. Call [`rasterisable`] first; the shape must lie
    /// wholly in front of the camera (camera `z` ≥ [`NEAR`]).
    pub(crate) fn add(
        &mut self,
        k: &Intrinsics,
        cam_inv: &Pose,
        shape: &dyn Shape,
        pose: &Pose,
        label: u16,
    ) {
        let to_camera = *cam_inv * *pose;
        let project = |p: Vector| {
            let c = to_camera * p;
            let inv_z = 1.0 / c.z.max(NEAR);
            (k.fx * c.x * inv_z + k.cx, k.fy * c.y * inv_z + k.cy, inv_z)
        };
        if let Some(mesh) = shape.as_trimesh() {
            let corners: Vec<(f32, f32, f32)> =
                mesh.vertices().iter().map(|&p| project(p)).collect();
            for t in mesh.indices() {
                self.push(
                    [
                        corners[t[0] as usize],
                        corners[t[1] as usize],
                        corners[t[2] as usize],
                    ],
                    label,
                );
            }
        } else if let Some(hull) = shape.as_convex_polyhedron() {
            let corners: Vec<(f32, f32, f32)> = hull.points().iter().map(|&p| project(p)).collect();
            let around = hull.vertices_adj_to_face();
            for face in hull.faces() {
                let first = face.first_vertex_or_edge as usize;
                let ids = &around[first..first + face.num_vertices_or_edges as usize];
                // A fan over the face's vertices (in order around it).
                for pair in ids[1..].windows(2) {
                    self.push(
                        [
                            corners[ids[0] as usize],
                            corners[pair[0] as usize],
                            corners[pair[1] as usize],
                        ],
                        label,
                    );
                }
            }
        }
    }

    fn push(&mut self, c: [(f32, f32, f32); 3], label: u16) {
        let u = [c[0].0, c[1].0, c[2].0];
        let v = [c[0].1, c[1].1, c[2].1];
        let inv_z = [c[0].2, c[1].2, c[2].2];
        // Farther than the range at every corner: nothing of it is drawn.
        if inv_z.iter().all(|&w| w * self.max_depth <= 1.0) {
            return;
        }
        let area = (u[1] - u[0]) * (v[2] - v[0]) - (v[1] - v[0]) * (u[2] - u[0]);
        if area == 0.0 || !area.is_finite() {
            return;
        }
        let (w, h) = (self.width as i32, self.height as i32);
        let lo = |a: [f32; 3]| a[0].min(a[1]).min(a[2]).ceil() as i32;
        let hi = |a: [f32; 3]| a[0].max(a[1]).max(a[2]).floor() as i32;
        let cols = [lo(u).max(0), hi(u).min(w - 1)];
        let rows = [lo(v).max(0), hi(v).min(h - 1)];
        if cols[0] > cols[1] || rows[0] > rows[1] {
            return;
        }
        let index = self.triangles.len() as u32;
        for band in rows[0] as usize / BAND_ROWS..=rows[1] as usize / BAND_ROWS {
            self.bands[band].push(index);
        }
        self.triangles.push(ScreenTriangle {
            u,
            v,
            inv_z,
            area,
            cols,
            rows,
            label,
        });
    }

    /// Whether any triangle was added.
    pub(crate) fn is_empty(&self) -> bool {
        self.triangles.is_empty()
    }

    /// Draws the triangles into `depth` and `labels` (row-major, `width * height`), keeping
    /// a pixel's value where it is nearer: a triangle wins where its depth is strictly less
    /// than what the pixel holds (initialise `depth` to the camera's range).
    pub(crate) fn draw(&self, depth: &mut [f32], labels: &mut [u16]) {
        let w = self.width;
        depth
            .par_chunks_mut(w * BAND_ROWS)
            .zip(labels.par_chunks_mut(w * BAND_ROWS))
            .enumerate()
            .for_each(|(band, (depth, labels))| {
                let first_row = (band * BAND_ROWS) as i32;
                let last_row = first_row + (depth.len() / w) as i32 - 1;
                for &i in &self.bands[band] {
                    self.fill(
                        &self.triangles[i as usize],
                        first_row,
                        last_row,
                        depth,
                        labels,
                    );
                }
            });
    }

    fn fill(
        &self,
        t: &ScreenTriangle,
        first_row: i32,
        last_row: i32,
        depth: &mut [f32],
        labels: &mut [u16],
    ) {
        // Barycentric weights as affine functions of the pixel: b_i = a_i·u + b_i·v + c_i.
        let inv_area = 1.0 / t.area;
        let edge = |i: usize, j: usize| {
            let (du, dv) = (t.u[j] - t.u[i], t.v[j] - t.v[i]);
            // Weight of the corner opposite edge i→j: cross((j - i), (p - i)) / area.
            (
                -dv * inv_area,
                du * inv_area,
                (dv * t.u[i] - du * t.v[i]) * inv_area,
            )
        };
        let weights = [edge(1, 2), edge(2, 0), edge(0, 1)];
        // 1/z as an affine function of the pixel.
        let (za, zb, zc) = weights
            .iter()
            .zip(t.inv_z)
            .fold((0.0, 0.0, 0.0), |(a, b, c), (w, iz)| {
                (a + w.0 * iz, b + w.1 * iz, c + w.2 * iz)
            });
        // Pixels on an edge belong to both triangles that share it (no cracks between them).
        const ON_EDGE: f32 = -1e-6;
        let inv_max = 1.0 / self.max_depth;
        for row in t.rows[0].max(first_row)..=t.rows[1].min(last_row) {
            let y = row as f32;
            let offset = (row - first_row) as usize * self.width;
            for col in t.cols[0]..=t.cols[1] {
                let x = col as f32;
                if weights.iter().any(|(a, b, c)| a * x + b * y + c < ON_EDGE) {
                    continue;
                }
                let inv_z = za * x + zb * y + zc;
                if inv_z <= inv_max {
                    continue;
                }
                let z = 1.0 / inv_z;
                let p = offset + col as usize;
                if z < depth[p] {
                    depth[p] = z;
                    labels[p] = t.label;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::look_at;
    use rapier3d::math::Rotation;
    use rapier3d::parry::query::{Ray, RayCast};
    use rapier3d::parry::shape::{ConvexPolyhedron, TriMesh, Triangle};

    const K: Intrinsics = Intrinsics {
        width: 64,
        height: 48,
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
    };

    /// The nearest hit of pixel `(u, v)`'s ray on `triangles` (world frame), by exact
    /// triangle ray casts.
    fn exact(camera: &Pose, triangles: &[[Vector; 3]], u: usize, v: usize) -> Option<f32> {
        let d =
            camera.rotation * Vector::new((u as f32 - K.cx) / K.fx, (v as f32 - K.cy) / K.fy, 1.0);
        let ray = Ray::new(camera.translation, d);
        triangles
            .iter()
            .filter_map(|t| {
                Triangle::new(t[0], t[1], t[2]).cast_ray(&Pose::IDENTITY, &ray, 100.0, true)
            })
            .min_by(f32::total_cmp)
    }

    /// Rasterises `shape` at `pose` and compares every pixel with exact ray casts on
    /// `triangles`: the same pixels hit (but for those within a hair of an edge), the same
    /// depth.
    fn check(shape: &dyn Shape, pose: &Pose, triangles: &[[Vector; 3]]) -> usize {
        let camera = look_at(
            Vector::new(1.5, 0.3, 0.8),
            Vector::new(0.0, 0.0, 0.3),
            Vector::Z,
        );
        let mut raster = Raster::new(&K, 10.0);
        assert!(rasterisable(shape));
        raster.add(&K, &camera.inverse(), shape, pose, 7);
        let (w, h) = (K.width as usize, K.height as usize);
        let mut depth = vec![10.0; w * h];
        let mut labels = vec![0u16; w * h];
        raster.draw(&mut depth, &mut labels);
        let (mut hits, mut edge) = (0, 0);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                match exact(&camera, triangles, u, v) {
                    Some(t) => {
                        if labels[i] == 0 {
                            edge += 1;
                            continue;
                        }
                        hits += 1;
                        assert_eq!(labels[i], 7);
                        assert!(
                            (depth[i] - t).abs() < 2e-5 * t,
                            "pixel ({u}, {v}): raster {} exact {t}",
                            depth[i]
                        );
                    }
                    None => {
                        if labels[i] != 0 {
                            edge += 1;
                        } else {
                            assert_eq!(depth[i], 10.0, "untouched");
                        }
                    }
                }
            }
        }
        assert!(edge <= hits / 50, "{edge} edge pixels of {hits}");
        hits
    }

    #[test]
    fn a_triangle_mesh_rasterises_as_its_exact_ray_casts() {
        // A tilted square of two triangles, and a lone triangle behind it.
        let vertices = vec![
            Vector::new(0.0, -0.3, 0.0),
            Vector::new(0.0, 0.3, 0.0),
            Vector::new(0.1, 0.3, 0.6),
            Vector::new(0.1, -0.3, 0.6),
            Vector::new(-0.4, -0.5, 0.0),
            Vector::new(-0.4, 0.5, 0.0),
            Vector::new(-0.4, 0.0, 0.8),
        ];
        let indices = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6]];
        let mesh = TriMesh::new(vertices.clone(), indices.clone()).unwrap();
        let pose = Pose::from_parts(Vector::new(0.05, 0.02, 0.0), Rotation::from_rotation_z(0.3));
        let triangles: Vec<[Vector; 3]> = indices
            .iter()
            .map(|t| t.map(|i| pose * vertices[i as usize]))
            .collect();
        let hits = check(&mesh, &pose, &triangles);
        assert!(hits > 400, "{hits} pixels");
    }

    #[test]
    fn a_convex_piece_rasterises_as_its_exact_ray_casts() {
        // A box's hull, turned so three faces show.
        let corners: Vec<Vector> = (0..8)
            .map(|c| {
                Vector::new(
                    if c & 1 == 0 { -0.2 } else { 0.2 },
                    if c & 2 == 0 { -0.15 } else { 0.15 },
                    if c & 4 == 0 { 0.0 } else { 0.5 },
                )
            })
            .collect();
        let hull = ConvexPolyhedron::from_convex_hull(&corners).unwrap();
        let pose = Pose::from_parts(
            Vector::new(0.0, 0.0, 0.05),
            Rotation::from_rotation_z(0.5) * Rotation::from_rotation_x(0.2),
        );
        let (points, indices) = hull.to_trimesh();
        let triangles: Vec<[Vector; 3]> = indices
            .iter()
            .map(|t| t.map(|i| pose * points[i as usize]))
            .collect();
        let hits = check(&hull, &pose, &triangles);
        assert!(hits > 250, "{hits} pixels");
    }

    #[test]
    fn farther_than_the_range_is_not_drawn() {
        let mesh = TriMesh::new(
            vec![
                Vector::new(-5.0, -5.0, 0.0),
                Vector::new(5.0, -5.0, 0.0),
                Vector::new(0.0, 5.0, 0.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        // Looking straight down at a floor triangle 3 m below.
        let camera = Pose::from_parts(
            Vector::new(0.0, 0.0, 3.0),
            Rotation::from_rotation_x(std::f32::consts::PI),
        );
        for (range, drawn) in [(2.9, false), (3.1, true)] {
            let mut raster = Raster::new(&K, range);
            raster.add(&K, &camera.inverse(), &mesh, &Pose::IDENTITY, 1);
            let mut depth = vec![range; 64 * 48];
            let mut labels = vec![0u16; 64 * 48];
            raster.draw(&mut depth, &mut labels);
            let centre = 23 * 64 + 31;
            assert_eq!(labels[centre] == 1, drawn, "range {range}");
            if drawn {
                assert!((depth[centre] - 3.0).abs() < 1e-5, "{}", depth[centre]);
            }
        }
    }
}

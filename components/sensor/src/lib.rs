//! # parta-sensor: depth frame → world-frame point cloud
//!
//! The first stage of the perception path (DESIGN.md, "The method", step 1): a `camera/depth`
//! frame (and, in sim, the `camera/labels` frame of the same sequence) becomes a
//! `perception/cloud` of about 2k points in the world frame, each with a unit normal and a part
//! label. The pipeline is a plain library ([`Sensor`]), so the `parta-sensor` process
//! ([`node`]), the data-collection tool and tests all run the same code.
//!
//! ## Pipeline ([`Sensor::process`])
//! 1. **Deproject** every pixel `(u, v)` with depth `d` (m along the camera's +z; NaN, ±inf,
//!    0 or negative = no return): `p_cam = ((u − cx)/fx · d, (v − cy)/fy · d, d)` with pixel
//!    centres at integer coordinates, camera frame OpenCV (x right, y down, z forward), then
//!    `p_world = world_from_camera · p_cam`.
//! 2. **Crop** to the depth range `[min_depth_m, max_depth_m]` and the axis-aligned workspace
//!    box (world frame; its default lower z of 5 mm drops the floor at z = 0).
//! 3. **Normals** from the organised image: the cross product of the horizontal and vertical
//!    tangents through the point, each the central difference of the neighbours
//!    `normal_step_px` away (one-sided where a neighbour is missing or across a depth
//!    discontinuity), normalised and flipped to face the camera, then rotated into the world
//!    frame. Points without two tangents are dropped. Neighbours outside the crop still count:
//!    the normal describes the surface, not the cropped set.
//! 4. **Voxel grid** of `voxel_size_m` aligned to the workspace box's lower corner, voxels in
//!    Morton (Z) order so that neighbouring voxels' points are near in memory: each
//!    occupied voxel keeps one *representative*, the point nearest the voxel's centroid (ties:
//!    the first in pixel order), with that point's own position, normal and label. A real,
//!    measured point keeps position, normal and label consistent with each other; a majority
//!    label would pair a label with a point that may not carry it.
//! 5. **Farthest-point sampling** of the representatives to exactly `points`, starting at the
//!    representative of the lowest voxel key (the occupied voxel first in Morton order from
//!    the workspace box's lower corner) and breaking ties
//!    toward the lowest index, so the output is a deterministic function of the input. The
//!    output is in pick order. When fewer voxels are occupied than `points`, every
//!    representative is output (still in FPS order) and the cloud is shorter: the header's
//!    `point_count` says how many. Repeating points to pad would feed duplicates to kNN-based
//!    networks downstream; a consumer that needs exactly N resamples itself.
//!
//! Labels: with a [`LabelImage`] each point carries its pixel's part id
//! (`CloudPoint::label`, [`CloudInfo::has_labels`]); without one, labels are 0.
//!
//! Buffers are kept in the [`Sensor`] and reused: once sized for a frame size (on the first
//! frame, or ahead with [`Sensor::reserve`]), `process` allocates nothing
//! (`tests/no_alloc.rs`). It runs on one thread: the machine has two cores and the graph has
//! other processes.
//!
//! ```
//! use parta_sensor::synthetic::{Camera, Scene};
//! use parta_sensor::{Sensor, SensorConfig};
//!
//! let camera = Camera::looking_at([1.2, 0.0, 1.0], [0.0, 0.0, 0.4], 160, 120, 60.0);
//! let scene = Scene::default().with_floor(9).with_box([-0.3, -0.4, 0.0], [0.3, 0.4, 0.8], 1);
//! let (mut depth, mut labels) = (Vec::new(), Vec::new());
//! scene.render(&camera, &mut depth, &mut labels);
//!
//! let config = SensorConfig { points: 256, ..SensorConfig::default() };
//! let mut sensor = Sensor::new(config)?;
//! let mut cloud = Vec::new();
//! let info = sensor.process(&camera.header(0, 0), &depth, None, &mut cloud)?;
//! assert_eq!(info.points, 256);
//! assert!(cloud.iter().all(|p| p.position[2] >= 0.005)); // the floor is cropped away
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

mod config;
mod error;
mod fps;
pub mod node;
mod pipeline;
mod sort;
pub mod synthetic;

pub use config::{ConfigError, MAX_VOXELS_PER_AXIS, SensorConfig};
pub use error::FrameError;
pub use pipeline::{CloudInfo, LabelImage, MAX_PIXELS, Sensor};

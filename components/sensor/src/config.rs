//! What the sensor keeps and how finely it samples: [`SensorConfig`].

use serde::{Deserialize, Serialize};

/// Most voxels along one axis of the workspace box (2^13): a voxel's sort key interleaves its
/// three coordinates (Morton order, 39 bits) above the candidate index (up to 24 bits) in one
/// `u64`.
pub const MAX_VOXELS_PER_AXIS: u64 = 1 << 13;

/// Configuration of a [`Sensor`](crate::Sensor). Every key is optional when read from TOML; a
/// misspelled key is an error.
///
/// Frames: the workspace box is in the world frame; depths are along the camera's +z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Points in the output cloud when enough remain after voxelization (farthest-point
    /// sampling picks exactly this many); otherwise every voxel representative is output.
    /// Default 2048.
    pub points: usize,
    /// Edge of the cubic voxels of the downsampling grid, m. Default 0.005.
    pub voxel_size_m: f32,
    /// Lower corner of the workspace box, m, world frame. Default `[-1.5, -1.5, 0.005]`: the
    /// floor at z = 0 is dropped.
    pub workspace_min_m: [f32; 3],
    /// Upper corner of the workspace box, m, world frame. Default `[1.5, 1.5, 2.5]`.
    pub workspace_max_m: [f32; 3],
    /// Nearest depth kept, m along the camera's +z. Default 0.05.
    pub min_depth_m: f32,
    /// Farthest depth kept, m along the camera's +z. Default 5.0.
    pub max_depth_m: f32,
    /// Distance, pixels, to the image neighbours whose points span the tangent plane of a
    /// normal (central differences, one-sided at holes and edges). Default 2.
    pub normal_step_px: u32,
    /// Steepest surface, degrees between the viewing ray and the surface normal, whose
    /// neighbours still count as one surface: a neighbour whose depth differs by more than
    /// `depth · step / focal · tan(max_incidence)` is across a depth discontinuity and is not
    /// used for the normal. Default 85.
    pub max_incidence_deg: f32,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            points: 2048,
            voxel_size_m: 0.005,
            workspace_min_m: [-1.5, -1.5, 0.005],
            workspace_max_m: [1.5, 1.5, 2.5],
            min_depth_m: 0.05,
            max_depth_m: 5.0,
            normal_step_px: 2,
            max_incidence_deg: 85.0,
        }
    }
}

/// Why a [`SensorConfig`] was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `points` is 0.
    #[error("points must be at least 1")]
    NoPoints,
    /// A length is not finite and > 0 (or >= 0 for `min_depth_m`).
    #[error("{key} = {value} must be finite and {bound}")]
    OutOfRange {
        /// The config key.
        key: &'static str,
        /// Its value.
        value: f32,
        /// What it must satisfy.
        bound: &'static str,
    },
    /// A box or depth range whose lower end is not below its upper end.
    #[error("{key}: lower bound {min} must be below upper bound {max}")]
    EmptyRange {
        /// The config key (`workspace x`, `depth range`, ...).
        key: &'static str,
        /// Lower bound, m.
        min: f32,
        /// Upper bound, m.
        max: f32,
    },
    /// The workspace box is too many voxels long along an axis for the sort key.
    #[error(
        "workspace box / voxel_size_m = {voxels} voxels along {axis}, more than \
         {MAX_VOXELS_PER_AXIS}: use larger voxels or a smaller box"
    )]
    VoxelGridTooFine {
        /// `x`, `y` or `z`.
        axis: &'static str,
        /// Voxels along that axis.
        voxels: u64,
    },
}

impl SensorConfig {
    /// Checks the config; [`Sensor::new`](crate::Sensor::new) calls it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.points == 0 {
            return Err(ConfigError::NoPoints);
        }
        let positive = |key, value: f32| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    key,
                    value,
                    bound: "> 0",
                })
            }
        };
        positive("voxel_size_m", self.voxel_size_m)?;
        positive("max_depth_m", self.max_depth_m)?;
        positive("normal_step_px", self.normal_step_px as f32)?;
        if !(self.min_depth_m.is_finite() && self.min_depth_m >= 0.0) {
            return Err(ConfigError::OutOfRange {
                key: "min_depth_m",
                value: self.min_depth_m,
                bound: ">= 0",
            });
        }
        if !(self.max_incidence_deg > 0.0 && self.max_incidence_deg < 90.0) {
            return Err(ConfigError::OutOfRange {
                key: "max_incidence_deg",
                value: self.max_incidence_deg,
                bound: "in (0, 90)",
            });
        }
        if self.min_depth_m >= self.max_depth_m {
            return Err(ConfigError::EmptyRange {
                key: "min_depth_m..max_depth_m",
                min: self.min_depth_m,
                max: self.max_depth_m,
            });
        }
        const AXES: [&str; 3] = ["workspace x", "workspace y", "workspace z"];
        for (axis, key) in AXES.iter().enumerate() {
            let (min, max) = (self.workspace_min_m[axis], self.workspace_max_m[axis]);
            for (k, v) in [("workspace_min_m", min), ("workspace_max_m", max)] {
                if !v.is_finite() {
                    return Err(ConfigError::OutOfRange {
                        key: k,
                        value: v,
                        bound: "finite",
                    });
                }
            }
            if min >= max {
                return Err(ConfigError::EmptyRange { key, min, max });
            }
        }
        for (axis, voxels) in ["x", "y", "z"].into_iter().zip(self.voxel_counts()) {
            if voxels > MAX_VOXELS_PER_AXIS {
                return Err(ConfigError::VoxelGridTooFine { axis, voxels });
            }
        }
        Ok(())
    }

    /// Voxels along x, y, z of the workspace box (each at least 1).
    pub(crate) fn voxel_counts(&self) -> [u64; 3] {
        std::array::from_fn(|axis| {
            let extent = (self.workspace_max_m[axis] - self.workspace_min_m[axis]) as f64;
            let n = (extent / self.voxel_size_m as f64).ceil();
            if n.is_finite() && n >= 1.0 {
                // Saturates for absurd values; validate() then refuses the config.
                n.min(u64::MAX as f64) as u64
            } else {
                1
            }
        })
    }
}

//! Limits, workspace and timing of the motion generator: one config type, read from the launch
//! file by the process (serde), validated once by [`TrajectoryConfig::validate`].

use serde::{Deserialize, Serialize};

/// Velocity, acceleration and jerk limits of one degree of freedom (symmetric: ±limit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisLimits {
    /// Maximum |velocity| (m/s or rad/s).
    pub max_velocity: f64,
    /// Maximum |acceleration| (m/s² or rad/s²).
    pub max_acceleration: f64,
    /// Maximum |jerk| (m/s³ or rad/s³).
    pub max_jerk: f64,
}

impl AxisLimits {
    fn is_valid(&self) -> bool {
        [self.max_velocity, self.max_acceleration, self.max_jerk]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }

    /// The limits after speed scaling `s` in (0, 1]: a time scaling of the motion by `1/s`, so
    /// velocity scales by `s`, acceleration by `s²` and jerk by `s³` (the path shape of a
    /// rest-to-rest segment is unchanged, it takes `1/s` times as long).
    pub fn scaled(&self, s: f64) -> Self {
        Self {
            max_velocity: self.max_velocity * s,
            max_acceleration: self.max_acceleration * s * s,
            max_jerk: self.max_jerk * s * s * s,
        }
    }
}

/// Axis-aligned box in the world frame that the gripper position (the TCP, m) must stay in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Workspace {
    /// Lower corner (x, y, z) in m, world frame.
    pub min: [f64; 3],
    /// Upper corner (x, y, z) in m, world frame.
    pub max: [f64; 3],
}

impl Workspace {
    /// Whether `p` (m, world) lies inside the box, widened by `tolerance` (m) on every side.
    pub fn contains(&self, p: &[f64; 3], tolerance: f64) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] - tolerance && p[i] <= self.max[i] + tolerance)
    }
}

/// Allowed opening of each finger, measured from the gripper's centre plane (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerRange {
    /// Smallest position of one finger (m), normally 0 (closed).
    pub min: f64,
    /// Largest position of one finger (m): 0.04 on the Franka hand (0.08 m total opening).
    pub max: f64,
}

/// Configuration of a [`crate::MotionGenerator`].
///
/// The defaults describe a flying Franka hand (gripper without an arm): conservative fractions
/// of the Franka Panda's published Cartesian limits (1.7 m/s, 13 m/s², 6500 m/s³ translational;
/// 2.5 rad/s, 25 rad/s², 12500 rad/s³ rotational) and of the Franka hand's finger speed
/// (0.1 m/s opening rate, so 0.05 m/s per finger). The low jerk limits give acceleration ramps of
/// ~0.1 s, which keeps contact-rich motions (door handles, drawers) gentle in simulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Control period (s): `update` must be called once per period. Default 0.001 (1 kHz).
    pub cycle_time: f64,
    /// Limits of each of x, y, z of the gripper position (world frame).
    /// Default 1.0 m/s, 5.0 m/s², 50 m/s³.
    pub linear: AxisLimits,
    /// Limits of each component of the orientation's rotation vector (see the crate docs;
    /// the angular speed |ω| never exceeds √3 · `max_velocity`, and equals the component rate on
    /// straight rest-to-rest segments). Default 1.5 rad/s, 8 rad/s², 80 rad/s³.
    pub angular: AxisLimits,
    /// Limits of each finger. Default 0.05 m/s, 0.5 m/s², 10 m/s³.
    pub finger: AxisLimits,
    /// Box the gripper position must stay in (world frame). Default x, y ∈ [-2, 2] m,
    /// z ∈ [0, 2] m.
    pub workspace: Workspace,
    /// Allowed finger positions. Default [0, 0.04] m (Franka hand).
    pub finger_range: FingerRange,
    /// Goals whose stamp is older than this when they arrive are rejected (s). Default 0.5.
    pub max_goal_age: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            cycle_time: 0.001,
            linear: AxisLimits {
                max_velocity: 1.0,
                max_acceleration: 5.0,
                max_jerk: 50.0,
            },
            angular: AxisLimits {
                max_velocity: 1.5,
                max_acceleration: 8.0,
                max_jerk: 80.0,
            },
            finger: AxisLimits {
                max_velocity: 0.05,
                max_acceleration: 0.5,
                max_jerk: 10.0,
            },
            // Around an object at the world origin, with room for the sim gripper's start
            // pose 1.5 m in front of it (parta-world's GripperConfig).
            workspace: Workspace {
                min: [-2.0, -2.0, 0.0],
                max: [2.0, 2.0, 2.0],
            },
            finger_range: FingerRange {
                min: 0.0,
                max: 0.04,
            },
            max_goal_age: 0.5,
        }
    }
}

/// Why a [`TrajectoryConfig`] was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// `cycle_time` is not a finite positive number of seconds.
    #[error("cycle time {0} s must be finite and > 0")]
    CycleTime(f64),
    /// A limit of the named group is not finite and > 0.
    #[error("{group} limits must be finite and > 0: {limits:?}")]
    Limits {
        /// "linear", "angular" or "finger".
        group: &'static str,
        /// The refused limits.
        limits: AxisLimits,
    },
    /// The workspace box is empty or not finite.
    #[error("workspace box is empty or not finite: {0:?}")]
    Workspace(Workspace),
    /// The finger range is empty, negative or not finite.
    #[error("finger range is empty or not finite: {0:?}")]
    FingerRange(FingerRange),
    /// `max_goal_age` is not finite and > 0.
    #[error("max goal age {0} s must be finite and > 0")]
    MaxGoalAge(f64),
}

impl TrajectoryConfig {
    /// Checks every field; the generator only runs with a validated config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.cycle_time.is_finite() && self.cycle_time > 0.0) {
            return Err(ConfigError::CycleTime(self.cycle_time));
        }
        for (group, limits) in [
            ("linear", self.linear),
            ("angular", self.angular),
            ("finger", self.finger),
        ] {
            if !limits.is_valid() {
                return Err(ConfigError::Limits { group, limits });
            }
        }
        let ws = self.workspace;
        if !(0..3).all(|i| ws.min[i].is_finite() && ws.max[i].is_finite() && ws.min[i] < ws.max[i])
        {
            return Err(ConfigError::Workspace(ws));
        }
        let fr = self.finger_range;
        if !(fr.min.is_finite() && fr.max.is_finite() && fr.min >= 0.0 && fr.min < fr.max) {
            return Err(ConfigError::FingerRange(fr));
        }
        if !(self.max_goal_age.is_finite() && self.max_goal_age > 0.0) {
            return Err(ConfigError::MaxGoalAge(self.max_goal_age));
        }
        Ok(())
    }

    /// Per-DoF limits in the generator's coordinate order (x, y, z, rx, ry, rz, finger 1,
    /// finger 2), after speed scaling `s`.
    pub(crate) fn dof_limits(&self, s: f64) -> [AxisLimits; 8] {
        let (l, a, f) = (
            self.linear.scaled(s),
            self.angular.scaled(s),
            self.finger.scaled(s),
        );
        [l, l, l, a, a, a, f, f]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid() {
        assert_eq!(TrajectoryConfig::default().validate(), Ok(()));
    }

    #[test]
    fn bad_fields_are_named() {
        let mut c = TrajectoryConfig::default();
        c.angular.max_jerk = 0.0;
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Limits {
                group: "angular",
                ..
            })
        ));
        let mut c = TrajectoryConfig::default();
        c.workspace.min[2] = 2.0;
        assert!(matches!(c.validate(), Err(ConfigError::Workspace(_))));
        let c = TrajectoryConfig {
            cycle_time: f64::NAN,
            ..TrajectoryConfig::default()
        };
        assert!(matches!(c.validate(), Err(ConfigError::CycleTime(_))));
    }
}

//! The node's settings: what a launch file may say, checked before anything starts.

use parta_schemas::GraphClock;
use serde::{Deserialize, Serialize};

use crate::{AxisLimits, ConfigError, FingerRange, TrajectoryConfig, Workspace};

/// Settings of the `parta-trajectory` node (launch file `[node.settings]`, TOML). Every key is
/// optional; the motion defaults are those of [`TrajectoryConfig::default`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectorySettings {
    /// Control rate (Hz): one setpoint per period. Realtime default 1000. In lockstep it is the
    /// sim's `physics_hz / steps_per_setpoint`: `parta launch` derives it from the sim's
    /// settings (and refuses a value that contradicts them); a node started by hand in
    /// lockstep must be given it. Checked at run time too: the node exits on a mismatch.
    pub control_rate_hz: Option<f64>,
    /// Lockstep: driver time (s) the node keeps stepping, holding the pose, after it became
    /// idle (and at start) before it stops sending setpoints and the sim freezes. Default 0.3.
    pub lockstep_settle_s: f64,
    /// Rate of `Running` status messages while a goal runs (Hz); state changes are always
    /// published at once. Default 50.
    pub status_rate_hz: f64,
    /// `robot/state` older than this (ms, since the last valid message was received) is lost:
    /// brake. Default 100.
    pub robot_state_timeout_ms: f64,
    /// A cycle that starts more than this many periods after it was due is a missed deadline:
    /// brake. Default 3.
    pub max_late_cycles: u32,
    /// Period of the goal-publisher liveness check while a goal runs (ms). Default 10.
    pub goal_stream_check_ms: f64,
    /// Brake when the last goal publisher disappears mid-motion. Default true.
    pub brake_on_goal_stream_loss: bool,
    /// Period of the heartbeat on `health` (s). Default 1.
    pub heartbeat_period_s: f64,
    /// Limits of x, y, z (m/s, m/s², m/s³). See [`TrajectoryConfig::linear`].
    pub linear: AxisLimits,
    /// Limits of each rotation-vector component (rad/s, rad/s², rad/s³). See
    /// [`TrajectoryConfig::angular`].
    pub angular: AxisLimits,
    /// Limits of each finger (m/s, m/s², m/s³).
    pub finger: AxisLimits,
    /// Box the TCP must stay in (m, world frame).
    pub workspace: Workspace,
    /// Allowed finger positions (m).
    pub finger_range: FingerRange,
    /// Goals whose publish stamp is older than this on arrival are stale (s). Default 0.5.
    pub max_goal_age_s: f64,
    /// SCHED_FIFO priority (1..=99) for the node's thread, with a 1 ns timer slack; 0 keeps the
    /// normal scheduler. Default 0. On a shared machine under load the normal scheduler
    /// preempts the node for several ms at a time (cycle overruns); if the process may not
    /// raise its priority, a warning is logged and it runs on.
    pub realtime_priority: u8,
}

impl Default for TrajectorySettings {
    fn default() -> Self {
        let c = TrajectoryConfig::default();
        Self {
            control_rate_hz: None,
            lockstep_settle_s: 0.3,
            status_rate_hz: 50.0,
            robot_state_timeout_ms: 100.0,
            max_late_cycles: 3,
            goal_stream_check_ms: 10.0,
            brake_on_goal_stream_loss: true,
            heartbeat_period_s: 1.0,
            linear: c.linear,
            angular: c.angular,
            finger: c.finger,
            workspace: c.workspace,
            finger_range: c.finger_range,
            max_goal_age_s: c.max_goal_age,
            realtime_priority: 0,
        }
    }
}

/// Why [`TrajectorySettings`] were refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SettingsError {
    /// A rate or duration is not finite and > 0.
    #[error("settings.{key} = {value} must be finite and > 0")]
    NotPositive {
        /// The settings key.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// `lockstep_settle_s` is negative or not finite.
    #[error("settings.lockstep_settle_s = {0} must be finite and >= 0")]
    SettleTime(f64),
    /// `max_late_cycles` is 0.
    #[error("settings.max_late_cycles must be at least 1")]
    MaxLateCycles,
    /// `realtime_priority` is above 99.
    #[error("settings.realtime_priority = {0} must be 0 (off) or 1..=99")]
    RealtimePriority(u8),
    /// Lockstep without `control_rate_hz`.
    #[error(
        "settings.control_rate_hz is required in lockstep: the sim's physics_hz / \
         steps_per_setpoint (`parta launch` derives it from the sim node's settings)"
    )]
    LockstepRate,
    /// The motion limits are invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

impl parta_runtime::NodeSettings for TrajectorySettings {
    fn check(&self) -> Result<(), String> {
        // The clock the launcher will hand the node (`--check-settings` gets it too).
        let clock = parta_runtime::clock_from_env()?;
        self.motion_config(clock)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

impl TrajectorySettings {
    /// The control rate on `clock`, Hz: the setting, else 1000 in realtime.
    pub fn control_rate_hz(&self, clock: GraphClock) -> Result<f64, SettingsError> {
        match (self.control_rate_hz, clock) {
            (Some(rate), _) => Ok(rate),
            (None, GraphClock::Realtime) => Ok(1.0 / TrajectoryConfig::default().cycle_time),
            (None, GraphClock::Lockstep) => Err(SettingsError::LockstepRate),
        }
    }

    /// The validated motion config these settings describe on `clock`.
    pub fn motion_config(&self, clock: GraphClock) -> Result<TrajectoryConfig, SettingsError> {
        let control_rate_hz = self.control_rate_hz(clock)?;
        for (key, value) in [
            ("control_rate_hz", control_rate_hz),
            ("status_rate_hz", self.status_rate_hz),
            ("robot_state_timeout_ms", self.robot_state_timeout_ms),
            ("goal_stream_check_ms", self.goal_stream_check_ms),
            ("heartbeat_period_s", self.heartbeat_period_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SettingsError::NotPositive { key, value });
            }
        }
        if !(self.lockstep_settle_s.is_finite() && self.lockstep_settle_s >= 0.0) {
            return Err(SettingsError::SettleTime(self.lockstep_settle_s));
        }
        if self.max_late_cycles == 0 {
            return Err(SettingsError::MaxLateCycles);
        }
        if self.realtime_priority > 99 {
            return Err(SettingsError::RealtimePriority(self.realtime_priority));
        }
        let config = TrajectoryConfig {
            cycle_time: 1.0 / control_rate_hz,
            linear: self.linear,
            angular: self.angular,
            finger: self.finger,
            workspace: self.workspace,
            finger_range: self.finger_range,
            max_goal_age: self.max_goal_age_s,
        };
        config.validate()?;
        Ok(config)
    }
}

pub(super) fn period_ns(control_rate_hz: f64) -> u64 {
    ((1e9 / control_rate_hz).round() as u64).max(1)
}

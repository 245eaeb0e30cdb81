//! The `parta-trajectory` process: `motion/goal` + `robot/state` in, `robot/setpoint` at the
//! control rate and `motion/status` out.
//!
//! ## Loop
//! One thread. A [`Ticker`] (timerfd on the absolute grid `t0 + k · period`) wakes the loop;
//! each wake polls the `motion/goal` and `robot/state` queues once (polling subscribers: no
//! syscall per poll), then serves every cycle that has come due since the last one (a wake late
//! by more than a period runs the missed updates and publishes the last setpoint); each
//! setpoint is the trajectory sampled at its cycle's due time, which it carries as its
//! `origin_stamp_ns`. No WaitSet on this path: iceoryx2's allocates per wake, and its own
//! intervals have millisecond granularity. SIGINT/SIGTERM interrupt the sleep and end the loop.
//!
//! ## Start-up
//! No setpoint is published before the first valid `robot/state`: the generator is created at
//! the measured pose (at rest) when it arrives.
//!
//! ## Safety
//! - Cycle overrun: a tick that finds its oldest unserved cycle more than
//!   [`TrajectorySettings::max_late_cycles`] periods late counts a deadline miss
//!   ([`DeadlineMonitor`] → `health`) and brakes ([`MotionReason::CycleDeadlineMissed`]).
//! - Robot state lost: no valid `robot/state` for [`TrajectorySettings::robot_state_timeout_ms`]
//!   → brake ([`MotionReason::RobotStateLost`]); goals are refused until it is back, and the
//!   generator is then re-synchronized to the measured pose once it is at rest.
//! - Stale goal: a goal received after its `start_deadline_ns`, or older than `max_goal_age_s`,
//!   is rejected ([`MotionReason::Stale`]) and, since the policy evidently lags, the running goal
//!   is aborted with a brake too.
//! - Bad goals (non-finite values, outside the workspace, finger or speed values out of range,
//!   schema validation failures) are rejected; the running motion goes on.
//! - Goal stream lost: see below.
//!
//! Every brake is a Ruckig stop within the configured (unscaled) limits, and its goal ends with
//! `Aborted` + the reason on `motion/status`.
//!
//! ## Goal-stream loss detection
//! iceoryx2 0.10 offers three signals; this node uses the first two.
//! 1. The goal service's publisher count (`dynamic_config().number_of_publishers()`, a read of
//!    shared memory): drops at once when a goal publisher is dropped, i.e. on a clean exit or a
//!    panic that unwinds.
//! 2. For a publisher whose process was killed (SIGKILL, abort, OOM) its port stays registered
//!    until some node cleans up dead nodes (the supervisor only does that at graph stop or when
//!    the restarted node starts). So the node also checks that the process of every registered
//!    goal publisher is alive: the pid is encoded in iceoryx2's node id
//!    (`UniqueNodeId::pid`), and `kill(pid, 0)` is one syscall without allocation. The pids are
//!    re-read (iceoryx2's `list_publishers` allocates a snapshot) only when a goal is accepted or
//!    the publisher count changes, never per cycle; liveness is checked every
//!    [`TrajectorySettings::goal_stream_check_ms`] while a goal runs.
//! 3. Not used: the event service's `notifier_dead_event` is only emitted when someone runs the
//!    dead-node cleanup (the same delay as in 2.), and parta-runtime creates `~event` services
//!    with iceoryx2's defaults, which configure no such event.
//!
//! Limits of the check: a killed process that is not yet reaped by its parent (a zombie) still
//!    counts as alive; pids are those of this host's pid namespace (iceoryx2 is host-local
//!    anyway). The runtime does not expose which publisher sent a message, so the stream counts
//!    as lost when *no* live goal publisher is left, not when the one that sent the running goal
//!    is gone.
//!
//! ## Lockstep ([`Clock::Lockstep`])
//! With the sim in `clock = "lockstep"` the driver steps only when a setpoint arrives, so the
//! node runs on the driver's clock instead of the Ticker: it sleeps in a WaitSet on the
//! `robot/state` and `motion/goal` listeners (and a timeout for the wall-clock watchdogs) and
//! runs exactly one generator cycle, publishing exactly one setpoint, per *new* `robot/state`
//! (`driver_time_ns` greater than the newest seen: the sim's idle heartbeat repeats its last
//! state, which must not step it again). Each wake first takes the newest state, then the goals,
//! then serves the state: whether a goal that arrives together with a state is applied before
//! or after it cannot depend on which message woke the loop first.
//! - The cycle time `1/control_rate_hz` must be the driver's step per setpoint
//!   (`steps_per_setpoint / physics_hz`): every served state is checked against the previous
//!   one, and a mismatch of more than 1 % is logged, reported on `health` and ends the node with
//!   [`NodeError::LockstepPeriod`] (safe: without setpoints the sim stands still).
//! - **Settle and freeze**, which makes episodes deterministic: from the first state, and
//!   whenever the node becomes idle after motion (no goal running and the generator at rest),
//!   it keeps serving states (holding the pose) until one's driver time is at least
//!   `T_end +` [`TrajectorySettings::lockstep_settle_s`], where `T_end` is the driver time of the
//!   cycle the node became idle in (for a goal that ends `Done` or is rejected/aborted at rest,
//!   the cycle it ended in; for a brake, the cycle the brake came to rest in: braking needs
//!   cycles, so the node keeps stepping while it brakes). That state is not served: the sim
//!   freezes on it until a goal is accepted, which is then served first. Each freeze publishes
//!   a `motion/status` with state `Idle` for the newest accepted goal and the frozen driver
//!   time: a peer that sends its next goal, or takes its next frame, only after that status
//!   sees a function of the goal sequence alone, not of when its goals arrived.
//! - No wall-clock staleness checks on goals (start deadline, `max_goal_age_s`): the driver
//!   stands still while a goal travels, so its wall-clock age says nothing about the scene.
//! - No cycle-overrun checks (the wall clock does not pace anything). Robot state lost: a
//!   published setpoint not answered by a new state within `robot_state_timeout_ms` (wall
//!   clock); never while frozen, since nothing is owed then. It aborts the goal and brakes,
//!   and the brake runs on the states that come back.
//! - `Running` statuses are paced in driver time (`status_rate_hz`), so they are part of the
//!   deterministic stream; the goal-stream and heartbeat checks stay on the wall clock.
//!
//! Every `motion/status` carries the `driver_time_ns` of the `robot/state` of the cycle it was
//! decided in (realtime: the newest state received).
//!
//! ## Allocation
//! The per-cycle path (tick, state and goal handling without state changes) allocates nothing
//! in this crate: fixed buffers, loaned samples, histograms sized up front; logs only on state
//! changes. The realtime path uses no WaitSet. The lockstep path does: iceoryx2 0.10's
//! `WaitSet::wait_and_process_once_with_timeout` pushes the triggered file descriptors into a
//! fresh `Vec` on each wake that has a notification (a known upstream cost), which lockstep,
//! paced by the driver rather than a deadline, can afford.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use parta_runtime::{
    DeadlineMonitor, HealthReporter, Ipc, LatencySummary, Publisher, ReceiveError, Runtime,
    RuntimeError, SendError, Subscriber, Ticker, WaitSetRunResult, now_ns,
};
use parta_schemas::topics::{
    MotionGoalTopic, MotionStatusTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{
    MotionGoalHeader, MotionReason, MotionState as WireState, MotionStatus, PlainHeader,
    RobotState, Topic,
};
use serde::{Deserialize, Serialize};
use tracing::{error, info, warn};

use crate::wire;
use crate::{
    AxisLimits, BrakeReason, ConfigError, CycleInput, FingerRange, Goal, GoalError, MAX_WAYPOINTS,
    MotionGenerator, MotionState, Setpoint, TrajectoryConfig, Waypoint, Workspace,
};

/// Subject of cycle-overrun reports on `health`.
pub const CYCLE_SUBJECT: &str = "trajectory/cycle";
/// Goals have no completion deadline on the wire; the core's is set this far ahead (s).
pub const NO_DEADLINE_S: f64 = 1e9;
/// Goal publishers whose pids are tracked (iceoryx2 services here accept 4).
const MAX_TRACKED_PUBLISHERS: usize = 8;

/// Subject of lockstep period mismatches on `health`.
pub const LOCKSTEP_SUBJECT: &str = "trajectory/lockstep_period";
/// Largest relative difference between the driver's step per setpoint and the cycle time.
const LOCKSTEP_PERIOD_TOLERANCE: f64 = 0.01;

/// What paces the node's cycles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    /// The wall clock: a Ticker at `control_rate_hz` (real robots, the sim in realtime).
    #[default]
    Realtime,
    /// The driver: one cycle per new `robot/state` (the sim in lockstep). See the module docs.
    Lockstep,
}

/// Settings of the `parta-trajectory` node (launch file `[node.settings]`, TOML). Every key is
/// optional; the motion defaults are those of [`TrajectoryConfig::default`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectorySettings {
    /// `realtime` (default) or `lockstep`: what paces the cycles (see the module docs).
    pub clock: Clock,
    /// Control rate (Hz): one setpoint per period. Default 1000. In lockstep it must equal the
    /// sim's `physics_hz / steps_per_setpoint` (checked: the node exits on a mismatch).
    pub control_rate_hz: f64,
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
            clock: Clock::Realtime,
            control_rate_hz: 1.0 / c.cycle_time,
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
    /// The motion limits are invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

impl parta_runtime::NodeSettings for TrajectorySettings {
    fn check(&self) -> Result<(), String> {
        self.motion_config().map(|_| ()).map_err(|e| e.to_string())
    }
}

impl TrajectorySettings {
    /// The validated motion config these settings describe.
    pub fn motion_config(&self) -> Result<TrajectoryConfig, SettingsError> {
        for (key, value) in [
            ("control_rate_hz", self.control_rate_hz),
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
            cycle_time: 1.0 / self.control_rate_hz,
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

    fn period_ns(&self) -> u64 {
        ((1e9 / self.control_rate_hz).round() as u64).max(1)
    }
}

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Node, service or port setup failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The settings are invalid.
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// The WaitSet could not attach or wait.
    #[error("waitset: {0}")]
    WaitSet(String),
    /// Lockstep: the driver's time step per setpoint is not the cycle time.
    #[error(
        "lockstep: the driver advances {measured_ms:.4} ms per setpoint ({measured_hz:.3} Hz) but \
         settings.control_rate_hz = {control_rate_hz} makes a {expected_ms:.4} ms cycle; set \
         control_rate_hz to the sim's physics_hz / steps_per_setpoint"
    )]
    LockstepPeriod {
        /// The configured rate (Hz).
        control_rate_hz: f64,
        /// Driver time between two consecutive served states (ms).
        measured_ms: f64,
        /// `1000 / measured_ms`.
        measured_hz: f64,
        /// `1000 / control_rate_hz`.
        expected_ms: f64,
    },
    /// The goal service could not be opened for the liveness check.
    #[error("opening {service} for the goal-stream check: {detail}")]
    GoalService {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// What one run of the node did; returned when it stops.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct NodeReport {
    /// Ticks that ran at least one generator update.
    pub cycles: u64,
    /// Setpoints published.
    pub setpoints: u64,
    /// Extra generator updates run for cycles whose ticks the WaitSet merged into a later one.
    pub catch_up_updates: u64,
    /// Cycle overruns (more than `max_late_cycles` periods late).
    pub deadline_misses: u64,
    /// Wake time minus due time of the oldest unserved cycle, per tick (ns).
    pub jitter: LatencySummary,
    /// Compute time of the tick handler: watchdogs, updates, setpoint and status publishing (ns).
    pub compute: LatencySummary,
    /// Goals accepted.
    pub goals_accepted: u64,
    /// Goals rejected (including schema-invalid messages).
    pub goals_rejected: u64,
    /// Setpoints or statuses that could not be published.
    pub send_failures: u64,
}

impl std::fmt::Display for NodeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "cycles={} setpoints={} catch_up={} deadline_misses={} goals accepted={} rejected={} \
             send_failures={} | jitter {} | compute {}",
            self.cycles,
            self.setpoints,
            self.catch_up_updates,
            self.deadline_misses,
            self.goals_accepted,
            self.goals_rejected,
            self.send_failures,
            self.jitter,
            self.compute
        )
    }
}

/// Tracks whether any process still publishes goals (see the module docs).
struct GoalStreamWatch {
    service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        Ipc,
        [parta_schemas::Waypoint],
        MotionGoalHeader,
    >,
    pids: [i32; MAX_TRACKED_PUBLISHERS],
    tracked: usize,
    known_count: usize,
}

impl GoalStreamWatch {
    fn open(rt: &Runtime) -> Result<Self, NodeError> {
        let service = rt.service_name(MotionGoalTopic::NAME);
        let err = |detail: String| NodeError::GoalService {
            service: service.clone(),
            detail,
        };
        let name = ServiceName::new(&service).map_err(|e| err(format!("{e:?}")))?;
        let factory = rt
            .node()
            .service_builder(&name)
            .publish_subscribe::<[parta_schemas::Waypoint]>()
            .user_header::<MotionGoalHeader>()
            .open()
            .map_err(|e| err(format!("{e:?}")))?;
        let mut watch = Self {
            service: factory,
            pids: [0; MAX_TRACKED_PUBLISHERS],
            tracked: 0,
            known_count: usize::MAX,
        };
        watch.rescan();
        Ok(watch)
    }

    /// Re-reads the publishers' pids. Allocates (iceoryx2 snapshot): events only.
    fn rescan(&mut self) {
        let dynamic = self.service.dynamic_config();
        self.known_count = dynamic.number_of_publishers();
        let (pids, tracked) = (&mut self.pids, &mut self.tracked);
        *tracked = 0;
        dynamic.list_publishers(|details| {
            if let Ok(pid) = details.node_id.pid::<Ipc>()
                && *tracked < MAX_TRACKED_PUBLISHERS
            {
                pids[*tracked] = pid.value();
                *tracked += 1;
            }
            CallbackProgression::Continue
        });
    }

    /// Whether a live process still publishes goals. Allocation-free unless the publisher count
    /// changed since the last look.
    fn alive(&mut self) -> bool {
        let count = self.service.dynamic_config().number_of_publishers();
        if count != self.known_count {
            self.rescan();
        }
        count > 0
            && self.pids[..self.tracked]
                .iter()
                .any(|&pid| process_alive(pid))
    }
}

fn process_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 performs only the existence and permission check.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Puts the calling thread on SCHED_FIFO at `priority` with a 1 ns timer slack.
fn enter_realtime(priority: u8) {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: plain syscalls on the calling thread with a valid parameter struct.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        // SAFETY: as above; PR_SET_TIMERSLACK takes the slack in ns.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) };
        info!(priority, "running on SCHED_FIFO");
    } else {
        warn!(
            priority,
            "cannot enter SCHED_FIFO ({}); running on the normal scheduler",
            std::io::Error::last_os_error()
        );
    }
}

/// Whether `generator` has come to rest: no motion planned and no brake running (what the
/// lockstep freeze waits for).
pub fn at_rest(generator: &MotionGenerator) -> bool {
    matches!(
        generator.progress().state,
        MotionState::Idle | MotionState::Done | MotionState::Stopped(_)
    )
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("constant histogram bounds are valid")
}

/// Everything the callbacks mutate. Subscribers live outside (the WaitSet borrows them).
struct Core {
    settings: TrajectorySettings,
    config: TrajectoryConfig,
    setpoints: Publisher<RobotSetpointTopic>,
    status: Publisher<MotionStatusTopic>,
    monitor: DeadlineMonitor,
    watch: GoalStreamWatch,
    generator: Option<MotionGenerator>,
    init_error_logged: bool,
    setpoint: Setpoint,
    waypoints: [Waypoint; MAX_WAYPOINTS],
    t0: u64,
    period_ns: u64,
    k_last: u64,
    state: RobotState,
    state_rx_ns: u64,
    state_lost: bool,
    resync_pending: bool,
    running: Option<(u64, u64)>,
    duplicates: u64,
    next_status_ns: u64,
    next_goal_check_ns: u64,
    next_heartbeat_ns: u64,
    jitter: Histogram<u64>,
    compute: Histogram<u64>,
    report: NodeReport,
    send_error_logged: bool,
    /// Origin stamp of the newest `robot/state` (lockstep setpoints carry it on).
    state_origin_ns: u64,
    /// Lockstep bookkeeping (unused in realtime).
    lockstep: LockstepState,
}

/// What the lockstep loop remembers between wakes (driver times in ns).
#[derive(Debug, Default)]
struct LockstepState {
    /// [`TrajectorySettings::lockstep_settle_s`] in ns.
    settle_ns: u64,
    /// The newest state (`Core::state`) is new and has not been served.
    pending: bool,
    /// Driver time of the last served state.
    served_ns: Option<u64>,
    /// Driver time of the cycle the node became idle in (`T_end`); `None` while in motion.
    idle_since_ns: Option<u64>,
    /// No setpoints are sent until a goal is accepted.
    frozen: bool,
    /// The goal the freeze's `Idle` status names: the newest accepted one (0 before any).
    last_goal_id: u64,
    /// Wall time the last setpoint was sent while its answer has not arrived yet.
    awaiting_since_ns: Option<u64>,
}

impl Core {
    fn secs(&self, ns: u64) -> f64 {
        (ns as i128 - self.t0 as i128) as f64 * 1e-9
    }

    fn publish_status(
        &mut self,
        goal_id: u64,
        state: WireState,
        reason: MotionReason,
        origin: u64,
    ) {
        let (segment, progress) = match (&self.generator, state) {
            (Some(g), WireState::Done) => (g.progress().segment as u32, 1.0),
            (Some(g), WireState::Running | WireState::Aborted | WireState::Preempted) => {
                let p = g.progress();
                let total = p.segment_count.max(1) as f64;
                (
                    p.segment as u32,
                    ((p.segment as f64 + p.fraction) / total).clamp(0.0, 1.0),
                )
            }
            _ => (0, 0.0),
        };
        let status = MotionStatus {
            goal_id,
            state: state as u8,
            reason: reason as u8,
            reserved: 0,
            segment,
            progress,
            driver_time_ns: self.state.driver_time_ns,
        };
        if let Err(e) = self
            .status
            .publish_copy(PlainHeader::default(), &[status], origin)
        {
            self.send_failed(&e);
        }
    }

    fn send_failed(&mut self, e: &SendError) {
        self.report.send_failures += 1;
        if !self.send_error_logged {
            self.send_error_logged = true;
            error!("publishing failed (further failures are only counted): {e}");
        }
    }

    /// Brakes and ends the running goal with `Aborted(reason)`.
    fn abort(&mut self, reason: BrakeReason) {
        if let Some(g) = &mut self.generator {
            g.brake(reason);
        }
        if let Some((id, origin)) = self.running.take() {
            warn!(goal = id, ?reason, "goal aborted, braking");
            self.publish_status(
                id,
                WireState::Aborted,
                wire::reason_of_brake(reason),
                origin,
            );
        }
    }

    fn on_tick(&mut self) {
        let wake = now_ns();
        let due = self.t0 + (self.k_last + 1) * self.period_ns;
        if wake < due {
            return;
        }
        let k_now = (wake - self.t0) / self.period_ns;
        let lateness = wake - due;
        self.jitter.saturating_record(lateness.max(1));
        if self.generator.is_none() {
            self.k_last = k_now;
            return;
        }
        let mut updates = k_now - self.k_last;
        let max_late_ns = self.settings.max_late_cycles as u64 * self.period_ns;
        if lateness > max_late_ns {
            self.report.deadline_misses += 1;
            self.monitor
                .missed(CYCLE_SUBJECT, Duration::from_nanos(max_late_ns));
            self.abort(BrakeReason::CycleOverrun);
            // Resume from the last setpoint: one update, the schedule restarts at this tick.
            updates = 1;
        }
        self.k_last = k_now;
        self.state_watchdog(wake);
        self.goal_stream_watchdog(wake);

        self.resync_if_pending();
        let Some(generator) = &mut self.generator else {
            return;
        };
        let contact = self.state.in_contact != 0;
        let first = k_now + 1 - updates;
        let mut progress = generator.progress();
        for k in first..=k_now {
            let now = (self.t0 + k * self.period_ns) as i128 - self.t0 as i128;
            progress = generator.update(
                &CycleInput {
                    now: now as f64 * 1e-9,
                    contact,
                },
                &mut self.setpoint,
            );
        }
        self.report.cycles += 1;
        self.report.catch_up_updates += updates - 1;

        let due_now = self.t0 + k_now * self.period_ns;
        self.publish_setpoint(due_now);
        self.end_cycle(&progress, wake);
        self.heartbeat_if_due(wake);
        self.compute
            .saturating_record(now_ns().saturating_sub(wake).max(1));
    }

    /// Resets the generator to the measured pose after a state loss, once it is at rest.
    fn resync_if_pending(&mut self) {
        let Some(generator) = &mut self.generator else {
            return;
        };
        if self.resync_pending && at_rest(generator) {
            self.resync_pending = false;
            match generator.reset(&wire::pose_from_state(&self.state)) {
                Ok(()) => info!("re-synchronized to the measured robot pose"),
                Err(e) => warn!("cannot re-synchronize to the measured pose: {e}"),
            }
        }
    }

    fn publish_setpoint(&mut self, origin: u64) {
        let item = wire::setpoint_to_wire(&self.setpoint);
        let sent = self.setpoints.loan_uninit(1).and_then(|mut sample| {
            *sample.user_header_mut() = PlainHeader::default();
            let sample = sample.write_from_fn(|_| item);
            self.setpoints.send(sample, origin)
        });
        match sent {
            Ok(_) => self.report.setpoints += 1,
            Err(e) => self.send_failed(&e),
        }
    }

    /// The running goal's status after a cycle; `clock_ns` paces the `Running` statuses (wall
    /// time in realtime, driver time in lockstep).
    fn end_cycle(&mut self, progress: &crate::Progress, clock_ns: u64) {
        if let Some((id, origin)) = self.running {
            match progress.state {
                MotionState::Done => {
                    self.running = None;
                    info!(goal = id, "goal done");
                    self.publish_status(id, WireState::Done, MotionReason::None, origin);
                }
                MotionState::Braking(r) | MotionState::Stopped(r) => {
                    self.running = None;
                    warn!(goal = id, reason = ?r, "goal aborted by the generator");
                    self.publish_status(id, WireState::Aborted, wire::reason_of_brake(r), origin);
                }
                _ if clock_ns >= self.next_status_ns => {
                    self.next_status_ns = clock_ns + self.status_period_ns();
                    self.publish_status(id, WireState::Running, MotionReason::None, origin);
                }
                _ => {}
            }
        }
    }

    fn status_period_ns(&self) -> u64 {
        (1e9 / self.settings.status_rate_hz) as u64
    }

    /// The clock `Running` statuses are paced by at wall time `wall`.
    fn status_clock_ns(&self, wall: u64) -> u64 {
        match self.settings.clock {
            Clock::Realtime => wall,
            Clock::Lockstep => self.state.driver_time_ns,
        }
    }

    fn heartbeat_if_due(&mut self, wake: u64) {
        if wake >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = wake + (self.settings.heartbeat_period_s * 1e9) as u64;
            self.monitor.heartbeat();
        }
    }

    fn state_watchdog(&mut self, wake: u64) {
        let timeout_ns = (self.settings.robot_state_timeout_ms * 1e6) as u64;
        if !self.state_lost && wake.saturating_sub(self.state_rx_ns) > timeout_ns {
            self.state_lost = true;
            warn!(
                timeout_ms = self.settings.robot_state_timeout_ms,
                "robot/state lost"
            );
            self.abort(BrakeReason::RobotStateLost);
        }
    }

    fn goal_stream_watchdog(&mut self, wake: u64) {
        if self.running.is_some()
            && self.settings.brake_on_goal_stream_loss
            && wake >= self.next_goal_check_ns
        {
            self.next_goal_check_ns = wake + (self.settings.goal_stream_check_ms * 1e6) as u64;
            if !self.watch.alive() {
                warn!("no live goal publisher left");
                self.abort(BrakeReason::GoalStreamLost);
            }
        }
    }

    fn on_state(&mut self, subscriber: &Subscriber<RobotStateTopic>) {
        match subscriber.receive_latest() {
            Ok(Some(sample)) => {
                let Some(state) = sample.payload().first() else {
                    return;
                };
                self.state = *state;
                self.state_origin_ns = sample.header().message.origin_stamp_ns;
                self.state_rx_ns = now_ns();
                if self.state_lost {
                    self.state_lost = false;
                    self.resync_pending = true;
                    info!("robot/state is back");
                }
                if self.generator.is_none() {
                    self.initialise();
                }
            }
            Ok(None) => {}
            Err(ReceiveError::Invalid(e)) => {
                self.monitor.invalid_message(RobotStateTopic::NAME, &e);
            }
            Err(e) => warn!("robot/state: {e}"),
        }
    }

    fn initialise(&mut self) {
        let pose = wire::pose_from_state(&self.state);
        match MotionGenerator::new(self.config, &pose) {
            Ok(g) => {
                info!(
                    position = ?pose.position,
                    orientation = ?pose.orientation,
                    fingers = ?pose.fingers,
                    "initialised at the measured robot pose"
                );
                self.generator = Some(g);
                // Serve cycles from now on, not from t0.
                self.k_last = now_ns().saturating_sub(self.t0) / self.period_ns;
            }
            Err(e) => {
                if !self.init_error_logged {
                    self.init_error_logged = true;
                    error!(
                        "cannot start at the measured robot pose (retrying on every state): {e}"
                    );
                }
            }
        }
    }

    fn on_goals(&mut self, subscriber: &Subscriber<MotionGoalTopic>) {
        loop {
            match subscriber.receive() {
                Ok(Some(sample)) => self.on_goal(sample.header(), sample.payload()),
                Ok(None) => break,
                Err(ReceiveError::Invalid(e)) => {
                    self.monitor.invalid_message(MotionGoalTopic::NAME, &e);
                    self.report.goals_rejected += 1;
                    // The runtime drops invalid messages without their header: the goal id is
                    // unknown, reported as 0.
                    self.publish_status(0, WireState::Rejected, wire::reason_of_validation(&e), 0);
                }
                Err(e) => {
                    warn!("motion/goal: {e}");
                    break;
                }
            }
        }
    }

    fn reject(
        &mut self,
        id: u64,
        origin: u64,
        reason: MotionReason,
        detail: &dyn std::fmt::Display,
    ) {
        self.report.goals_rejected += 1;
        warn!(goal = id, ?reason, "goal rejected: {detail}");
        self.publish_status(id, WireState::Rejected, reason, origin);
    }

    fn on_goal(&mut self, header: &MotionGoalHeader, items: &[parta_schemas::Waypoint]) {
        let (id, origin) = (header.goal_id, header.message.origin_stamp_ns);
        let now = now_ns();
        if self.generator.is_none() {
            return self.reject(
                id,
                origin,
                MotionReason::RobotStateLost,
                &"no robot/state yet",
            );
        }
        if self.state_lost {
            return self.reject(
                id,
                origin,
                MotionReason::RobotStateLost,
                &"robot/state lost",
            );
        }
        if self.running.map(|(running, _)| running) == Some(id) {
            self.duplicates += 1;
            return;
        }
        // Lockstep: the driver stands still while a goal travels, so the wall time a goal took
        // to arrive says nothing about the scene; a wall-clock check here would make the
        // episode depend on the machine's load. Only dead peers are watched on the wall clock.
        let lockstep = self.settings.clock == Clock::Lockstep;
        if !lockstep && header.start_deadline_ns != 0 && now > header.start_deadline_ns {
            let late_ms = (now - header.start_deadline_ns) as f64 * 1e-6;
            self.reject(
                id,
                origin,
                MotionReason::Stale,
                &format_args!("{late_ms:.1} ms past its start deadline"),
            );
            self.abort(BrakeReason::GoalTooOld);
            return;
        }
        let n = items.len().min(MAX_WAYPOINTS);
        for (dst, src) in self.waypoints.iter_mut().zip(&items[..n]) {
            *dst = wire::waypoint_from_wire(src);
        }
        let now_s = self.secs(now);
        let goal = Goal {
            id,
            stamp: if lockstep {
                now_s
            } else {
                self.secs(header.message.publish_stamp_ns)
            },
            deadline: now_s + NO_DEADLINE_S,
            waypoints: &self.waypoints[..n],
        };
        let Some(generator) = &mut self.generator else {
            return;
        };
        match generator.set_goal(&goal, now_s) {
            Ok(()) => {
                self.report.goals_accepted += 1;
                if let Some((old, old_origin)) = self.running.replace((id, origin)) {
                    info!(goal = old, by = id, "goal preempted");
                    self.publish_status(old, WireState::Preempted, MotionReason::None, old_origin);
                }
                info!(goal = id, waypoints = n, "goal accepted");
                self.publish_status(id, WireState::Running, MotionReason::None, origin);
                self.next_status_ns = self.status_clock_ns(now) + self.status_period_ns();
                self.watch.rescan();
                self.next_goal_check_ns = now;
                self.lockstep.last_goal_id = id;
                if self.lockstep.frozen {
                    self.lockstep.frozen = false;
                    info!(
                        goal = id,
                        driver_time_ns = self.state.driver_time_ns,
                        "lockstep: goal accepted, resuming"
                    );
                }
            }
            Err(e) => {
                self.reject(id, origin, wire::reason_of_goal_error(&e), &e);
                if matches!(e, GoalError::TooOld { .. }) {
                    self.abort(BrakeReason::GoalTooOld);
                }
            }
        }
    }

    /// One wake of the lockstep loop: the newest state, then the goals, the wall-clock
    /// watchdogs, and the state served (or the sim frozen on it).
    fn lockstep_wake(
        &mut self,
        states: &Subscriber<RobotStateTopic>,
        goals: &Subscriber<MotionGoalTopic>,
    ) -> Result<(), NodeError> {
        self.lockstep_on_state(states);
        self.on_goals(goals);
        let wake = now_ns();
        self.lockstep_state_watchdog(wake);
        self.goal_stream_watchdog(wake);
        self.update_idle();
        if self.generator.is_some() && self.lockstep.pending && !self.lockstep.frozen {
            let t = self.state.driver_time_ns;
            let settle_ns = self.lockstep.settle_ns;
            if self
                .lockstep
                .idle_since_ns
                .is_some_and(|t_end| t >= t_end.saturating_add(settle_ns))
            {
                self.lockstep.frozen = true;
                info!(
                    driver_time_ns = t,
                    idle_since_ns = self.lockstep.idle_since_ns,
                    position = ?self.state.pose.position,
                    "lockstep: settled, freezing the driver until the next goal"
                );
                // The policy's cue that the scene is settled and stands still at `t`: its next
                // goal, or the frame it waits for, is then a function of driver time alone.
                let origin = self.state_origin_ns;
                self.publish_status(
                    self.lockstep.last_goal_id,
                    WireState::Idle,
                    MotionReason::None,
                    origin,
                );
            } else {
                self.lockstep_cycle(wake)?;
                self.update_idle();
            }
        }
        self.heartbeat_if_due(wake);
        Ok(())
    }

    /// Takes the newest `robot/state`; only one with a later driver time than the newest seen
    /// counts (the sim's idle heartbeat repeats its state).
    fn lockstep_on_state(&mut self, subscriber: &Subscriber<RobotStateTopic>) {
        let (state, origin) = match subscriber.receive_latest() {
            Ok(Some(sample)) => match sample.payload().first() {
                Some(state) => (*state, sample.header().message.origin_stamp_ns),
                None => return,
            },
            Ok(None) => return,
            Err(ReceiveError::Invalid(e)) => {
                self.monitor.invalid_message(RobotStateTopic::NAME, &e);
                return;
            }
            Err(e) => {
                warn!("robot/state: {e}");
                return;
            }
        };
        let t = state.driver_time_ns;
        let first = self.generator.is_none() && self.lockstep.served_ns.is_none();
        let newer = first || t > self.state.driver_time_ns;
        // A driver that restarted (its clock starts over) is only taken once the old one was
        // declared lost; before that an older time is a stale message.
        let restarted = self.state_lost && t < self.state.driver_time_ns;
        if !(newer || restarted) {
            return;
        }
        if restarted {
            info!(
                driver_time_ns = t,
                "lockstep: driver time went back, driver restarted"
            );
            self.lockstep.served_ns = None;
        }
        self.state = state;
        self.state_origin_ns = origin;
        self.state_rx_ns = now_ns();
        self.lockstep.pending = true;
        self.lockstep.awaiting_since_ns = None;
        if self.state_lost {
            self.state_lost = false;
            self.resync_pending = true;
            info!("robot/state is back");
        }
        if self.generator.is_none() {
            self.initialise();
        }
    }

    /// A setpoint went unanswered for `robot_state_timeout_ms`: the driver stopped stepping.
    fn lockstep_state_watchdog(&mut self, wake: u64) {
        let timeout_ns = (self.settings.robot_state_timeout_ms * 1e6) as u64;
        if let Some(sent) = self.lockstep.awaiting_since_ns
            && !self.state_lost
            && wake.saturating_sub(sent) > timeout_ns
        {
            self.state_lost = true;
            self.lockstep.awaiting_since_ns = None;
            warn!(
                timeout_ms = self.settings.robot_state_timeout_ms,
                "robot/state lost: the driver did not answer the last setpoint"
            );
            self.abort(BrakeReason::RobotStateLost);
        }
    }

    /// Tracks `T_end`: the driver time of the cycle the node became idle (no goal, at rest).
    fn update_idle(&mut self) {
        let idle = self.running.is_none() && self.generator.as_ref().is_some_and(at_rest);
        if !idle {
            self.lockstep.idle_since_ns = None;
        } else if self.lockstep.idle_since_ns.is_none() {
            self.lockstep.idle_since_ns = Some(self.state.driver_time_ns);
        }
    }

    /// Serves the newest state: one generator update, one setpoint.
    fn lockstep_cycle(&mut self, wake: u64) -> Result<(), NodeError> {
        let t = self.state.driver_time_ns;
        if let Some(previous) = self.lockstep.served_ns {
            // The sim steps only on this node's setpoints, so the state after a served one is
            // exactly one setpoint's worth of physics later.
            let measured_ns = t.saturating_sub(previous);
            let expected = self.period_ns as f64;
            if (measured_ns as f64 - expected).abs() > LOCKSTEP_PERIOD_TOLERANCE * expected {
                let measured_ms = measured_ns as f64 * 1e-6;
                let err = NodeError::LockstepPeriod {
                    control_rate_hz: self.settings.control_rate_hz,
                    measured_ms,
                    measured_hz: 1e3 / measured_ms,
                    expected_ms: expected * 1e-6,
                };
                error!(
                    control_rate_hz = self.settings.control_rate_hz,
                    measured_period_ms = measured_ms,
                    "{err}"
                );
                self.monitor
                    .missed(LOCKSTEP_SUBJECT, Duration::from_nanos(self.period_ns));
                return Err(err);
            }
        }
        self.lockstep.served_ns = Some(t);
        self.lockstep.pending = false;
        self.resync_if_pending();
        let Some(generator) = &mut self.generator else {
            return Ok(());
        };
        let input = CycleInput {
            // The goal stamps and deadlines the generator compares this with are wall times;
            // its motion advances by the cycle time per update whatever the clock says.
            now: (wake as i128 - self.t0 as i128) as f64 * 1e-9,
            contact: self.state.in_contact != 0,
        };
        let progress = generator.update(&input, &mut self.setpoint);
        self.report.cycles += 1;
        self.publish_setpoint(self.state_origin_ns);
        self.lockstep.awaiting_since_ns = Some(now_ns());
        self.end_cycle(&progress, t);
        self.compute
            .saturating_record(now_ns().saturating_sub(wake).max(1));
        Ok(())
    }

    fn finish(mut self) -> NodeReport {
        self.report.jitter = LatencySummary::of(&self.jitter);
        self.report.compute = LatencySummary::of(&self.compute);
        self.report
    }
}

/// Runs the node on `rt` until SIGINT/SIGTERM, or until `stop` is set (checked on every wake).
/// Returns what it did.
///
/// ```no_run
/// let rt = parta_runtime::Runtime::builder("trajectory").create()?;
/// let settings: parta_trajectory::node::TrajectorySettings = rt.settings()?;
/// let report = parta_trajectory::node::run(&rt, &settings, None)?;
/// println!("{report}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn run(
    rt: &Runtime,
    settings: &TrajectorySettings,
    stop: Option<&AtomicBool>,
) -> Result<NodeReport, NodeError> {
    let config = settings.motion_config()?;
    if settings.realtime_priority > 0 {
        enter_realtime(settings.realtime_priority);
    }
    // Realtime sleeps on the ticker and polls the queues once per cycle: no WaitSet on the
    // real-time path (iceoryx2's WaitSet allocates a Vec of triggered descriptors per wake).
    // Lockstep sleeps on the queues' listeners.
    let (goals, states) = match settings.clock {
        Clock::Realtime => (
            rt.subscriber::<MotionGoalTopic>().polling().create()?,
            rt.subscriber::<RobotStateTopic>()
                .queue_depth(1)
                .polling()
                .create()?,
        ),
        Clock::Lockstep => (
            rt.subscriber::<MotionGoalTopic>().create()?,
            rt.subscriber::<RobotStateTopic>().queue_depth(1).create()?,
        ),
    };
    let setpoints = rt.publisher::<RobotSetpointTopic>().create()?;
    let status = rt.publisher::<MotionStatusTopic>().create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let watch = GoalStreamWatch::open(rt)?;
    let period_ns = settings.period_ns();
    let t0 = now_ns();
    let mut core = Core {
        settings: *settings,
        config,
        setpoints,
        status,
        monitor,
        watch,
        generator: None,
        init_error_logged: false,
        setpoint: Setpoint::default(),
        waypoints: [Waypoint::default(); MAX_WAYPOINTS],
        t0,
        period_ns,
        k_last: 0,
        state: RobotState::default(),
        state_rx_ns: t0,
        state_lost: false,
        resync_pending: false,
        running: None,
        duplicates: 0,
        next_status_ns: 0,
        next_goal_check_ns: 0,
        next_heartbeat_ns: t0,
        jitter: histogram(),
        compute: histogram(),
        report: NodeReport::default(),
        send_error_logged: false,
        state_origin_ns: 0,
        lockstep: LockstepState {
            settle_ns: (settings.lockstep_settle_s * 1e9).round() as u64,
            ..LockstepState::default()
        },
    };
    info!(
        rate_hz = settings.control_rate_hz,
        clock = ?settings.clock,
        namespace = rt.namespace(),
        "trajectory: waiting for the first robot/state"
    );
    let stopped_by = match settings.clock {
        Clock::Realtime => run_realtime(&mut core, &states, &goals, stop)?,
        Clock::Lockstep => run_lockstep(&mut core, &states, &goals, stop)?,
    };
    let duplicates = core.duplicates;
    let report = core.finish();
    info!(stopped_by, duplicates, "trajectory stopping: {report}");
    Ok(report)
}

fn stop_requested(stop: Option<&AtomicBool>) -> bool {
    stop.is_some_and(|s| s.load(Ordering::Relaxed))
}

fn run_realtime(
    core: &mut Core,
    states: &Subscriber<RobotStateTopic>,
    goals: &Subscriber<MotionGoalTopic>,
    stop: Option<&AtomicBool>,
) -> Result<&'static str, NodeError> {
    // A timerfd on the `t0 + k · period` grid: WaitSet intervals have millisecond
    // granularity, which at 1 kHz means up to a period of jitter and merged ticks.
    let ticker = Ticker::starting_at(
        core.t0 + core.period_ns,
        Duration::from_nanos(core.period_ns),
    )?;
    Ok(loop {
        // The due times come from the grid; the expiration count only clears the readiness.
        ticker.wait();
        if parta_runtime::termination_requested() {
            break "termination request";
        }
        if stop_requested(stop) {
            break "stop flag";
        }
        // The cycle first, then what arrived: a goal or a state change takes effect from the
        // setpoint just published (the order the tests' limit checks were validated with).
        core.on_tick();
        core.on_state(states);
        core.on_goals(goals);
    })
}

fn run_lockstep(
    core: &mut Core,
    states: &Subscriber<RobotStateTopic>,
    goals: &Subscriber<MotionGoalTopic>,
    stop: Option<&AtomicBool>,
) -> Result<&'static str, NodeError> {
    let waitset = parta_runtime::waitset()?;
    let attach_err = |e| NodeError::WaitSet(format!("{e:?}"));
    let _on_state = waitset
        .attach_notification(states.listener())
        .map_err(attach_err)?;
    let _on_goal = waitset
        .attach_notification(goals.listener())
        .map_err(attach_err)?;
    // The watchdogs run on the wall clock, also while no message arrives.
    let s = &core.settings;
    let watchdog_ms = s
        .goal_stream_check_ms
        .min(s.robot_state_timeout_ms / 4.0)
        .min(s.heartbeat_period_s * 1e3);
    let timeout = Duration::from_secs_f64((watchdog_ms * 1e-3).max(1e-4));
    loop {
        // The callback only wakes the loop: the queues are drained below, which also consumes
        // the wake-ups.
        let result = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| NodeError::WaitSet(format!("{e:?}")))?;
        // `Interrupt` only cut the wait short (SIGCONT after a SIGSTOP): wait again.
        if result == WaitSetRunResult::TerminationRequest {
            return Ok("termination request");
        }
        if stop_requested(stop) {
            return Ok("stop flag");
        }
        core.lockstep_wake(states, goals)?;
    }
}

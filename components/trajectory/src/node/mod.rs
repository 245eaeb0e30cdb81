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
//! While a goal runs, every [`TrajectorySettings::goal_stream_check_ms`] the node asks the
//! runtime how many goal publishers are alive
//! ([`Subscriber::live_publishers`](parta_runtime::Subscriber::live_publishers): registered
//! publishers whose processes exist, so a SIGKILLed policy counts as gone at once, not when
//! someone cleans up its dead node). None left → brake. The check reads shared memory and makes
//! one `kill(pid, 0)` per publisher; it allocates only when the publisher set changed. The
//! stream counts as lost when *no* live goal publisher is left, not when the one that sent the
//! running goal is gone (the runtime does not say which publisher sent a message).
//!
//! ## Lockstep ([`GraphClock::Lockstep`])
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
use parta_runtime::kit::histogram;
use parta_runtime::{
    DeadlineMonitor, EventLoop, HealthReporter, LatencySummary, Publisher, ReceiveError, Runtime,
    RuntimeError, SendLatch, Subscriber, Ticker, Waited, now_ns,
};
use parta_schemas::topics::{
    MotionGoalTopic, MotionStatusTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{
    GraphClock, MotionGoalHeader, MotionReason, MotionState as WireState, MotionStatus,
    PlainHeader, RobotState, Topic,
};
use serde::{Deserialize, Serialize};
use tracing::{error, info, warn};

use crate::wire;
use crate::{
    BrakeReason, CycleInput, Goal, GoalError, MAX_WAYPOINTS, MotionGenerator, MotionState,
    Setpoint, TrajectoryConfig, Waypoint,
};

mod lockstep;
mod realtime;
mod settings;

pub use settings::{SettingsError, TrajectorySettings};

/// Subject of cycle-overrun reports on `health`.
pub const CYCLE_SUBJECT: &str = "trajectory/cycle";
/// Goals have no completion deadline on the wire; the core's is set this far ahead (s).
pub const NO_DEADLINE_S: f64 = 1e9;

/// Subject of lockstep period mismatches on `health`.
pub const LOCKSTEP_SUBJECT: &str = "trajectory/lockstep_period";
/// Largest relative difference between the driver's step per setpoint and the cycle time.
const LOCKSTEP_PERIOD_TOLERANCE: f64 = 0.01;

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Node, service or port setup failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The settings are invalid.
    #[error(transparent)]
    Settings(#[from] SettingsError),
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

/// Whether `generator` has come to rest: no motion planned and no brake running (what the
/// lockstep freeze waits for).
pub fn at_rest(generator: &MotionGenerator) -> bool {
    matches!(
        generator.progress().state,
        MotionState::Idle | MotionState::Done | MotionState::Stopped(_)
    )
}

/// Everything the callbacks mutate. Subscribers live outside (the WaitSet borrows them).
struct Core {
    settings: TrajectorySettings,
    config: TrajectoryConfig,
    setpoints: Publisher<RobotSetpointTopic>,
    status: Publisher<MotionStatusTopic>,
    monitor: DeadlineMonitor,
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
    /// The state is back after a loss and the generator still holds the pose from before it.
    resync_pending: bool,
    /// The pending resync was refused (a measured pose the generator cannot take).
    resync_refused: bool,
    /// The generator was re-synchronized and the stream still shows the old pose: the next
    /// cycle publishes the measured pose at rest without advancing, so a goal accepted in the
    /// wake the state came back in starts one cycle later and the jump never hides inside a
    /// motion's first setpoint (a driver, and the fault table, tell a resync by it).
    resynced_unpublished: bool,
    running: Option<(u64, u64)>,
    duplicates: u64,
    next_status_ns: u64,
    next_goal_check_ns: u64,
    next_heartbeat_ns: u64,
    jitter: Histogram<u64>,
    compute: Histogram<u64>,
    report: NodeReport,
    sends: SendLatch,
    /// What paces the cycles.
    clock: GraphClock,
    /// The control rate, Hz (see [`TrajectorySettings::control_rate_hz`]).
    control_rate_hz: f64,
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
            self.sends.failed(MotionStatusTopic::NAME, goal_id, &e);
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

    /// Resets the generator to the measured pose after a state loss, once it is at rest.
    fn resync_if_pending(&mut self) {
        let Some(generator) = &mut self.generator else {
            return;
        };
        if self.resync_pending && at_rest(generator) {
            match generator.reset(&wire::pose_from_state(&self.state)) {
                Ok(()) => {
                    self.resync_pending = false;
                    self.resync_refused = false;
                    self.resynced_unpublished = true;
                    info!("re-synchronized to the measured robot pose");
                }
                // Planning on from the old pose would hand the driver a jump: goals stay
                // refused and every new state is tried again. Logged once per streak.
                Err(e) if !self.resync_refused => {
                    self.resync_refused = true;
                    warn!(
                        "cannot re-synchronize to the measured pose: {e}; goals are refused until it can"
                    );
                }
                Err(_) => {}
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
            Ok(_) => {
                self.report.setpoints += 1;
                self.sends.sent();
            }
            Err(e) => self
                .sends
                .failed(RobotSetpointTopic::NAME, self.report.cycles, &e),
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
        match self.clock {
            GraphClock::Realtime => wall,
            GraphClock::Lockstep => self.state.driver_time_ns,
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

    fn goal_stream_watchdog(&mut self, wake: u64, goals: &Subscriber<MotionGoalTopic>) {
        if self.running.is_some()
            && self.settings.brake_on_goal_stream_loss
            && wake >= self.next_goal_check_ns
        {
            self.next_goal_check_ns = wake + (self.settings.goal_stream_check_ms * 1e6) as u64;
            if goals.live_publishers() == 0 {
                warn!("no live goal publisher left");
                self.abort(BrakeReason::GoalStreamLost);
            }
        }
    }

    /// Takes `state` as the newest measurement: one after a loss schedules the resync to the
    /// measured pose, the first one starts the generator there.
    fn accept_state(&mut self, state: RobotState, origin: u64) {
        self.state = state;
        self.state_origin_ns = origin;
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
        // Still at the pose from before a state loss: a plan from there could start far from
        // where the (possibly restarted) driver's robot now is.
        self.resync_if_pending();
        if self.resync_pending {
            return self.reject(
                id,
                origin,
                MotionReason::RobotStateLost,
                &"robot/state back, not yet re-synchronized to its pose",
            );
        }
        if self.running.map(|(running, _)| running) == Some(id) {
            self.duplicates += 1;
            return;
        }
        // Lockstep: the driver stands still while a goal travels, so the wall time a goal took
        // to arrive says nothing about the scene; a wall-clock check here would make the
        // episode depend on the machine's load. Only dead peers are watched on the wall clock.
        let lockstep = self.clock == GraphClock::Lockstep;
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

    fn finish(mut self) -> NodeReport {
        self.report.jitter = LatencySummary::of(&self.jitter);
        self.report.compute = LatencySummary::of(&self.compute);
        self.report.send_failures = self.sends.failures();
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
    let clock = rt.clock();
    let control_rate_hz = settings.control_rate_hz(clock)?;
    let config = settings.motion_config(clock)?;
    if settings.realtime_priority > 0 {
        realtime::enter_realtime(settings.realtime_priority);
    }
    // Realtime sleeps on the ticker and polls the queues once per cycle: no WaitSet on the
    // real-time path (iceoryx2's WaitSet allocates a Vec of triggered descriptors per wake).
    // Lockstep sleeps on the queues' listeners.
    let (goals, states) = match clock {
        GraphClock::Realtime => (
            rt.subscriber::<MotionGoalTopic>().polling().create()?,
            rt.subscriber::<RobotStateTopic>()
                .queue_depth(1)
                .polling()
                .create()?,
        ),
        GraphClock::Lockstep => (
            rt.subscriber::<MotionGoalTopic>().create()?,
            rt.subscriber::<RobotStateTopic>().queue_depth(1).create()?,
        ),
    };
    let setpoints = rt.publisher::<RobotSetpointTopic>().create()?;
    let status = rt.publisher::<MotionStatusTopic>().create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let period_ns = settings::period_ns(control_rate_hz);
    let t0 = now_ns();
    let mut core = Core {
        settings: *settings,
        config,
        setpoints,
        status,
        monitor,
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
        resync_refused: false,
        resynced_unpublished: false,
        running: None,
        duplicates: 0,
        next_status_ns: 0,
        next_goal_check_ns: 0,
        next_heartbeat_ns: t0,
        jitter: histogram(),
        compute: histogram(),
        report: NodeReport::default(),
        sends: SendLatch::default(),
        clock,
        control_rate_hz,
        state_origin_ns: 0,
        lockstep: LockstepState {
            settle_ns: (settings.lockstep_settle_s * 1e9).round() as u64,
            ..LockstepState::default()
        },
    };
    info!(
        rate_hz = control_rate_hz,
        clock = clock.as_str(),
        namespace = rt.namespace(),
        "trajectory: waiting for the first robot/state"
    );
    let stopped_by = match clock {
        GraphClock::Realtime => realtime::run(&mut core, &states, &goals, stop)?,
        GraphClock::Lockstep => lockstep::run(&mut core, &states, &goals, stop)?,
    };
    let duplicates = core.duplicates;
    let report = core.finish();
    info!(stopped_by, duplicates, "trajectory stopping: {report}");
    Ok(report)
}

fn stop_requested(stop: Option<&AtomicBool>) -> bool {
    stop.is_some_and(|s| s.load(Ordering::Relaxed))
}

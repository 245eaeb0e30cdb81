//! The `parta-policy` process: `perception/affordance`, `motion/status` and `robot/state` in,
//! `motion/goal` and `health` out; one episode, then exit.
//!
//! ## Loop
//! One thread, one WaitSet with the three subscribers' listeners. Every wake drains all three
//! queues (robot state: the newest is kept; statuses: queued in order; affordance: see below),
//! sends a heartbeat when due and checks the episode deadline. The episode is a sequence of
//! blocking stages, each waiting on that WaitSet with a timeout no longer than its deadline:
//!
//! 1. first `robot/state` (the driver is up); `T_end` = 0, the driver clock's start;
//! 2. **perception**: a valid `perception/affordance` message captured (driver time) at or
//!    after the scene came to rest, and newer than the last one used: in realtime at or after
//!    `T_end + settle_s`; in lockstep at or after the time the trajectory froze the driver
//!    (its `Idle` status after `T_end`; before the first motion, `settle_s`), i.e. the one
//!    frame of the frozen scene. Messages captured before `T_end` are skipped and counted,
//!    never copied; of several fresh ones the newest is used;
//! 3. progress of the tracked part ([`crate::progress`]) → success, or budget spent → failure;
//! 4. choice ([`crate::choice::next_candidate`]): the first candidate of
//!    [`crate::choice::rank`] not yet tried on this observation (with `informed_actions`
//!    bounded by its part's perceived articulation, [`crate::choice::informed`]) whose first
//!    goal can be planned (refused and unplannable ones are passed over without spending a
//!    step); nothing left → a failed step, back to 2 (lockstep: the episode ends, since a
//!    scene nobody moves never changes);
//! 5. **motion**: the step's goals ([`crate::geometry`]), each with a fresh id and
//!    `start_deadline_ns = now + goal_start_deadline_s`, each awaited until its terminal status;
//!    the terminal status's `driver_time_ns` becomes `T_end` (the newest `robot/state`'s when a
//!    trajectory leaves it 0). A pull's approach ends by contact (`Aborted`/`Contact`, the
//!    trajectory ends the goal there) or `Done`; the close-and-pull goal then waits for the
//!    gripper to be at rest (the trajectory refuses goals while it brakes) and starts from the
//!    measured position. Any other `Aborted`/`Rejected`/`Preempted` is a failed step, logged
//!    with its reason; after a failed interaction a release goal opens the fingers and backs off.
//!
//! ## Lockstep
//! Nothing the policy decides may depend on the wall clock, so that an episode is a function
//! of seed and weights on an idle and on a loaded machine: every goal after the first of a step
//! is sent only once the trajectory has reported the driver frozen after the previous one (the
//! trajectory's settle-and-freeze; see `parta-trajectory`), rest after a contact is that
//! report (never a speed read at some wall-clock moment), and the observation is the frame of
//! the frozen scene. A step that moved nothing (its goals rejected, none sent) leaves the scene
//! frozen where the observation saw it: the next step acts on the same observation, at its next
//! untried candidate, instead of waiting for a frame that will not come.
//!
//! ## Deadlines (wall clock, `CLOCK_MONOTONIC`)
//! `perception_deadline_s` per wait, `motion_deadline_s` per goal, `episode_deadline_s`
//! overall. A miss is counted, logged and published on `health` (subjects `policy/perception`,
//! `policy/motion`, `policy/episode`) through [`DeadlineMonitor`], then the configured
//! reaction ([`Reactor`]): `retry` waits again (perception) or holds and redoes the step
//! (motion), at most `max_retries` times in a row; `abort` (and the episode deadline, and
//! SIGINT/SIGTERM) ends the episode with a hold goal at the measured pose.

use std::collections::VecDeque;
use std::time::Duration;

use hdrhistogram::Histogram;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, HealthReporter, LatencySummary, Publisher, ReceiveError,
    Runtime, RuntimeError, Subscriber, WaitSet, WaitSetRunResult,
};
use parta_schemas::topics::{AffordanceTopic, MotionGoalTopic, MotionStatusTopic, RobotStateTopic};
use parta_schemas::{
    AffordanceHeader, MotionGoalHeader, MotionReason, MotionState, MotionStatus, PointAffordance,
    Primitive, RobotState, Topic,
};
use tracing::{debug, error, info, warn};

use crate::choice::next_candidate;
use crate::deadline::{Clock, Deadline, Decision, MonotonicClock, Reactor, Stage};
use crate::geometry::{self, Action, GoalKind, GoalPlan, Vec3};
use crate::opening;
use crate::progress::{Tracker, target_instance};
use crate::settings::{PolicySettings, SettingsError};
use crate::summary::{
    DeadlineMisses, EpisodeSummary, GoalCounts, Latencies, Outcome, PerceptionCounts, StepRecord,
    TrackedPart,
};

/// Why the node could not run an episode.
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
}

/// A usable perception result, copied out of shared memory.
#[derive(Debug, Clone)]
struct Observation {
    header: AffordanceHeader,
    points: Vec<PointAffordance>,
    received_ns: u64,
    /// How long the stage waited for it, ns (set when it is taken).
    waited_ns: u64,
}

impl Observation {
    fn driver_time_ns(&self) -> u64 {
        self.header.driver_time_ns
    }

    fn age_ns(&self) -> u64 {
        self.received_ns
            .saturating_sub(self.header.message.origin_stamp_ns)
    }
}

/// What ends an episode early.
#[derive(Debug)]
enum Interrupt {
    /// The episode deadline passed.
    EpisodeDeadline,
    /// SIGINT/SIGTERM.
    Terminated,
    /// A deadline reaction said abort.
    Abort(String),
    /// The WaitSet failed.
    Fatal(NodeError),
}

/// How one goal ended.
#[derive(Debug, Clone, Copy)]
enum GoalEnd {
    /// A terminal status arrived.
    Status(MotionStatus),
    /// The motion deadline passed first.
    DeadlineMissed,
}

/// How a step's motion ended.
enum StepEnd {
    Done,
    Failed(String),
    /// A goal missed its deadline (the reaction is the caller's).
    MotionDeadline,
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 600_000_000_000, 3).expect("constant histogram bounds are valid")
}

fn speed(v: &[f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

struct Ports<'a> {
    waitset: &'a WaitSet,
    affordance: &'a Subscriber<AffordanceTopic>,
    status: &'a Subscriber<MotionStatusTopic>,
    state: &'a Subscriber<RobotStateTopic>,
    goals: Publisher<MotionGoalTopic>,
    monitor: DeadlineMonitor,
}

struct Episode<'a> {
    s: &'a PolicySettings,
    io: Ports<'a>,
    clock: MonotonicClock,
    reactor: Reactor,
    episode_deadline: Deadline,
    episode_deadline_reported: bool,
    next_heartbeat_ns: u64,

    robot: Option<RobotState>,
    /// The gripper's pose at the first `robot/state` (where [`geometry::park`] goes).
    home: Option<parta_schemas::Pose>,
    robot_sequence: u64,
    first_driver_ns: Option<u64>,
    statuses: VecDeque<MotionStatus>,
    /// The newest perception result not yet used (copied out of shared memory), kept only if
    /// it could still be fresh: captured no earlier than `t_end_ns` at its arrival.
    latest: Option<Observation>,
    /// Lockstep: driver time of the newest freeze the trajectory reported (`Idle` status).
    frozen_at_ns: Option<u64>,
    t_end_ns: u64,
    last_used_driver_ns: Option<u64>,
    next_goal_id: u64,

    /// The acted doors and drawers (informed: each acted one; else the first only).
    trackers: Vec<Tracker>,
    progress: Option<f64>,
    records: Vec<StepRecord>,
    misses: DeadlineMisses,
    retries: u32,
    perception: PerceptionCounts,
    goals: GoalCounts,
    age: Histogram<u64>,
    wait: Histogram<u64>,
    motion: Histogram<u64>,
}

impl<'a> Episode<'a> {
    fn now(&self) -> u64 {
        self.clock.now_ns()
    }

    /// Waits once (at most `timeout`, at least 1 ms), then drains every queue.
    fn pump(&mut self, timeout: Duration) -> Result<(), Interrupt> {
        let now = self.now();
        let to_heartbeat = Duration::from_nanos(self.next_heartbeat_ns.saturating_sub(now));
        let timeout = timeout
            .min(to_heartbeat)
            .min(self.episode_deadline.remaining(&self.clock))
            .max(Duration::from_millis(1));
        let result = self
            .io
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| Interrupt::Fatal(NodeError::WaitSet(format!("{e:?}"))))?;
        if matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            return Err(Interrupt::Terminated);
        }
        self.drain();
        let now = self.now();
        if now >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now + (self.s.heartbeat_period_s * 1e9) as u64;
            self.io.monitor.heartbeat();
        }
        if self.episode_deadline.missed(&self.clock) {
            if !self.episode_deadline_reported {
                self.episode_deadline_reported = true;
                self.misses.episode += 1;
                self.io
                    .monitor
                    .missed(Stage::Episode.subject(), self.episode_deadline.limit);
            }
            return Err(Interrupt::EpisodeDeadline);
        }
        Ok(())
    }

    fn drain(&mut self) {
        loop {
            match self.io.state.receive() {
                Ok(Some(sample)) => {
                    if let Some(state) = sample.payload().first() {
                        self.first_driver_ns.get_or_insert(state.driver_time_ns);
                        self.robot = Some(*state);
                        self.robot_sequence += 1;
                    }
                }
                Ok(None) => break,
                Err(ReceiveError::Invalid(e)) => {
                    self.io.monitor.invalid_message(RobotStateTopic::NAME, &e)
                }
                Err(e) => {
                    error!("{e}");
                    break;
                }
            }
        }
        loop {
            match self.io.status.receive() {
                Ok(Some(sample)) => {
                    let Some(status) = sample.payload().first().copied() else {
                        continue;
                    };
                    if status.state == MotionState::Idle as u8 && status.driver_time_ns != 0 {
                        self.frozen_at_ns = self.frozen_at_ns.max(Some(status.driver_time_ns));
                    }
                    self.statuses.push_back(status);
                }
                Ok(None) => break,
                Err(ReceiveError::Invalid(e)) => {
                    self.io.monitor.invalid_message(MotionStatusTopic::NAME, &e)
                }
                Err(e) => {
                    error!("{e}");
                    break;
                }
            }
        }
        loop {
            match self.io.affordance.receive() {
                Ok(Some(sample)) => {
                    let header = *sample.header();
                    let newer = self
                        .last_used_driver_ns
                        .is_none_or(|used| header.driver_time_ns > used);
                    // Captured before the last motion's end: it can never be fresh, do not copy.
                    if header.driver_time_ns < self.t_end_ns || !newer {
                        self.perception.stale_skipped += 1;
                        debug!(
                            driver_time_ns = header.driver_time_ns,
                            t_end_ns = self.t_end_ns,
                            "skipping stale perception"
                        );
                        continue;
                    }
                    let observation = Observation {
                        header,
                        points: sample.payload().to_vec(),
                        received_ns: self.now(),
                        waited_ns: 0,
                    };
                    if let Some(old) = self.latest.replace(observation) {
                        let was_fresh = self
                            .fresh_from_ns()
                            .is_some_and(|from| old.driver_time_ns() >= from);
                        if was_fresh {
                            self.perception.superseded += 1;
                        } else {
                            self.perception.stale_skipped += 1;
                        }
                    }
                }
                Ok(None) => break,
                Err(ReceiveError::Invalid(e)) => {
                    self.perception.invalid += 1;
                    self.io.monitor.invalid_message(AffordanceTopic::NAME, &e);
                }
                Err(e) => {
                    error!("{e}");
                    break;
                }
            }
        }
    }

    fn wait_first_robot_state(&mut self) -> Result<(), Interrupt> {
        while self.robot.is_none() {
            self.pump(Duration::from_secs(1))?;
        }
        self.home = self.robot.map(|r| r.pose);
        // The episode starts at the driver's time 0, not at the first state this node saw: a
        // lockstep trajectory freezes the sim `settle` after time 0, so a policy that started
        // a few steps late would otherwise wait for a frame that never comes.
        self.t_end_ns = 0;
        info!(
            driver_time_ns = self.first_driver_ns.unwrap_or(0),
            "first robot/state"
        );
        Ok(())
    }

    /// The earliest driver time a usable observation may have been captured at, once known:
    /// `T_end + settle_s` in realtime and for the first observation (the lockstep trajectory
    /// settles as long as the policy does, so exactly one frame is that late); after a lockstep
    /// motion, the time the trajectory froze the driver at, reported after `T_end`.
    fn fresh_from_ns(&self) -> Option<u64> {
        if self.s.lockstep && self.last_used_driver_ns.is_some() {
            self.frozen_at_ns.filter(|&t| t >= self.t_end_ns)
        } else {
            Some(self.t_end_ns + (self.s.settle_s * 1e9) as u64)
        }
    }

    /// Waits for a usable observation: the newest one captured at or after
    /// [`Self::fresh_from_ns`]; `None` when the perception deadline passed (reported).
    fn wait_perception(&mut self) -> Result<Option<Observation>, Interrupt> {
        let limit = Duration::from_secs_f64(self.s.perception_deadline_s);
        let deadline = Deadline::start(Stage::Perception, limit, &self.clock);
        let result = loop {
            if let Some(fresh_from) = self.fresh_from_ns()
                && let Some(latest) = self.latest.take()
            {
                if latest.driver_time_ns() >= fresh_from {
                    break Ok(Some(latest));
                }
                self.perception.stale_skipped += 1;
            }
            if deadline.missed(&self.clock) {
                self.misses.perception += 1;
                self.io.monitor.missed(Stage::Perception.subject(), limit);
                break Ok(None);
            }
            if let Err(e) = self.pump(deadline.remaining(&self.clock)) {
                break Err(e);
            }
        };
        let mut result = result;
        if let Ok(Some(observation)) = &mut result {
            self.perception.used += 1;
            self.last_used_driver_ns = Some(observation.driver_time_ns());
            observation.waited_ns = self.now().saturating_sub(deadline.started_ns).max(1);
            self.wait.saturating_record(observation.waited_ns);
            self.age.saturating_record(observation.age_ns().max(1));
        }
        result
    }

    /// Lockstep: waits until the trajectory reports the driver frozen (an `Idle` status) at a
    /// driver time at or after `after_ns` and the `robot/state` of that time has arrived too,
    /// and returns that time; `None` when the deadline passed first. Only then does the scene
    /// stand still at a time that depends on the goal sequence alone, so the next goal (planned
    /// from the measured pose) or frame cannot depend on the machine's load. The state comes on
    /// another topic than the status: under load the status can be read first.
    fn wait_settled(&mut self, after_ns: u64, limit: Duration) -> Result<Option<u64>, Interrupt> {
        let deadline = Deadline::start(Stage::Motion, limit, &self.clock);
        loop {
            if let Some(frozen) = self.frozen_at_ns.filter(|&t| t >= after_ns)
                && self.robot.is_some_and(|r| r.driver_time_ns >= frozen)
            {
                return Ok(Some(frozen));
            }
            if deadline.missed(&self.clock) {
                return Ok(None);
            }
            self.pump(deadline.remaining(&self.clock))?;
        }
    }

    /// Sends a goal and waits for its terminal status or its deadline.
    fn run_goal(&mut self, plan: &GoalPlan, origin_ns: u64) -> Result<GoalEnd, Interrupt> {
        let limit = Duration::from_secs_f64(self.s.motion_deadline_s);
        // Lockstep: a goal sent while the last one's settle is still stepping the sim would
        // start at a cycle that depends on when it arrived.
        if self.s.lockstep && self.wait_settled(self.t_end_ns, limit)?.is_none() {
            self.misses.motion += 1;
            self.io.monitor.missed(Stage::Motion.subject(), limit);
            return Ok(GoalEnd::DeadlineMissed);
        }
        self.next_goal_id += 1;
        let goal_id = self.next_goal_id;
        let now = self.now();
        let header = MotionGoalHeader {
            goal_id,
            start_deadline_ns: now + (self.s.goal_start_deadline_s * 1e9) as u64,
            ..Default::default()
        };
        // Statuses of earlier goals are history by now.
        self.statuses.clear();
        match self
            .io
            .goals
            .publish_copy(header, &plan.waypoints, origin_ns)
        {
            Ok(0) => warn!(goal = goal_id, "goal sent, but no trajectory subscribes"),
            Ok(_) => {}
            Err(e) => error!(goal = goal_id, "goal not sent: {e}"),
        }
        self.goals.sent += 1;
        info!(
            goal = goal_id,
            kind = plan.kind.name(),
            waypoints = plan.waypoints.len(),
            "goal sent"
        );
        let deadline = Deadline::start(Stage::Motion, limit, &self.clock);
        loop {
            while let Some(status) = self.statuses.pop_front() {
                // An unparsable goal is rejected with id 0: it can only be ours.
                let ours = status.goal_id == goal_id
                    || (status.goal_id == 0 && status.state == MotionState::Rejected as u8);
                let terminal = matches!(
                    MotionState::try_from(status.state),
                    Ok(MotionState::Done
                        | MotionState::Rejected
                        | MotionState::Aborted
                        | MotionState::Preempted)
                );
                if ours && terminal {
                    self.motion
                        .saturating_record(self.now().saturating_sub(now).max(1));
                    self.t_end_ns = if status.driver_time_ns != 0 {
                        status.driver_time_ns
                    } else {
                        self.robot.map_or(self.t_end_ns, |r| r.driver_time_ns)
                    };
                    self.count(&status, plan.kind);
                    return Ok(GoalEnd::Status(status));
                }
            }
            if deadline.missed(&self.clock) {
                self.misses.motion += 1;
                self.io.monitor.missed(Stage::Motion.subject(), limit);
                // The motion may still be running: nothing older than now describes the scene.
                self.t_end_ns = self.robot.map_or(self.t_end_ns, |r| r.driver_time_ns);
                return Ok(GoalEnd::DeadlineMissed);
            }
            self.pump(deadline.remaining(&self.clock))?;
        }
    }

    fn count(&mut self, status: &MotionStatus, kind: GoalKind) {
        let state = MotionState::try_from(status.state);
        let reason = MotionReason::try_from(status.reason);
        match state {
            Ok(MotionState::Done) => self.goals.done += 1,
            Ok(MotionState::Aborted)
                if kind == GoalKind::Approach && reason == Ok(MotionReason::Contact) =>
            {
                self.goals.contact_stops += 1
            }
            Ok(MotionState::Aborted) => self.goals.aborted += 1,
            Ok(MotionState::Rejected) => self.goals.rejected += 1,
            Ok(MotionState::Preempted) => self.goals.preempted += 1,
            _ => {}
        }
    }

    /// Waits until the gripper is at rest after the last goal: in realtime a `robot/state`,
    /// newer than the last one seen, slower than `rest_speed` (linear and angular); in lockstep
    /// the trajectory's freeze after `t_end` (a gripper pressed against a handle may never read
    /// below `rest_speed`, and a speed read at a wall-clock moment would make the episode
    /// depend on the machine's load). `false` when the motion deadline passed first.
    fn wait_rest(&mut self) -> Result<bool, Interrupt> {
        let limit = Duration::from_secs_f64(self.s.motion_deadline_s);
        if self.s.lockstep {
            return Ok(self.wait_settled(self.t_end_ns, limit)?.is_some());
        }
        let deadline = Deadline::start(Stage::Motion, limit, &self.clock);
        let seen = self.robot_sequence;
        loop {
            if self.robot_sequence > seen
                && let Some(r) = self.robot
                && speed(&r.linear_velocity) < self.s.rest_speed
                && speed(&r.angular_velocity) < self.s.rest_speed
            {
                return Ok(true);
            }
            if deadline.missed(&self.clock) {
                return Ok(false);
            }
            self.pump(deadline.remaining(&self.clock))?;
        }
    }

    fn here(&self) -> Option<Vec3> {
        self.robot.map(|r| geometry::position(&r.pose))
    }

    fn describe(status: &MotionStatus) -> String {
        let state = MotionState::try_from(status.state)
            .map_or(format!("state {}", status.state), |s| format!("{s:?}"));
        let reason = MotionReason::try_from(status.reason)
            .map_or(format!("reason {}", status.reason), |r| format!("{r:?}"));
        format!("{state}/{reason}")
    }

    /// Runs the step's goals (see the module docs).
    fn execute(
        &mut self,
        action: &Action,
        origin_ns: u64,
        goals: &mut Vec<u64>,
    ) -> Result<StepEnd, Interrupt> {
        let first = match geometry::first_goal(action, self.s) {
            Ok(plan) => plan,
            Err(e) => return Ok(StepEnd::Failed(format!("unplannable: {e}"))),
        };
        let end = self.run_goal(&first, origin_ns)?;
        goals.push(self.next_goal_id);
        let status = match end {
            GoalEnd::DeadlineMissed => return Ok(StepEnd::MotionDeadline),
            GoalEnd::Status(status) => status,
        };
        let state = MotionState::try_from(status.state);
        let reason = MotionReason::try_from(status.reason);
        if action.primitive == Primitive::Push {
            return Ok(match state {
                Ok(MotionState::Done) => StepEnd::Done,
                _ => {
                    warn!(
                        goal = status.goal_id,
                        "push failed: {}",
                        Self::describe(&status)
                    );
                    self.recover(action, origin_ns, goals)?;
                    StepEnd::Failed(format!("push {}", Self::describe(&status)))
                }
            });
        }
        let contact = state == Ok(MotionState::Aborted) && reason == Ok(MotionReason::Contact);
        if !(state == Ok(MotionState::Done) || contact) {
            warn!(
                goal = status.goal_id,
                "approach failed: {}",
                Self::describe(&status)
            );
            return Ok(StepEnd::Failed(format!(
                "approach {}",
                Self::describe(&status)
            )));
        }
        // The interaction starts from the measured position: read it at rest. In lockstep
        // also after a `Done`, since the state a wall-clock moment happens to show while the
        // trajectory settles is not a function of the goal sequence.
        if (contact || self.s.lockstep) && !self.wait_rest()? {
            return Ok(StepEnd::Failed(
                "gripper not at rest after the approach".into(),
            ));
        }
        // The trajectory may still be braking from the contact: one more try after rest.
        for attempt in 0..2 {
            let Some(here) = self.here() else {
                return Ok(StepEnd::Failed("no robot/state".into()));
            };
            let plan = match geometry::pull_interaction(action, &here, self.s) {
                Ok(plan) => plan,
                Err(e) => return Ok(StepEnd::Failed(format!("unplannable: {e}"))),
            };
            let end = self.run_goal(&plan, origin_ns)?;
            goals.push(self.next_goal_id);
            let status = match end {
                GoalEnd::DeadlineMissed => return Ok(StepEnd::MotionDeadline),
                GoalEnd::Status(status) => status,
            };
            let state = MotionState::try_from(status.state);
            let braking = state == Ok(MotionState::Rejected)
                && MotionReason::try_from(status.reason) == Ok(MotionReason::Contact);
            if state == Ok(MotionState::Done) {
                return Ok(StepEnd::Done);
            }
            if braking && attempt == 0 && self.wait_rest()? {
                continue;
            }
            warn!(
                goal = status.goal_id,
                "pull failed: {}",
                Self::describe(&status)
            );
            self.recover(action, origin_ns, goals)?;
            return Ok(StepEnd::Failed(format!("pull {}", Self::describe(&status))));
        }
        Ok(StepEnd::Failed("pull refused while braking".into()))
    }

    /// Parks the gripper (best effort; [`geometry::park`]) after a step that moved it.
    fn park(
        &mut self,
        action: &Action,
        origin_ns: u64,
        goals: &mut Vec<u64>,
    ) -> Result<(), Interrupt> {
        let Some(home) = self.home else {
            return Ok(());
        };
        let s = self.s;
        self.run_from_rest(
            |here| geometry::park(action, here, &home, s),
            origin_ns,
            goals,
        )
    }

    /// Opens the fingers and backs off (best effort) after a failed interaction.
    fn recover(
        &mut self,
        action: &Action,
        origin_ns: u64,
        goals: &mut Vec<u64>,
    ) -> Result<(), Interrupt> {
        let s = self.s;
        self.run_from_rest(|here| geometry::release(action, here, s), origin_ns, goals)
    }

    /// Plans a goal from the gripper's position at rest (see `execute`) and runs it; a goal
    /// that cannot be planned or does not finish is only logged (release, park).
    fn run_from_rest(
        &mut self,
        plan: impl FnOnce(&Vec3) -> Result<GoalPlan, geometry::PlanError>,
        origin_ns: u64,
        goals: &mut Vec<u64>,
    ) -> Result<(), Interrupt> {
        self.wait_rest()?;
        let Some(here) = self.here() else {
            return Ok(());
        };
        let plan = match plan(&here) {
            Ok(plan) => plan,
            Err(e) => {
                warn!("best-effort goal not sent: {e}");
                return Ok(());
            }
        };
        let end = self.run_goal(&plan, origin_ns)?;
        goals.push(self.next_goal_id);
        if let GoalEnd::Status(status) = end
            && status.state != MotionState::Done as u8
        {
            warn!("{} failed: {}", plan.kind.name(), Self::describe(&status));
        }
        Ok(())
    }

    /// Sends a goal that holds the measured pose and waits briefly for it to end.
    fn hold(&mut self) {
        let Some(robot) = self.robot else {
            warn!("no robot/state: nothing to hold");
            return;
        };
        let plan = geometry::hold(&robot.pose, robot.finger_positions, self.s);
        self.next_goal_id += 1;
        let goal_id = self.next_goal_id;
        let now = self.now();
        let header = MotionGoalHeader {
            goal_id,
            start_deadline_ns: now + (self.s.goal_start_deadline_s * 1e9) as u64,
            ..Default::default()
        };
        self.statuses.clear();
        if let Err(e) = self.io.goals.publish_copy(header, &plan.waypoints, now) {
            error!("hold goal not sent: {e}");
            return;
        }
        self.goals.sent += 1;
        info!(goal = goal_id, position = ?robot.pose.position, "hold goal sent");
        let deadline = Deadline::start(
            Stage::Motion,
            Duration::from_secs_f64(self.s.hold_timeout_s),
            &self.clock,
        );
        // Best effort: a terminated process or a missing trajectory must not keep us here.
        while !deadline.missed(&self.clock) {
            while let Some(status) = self.statuses.pop_front() {
                if status.goal_id == goal_id && status.state != MotionState::Running as u8 {
                    self.count(&status, GoalKind::Hold);
                    info!("hold goal ended: {}", Self::describe(&status));
                    return;
                }
            }
            let timeout = deadline
                .remaining(&self.clock)
                .max(Duration::from_millis(1));
            match self
                .io
                .waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            {
                Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) | Err(_) => {
                    return;
                }
                Ok(_) => self.drain(),
            }
        }
        warn!(goal = goal_id, "no terminal status for the hold goal");
    }
}

/// Perceived progress a step must add for its point not to be avoided afterwards.
const MIN_PROGRESS_GAIN: f64 = 0.02;

/// Most doors and drawers tracked at once in one episode.
const MAX_TRACKED_PARTS: usize = 8;

/// One episode's result and counters, turned into the summary.
struct Ending {
    outcome: Outcome,
    reason: String,
}

fn run_episode(ep: &mut Episode<'_>) -> Ending {
    let interrupted = |ep: &mut Episode<'_>, i: Interrupt| -> Ending {
        let reason = match i {
            Interrupt::EpisodeDeadline => {
                format!("episode deadline of {} s missed", ep.s.episode_deadline_s)
            }
            Interrupt::Terminated => "termination requested".to_owned(),
            Interrupt::Abort(reason) => reason,
            Interrupt::Fatal(e) => format!("fatal: {e}"),
        };
        warn!("aborting the episode: {reason}");
        ep.hold();
        Ending {
            outcome: Outcome::Aborted,
            reason,
        }
    };
    if let Err(i) = ep.wait_first_robot_state() {
        return interrupted(ep, i);
    }
    let mut steps_spent = 0u32;
    // The observation the last step acted on, and the points of it already tried.
    let mut current: Option<Observation> = None;
    let mut tried: Vec<u32> = Vec::new();
    // Where steps acted without the perceived progress growing (informed: not acted on again).
    let mut no_progress_points: Vec<Vec3> = Vec::new();
    let mut progress_before_step: Option<f64> = None;
    let mut last_acted: Option<Vec3> = None;
    loop {
        // Lockstep: a step that moved nothing (its goals rejected, or none sent) leaves the
        // scene frozen as the observation saw it and no new frame will come, so the same
        // observation is acted on again at its next untried candidate.
        let unchanged = ep.s.lockstep
            && current
                .as_ref()
                .is_some_and(|o| ep.t_end_ns <= o.driver_time_ns());
        if !unchanged {
            let observation = match ep.wait_perception() {
                Err(i) => return interrupted(ep, i),
                Ok(Some(observation)) => {
                    ep.reactor.completed();
                    observation
                }
                Ok(None) => match ep.reactor.missed(Stage::Perception) {
                    Decision::Retry(n) => {
                        ep.retries += 1;
                        warn!(retry = n, "no usable perception in time: waiting again");
                        continue;
                    }
                    Decision::Abort => {
                        let reason = format!(
                            "perception deadline ({} s) missed {} times in a row",
                            ep.s.perception_deadline_s,
                            ep.reactor.retries_in_a_row() + 1
                        );
                        return interrupted(ep, Interrupt::Abort(reason));
                    }
                },
            };
            if ep.s.lockstep {
                // Lockstep only ever uses the frame of a frozen scene.
                ep.frozen_at_ns = ep.frozen_at_ns.max(Some(observation.driver_time_ns()));
            }
            let mut seen = false;
            for (k, tracker) in ep.trackers.iter_mut().enumerate() {
                if tracker
                    .update(&observation.header, &observation.points)
                    .is_some()
                {
                    seen = true;
                } else {
                    warn!(
                        tracker = k,
                        "tracked part not re-identified in this observation"
                    );
                }
            }
            if seen {
                // The furthest-open tracked part; one not seen this time keeps its last reading.
                if let Some(progress) = ep
                    .trackers
                    .iter()
                    .filter_map(|t| t.last_progress)
                    .reduce(f64::max)
                {
                    ep.progress = Some(progress);
                    if let Some(last) = ep.records.last_mut() {
                        last.progress_after = Some(progress);
                    }
                    info!(progress, "perceived progress");
                }
            }
            if ep.progress.is_some_and(|p| p >= ep.s.target_open_fraction) {
                return Ending {
                    outcome: Outcome::Success,
                    reason: format!(
                        "perceived progress {:.3} reached {:.3}",
                        ep.progress.unwrap_or_default(),
                        ep.s.target_open_fraction
                    ),
                };
            }
            if let Some(point) = last_acted.take() {
                let gained = ep.progress.unwrap_or(0.0) - progress_before_step.unwrap_or(0.0);
                if gained < MIN_PROGRESS_GAIN {
                    no_progress_points.push(point);
                }
            }
            current = Some(observation);
            tried.clear();
        }
        let Some(observation) = current.as_ref() else {
            continue;
        };
        if steps_spent >= ep.s.step_budget {
            return Ending {
                outcome: Outcome::Failed,
                reason: format!(
                    "step budget of {} spent at progress {:?}",
                    ep.s.step_budget, ep.progress
                ),
            };
        }
        steps_spent += 1;
        let mut record = StepRecord {
            index: steps_spent,
            instance: None,
            class: None,
            primitive: None,
            point_index: None,
            point: None,
            score: None,
            result: String::new(),
            progress_after: None,
            observation_driver_time_ns: observation.driver_time_ns(),
            perception_age_ms: observation.age_ns() as f64 * 1e-6,
            perception_wait_ms: observation.waited_ns as f64 * 1e-6,
            motion_ms: 0.0,
            goals: Vec::new(),
        };
        let choice = match next_candidate(
            ep.s,
            &observation.header,
            &observation.points,
            &mut tried,
            &no_progress_points,
        ) {
            Ok(choice) => choice,
            Err(reason) => {
                ep.perception.nothing_actionable += 1;
                warn!(step = steps_spent, "failed step: {reason}");
                record.result = reason.clone();
                ep.records.push(record);
                if ep.s.lockstep {
                    // Nothing moved, so nothing will change: waiting would only end in a
                    // perception deadline.
                    return Ending {
                        outcome: Outcome::Failed,
                        reason: format!(
                            "{reason}; the lockstep scene stands still, nothing is left to try"
                        ),
                    };
                }
                continue;
            }
        };
        let (h, p) = (&observation.header, &observation.points);
        if (ep.trackers.is_empty() || ep.s.informed_actions)
            && ep.trackers.len() < MAX_TRACKED_PARTS
            && let Some(target) = target_instance(h, p, choice.instance)
            && !ep
                .trackers
                .iter()
                .any(|t| t.reidentify(h, p) == Some(target))
        {
            let hinge =
                ep.s.informed_actions
                    .then(|| opening::estimate(h, p, target, &choice.action.point))
                    .flatten()
                    .and_then(|o| o.hinge);
            let tracker = Tracker::start(
                h,
                p,
                target,
                ep.s.hinge_range_rad,
                ep.s.slider_range_m,
                ep.s.reid_gate_m,
                hinge,
            );
            if let Some(tracker) = tracker {
                ep.trackers.push(tracker);
                ep.progress.get_or_insert(0.0);
            }
        }
        let a = choice.action;
        last_acted = Some(a.point);
        progress_before_step = ep.progress;
        record.instance = Some(choice.instance);
        record.class = Some(choice.class);
        record.primitive = Some(a.primitive);
        record.point_index = Some(choice.point_index);
        record.point = Some([a.point.x, a.point.y, a.point.z]);
        record.score = Some(choice.score);
        info!(
            step = steps_spent,
            instance = choice.instance,
            class = choice.class.gapartnet_name(),
            primitive = a.primitive.name(),
            point = choice.point_index,
            score = choice.score,
            "acting"
        );
        let motion_start = ep.now();
        let mut goals = Vec::new();
        let origin_ns = observation.header.message.origin_stamp_ns;
        let mut end = ep.execute(&a, origin_ns, &mut goals);
        if ep.s.park_between_steps
            && !goals.is_empty()
            && matches!(end, Ok(StepEnd::Done | StepEnd::Failed(_)))
            && let Err(i) = ep.park(&a, origin_ns, &mut goals)
        {
            end = Err(i);
        }
        record.goals = goals;
        record.motion_ms = ep.now().saturating_sub(motion_start) as f64 * 1e-6;
        let end = match end {
            Ok(end) => end,
            Err(i) => {
                record.result = "interrupted".into();
                ep.records.push(record);
                return interrupted(ep, i);
            }
        };
        match end {
            StepEnd::Done => {
                ep.reactor.completed();
                record.result = "done".into();
                ep.records.push(record);
            }
            StepEnd::Failed(reason) => {
                warn!(step = steps_spent, "failed step: {reason}");
                record.result = reason;
                ep.records.push(record);
            }
            StepEnd::MotionDeadline => {
                record.result = "motion deadline missed".into();
                ep.records.push(record);
                match ep.reactor.missed(Stage::Motion) {
                    Decision::Retry(n) => {
                        ep.retries += 1;
                        warn!(
                            retry = n,
                            "motion deadline missed: holding, redoing the step"
                        );
                        ep.hold();
                        // A redone step does not spend the budget again.
                        steps_spent -= 1;
                    }
                    Decision::Abort => {
                        let reason =
                            format!("motion deadline ({} s) missed", ep.s.motion_deadline_s);
                        return interrupted(ep, Interrupt::Abort(reason));
                    }
                }
            }
        }
    }
}

/// Runs one episode on `rt` and returns its summary (also logged, printed on stdout and
/// written to `summary_file` if set). Returns early only when setup fails.
pub fn run(rt: &Runtime, settings: &PolicySettings) -> Result<EpisodeSummary, NodeError> {
    settings.validate()?;
    let affordance = rt.subscriber::<AffordanceTopic>().create()?;
    let status = rt.subscriber::<MotionStatusTopic>().create()?;
    let state = rt.subscriber::<RobotStateTopic>().create()?;
    let goals = rt.publisher::<MotionGoalTopic>().create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let ws_err = |e: &dyn std::fmt::Debug| NodeError::WaitSet(format!("{e:?}"));
    let waitset = parta_runtime::waitset()?;
    let _guards = [
        waitset
            .attach_notification(affordance.listener())
            .map_err(|e| ws_err(&e))?,
        waitset
            .attach_notification(status.listener())
            .map_err(|e| ws_err(&e))?,
        waitset
            .attach_notification(state.listener())
            .map_err(|e| ws_err(&e))?,
    ];
    let clock = MonotonicClock;
    let started_ns = clock.now_ns();
    let mut ep = Episode {
        s: settings,
        io: Ports {
            waitset: &waitset,
            affordance: &affordance,
            status: &status,
            state: &state,
            goals,
            monitor,
        },
        clock,
        reactor: Reactor::new(
            settings.perception_deadline_reaction,
            settings.motion_deadline_reaction,
            settings.max_retries,
        ),
        episode_deadline: Deadline::start(
            Stage::Episode,
            Duration::from_secs_f64(settings.episode_deadline_s),
            &clock,
        ),
        episode_deadline_reported: false,
        next_heartbeat_ns: started_ns,
        robot: None,
        home: None,
        robot_sequence: 0,
        first_driver_ns: None,
        statuses: VecDeque::new(),
        latest: None,
        frozen_at_ns: None,
        t_end_ns: 0,
        last_used_driver_ns: None,
        next_goal_id: started_ns,
        trackers: Vec::new(),
        progress: None,
        records: Vec::new(),
        misses: DeadlineMisses::default(),
        retries: 0,
        perception: PerceptionCounts::default(),
        goals: GoalCounts::default(),
        age: histogram(),
        wait: histogram(),
        motion: histogram(),
    };
    info!(
        namespace = rt.namespace(),
        step_budget = settings.step_budget,
        target = settings.target_open_fraction,
        "policy: episode starts, waiting for robot/state"
    );
    let ending = run_episode(&mut ep);
    let (aff, st, rs) = (affordance.stats(), status.stats(), state.stats());
    ep.perception.invalid = ep.perception.invalid.max(aff.invalid);
    // Lockstep episodes start at driver time 0 (the trajectory steps the sim from there), not
    // at whichever state this process happened to see first.
    let episode_start_ns = if settings.lockstep {
        Some(0)
    } else {
        ep.first_driver_ns
    };
    let driver_time_s = match (episode_start_ns, ep.robot) {
        (Some(first), Some(last)) => last.driver_time_ns.saturating_sub(first) as f64 * 1e-9,
        _ => 0.0,
    };
    let failed_steps = ep.records.iter().filter(|r| r.result != "done").count() as u32;
    let summary = EpisodeSummary {
        outcome: ending.outcome,
        success: ending.outcome == Outcome::Success,
        aborted: ending.outcome == Outcome::Aborted,
        reason: ending.reason,
        progress: ep.progress,
        target_open_fraction: settings.target_open_fraction,
        tracked: ep
            .trackers
            .iter()
            .max_by(|a, b| {
                a.last_progress
                    .unwrap_or(0.0)
                    .total_cmp(&b.last_progress.unwrap_or(0.0))
            })
            .map(|t| TrackedPart {
                class: t.class,
                articulation: t.articulation,
            }),
        steps: ep.records.len() as u32,
        failed_steps,
        step_records: std::mem::take(&mut ep.records),
        wall_time_s: clock.now_ns().saturating_sub(started_ns) as f64 * 1e-9,
        driver_time_s,
        deadline_misses: ep.misses,
        retries: ep.retries,
        perception: ep.perception,
        goals: ep.goals,
        latency: Latencies {
            perception_age: LatencySummary::of(&ep.age),
            perception_wait: LatencySummary::of(&ep.wait),
            motion: LatencySummary::of(&ep.motion),
            affordance_hop: aff.hop,
            affordance_end_to_end: aff.end_to_end,
            status_hop: st.hop,
            status_end_to_end: st.end_to_end,
            robot_state_hop: rs.hop,
        },
    };
    report(&summary, settings);
    Ok(summary)
}

fn report(summary: &EpisodeSummary, settings: &PolicySettings) {
    let text = summary.to_string();
    info!("episode summary\n{text}");
    println!("{text}");
    if !settings.summary_file.is_empty() {
        let path = std::path::Path::new(&settings.summary_file);
        match summary.write_json(path) {
            Ok(()) => info!(path = %path.display(), "summary written"),
            Err(e) => error!(path = %path.display(), "summary not written: {e}"),
        }
    }
}

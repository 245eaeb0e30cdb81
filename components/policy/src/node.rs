//! The `parta-policy` process: `perception/affordance`, `motion/status` and `robot/state` in,
//! `motion/goal` and `health` out; one episode, then exit. The step loop itself is
//! [`crate::episode::run`]; this module is its [`crate::episode::Link`] over iceoryx2 (the
//! waits, the freshness rules and the deadlines below).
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
use parta_runtime::kit::histogram;
use parta_runtime::{
    DeadlineMonitor, EventLoop, HealthReporter, LatencySummary, Publisher, Runtime, RuntimeError,
    Subscriber, Waited,
};
use parta_schemas::topics::{AffordanceTopic, MotionGoalTopic, MotionStatusTopic, RobotStateTopic};
use parta_schemas::{GraphClock, MotionGoalHeader, MotionState, MotionStatus, RobotState};
use tracing::{debug, error, info, warn};

use crate::deadline::{Clock, Deadline, MonotonicClock, Stage};
use crate::episode::{self, GoalEnd, Interrupt, Link, Observation};
use crate::geometry::{self, GoalKind, GoalPlan};
use crate::settings::{PolicySettings, SettingsError};
use crate::summary::{
    DeadlineMisses, EpisodeSummary, GoalCounts, Latencies, Outcome, PerceptionCounts,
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
}

fn speed(v: &[f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

struct Ports<'a> {
    events: &'a EventLoop,
    affordance: &'a Subscriber<AffordanceTopic>,
    status: &'a Subscriber<MotionStatusTopic>,
    state: &'a Subscriber<RobotStateTopic>,
    goals: Publisher<MotionGoalTopic>,
    monitor: DeadlineMonitor,
}

/// The episode's [`Link`] over iceoryx2: the ports, what arrived on them, the deadlines and
/// the counters that go into the summary.
struct Episode<'a> {
    s: &'a PolicySettings,
    io: Ports<'a>,
    clock: MonotonicClock,
    episode_deadline: Deadline,
    episode_deadline_reported: bool,
    next_heartbeat_ns: u64,

    robot: Option<RobotState>,
    robot_sequence: u64,
    /// Driver times (before, after) of the first `robot/state` that went back in time.
    driver_restarted: Option<(u64, u64)>,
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

    misses: DeadlineMisses,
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
        // A signal that only cut the wait short (SIGCONT after a SIGSTOP) is no reason to end
        // the episode; SIGINT/SIGTERM are.
        let waited = self
            .io
            .events
            .wait_once(timeout)
            .map_err(|e| Interrupt::Fatal(e.to_string()))?;
        if waited == Waited::TerminationRequest {
            return Err(Interrupt::Terminated);
        }
        self.drain();
        if let Some((before, after)) = self.driver_restarted {
            // A driver that restarted (the sim: a fresh scene) is not the world the episode
            // observed and moved; nothing learned about it holds any more.
            return Err(Interrupt::Abort(format!(
                "the driver restarted mid-episode (driver time went back from {:.3} s to {:.3} s)",
                before as f64 * 1e-9,
                after as f64 * 1e-9
            )));
        }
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
        while let Some(sample) = self.io.state.next_valid(&mut self.io.monitor) {
            if let Some(state) = sample.payload().first() {
                if let Some(previous) = &self.robot
                    && state.driver_time_ns < previous.driver_time_ns
                {
                    self.driver_restarted
                        .get_or_insert((previous.driver_time_ns, state.driver_time_ns));
                }
                self.first_driver_ns.get_or_insert(state.driver_time_ns);
                self.robot = Some(*state);
                self.robot_sequence += 1;
            }
        }
        while let Some(sample) = self.io.status.next_valid(&mut self.io.monitor) {
            let Some(status) = sample.payload().first().copied() else {
                continue;
            };
            if status.state == MotionState::Idle as u8 && status.driver_time_ns != 0 {
                self.frozen_at_ns = self.frozen_at_ns.max(Some(status.driver_time_ns));
            }
            self.statuses.push_back(status);
        }
        while let Some(sample) = self.io.affordance.next_valid(&mut self.io.monitor) {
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
    }

    fn wait_first_robot_state(&mut self) -> Result<(), Interrupt> {
        while self.robot.is_none() {
            self.pump(Duration::from_secs(1))?;
        }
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
        match MotionState::try_from(status.state) {
            Ok(MotionState::Done) => self.goals.done += 1,
            Ok(MotionState::Aborted) if episode::contact_stop(status, kind) => {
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
                    info!("hold goal ended: {}", episode::describe(&status));
                    return;
                }
            }
            let timeout = deadline
                .remaining(&self.clock)
                .max(Duration::from_millis(1));
            match self.io.events.wait_once(timeout) {
                Ok(Waited::TerminationRequest) | Err(_) => return,
                Ok(Waited::Woke) => self.drain(),
            }
        }
        warn!(goal = goal_id, "no terminal status for the hold goal");
    }
}

impl Link for Episode<'_> {
    fn start(&mut self) -> Result<(), Interrupt> {
        self.wait_first_robot_state()
    }

    fn observe(&mut self) -> Result<Option<Observation>, Interrupt> {
        let observation = self.wait_perception()?;
        if self.s.lockstep
            && let Some(o) = &observation
        {
            // Lockstep only ever uses the frame of a frozen scene.
            self.frozen_at_ns = self.frozen_at_ns.max(Some(o.driver_time_ns()));
        }
        Ok(observation)
    }

    fn run_goal(&mut self, plan: &GoalPlan, origin_ns: u64) -> Result<(u64, GoalEnd), Interrupt> {
        let end = Episode::run_goal(self, plan, origin_ns)?;
        Ok((self.next_goal_id, end))
    }

    fn wait_rest(&mut self) -> Result<bool, Interrupt> {
        Episode::wait_rest(self)
    }

    fn robot(&self) -> Option<RobotState> {
        self.robot
    }

    fn motion_end_ns(&self) -> u64 {
        self.t_end_ns
    }

    fn hold(&mut self) {
        Episode::hold(self)
    }

    fn now_ns(&self) -> u64 {
        self.now()
    }
}

/// Runs one episode on `rt` and returns its summary (also logged, printed on stdout and
/// written to `summary_file` if set). Returns early only when setup fails.
pub fn run(rt: &Runtime, settings: &PolicySettings) -> Result<EpisodeSummary, NodeError> {
    settings.validate()?;
    let settings = &PolicySettings {
        lockstep: rt.clock() == GraphClock::Lockstep,
        ..settings.clone()
    };
    let affordance = rt.subscriber::<AffordanceTopic>().create()?;
    let status = rt.subscriber::<MotionStatusTopic>().create()?;
    let state = rt.subscriber::<RobotStateTopic>().create()?;
    let goals = rt.publisher::<MotionGoalTopic>().create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    // Every wake drains every queue (`pump`), so which attachment fired does not matter.
    let events = EventLoop::new()?;
    let _wakes = [
        events.on_message(&affordance)?,
        events.on_message(&status)?,
        events.on_message(&state)?,
    ];
    let clock = MonotonicClock;
    let started_ns = clock.now_ns();
    let mut ep = Episode {
        s: settings,
        io: Ports {
            events: &events,
            affordance: &affordance,
            status: &status,
            state: &state,
            goals,
            monitor,
        },
        clock,
        episode_deadline: Deadline::start(
            Stage::Episode,
            Duration::from_secs_f64(settings.episode_deadline_s),
            &clock,
        ),
        episode_deadline_reported: false,
        next_heartbeat_ns: started_ns,
        robot: None,
        robot_sequence: 0,
        driver_restarted: None,
        first_driver_ns: None,
        statuses: VecDeque::new(),
        latest: None,
        frozen_at_ns: None,
        t_end_ns: 0,
        last_used_driver_ns: None,
        next_goal_id: started_ns,
        misses: DeadlineMisses::default(),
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
    let mut ending = episode::run(&mut ep, settings);
    ep.perception.nothing_actionable += ending.nothing_actionable;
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
    let failed_steps = ending.records.iter().filter(|r| r.result != "done").count() as u32;
    let summary = EpisodeSummary {
        outcome: ending.outcome,
        success: ending.outcome == Outcome::Success,
        aborted: ending.outcome == Outcome::Aborted,
        reason: ending.reason,
        progress: ending.progress,
        target_open_fraction: settings.target_open_fraction,
        tracked: ending.tracked,
        steps: ending.records.len() as u32,
        failed_steps,
        step_records: std::mem::take(&mut ending.records),
        wall_time_s: clock.now_ns().saturating_sub(started_ns) as f64 * 1e-9,
        driver_time_s,
        deadline_misses: ep.misses,
        retries: ending.retries,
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

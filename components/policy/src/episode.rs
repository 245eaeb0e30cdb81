//! One episode of the policy over any [`Link`]: the step loop the `parta-policy` process runs
//! over iceoryx2 ([`crate::node`]) and `parta eval` runs in one process, so both decide alike.
//!
//! The loop: wait for an observation ([`Link::observe`]); update the tracked parts' progress
//! ([`crate::progress`]) → success, or budget spent → failure; choose the next candidate
//! ([`crate::choice::next_candidate`]); run the step's goals ([`execute`]); repeat. A link that
//! runs the lockstep clock ([`PolicySettings::lockstep`]) freezes the scene after each motion,
//! so a step that moved nothing leaves the same scene: the next step acts on the same
//! observation at its next untried candidate instead of waiting for a frame that will not
//! come.

use parta_schemas::{
    AffordanceHeader, MotionReason, MotionState, MotionStatus, PointAffordance, Pose, Primitive,
    RobotState,
};
use tracing::{debug, info, warn};

use crate::choice::next_candidate;
use crate::deadline::{Decision, Reactor, Stage};
use crate::geometry::{self, Action, GoalKind, GoalPlan, PlanError, Vec3};
use crate::opening;
use crate::progress::{Tracker, target_instance};
use crate::settings::PolicySettings;
use crate::summary::{Outcome, StepRecord, TrackedPart};

/// A usable perception result, copied out of its message.
#[derive(Debug, Clone)]
pub struct Observation {
    /// The message header.
    pub header: AffordanceHeader,
    /// Its points.
    pub points: Vec<PointAffordance>,
    /// When it was received (the link's clock, ns).
    pub received_ns: u64,
    /// How long the wait for it took, ns.
    pub waited_ns: u64,
}

impl Observation {
    /// Driver time of the frame it was computed from.
    pub fn driver_time_ns(&self) -> u64 {
        self.header.driver_time_ns
    }

    /// Receive time − origin stamp, ns.
    pub fn age_ns(&self) -> u64 {
        self.received_ns
            .saturating_sub(self.header.message.origin_stamp_ns)
    }
}

/// What ends an episode early.
#[derive(Debug)]
pub enum Interrupt {
    /// The episode deadline passed.
    EpisodeDeadline,
    /// SIGINT/SIGTERM.
    Terminated,
    /// A deadline reaction said abort.
    Abort(String),
    /// The link failed.
    Fatal(String),
}

/// How one goal ended.
#[derive(Debug, Clone, Copy)]
pub enum GoalEnd {
    /// A terminal status arrived.
    Status(MotionStatus),
    /// The motion deadline passed first (counted and reported by the link).
    DeadlineMissed,
}

/// The robot, the perception and the clocks as one episode sees them.
pub trait Link {
    /// Waits for the first robot state; the episode's driver time starts at 0.
    fn start(&mut self) -> Result<(), Interrupt>;
    /// Waits for a usable observation: newer than the last one used and captured after the
    /// scene came to rest. `None` when the perception deadline passed (counted by the link).
    fn observe(&mut self) -> Result<Option<Observation>, Interrupt>;
    /// Sends a goal and waits for its terminal status or its deadline; returns the goal's id.
    fn run_goal(&mut self, plan: &GoalPlan, origin_ns: u64) -> Result<(u64, GoalEnd), Interrupt>;
    /// Waits until the gripper is at rest after the last goal; `false` when the motion
    /// deadline passed first.
    fn wait_rest(&mut self) -> Result<bool, Interrupt>;
    /// The newest robot state.
    fn robot(&self) -> Option<RobotState>;
    /// Driver time the last motion ended at (0 before any).
    fn motion_end_ns(&self) -> u64;
    /// Holds the measured pose (best effort) before the episode is given up.
    fn hold(&mut self);
    /// The link's clock (for step timings), ns.
    fn now_ns(&self) -> u64;
}

/// How an episode ended, with what it did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EpisodeResult {
    /// Success, failure or abort.
    pub outcome: Outcome,
    /// Why.
    pub reason: String,
    /// Perceived progress of the furthest-open tracked part.
    pub progress: Option<f64>,
    /// The steps.
    pub records: Vec<StepRecord>,
    /// The furthest-open tracked part.
    pub tracked: Option<TrackedPart>,
    /// Deadline retries.
    pub retries: u32,
    /// Observations found not actionable.
    pub nothing_actionable: u64,
}

/// Perceived progress a step must add for its point not to be avoided afterwards.
const MIN_PROGRESS_GAIN: f64 = 0.02;

/// Most doors and drawers tracked at once in one episode.
const MAX_TRACKED_PARTS: usize = 8;

/// How a step's motion ended.
enum StepEnd {
    Done,
    Failed(String),
    /// A goal missed its deadline (the reaction is the caller's).
    MotionDeadline,
}

/// A status as `State/Reason` for logs and step results.
pub fn describe(status: &MotionStatus) -> String {
    let state = MotionState::try_from(status.state)
        .map_or(format!("state {}", status.state), |s| format!("{s:?}"));
    let reason = MotionReason::try_from(status.reason)
        .map_or(format!("reason {}", status.reason), |r| format!("{r:?}"));
    format!("{state}/{reason}")
}

fn here(link: &impl Link) -> Option<Vec3> {
    link.robot().map(|r| geometry::position(&r.pose))
}

/// Runs one episode over `link` with settings `s`.
pub fn run(link: &mut impl Link, s: &PolicySettings) -> EpisodeResult {
    let mut state = State {
        s,
        reactor: Reactor::new(
            s.perception_deadline_reaction,
            s.motion_deadline_reaction,
            s.max_retries,
        ),
        trackers: Vec::new(),
        progress: None,
        records: Vec::new(),
        retries: 0,
        nothing_actionable: 0,
    };
    let (outcome, reason) = match state.run(link) {
        Ok(ending) => ending,
        Err(i) => {
            let reason = match i {
                Interrupt::EpisodeDeadline => {
                    format!("episode deadline of {} s missed", s.episode_deadline_s)
                }
                Interrupt::Terminated => "termination requested".to_owned(),
                Interrupt::Abort(reason) => reason,
                Interrupt::Fatal(e) => format!("fatal: {e}"),
            };
            warn!("aborting the episode: {reason}");
            link.hold();
            (Outcome::Aborted, reason)
        }
    };
    let tracked = state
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
        });
    EpisodeResult {
        outcome,
        reason,
        progress: state.progress,
        records: state.records,
        tracked,
        retries: state.retries,
        nothing_actionable: state.nothing_actionable,
    }
}

struct State<'a> {
    s: &'a PolicySettings,
    reactor: Reactor,
    /// The acted doors and drawers (informed: each acted one; else the first only).
    trackers: Vec<Tracker>,
    progress: Option<f64>,
    records: Vec<StepRecord>,
    retries: u32,
    nothing_actionable: u64,
}

impl State<'_> {
    fn run(&mut self, link: &mut impl Link) -> Result<(Outcome, String), Interrupt> {
        let s = self.s;
        link.start()?;
        let mut steps_spent = 0u32;
        // The observation the last step acted on, and the points of it already tried.
        let mut current: Option<Observation> = None;
        let mut tried: Vec<u32> = Vec::new();
        // Where steps acted without the perceived progress growing (informed: not acted on
        // again).
        let mut no_progress_points: Vec<Vec3> = Vec::new();
        let mut progress_before_step: Option<f64> = None;
        let mut last_acted: Option<Vec3> = None;
        // Where parking returns to: the gripper's pose at the first observation, with the
        // scene at rest (in lockstep, frozen). The first state a process happens to receive
        // is not a fixed moment: the gripper still settles on its spring then, and a park
        // aimed there ends elsewhere in the graph than in process.
        let mut home: Option<Pose> = None;
        loop {
            let unchanged = s.lockstep
                && current
                    .as_ref()
                    .is_some_and(|o| link.motion_end_ns() <= o.driver_time_ns());
            if !unchanged {
                let mut observation = match link.observe()? {
                    Some(observation) => {
                        self.reactor.completed();
                        observation
                    }
                    None => match self.reactor.missed(Stage::Perception) {
                        Decision::Retry(n) => {
                            self.retries += 1;
                            warn!(retry = n, "no usable perception in time: waiting again");
                            continue;
                        }
                        Decision::Abort => {
                            return Err(Interrupt::Abort(format!(
                                "perception deadline ({} s) missed {} times in a row",
                                s.perception_deadline_s,
                                self.reactor.retries_in_a_row() + 1
                            )));
                        }
                    },
                };
                if home.is_none() {
                    home = link.robot().map(|r| r.pose);
                }
                if let Some(robot) = link.robot() {
                    let removed = crate::geometry::remove_gripper_points(
                        &mut observation.points,
                        &robot.pose,
                        &s.gripper_box_min_m,
                        &s.gripper_box_max_m,
                    );
                    if removed > 0 {
                        debug!(removed, "points of the gripper taken out of the parts");
                    }
                }
                self.update_progress(&observation);
                if self.progress.is_some_and(|p| p >= s.target_open_fraction) {
                    return Ok((
                        Outcome::Success,
                        format!(
                            "perceived progress {:.3} reached {:.3}",
                            self.progress.unwrap_or_default(),
                            s.target_open_fraction
                        ),
                    ));
                }
                if let Some(point) = last_acted.take() {
                    let gained = self.progress.unwrap_or(0.0) - progress_before_step.unwrap_or(0.0);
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
            if steps_spent >= s.step_budget {
                return Ok((
                    Outcome::Failed,
                    match self.progress {
                        Some(p) => {
                            format!("step budget of {} spent at progress {p:.3}", s.step_budget)
                        }
                        None => format!(
                            "step budget of {} spent with no progress perceived",
                            s.step_budget
                        ),
                    },
                ));
            }
            steps_spent += 1;
            let mut record = StepRecord {
                index: steps_spent,
                instance: None,
                class: None,
                primitive: None,
                point_index: None,
                point: None,
                direction: None,
                score: None,
                result: String::new(),
                progress_after: None,
                observation_driver_time_ns: observation.driver_time_ns(),
                perception_age_ms: observation.age_ns() as f64 * 1e-6,
                perception_wait_ms: observation.waited_ns as f64 * 1e-6,
                motion_ms: 0.0,
                goals: Vec::new(),
            };
            let (h, p) = (&observation.header, &observation.points);
            let choice = match next_candidate(s, h, p, &mut tried, &no_progress_points) {
                Ok(choice) => choice,
                Err(reason) => {
                    self.nothing_actionable += 1;
                    warn!(step = steps_spent, "failed step: {reason}");
                    record.result = reason.clone();
                    self.records.push(record);
                    if s.lockstep {
                        // Nothing moved, so nothing will change: waiting would only end in a
                        // perception deadline.
                        return Ok((
                            Outcome::Failed,
                            format!(
                                "{reason}; the lockstep scene stands still, nothing is left to try"
                            ),
                        ));
                    }
                    continue;
                }
            };
            self.track(h, p, choice.instance, &choice.action.point);
            let a = choice.action;
            last_acted = Some(a.point);
            progress_before_step = self.progress;
            record.instance = Some(choice.instance);
            record.class = Some(choice.class);
            record.primitive = Some(a.primitive);
            record.point_index = Some(choice.point_index);
            record.point = Some([a.point.x, a.point.y, a.point.z]);
            record.direction = Some([a.direction.x, a.direction.y, a.direction.z]);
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
            let motion_start = link.now_ns();
            let mut goals = Vec::new();
            let origin_ns = observation.header.message.origin_stamp_ns;
            let mut end = execute(link, s, &a, origin_ns, &mut goals);
            if s.park_between_steps
                && !goals.is_empty()
                && matches!(end, Ok(StepEnd::Done | StepEnd::Failed(_)))
                && let Some(home) = &home
                && let Err(i) = park(link, s, &a, home, origin_ns, &mut goals)
            {
                end = Err(i);
            }
            record.goals = goals;
            record.motion_ms = link.now_ns().saturating_sub(motion_start) as f64 * 1e-6;
            let end = match end {
                Ok(end) => end,
                Err(i) => {
                    record.result = "interrupted".into();
                    self.records.push(record);
                    return Err(i);
                }
            };
            match end {
                StepEnd::Done => {
                    self.reactor.completed();
                    record.result = "done".into();
                    self.records.push(record);
                }
                StepEnd::Failed(reason) => {
                    warn!(step = steps_spent, "failed step: {reason}");
                    record.result = reason;
                    self.records.push(record);
                }
                StepEnd::MotionDeadline => {
                    record.result = "motion deadline missed".into();
                    self.records.push(record);
                    match self.reactor.missed(Stage::Motion) {
                        Decision::Retry(n) => {
                            self.retries += 1;
                            warn!(
                                retry = n,
                                "motion deadline missed: holding, redoing the step"
                            );
                            link.hold();
                            // A redone step does not spend the budget again.
                            steps_spent -= 1;
                        }
                        Decision::Abort => {
                            return Err(Interrupt::Abort(format!(
                                "motion deadline ({} s) missed",
                                s.motion_deadline_s
                            )));
                        }
                    }
                }
            }
        }
    }

    /// Updates every tracker with `observation`; the episode's progress is the furthest-open
    /// tracked part's (one not seen this time keeps its last reading), set only when some
    /// tracker saw its part.
    fn update_progress(&mut self, observation: &Observation) {
        let mut seen = false;
        for (k, tracker) in self.trackers.iter_mut().enumerate() {
            if tracker
                .update(&observation.header, &observation.points)
                .is_some()
            {
                seen = true;
            } else {
                // Expected when the part swung out of view or the segmentation split it; the
                // tracker keeps its last reading.
                info!(
                    tracker = k,
                    "tracked part not re-identified in this observation"
                );
            }
        }
        if !seen {
            return;
        }
        if let Some(progress) = self
            .trackers
            .iter()
            .filter_map(|t| t.last_progress)
            .reduce(f64::max)
        {
            self.progress = Some(progress);
            if let Some(last) = self.records.last_mut() {
                last.progress_after = Some(progress);
            }
            info!(progress, "perceived progress");
        }
    }

    /// Starts tracking the door or drawer the chosen instance belongs to, unless it is
    /// tracked already (informed: every acted one; else only the first).
    fn track(&mut self, h: &AffordanceHeader, p: &[PointAffordance], instance: u16, acted: &Vec3) {
        let s = self.s;
        if !(self.trackers.is_empty() || s.informed_actions)
            || self.trackers.len() >= MAX_TRACKED_PARTS
        {
            return;
        }
        let Some(target) = target_instance(h, p, instance) else {
            return;
        };
        if self
            .trackers
            .iter()
            .any(|t| t.reidentify(h, p) == Some(target))
        {
            return;
        }
        let hinge = s
            .informed_actions
            .then(|| opening::estimate(h, p, target, acted))
            .flatten()
            .and_then(|o| o.hinge);
        let tracker = Tracker::start(
            h,
            p,
            target,
            s.hinge_range_rad,
            s.slider_range_m,
            s.reid_gate_m,
            hinge,
        );
        if let Some(tracker) = tracker {
            let tracker = if s.progress_from_closed {
                tracker.counting_from_the_front(p, target)
            } else {
                tracker
            };
            self.trackers.push(tracker);
            self.progress.get_or_insert(0.0);
        }
    }
}

/// Runs the step's goals. A push is one goal. A pull's approach ends by contact (the
/// trajectory ends the goal there with `Aborted`/`Contact`) or `Done`; the close-and-pull
/// goal then waits for the gripper to be at rest (the trajectory refuses goals while it
/// brakes) and starts from the measured position. Any other end is a failed step; after a
/// failed interaction a release goal opens the fingers and backs off.
fn execute(
    link: &mut impl Link,
    s: &PolicySettings,
    action: &Action,
    origin_ns: u64,
    goals: &mut Vec<u64>,
) -> Result<StepEnd, Interrupt> {
    let status = match planned_goal(link, geometry::first_goal(action, s), origin_ns, goals)? {
        Ok(status) => status,
        Err(end) => return Ok(end),
    };
    let state = MotionState::try_from(status.state);
    let reason = MotionReason::try_from(status.reason);
    if action.primitive == Primitive::Push {
        return Ok(match state {
            Ok(MotionState::Done) => StepEnd::Done,
            _ => {
                warn!(goal = status.goal_id, "push failed: {}", describe(&status));
                recover(link, s, action, origin_ns, goals)?;
                StepEnd::Failed(format!("push {}", describe(&status)))
            }
        });
    }
    let contact = state == Ok(MotionState::Aborted) && reason == Ok(MotionReason::Contact);
    if !(state == Ok(MotionState::Done) || contact) {
        warn!(
            goal = status.goal_id,
            "approach failed: {}",
            describe(&status)
        );
        return Ok(StepEnd::Failed(format!("approach {}", describe(&status))));
    }
    // The interaction starts from the measured position: read it at rest. In lockstep also
    // after a `Done`, since the state a wall-clock moment happens to show while the
    // trajectory settles is not a function of the goal sequence.
    if (contact || s.lockstep) && !link.wait_rest()? {
        return Ok(StepEnd::Failed(
            "gripper not at rest after the approach".into(),
        ));
    }
    // The trajectory may still be braking from the contact: one more try after rest.
    for attempt in 0..2 {
        let Some(here) = here(link) else {
            return Ok(StepEnd::Failed("no robot/state".into()));
        };
        let plan = geometry::pull_interaction(action, &here, s);
        let status = match planned_goal(link, plan, origin_ns, goals)? {
            Ok(status) => status,
            Err(end) => return Ok(end),
        };
        let state = MotionState::try_from(status.state);
        let braking = state == Ok(MotionState::Rejected)
            && MotionReason::try_from(status.reason) == Ok(MotionReason::Contact);
        if state == Ok(MotionState::Done) {
            return Ok(StepEnd::Done);
        }
        if braking && attempt == 0 && link.wait_rest()? {
            continue;
        }
        warn!(goal = status.goal_id, "pull failed: {}", describe(&status));
        recover(link, s, action, origin_ns, goals)?;
        return Ok(StepEnd::Failed(format!("pull {}", describe(&status))));
    }
    Ok(StepEnd::Failed("pull refused while braking".into()))
}

/// Runs a step's goal if it could be planned: its terminal status, or how the step ends (an
/// unplannable goal fails the step, a missed deadline is the caller's to react to).
fn planned_goal(
    link: &mut impl Link,
    plan: Result<GoalPlan, PlanError>,
    origin_ns: u64,
    goals: &mut Vec<u64>,
) -> Result<Result<MotionStatus, StepEnd>, Interrupt> {
    let plan = match plan {
        Ok(plan) => plan,
        Err(e) => return Ok(Err(StepEnd::Failed(format!("unplannable: {e}")))),
    };
    let (id, end) = link.run_goal(&plan, origin_ns)?;
    goals.push(id);
    Ok(match end {
        GoalEnd::DeadlineMissed => Err(StepEnd::MotionDeadline),
        GoalEnd::Status(status) => Ok(status),
    })
}

/// Parks the gripper (best effort; [`geometry::park`]) after a step that moved it.
fn park(
    link: &mut impl Link,
    s: &PolicySettings,
    action: &Action,
    home: &Pose,
    origin_ns: u64,
    goals: &mut Vec<u64>,
) -> Result<(), Interrupt> {
    run_from_rest(
        link,
        |here| geometry::park(action, here, home, s),
        origin_ns,
        goals,
    )
}

/// Opens the fingers and backs off (best effort) after a failed interaction.
fn recover(
    link: &mut impl Link,
    s: &PolicySettings,
    action: &Action,
    origin_ns: u64,
    goals: &mut Vec<u64>,
) -> Result<(), Interrupt> {
    run_from_rest(
        link,
        |here| geometry::release(action, here, s),
        origin_ns,
        goals,
    )
}

/// Plans a goal from the gripper's position at rest (see [`execute`]) and runs it; a goal
/// that cannot be planned or does not finish is only logged (release, park).
fn run_from_rest(
    link: &mut impl Link,
    plan: impl FnOnce(&Vec3) -> Result<GoalPlan, PlanError>,
    origin_ns: u64,
    goals: &mut Vec<u64>,
) -> Result<(), Interrupt> {
    link.wait_rest()?;
    let Some(here) = here(link) else {
        return Ok(());
    };
    let plan = match plan(&here) {
        Ok(plan) => plan,
        Err(e) => {
            warn!("best-effort goal not sent: {e}");
            return Ok(());
        }
    };
    let (id, end) = link.run_goal(&plan, origin_ns)?;
    goals.push(id);
    if let GoalEnd::Status(status) = end
        && status.state != MotionState::Done as u8
    {
        warn!("{} failed: {}", plan.kind.name(), describe(&status));
    }
    Ok(())
}

/// The kind of goal a status belongs to matters for the counts: an approach that stops on
/// contact did what it was sent for.
pub fn contact_stop(status: &MotionStatus, kind: GoalKind) -> bool {
    kind == GoalKind::Approach
        && status.state == MotionState::Aborted as u8
        && status.reason == MotionReason::Contact as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Rotation;
    use parta_schemas::{MotionState as Wire, PartClass, PartScore};

    /// A door 0.4 m wide hinged on the vertical line through `hinge`, opened by `angle`
    /// (instance 0), with a bar handle near its free edge (instance 1), seen at `t` ns.
    fn door(angle: f64, t: u64) -> Observation {
        let hinge = Vec3::new(0.6, -0.2, 0.8);
        let r = Rotation::from_axis_angle(&Vec3::z_axis(), angle);
        let on_door = |local: Vec3| hinge + r * local;
        let pose = |p: Vec3| parta_schemas::Pose {
            position: [p.x, p.y, p.z],
            orientation: [r.coords.x, r.coords.y, r.coords.z, r.coords.w],
        };
        let mut header = AffordanceHeader {
            part_count: 2,
            driver_time_ns: t,
            ..Default::default()
        };
        header.parts[0] = PartScore {
            instance: 0,
            class: PartClass::HingeDoor as u8,
            score: 0.9,
            world_from_part: pose(on_door(Vec3::new(0.0, 0.2, 0.0))),
            ..Default::default()
        };
        header.parts[1] = PartScore {
            instance: 1,
            class: PartClass::LineFixedHandle as u8,
            score: 0.5,
            best_point: 27,
            world_from_part: pose(on_door(Vec3::new(0.04, 0.35, 0.0))),
            ..Default::default()
        };
        let n = r * Vec3::x();
        let mut points = Vec::new();
        let mut push = |p: Vec3, instance: i16, score: f32| {
            points.push(PointAffordance {
                position: [p.x as f32, p.y as f32, p.z as f32],
                normal: [n.x as f32, n.y as f32, n.z as f32],
                direction: [n.x as f32, n.y as f32, n.z as f32],
                score,
                instance,
                primitive: Primitive::Pull as u8,
                ..Default::default()
            })
        };
        for k in 0..=8 {
            for z in [-0.1, 0.0, 0.1] {
                push(
                    on_door(Vec3::new(0.0, 0.05 * k as f64, z)),
                    0,
                    0.1 + 0.01 * k as f32,
                );
            }
        }
        for z in [-0.05, 0.0, 0.05] {
            push(on_door(Vec3::new(0.04, 0.35, z)), 1, 0.8);
        }
        Observation {
            header,
            points,
            received_ns: t,
            waited_ns: 1,
        }
    }

    /// A scripted robot: every goal ends with `answer`; each observation shows the door at
    /// the angle `opened` gives for the number of goals that ended `Done` so far.
    struct Script {
        answer: Wire,
        opened: fn(usize) -> f64,
        done: usize,
        t: u64,
        t_end: u64,
        observed: usize,
        goals: Vec<GoalKind>,
        /// Approaches end `Aborted`/`Contact` (stopped on contact) instead of `answer`.
        contact_on_approach: bool,
        /// Interactions end `Aborted` instead of `answer`.
        abort_interaction: bool,
        /// No observation is ever fresh (every wait's deadline passes).
        blind: bool,
        held: bool,
        /// The robot's TCP pose it reports.
        tcp: parta_schemas::Pose,
    }

    impl Script {
        fn new(answer: Wire, opened: fn(usize) -> f64) -> Self {
            Self {
                answer,
                opened,
                done: 0,
                t: 0,
                t_end: 0,
                observed: 0,
                goals: Vec::new(),
                contact_on_approach: false,
                abort_interaction: false,
                blind: false,
                held: false,
                tcp: parta_schemas::Pose {
                    position: [0.0; 3],
                    orientation: [0.0, 0.0, 0.0, 1.0],
                },
            }
        }
    }

    impl Link for Script {
        fn start(&mut self) -> Result<(), Interrupt> {
            Ok(())
        }
        fn observe(&mut self) -> Result<Option<Observation>, Interrupt> {
            self.observed += 1;
            if self.blind {
                return Ok(None);
            }
            self.t += 1_000;
            Ok(Some(door((self.opened)(self.done), self.t)))
        }
        fn run_goal(&mut self, plan: &GoalPlan, _: u64) -> Result<(u64, GoalEnd), Interrupt> {
            self.goals.push(plan.kind);
            let (state, reason) = match plan.kind {
                GoalKind::Approach if self.contact_on_approach => {
                    (Wire::Aborted, MotionReason::Contact)
                }
                GoalKind::Interact if self.abort_interaction => (Wire::Aborted, MotionReason::None),
                _ => (self.answer, MotionReason::None),
            };
            if state != Wire::Rejected {
                self.t += 1_000;
            }
            if state == Wire::Done {
                self.done += 1;
            }
            self.t_end = self.t;
            let status = MotionStatus {
                goal_id: self.goals.len() as u64,
                state: state as u8,
                reason: reason as u8,
                driver_time_ns: self.t,
                ..Default::default()
            };
            Ok((self.goals.len() as u64, GoalEnd::Status(status)))
        }
        fn wait_rest(&mut self) -> Result<bool, Interrupt> {
            Ok(true)
        }
        fn robot(&self) -> Option<RobotState> {
            Some(RobotState {
                pose: self.tcp,
                ..Default::default()
            })
        }
        fn motion_end_ns(&self) -> u64 {
            self.t_end
        }
        fn hold(&mut self) {
            self.held = true;
        }
        fn now_ns(&self) -> u64 {
            self.t
        }
    }

    fn lockstep() -> PolicySettings {
        PolicySettings {
            lockstep: true,
            ..PolicySettings::default()
        }
    }

    #[test]
    fn the_episode_ends_when_the_tracked_door_is_perceived_open() {
        // Each completed goal swings the door 0.2 rad; the target is half of 1.2 rad.
        let mut link = Script::new(Wire::Done, |done| 0.2 * done as f64);
        let r = run(&mut link, &lockstep());
        assert_eq!(r.outcome, Outcome::Success, "{}", r.reason);
        let last = r.records.last().unwrap();
        assert!(r.progress.unwrap() >= 0.5 && last.progress_after == r.progress);
        assert!(
            r.records.len() < 8,
            "stopped before the budget: {}",
            r.records.len()
        );
        assert_eq!(
            link.observed,
            r.records.len() + 1,
            "one observation a step, one to judge"
        );
        // The best part is the door (score 0.9), its best point is point 0; a pull is an
        // approach then an interaction.
        assert_eq!(r.records[0].instance, Some(0));
        assert_eq!(&link.goals[..2], &[GoalKind::Approach, GoalKind::Interact]);
        assert!(r.records.iter().all(|s| s.result == "done"));
    }

    #[test]
    fn the_grippers_own_points_are_never_acted_on() {
        // The gripper stands where the closed door is (its centre, 0.6 m in front of the
        // hinge line's x): with its volume covering the door's points, the door (the best
        // part) is no part any more, and the handle in front of it is acted on instead.
        let door_centre = parta_schemas::Pose {
            position: [0.6, 0.0, 0.8],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let first_instance = |filter: bool| {
            let mut link = Script::new(Wire::Done, |_| 0.0);
            link.tcp = door_centre;
            let mut s = lockstep();
            s.step_budget = 1;
            if filter {
                s.gripper_box_min_m = [-0.01, -0.25, -0.15];
                s.gripper_box_max_m = [0.01, 0.25, 0.15];
            }
            run(&mut link, &s).records[0].instance
        };
        assert_eq!(
            first_instance(false),
            Some(0),
            "the door, without the filter"
        );
        assert_eq!(first_instance(true), Some(1), "the handle, with it");
    }

    #[test]
    fn a_door_that_never_opens_spends_the_budget() {
        let mut link = Script::new(Wire::Done, |_| 0.0);
        let s = lockstep();
        let r = run(&mut link, &s);
        assert_eq!(r.outcome, Outcome::Failed);
        assert_eq!(r.records.len(), s.step_budget as usize);
        assert!(r.reason.contains("step budget"), "{}", r.reason);
        assert_eq!(r.progress, Some(0.0));
    }

    #[test]
    fn in_lockstep_a_step_that_moved_nothing_acts_on_the_same_observation_again() {
        // Every goal is rejected at the observation's time: nothing moves, no new frame.
        let mut link = Script::new(Wire::Rejected, |_| 0.0);
        let r = run(&mut link, &lockstep());
        assert_eq!(
            link.observed, 1,
            "never waits for a frame a frozen scene cannot give"
        );
        let points: Vec<_> = r.records.iter().map(|s| s.point_index).collect();
        let mut distinct = points.clone();
        distinct.sort();
        distinct.dedup();
        assert_eq!(
            distinct.len(),
            points.len(),
            "each step a new candidate: {points:?}"
        );
        let results: Vec<_> = r.records.iter().map(|s| s.result.as_str()).collect();
        assert!(
            results
                .iter()
                .all(|s| s.starts_with("approach Rejected") || s.starts_with("no candidate left")),
            "{results:?}"
        );
        assert_eq!(r.outcome, Outcome::Failed);
        // Without lockstep the same rejection waits for a new observation each step.
        let mut link = Script::new(Wire::Rejected, |_| 0.0);
        let r = run(&mut link, &PolicySettings::default());
        assert_eq!(link.observed, r.records.len() + 1);
    }

    #[test]
    fn missed_perception_is_retried_then_aborts_with_a_hold() {
        let s = PolicySettings {
            max_retries: 2,
            ..lockstep()
        };
        let mut link = Script::new(Wire::Done, |_| 0.0);
        link.blind = true;
        let r = run(&mut link, &s);
        assert_eq!(r.outcome, Outcome::Aborted);
        assert_eq!(link.observed, 3, "two retries, then the miss that aborts");
        assert_eq!(r.retries, 2);
        assert!(link.held, "an aborted episode holds the gripper");
        assert!(r.reason.contains("3 times in a row"), "{}", r.reason);
        assert!(r.records.is_empty());
    }

    #[test]
    fn a_pull_whose_approach_stops_on_contact_goes_on_to_the_interaction() {
        // Approaches end Aborted/Contact (the trajectory's stop on contact), the rest Done.
        let mut link = Script::new(Wire::Done, |done| 0.2 * done as f64);
        link.contact_on_approach = true;
        let r = run(&mut link, &lockstep());
        assert_eq!(r.outcome, Outcome::Success, "{}", r.reason);
        assert_eq!(&link.goals[..2], &[GoalKind::Approach, GoalKind::Interact]);
        assert!(r.records.iter().all(|s| s.result == "done"));
    }

    #[test]
    fn an_aborted_interaction_fails_the_step_and_releases() {
        let mut link = Script::new(Wire::Done, |_| 0.0);
        link.abort_interaction = true;
        let s = PolicySettings {
            step_budget: 1,
            ..lockstep()
        };
        let r = run(&mut link, &s);
        assert_eq!(
            &link.goals,
            &[GoalKind::Approach, GoalKind::Interact, GoalKind::Release]
        );
        assert!(
            r.records[0].result.starts_with("pull Aborted"),
            "{}",
            r.records[0].result
        );
        assert_eq!(r.records[0].goals, vec![1, 2, 3]);
        assert_eq!(r.outcome, Outcome::Failed);
    }
}

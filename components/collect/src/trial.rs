//! One interaction trial: a pull or a push at a point along a direction, in a fresh world.
//!
//! # The primitives (world frame, metres, seconds)
//! The gripper's approach axis (TCP `+z`) is `−n`, `n` the point's outward normal. Its closing
//! axis (TCP `+y`) is the target part's canonical `y` axis ([`parta_world::CanonicalFrame`])
//! projected onto the plane normal to `n` (canonical `z` if that projection vanishes), turned
//! about the approach axis by a seeded jitter of up to [`TrialConfig::roll_jitter_deg`]. For a
//! line handle the canonical `y` runs across the bar, so the fingers close across it; the
//! policy can apply the same rule to the part poses the segmenter estimates.
//!
//! - **pull**: the gripper starts at rest, fingers open, at the pre-contact pose: the first pose
//!   on the approach line, from the grasp pose outward in 5 mm steps, where the palm and open
//!   fingers keep 2 mm from everything ([`gripper_clear`]; a bar handle's grasp pose itself is
//!   usually free), at most [`TrialConfig::pre_grasp_distance`] in front of the point. It moves
//!   along `−n` toward the grasp pose, [`TrialConfig::grasp_depth`] (± a seeded
//!   [`TrialConfig::depth_jitter`]) behind the point, stopping at the first contact (the
//!   waypoint's `stop_on_contact`); then a second goal closes the fingers where it stopped and
//!   moves [`TrialConfig::pull_distance`] along the direction.
//! - **push**: the gripper starts with the fingers closed and the finger tips
//!   [`TrialConfig::push_clearance`] in front of the point, moves along `−n` until the tips
//!   reach the point, then [`TrialConfig::push_distance`] along the direction.
//!
//! Every motion is a goal of waypoints for the graph's own motion generator
//! ([`parta_motion::MotionGenerator`], cycle time = the world's `dt`), whose setpoint feeds
//! [`World::set_gripper_target`] each physics step: the data describe the motions the graph
//! executes.
//!
//! # Success (defined once: [`is_success`])
//! A trial succeeds as soon as **(1)** the target part's joint has moved toward open
//! (`q − q_start`, `q` grows as a part opens) by at least
//! [`SuccessCriteria::min_prismatic_travel`] (1 cm) for a drawer or
//! [`SuccessCriteria::min_revolute_travel`] (0.02 rad) for a door, **and (2)** the gripper has
//! touched a part of the target part's link (the door or drawer itself or its handle), **and
//! (3)** it has touched no part of another movable link (touching the fixed body is allowed).
//! The trial ends at success (early exit), or as a failure when: a pull's grasp missed (60 ms
//! into the pull, not both fingers touch the target's link, or the width is below
//! [`TrialConfig::min_grasp_width`] or not 1 cm short of fully open); a pull's fingers lost
//! the target's link for 0.1 s; the part moved toward closed by twice the threshold; the
//! gripper is blocked (in contact, its palm lags the setpoint
//! by [`TrialConfig::blocked_lag`] while the part has not opened half the threshold); the
//! motion ended [`TrialConfig::settle_time`] ago; or [`TrialConfig::max_time`] ran out.

use parta_motion::{
    CycleInput, Goal, GripperPose, MotionGenerator, MotionState, Setpoint, TrajectoryConfig,
};
use parta_world::rng::Rng;
use parta_world::{GripperLink, JointKind, ObjectSpec, Pose, Rotation, Vector, World, WorldConfig};
use rapier3d::math::Mat3;
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result, config_err};

/// The two interaction primitives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Primitive {
    /// Approach, close the fingers, move along the direction.
    Pull = 0,
    /// Approach with closed fingers, move along the direction without grasping.
    Push = 1,
}

impl Primitive {
    /// Both primitives, in storage order (index = discriminant).
    pub const ALL: [Primitive; 2] = [Primitive::Pull, Primitive::Push];

    /// Lower-case name (`pull`, `push`).
    pub fn name(self) -> &'static str {
        match self {
            Primitive::Pull => "pull",
            Primitive::Push => "push",
        }
    }
}

/// Thresholds of the success criterion ([`is_success`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessCriteria {
    /// Least opening travel of a prismatic joint (m). Default 0.01.
    pub min_prismatic_travel: f32,
    /// Least opening travel of a revolute joint (rad). Default 0.02.
    pub min_revolute_travel: f32,
}

impl Default for SuccessCriteria {
    fn default() -> Self {
        Self {
            min_prismatic_travel: 0.01,
            min_revolute_travel: 0.02,
        }
    }
}

/// What the success criterion looks at, gathered during a trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Kind of the target part's joint.
    pub joint: JointKind,
    /// `q − q_start` of that joint (m or rad; > 0 is toward open).
    pub travel: f32,
    /// Whether the gripper touched a part of the target's link so far.
    pub touched_target: bool,
    /// Whether the gripper touched a part of another movable link so far.
    pub touched_other: bool,
}

/// **The** success criterion of a trial (see the module docs); every label derives from it.
pub fn is_success(o: &Observation, c: &SuccessCriteria) -> bool {
    let threshold = match o.joint {
        JointKind::Prismatic => c.min_prismatic_travel,
        JointKind::Revolute => c.min_revolute_travel,
    };
    o.travel >= threshold && o.touched_target && !o.touched_other
}

/// Settings of a trial; defaults in one place ([`TrialConfig::default`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrialConfig {
    /// Pull: TCP distance in front of the point at the start (m). Default 0.035 (the pad tips,
    /// 2.5 cm ahead of the TCP, start 1 cm off the surface).
    pub pre_grasp_distance: f32,
    /// Pull: TCP depth behind the point when the fingers close (m). Default 0.008 (a bar's
    /// centre line behind its front face).
    pub grasp_depth: f32,
    /// Pull: travel along the direction after the grasp (m). Default 0.08.
    pub pull_distance: f32,
    /// Push: gap between the closed finger tips and the point at the start (m). Default 0.01.
    pub push_clearance: f32,
    /// Push: travel along the direction (m). Default 0.08.
    pub push_distance: f32,
    /// Uniform jitter of the grasp depth, ± m. Default 0.002.
    pub depth_jitter: f32,
    /// Uniform jitter of the gripper roll about the approach axis, ± degrees. Default 5.
    pub roll_jitter_deg: f32,
    /// Time the trial goes on after the motion ends (s). Default 0.1.
    pub settle_time: f32,
    /// Longest trial (simulated s). Default 2.
    pub max_time: f32,
    /// Pull: a finger width below this once the pull starts means the grasp missed (m).
    /// Default 0.002.
    pub min_grasp_width: f32,
    /// A trial whose palm, in contact, lags its setpoint by more than this while the part has
    /// not opened half the threshold is blocked and ends (m). Default 0.03 (90 N of spring).
    pub blocked_lag: f32,
    /// Thresholds of success.
    pub success: SuccessCriteria,
    /// Limits of the motion generator. `cycle_time` is ignored: trials use the world's `dt`.
    /// Default: [`TrajectoryConfig::default`] (the graph's), except the finger limits
    /// (0.2 m/s, 4 m/s², 200 m/s³: the gripper's own finger speed, so a grasp takes ~0.25 s
    /// instead of ~0.9 s) and a workspace covering every procedural object.
    pub trajectory: TrajectoryConfig,
}

impl Default for TrialConfig {
    fn default() -> Self {
        let mut trajectory = TrajectoryConfig::default();
        trajectory.finger.max_velocity = 0.2;
        trajectory.finger.max_acceleration = 4.0;
        trajectory.finger.max_jerk = 200.0;
        trajectory.workspace.min = [-3.0, -3.0, 0.0];
        trajectory.workspace.max = [3.0, 3.0, 3.0];
        Self {
            pre_grasp_distance: 0.035,
            grasp_depth: 0.008,
            pull_distance: 0.08,
            push_clearance: 0.01,
            push_distance: 0.08,
            depth_jitter: 0.002,
            roll_jitter_deg: 5.0,
            settle_time: 0.1,
            max_time: 2.0,
            min_grasp_width: 0.002,
            blocked_lag: 0.03,
            success: SuccessCriteria::default(),
            trajectory,
        }
    }
}

impl TrialConfig {
    /// Checks every field; the error names it (prefixed `trial.`).
    pub fn validate(&self) -> Result<()> {
        let nonneg = [
            ("pre_grasp_distance", self.pre_grasp_distance),
            ("grasp_depth", self.grasp_depth),
            ("push_clearance", self.push_clearance),
            ("depth_jitter", self.depth_jitter),
            ("roll_jitter_deg", self.roll_jitter_deg),
            ("settle_time", self.settle_time),
            ("min_grasp_width", self.min_grasp_width),
        ];
        if !(self.blocked_lag.is_finite() && self.blocked_lag > 0.0) {
            return Err(config_err("trial.blocked_lag", "must be > 0"));
        }
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(config_err(
                    format!("trial.{name}"),
                    format!("{v} must be ≥ 0"),
                ));
            }
        }
        let pos = [
            ("pull_distance", self.pull_distance),
            ("push_distance", self.push_distance),
            ("max_time", self.max_time),
            (
                "success.min_prismatic_travel",
                self.success.min_prismatic_travel,
            ),
            (
                "success.min_revolute_travel",
                self.success.min_revolute_travel,
            ),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(config_err(
                    format!("trial.{name}"),
                    format!("{v} must be > 0"),
                ));
            }
        }
        self.trajectory
            .validate()
            .map_err(|e| config_err("trial.trajectory", e.to_string()))
    }
}

/// One trial's input (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialSpec {
    /// The interaction point (m).
    pub point: Vector,
    /// Outward unit normal at the point.
    pub normal: Vector,
    /// Unit direction of the motion after the approach.
    pub direction: Vector,
    /// Pull or push.
    pub primitive: Primitive,
    /// Id of the part the point lies on.
    pub part_id: u16,
    /// Seeds the jitter.
    pub seed: u64,
}

/// How a trial ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum TrialStatus {
    /// [`is_success`] held.
    Success = 0,
    /// Pull: the fingers did not close on the target's link.
    NoGrasp = 1,
    /// The motion ended without opening the part enough.
    NotMoved = 2,
    /// The part opened, but the gripper touched another movable part or never the target.
    WrongPart = 3,
    /// The motion generator refused the motion (outside its workspace).
    Unplannable = 4,
    /// The part cannot move (no joint, or the part id is unknown).
    NotMovable = 5,
    /// [`TrialConfig::max_time`] ran out.
    Timeout = 6,
}

impl TrialStatus {
    /// All statuses, index = discriminant.
    pub const ALL: [TrialStatus; 7] = [
        TrialStatus::Success,
        TrialStatus::NoGrasp,
        TrialStatus::NotMoved,
        TrialStatus::WrongPart,
        TrialStatus::Unplannable,
        TrialStatus::NotMovable,
        TrialStatus::Timeout,
    ];
}

/// A trial's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialOutcome {
    /// How it ended.
    pub status: TrialStatus,
    /// Final `q − q_start` of the target's joint (m or rad).
    pub travel: f32,
    /// Simulated time (s).
    pub sim_time: f32,
    /// Physics steps run.
    pub steps: u32,
}

impl TrialOutcome {
    /// Whether the trial succeeded.
    pub fn success(&self) -> bool {
        self.status == TrialStatus::Success
    }

    fn ended(status: TrialStatus) -> Self {
        Self {
            status,
            travel: 0.0,
            sim_time: 0.0,
            steps: 0,
        }
    }
}

/// The TCP orientation for an interaction at a point with unit normal `n` on a part whose
/// canonical frame has world rotation `part`: approach `+z = −n`, closing axis `+y` from the
/// part's canonical `y` (see the module docs), turned by `roll` (rad) about the approach.
pub fn gripper_orientation(n: Vector, part: Rotation, roll: f32) -> Rotation {
    let z = -n.normalize();
    let project = |v: Vector| v - v.dot(z) * z;
    let mut y = project(part * Vector::Y);
    if y.length() < 0.3 {
        y = project(part * Vector::Z);
    }
    if y.length() < 1e-3 {
        y = crate::directions::tangent_frame(n).0;
    }
    let y = y.normalize();
    let x = y.cross(z);
    let base = Rotation::from_mat3(&Mat3::from_cols(x, y, z)).normalize();
    (Rotation::from_axis_angle(z, roll) * base).normalize()
}

/// Spacing of the candidate start poses of a pull's approach (m).
const APPROACH_STEP: f32 = 0.005;
/// Clearance the gripper keeps from everything at its start pose (m).
const START_CLEARANCE: f32 = 0.002;

/// Whether the gripper's palm and open fingers at TCP pose `tcp` (world) with finger opening
/// `width` (m) keep 2 mm (`START_CLEARANCE`) from every other collider (object and floor).
pub fn gripper_clear(world: &World, tcp: &Pose, width: f32) -> bool {
    use rapier3d::parry::shape::Cuboid;
    let g = &world.config().gripper;
    let m = START_CLEARANCE;
    let [px, py, pz] = g.palm_half_extents;
    let [fx, fy, fz] = g.pad_half_extents;
    let palm = Cuboid::new(Vector::new(px + m, py + m, pz + m));
    let pad = Cuboid::new(Vector::new(fx + m, fy + m, fz + m));
    let side = 0.5 * width + fy;
    let boxes = [
        (
            *tcp * Pose::from_translation(Vector::new(0.0, 0.0, -(pz + fz))),
            &palm,
        ),
        (
            *tcp * Pose::from_translation(Vector::new(0.0, side, 0.0)),
            &pad,
        ),
        (
            *tcp * Pose::from_translation(Vector::new(0.0, -side, 0.0)),
            &pad,
        ),
    ];
    let phys = world.physics();
    for (_, co) in phys.colliders.iter() {
        if co.user_data as u16 == parta_world::GRIPPER_LABEL {
            continue;
        }
        let pose = world.collider_pose(co);
        for (bp, shape) in &boxes {
            let hit = rapier3d::parry::query::intersection_test(bp, *shape, &pose, co.shape())
                .map(|r| r.intersecting)
                .unwrap_or(true);
            if hit {
                return false;
            }
        }
    }
    true
}

/// The motion generator's state for TCP pose `p` with both fingers at `fingers` (m).
pub(crate) fn gripper_pose(p: &Pose, fingers: f64) -> GripperPose {
    let t = p.translation;
    let q = p.rotation;
    GripperPose {
        position: [t.x as f64, t.y as f64, t.z as f64],
        orientation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
        fingers: [fingers, fingers],
    }
}

fn waypoint(p: Vector, q: Rotation, fingers: f64) -> parta_motion::Waypoint {
    parta_motion::Waypoint {
        position: [p.x as f64, p.y as f64, p.z as f64],
        orientation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
        fingers: [fingers, fingers],
        ..parta_motion::Waypoint::default()
    }
}

/// Runs one trial in a fresh world built from `spec` with `world_config` (the scene's, so joint
/// states start where the scene shows them).
pub fn run_trial(
    spec: &ObjectSpec,
    world_config: &WorldConfig,
    cfg: &TrialConfig,
    t: &TrialSpec,
) -> Result<TrialOutcome> {
    let world = World::from_spec(spec, world_config.clone())
        .map_err(|source| CollectError::World { scene: 0, source })?;
    run_trial_in(world, cfg, t)
}

/// Runs one trial in `world` (fresh, or in the state the trial should start from).
pub fn run_trial_in(mut world: World, cfg: &TrialConfig, t: &TrialSpec) -> Result<TrialOutcome> {
    let Some(annotation) = world.annotation(t.part_id) else {
        return Ok(TrialOutcome::ended(TrialStatus::NotMovable));
    };
    let target_link = annotation.link;
    let Some(joint) = annotation.joint.as_ref().map(|j| j.kind) else {
        return Ok(TrialOutcome::ended(TrialStatus::NotMovable));
    };
    let Some((part_frame, _)) = world.part_frame_world(t.part_id) else {
        return Ok(TrialOutcome::ended(TrialStatus::NotMovable));
    };
    // Part id → (link, movable) for the contact bookkeeping.
    let max_id = world.annotations().iter().map(|a| a.id).max().unwrap_or(0) as usize;
    let mut link_of = vec![(usize::MAX, false); max_id + 1];
    for a in world.annotations() {
        link_of[a.id as usize] = (a.link, a.joint.is_some());
    }

    let mut rng = Rng::new_mixed(t.seed);
    let roll = (2.0 * rng.unit() - 1.0) * cfg.roll_jitter_deg.to_radians();
    let depth_jitter = (2.0 * rng.unit() - 1.0) * cfg.depth_jitter;
    let n = t.normal.normalize();
    let rot = gripper_orientation(n, part_frame.rotation, roll);
    let gcfg = &world.config().gripper;
    let pad_tip = gcfg.pad_half_extents[2];
    let half_open = 0.5 * gcfg.max_opening as f64;

    let direction = t.direction.normalize();
    // Pull: goal 1 approaches (stopping at the first contact), goal 2 closes and pulls from
    // wherever the approach ended. Push: one goal, to the contact pose and on along the
    // direction.
    let (start, start_fingers, first_goal) = match t.primitive {
        Primitive::Pull => {
            let grasp = t.point - n * (cfg.grasp_depth + depth_jitter);
            // The approach starts at the nearest collision-free pose on the approach line.
            let reach = cfg.pre_grasp_distance + cfg.grasp_depth + depth_jitter;
            let steps = (reach / APPROACH_STEP).ceil().max(0.0) as usize;
            let start = (0..=steps)
                .map(|i| grasp + n * (i as f32 * APPROACH_STEP).min(reach))
                .find(|p| gripper_clear(&world, &Pose::from_parts(*p, rot), gcfg.max_opening))
                .unwrap_or(grasp + n * reach);
            let mut approach = waypoint(grasp, rot, half_open);
            approach.stop_on_contact = true;
            (start, half_open, vec![approach])
        }
        Primitive::Push => {
            let contact = t.point + n * pad_tip;
            let start = contact + n * cfg.push_clearance;
            let end = contact + direction * cfg.push_distance;
            (
                start,
                0.0,
                vec![waypoint(contact, rot, 0.0), waypoint(end, rot, 0.0)],
            )
        }
    };
    let mut tcfg = cfg.trajectory;
    tcfg.cycle_time = world.config().dt as f64;
    tcfg.finger_range.max = tcfg.finger_range.max.max(half_open);
    let start_pose = Pose::from_parts(start, rot);
    let mut generator = match MotionGenerator::new(tcfg, &gripper_pose(&start_pose, start_fingers))
    {
        Ok(g) => g,
        Err(parta_motion::InitError::State(_)) => {
            return Ok(TrialOutcome::ended(TrialStatus::Unplannable));
        }
        Err(e) => return Err(CollectError::Trajectory(e.to_string())),
    };
    world.reset_gripper(start_pose, (2.0 * start_fingers) as f32);
    let deadline = cfg.max_time as f64 + 1.0;
    let goal = Goal {
        id: 1,
        stamp: 0.0,
        deadline,
        waypoints: &first_goal,
    };
    if generator.set_goal(&goal, 0.0).is_err() {
        return Ok(TrialOutcome::ended(TrialStatus::Unplannable));
    }

    let q0 = world.joint_position(target_link).unwrap_or(0.0);
    let dt = world.config().dt as f64;
    let mut obs = Observation {
        joint,
        travel: 0.0,
        touched_target: false,
        touched_other: false,
    };
    let mut setpoint = Setpoint::default();
    let mut now = 0.0f64;
    let mut steps = 0u32;
    let mut contact = false;
    // Pull phases: 0 approach, 1 close + pull. `moving_since`: when the motion along the
    // direction began (pull: its second segment; push: first contact with the target).
    let mut phase = 0;
    let mut moving_since: Option<f64> = None;
    let mut grasp_checked = false;
    let mut last_finger_contact = 0.0f64;
    let mut done_at: Option<f64> = None;
    let status = loop {
        now += dt;
        let mut progress = generator.update(&CycleInput { now, contact }, &mut setpoint);
        let at_rest = matches!(progress.state, MotionState::Done | MotionState::Stopped(_));
        if t.primitive == Primitive::Pull && phase == 0 && at_rest {
            // The approach ended (reached, or stopped at the first contact): close and pull
            // from where the gripper is now.
            let here = Vector::new(
                setpoint.position[0] as f32,
                setpoint.position[1] as f32,
                setpoint.position[2] as f32,
            );
            let second = [
                waypoint(here, rot, 0.0),
                waypoint(here + direction * cfg.pull_distance, rot, 0.0),
            ];
            let goal = Goal {
                id: 2,
                stamp: now,
                deadline: now + deadline,
                waypoints: &second,
            };
            if generator.set_goal(&goal, now).is_err() {
                break TrialStatus::Unplannable;
            }
            phase = 1;
            progress = generator.progress();
        }
        let [x, y, z] = setpoint.position.map(|v| v as f32);
        let [qx, qy, qz, qw] = setpoint.orientation.map(|v| v as f32);
        let pose = Pose::from_parts(
            Vector::new(x, y, z),
            Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
        );
        world.set_gripper_target(pose, (setpoint.fingers[0] + setpoint.fingers[1]) as f32);
        world.step();
        steps += 1;
        contact = false;
        let mut fingers_on_target = [false; 2];
        for c in world.gripper_contacts() {
            let Some(&(link, movable)) = link_of.get(c.part_id as usize) else {
                continue;
            };
            contact |= c.part_id != 0;
            if link == target_link {
                obs.touched_target = true;
                match c.gripper_link {
                    GripperLink::LeftFinger => fingers_on_target[0] = true,
                    GripperLink::RightFinger => fingers_on_target[1] = true,
                    GripperLink::Palm => {}
                }
            } else if movable {
                obs.touched_other = true;
            }
        }
        obs.travel = world.joint_position(target_link).unwrap_or(q0) - q0;
        if is_success(&obs, &cfg.success) {
            break TrialStatus::Success;
        }
        match t.primitive {
            Primitive::Pull if phase == 1 && progress.segment >= 1 => {
                let since = *moving_since.get_or_insert(now);
                if fingers_on_target[0] || fingers_on_target[1] {
                    last_finger_contact = now;
                }
                if !grasp_checked && now - since >= GRASP_CHECK_DELAY {
                    grasp_checked = true;
                    // A grasp: both fingers on the target's link, closed part of the way
                    // onto something (not blocked wide open, not shut on nothing).
                    let width = world.gripper_state().finger_width;
                    let closed_some = width < world.config().gripper.max_opening - 0.01;
                    let grasped = fingers_on_target[0] && fingers_on_target[1];
                    if width < cfg.min_grasp_width || !closed_some || !grasped {
                        break TrialStatus::NoGrasp;
                    }
                }
                if grasp_checked && now - last_finger_contact > GRIP_LOST_TIME {
                    break TrialStatus::NotMoved;
                }
            }
            Primitive::Push if obs.touched_target => {
                moving_since.get_or_insert(now);
            }
            _ => {}
        }
        // Blocked: in contact, the palm lags its setpoint by more than `blocked_lag` and the
        // part has not opened: pushing harder within the force caps will not open it.
        // Closing: the part moved toward closed by twice the threshold; a straight motion
        // along this direction will not open it.
        if obs.travel < -2.0 * min_travel(joint, &cfg.success) {
            break TrialStatus::NotMoved;
        }
        if moving_since.is_some() {
            let state = world.gripper_state();
            let lag = (state.target_pose.translation - state.pose.translation).length();
            if lag > cfg.blocked_lag && obs.travel < 0.5 * min_travel(joint, &cfg.success) {
                break TrialStatus::NotMoved;
            }
        }
        if matches!(progress.state, MotionState::Done | MotionState::Stopped(_)) {
            let d = *done_at.get_or_insert(now);
            if now - d >= cfg.settle_time as f64 {
                break final_status(&obs, &cfg.success);
            }
        }
        if now >= cfg.max_time as f64 {
            break TrialStatus::Timeout;
        }
    };
    Ok(TrialOutcome {
        status,
        travel: obs.travel,
        sim_time: now as f32,
        steps,
    })
}

/// Time into the pull at which the grasp is checked (s).
const GRASP_CHECK_DELAY: f64 = 0.06;
/// A pull whose fingers touch the target's link for none of this long has lost its grip (s).
const GRIP_LOST_TIME: f64 = 0.1;

fn min_travel(joint: JointKind, c: &SuccessCriteria) -> f32 {
    match joint {
        JointKind::Prismatic => c.min_prismatic_travel,
        JointKind::Revolute => c.min_revolute_travel,
    }
}

/// Why a trial that never met [`is_success`] failed.
fn final_status(o: &Observation, c: &SuccessCriteria) -> TrialStatus {
    let moved = is_success(
        &Observation {
            touched_target: true,
            touched_other: false,
            ..*o
        },
        c,
    );
    if moved {
        TrialStatus::WrongPart
    } else {
        TrialStatus::NotMoved
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn success_needs_travel_and_the_right_contact() {
        let c = SuccessCriteria::default();
        let ok = Observation {
            joint: JointKind::Prismatic,
            travel: 0.011,
            touched_target: true,
            touched_other: false,
        };
        assert!(is_success(&ok, &c));
        assert!(!is_success(
            &Observation {
                travel: 0.009,
                ..ok
            },
            &c
        ));
        assert!(!is_success(
            &Observation {
                travel: -0.05,
                ..ok
            },
            &c
        ));
        assert!(!is_success(
            &Observation {
                touched_target: false,
                ..ok
            },
            &c
        ));
        assert!(!is_success(
            &Observation {
                touched_other: true,
                ..ok
            },
            &c
        ));
        let door = Observation {
            joint: JointKind::Revolute,
            travel: 0.015,
            ..ok
        };
        assert!(!is_success(&door, &c));
        assert!(is_success(
            &Observation {
                travel: 0.021,
                ..door
            },
            &c
        ));
    }

    #[test]
    fn orientation_approaches_against_the_normal() {
        let n = Vector::new(1.0, 0.0, 0.0);
        let r = gripper_orientation(n, Rotation::IDENTITY, 0.0);
        assert!((r * Vector::Z + n).length() < 1e-5);
        assert!((r * Vector::Y - Vector::Y).length() < 1e-5);
    }
}

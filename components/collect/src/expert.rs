//! The scripted expert: opens a door or drawer from sim truth (the true handle, joint axis and
//! range), with the graph's gripper, motion generator and physics. It is the upper bound any
//! policy with the same hardware can reach, reported beside every evaluation, and the check
//! that an object set poses tasks the hardware can do at all.
//!
//! # Tasks ([`episode_tasks`])
//! An episode's task is a door or drawer a push or a pull can open (the paper's tasks): one
//! with a handle to grasp ([`TaskKind::Handle`]), or a handle-less one standing ajar with an
//! opening gap at its free edge ([`TaskKind::AjarEdge`]). Closed parts without a handle stay in
//! the objects (they are realistic) but are no task: nothing but friction tricks opens them.
//!
//! # The motion ([`open_part`])
//! After the world settles ([`ExpertConfig::settle_time`]), for a handle: the grip point is the
//! centre of the handle's outermost shape (a bar, or a knob's cap), the tool approaches it
//! along the part's front normal from [`ExpertConfig::approach_distance`] with open fingers
//! (the finger tips kept off the front face), closes across the bar (the handle's canonical
//! `y`) and dwells [`ExpertConfig::close_dwell`]; the grasp counts only if both pads touch the
//! part's link. It then moves rigidly with the part to [`ExpertConfig::open_fraction`] of its
//! range: one straight segment for a drawer, steps of [`ExpertConfig::arc_step_rad`] along the
//! hinge arc for a door (the tool turns with it). It releases, backs off and lets the world
//! settle ([`ExpertConfig::final_settle`]). An ajar handle-less door is hooked: closed fingers
//! go [`ExpertConfig::hook_depth`] behind its free edge, through the gap, and pull it along the
//! arc; an ajar drawer is hooked behind its front's top edge.
//!
//! Success is the task's: the part open by at least [`ExpertConfig::success_fraction`] of its
//! range at the end (after the release), not merely at some moment.

use parta_motion::{CycleInput, Goal, MotionGenerator, MotionState, Setpoint, TrajectoryConfig};
use parta_world::{GripperLink, JointKind, ObjectSpec, PartClass, Pose, Rotation, Vector, World};
use serde::{Deserialize, Serialize};

use crate::error::{CollectError, Result};
use crate::trial::{TrialConfig, gripper_clear, gripper_orientation, gripper_pose};

/// Settings of the expert; defaults in one place ([`ExpertConfig::default`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Simulated time the world settles, at the episode's start, before the tasks are read
    /// and the expert moves (s). Default 0.25.
    pub settle_time: f32,
    /// Start of the straight approach, in front of the grip point (m). Default 0.10.
    pub approach_distance: f32,
    /// Gap kept between the finger tips and the front face on the approach (m). Default 0.004.
    pub face_clearance: f32,
    /// Time the closed fingers dwell before the part is moved (s). Default 0.25.
    pub close_dwell: f32,
    /// The part is moved to this fraction of its range. Default 0.9.
    pub open_fraction: f32,
    /// Angle between the waypoints along a door's arc (rad). Default 0.1.
    pub arc_step_rad: f32,
    /// Speed scaling of the approach and of the motion with the part, in (0, 1]. Default 0.3.
    pub speed_scaling: f64,
    /// Back-off along the front normal after the release (m). Default 0.08.
    pub retreat_distance: f32,
    /// Simulated time the world settles after the release, before success is judged (s).
    /// Default 0.5.
    pub final_settle: f32,
    /// Hook: how far behind a handle-less part's free edge the closed fingers go (m).
    /// Default 0.03.
    pub hook_depth: f32,
    /// A handle-less part is a task when its free edge stands this far out of the closed
    /// position (m): room for the closed fingers' 2 cm and the panel. Default 0.05.
    pub min_gap: f32,
    /// Success: open by at least this fraction of the range at the end. Default 0.5.
    pub success_fraction: f32,
    /// Longest simulated time of one goal (s). Default 40 (a door carried along its arc in 0.1 rad
    /// steps takes ~15 s at the default speed scaling).
    pub goal_timeout: f32,
    /// Limits of the motion generator (`cycle_time` is the world's `dt`). Default: the trials'.
    pub trajectory: TrajectoryConfig,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            settle_time: 0.25,
            approach_distance: 0.10,
            face_clearance: 0.004,
            close_dwell: 0.25,
            open_fraction: 0.9,
            arc_step_rad: 0.1,
            speed_scaling: 0.3,
            retreat_distance: 0.08,
            final_settle: 0.5,
            hook_depth: 0.03,
            min_gap: 0.05,
            success_fraction: 0.5,
            goal_timeout: 40.0,
            trajectory: TrialConfig::default().trajectory,
        }
    }
}

/// What makes a part an episode's task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// A bar or knob to grasp (its part id).
    Handle {
        /// The handle part's id.
        handle: u16,
    },
    /// No handle, but the part stands ajar with a gap at its free edge.
    AjarEdge,
}

/// One door or drawer an episode may target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// The door's or drawer's part id.
    pub part: u16,
    /// Its class.
    pub class: PartClass,
    /// Why it is a task.
    pub kind: TaskKind,
    /// Open fraction at the start.
    pub initial_fraction: f32,
}

/// The tasks of an object in its current state (world truth), handles first, then ajar parts;
/// within each, in part-id order. Parts already open by the success fraction are no task, nor
/// are ajar handle-less parts whose free edge the closed fingers cannot reach from above.
pub fn episode_tasks(world: &World, cfg: &ExpertConfig) -> Vec<Task> {
    let mut tasks = Vec::new();
    for a in world.annotations() {
        let Some(joint) = a.joint.as_ref() else {
            continue;
        };
        if !matches!(a.class, PartClass::HingeDoor | PartClass::SliderDrawer) {
            continue;
        }
        let fraction = world.part_open_fraction(a.id).unwrap_or(0.0);
        if fraction >= cfg.success_fraction {
            continue;
        }
        let handle = world.annotations().iter().find(|h| {
            world.moves_with(h.link, a.link)
                && matches!(
                    h.class,
                    PartClass::LineFixedHandle | PartClass::RoundFixedHandle
                )
        });
        let kind = match handle {
            Some(h) => TaskKind::Handle { handle: h.id },
            None => {
                let q = world.joint_position(a.link).unwrap_or(0.0) - joint.limits[0];
                let gap = match joint.kind {
                    JointKind::Prismatic => q,
                    // The free edge is the panel's far edge from the hinge.
                    JointKind::Revolute => free_edge_radius(a) * q.sin(),
                };
                if gap < cfg.min_gap || reachable_hook(world, a, cfg).is_none() {
                    continue;
                }
                TaskKind::AjarEdge
            }
        };
        tasks.push(Task {
            part: a.id,
            class: a.class,
            kind,
            initial_fraction: fraction,
        });
    }
    tasks.sort_by_key(|t| (matches!(t.kind, TaskKind::AjarEdge), t.part));
    tasks
}

/// Distance from a door's hinge line to its free edge (m), from its rest box and joint.
fn free_edge_radius(a: &parta_world::PartAnnotation) -> f32 {
    let Some(j) = a.joint.as_ref() else {
        return 0.0;
    };
    let c = Vector::from_array(a.frame.center);
    let origin = Vector::from_array(j.origin);
    let axis = Vector::from_array(j.axis).normalize();
    let h = Vector::from_array(a.frame.half_extents);
    // The box's extent away from the hinge line: twice the centre's distance from it.
    let to_centre = (c - origin) - axis * (c - origin).dot(axis);
    2.0 * to_centre.length().max(h.min_element())
}

/// How an attempt ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExpertStatus {
    /// Open by the success fraction at the end.
    Opened,
    /// The fingers did not close on the part.
    NoGrasp,
    /// The motion ran but the part ended short of the success fraction.
    NotOpened,
    /// The motion generator refused a waypoint (outside its workspace, bad start state).
    Unplannable,
    /// A goal ran out of time.
    Timeout,
}

/// One attempt of the expert at one task.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertAttempt {
    /// The task.
    pub task: Task,
    /// How it ended.
    pub status: ExpertStatus,
    /// Highest open fraction reached.
    pub max_fraction: f32,
    /// Open fraction at the end.
    pub final_fraction: f32,
    /// Simulated time of the attempt (s).
    pub sim_time: f32,
}

/// Drives the world with the motion generator, one physics step per cycle.
struct Driver {
    generator: MotionGenerator,
    setpoint: Setpoint,
    now: f64,
    contact: bool,
    goal_id: u64,
    timeout: f64,
}

/// How one goal ended.
enum GoalEnd {
    Done,
    Stopped,
    Refused,
    Timeout,
}

impl Driver {
    fn new(world: &mut World, cfg: &ExpertConfig, start: Pose, fingers: f64) -> Result<Self> {
        let mut tcfg = cfg.trajectory;
        tcfg.cycle_time = world.config().dt as f64;
        let half_open = 0.5 * world.config().gripper.max_opening as f64;
        tcfg.finger_range.max = tcfg.finger_range.max.max(half_open);
        let generator = MotionGenerator::new(tcfg, &gripper_pose(&start, fingers))
            .map_err(|e| CollectError::Trajectory(e.to_string()))?;
        world.reset_gripper(start, (2.0 * fingers) as f32);
        Ok(Self {
            generator,
            setpoint: Setpoint::default(),
            now: 0.0,
            contact: false,
            goal_id: 0,
            timeout: cfg.goal_timeout as f64,
        })
    }

    /// One cycle: a setpoint, one physics step.
    fn step(&mut self, world: &mut World) {
        self.now += world.config().dt as f64;
        self.generator.update(
            &CycleInput {
                now: self.now,
                contact: self.contact,
            },
            &mut self.setpoint,
        );
        let [x, y, z] = self.setpoint.position.map(|v| v as f32);
        let [qx, qy, qz, qw] = self.setpoint.orientation.map(|v| v as f32);
        let pose = Pose::from_parts(
            Vector::new(x, y, z),
            Rotation::from_xyzw(qx, qy, qz, qw).normalize(),
        );
        world.set_gripper_target(
            pose,
            (self.setpoint.fingers[0] + self.setpoint.fingers[1]) as f32,
        );
        world.step();
        self.contact = world.gripper_contacts().iter().any(|c| c.part_id != 0);
    }

    /// Runs `waypoints` as one goal to its end, calling `watch` after every step.
    fn run(
        &mut self,
        world: &mut World,
        waypoints: &[parta_motion::Waypoint],
        mut watch: impl FnMut(&World),
    ) -> GoalEnd {
        self.goal_id += 1;
        let goal = Goal {
            id: self.goal_id,
            stamp: self.now,
            deadline: self.now + self.timeout + 1.0,
            waypoints,
        };
        if self.generator.set_goal(&goal, self.now).is_err() {
            return GoalEnd::Refused;
        }
        let until = self.now + self.timeout;
        loop {
            self.step(world);
            watch(world);
            match self.generator.progress().state {
                MotionState::Done => return GoalEnd::Done,
                MotionState::Stopped(_) => return GoalEnd::Stopped,
                _ => {}
            }
            if self.now >= until {
                return GoalEnd::Timeout;
            }
        }
    }

    /// Holds the last setpoint for `seconds` of simulated time.
    fn hold(&mut self, world: &mut World, seconds: f32, mut watch: impl FnMut(&World)) {
        let until = self.now + seconds as f64;
        while self.now < until {
            self.step(world);
            watch(world);
        }
    }
}

fn waypoint(p: &Pose, fingers: f64, speed_scaling: f64) -> parta_motion::Waypoint {
    let t = p.translation;
    let q = p.rotation;
    parta_motion::Waypoint {
        position: [t.x as f64, t.y as f64, t.z as f64],
        orientation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
        fingers: [fingers, fingers],
        speed_scaling,
        stop_on_contact: false,
    }
}

/// World pose of each collider of part `id` (body pose times the collider's local pose).
fn part_shape_centres(world: &World, id: u16) -> Vec<Vector> {
    world
        .physics()
        .colliders
        .iter()
        .filter(|(_, co)| co.user_data as u16 == id)
        // The shape's own centre: a mesh's convex piece sits at its link's origin.
        .map(|(_, co)| world.collider_pose(co) * co.shape().compute_local_aabb().center())
        .collect()
}

/// The part's joint in the world frame: (kind, a point on the axis, unit axis, limits).
fn world_joint(world: &World, link: usize) -> Option<(JointKind, Vector, Vector, [f32; 2])> {
    let j = world.link_joint(link)?;
    let object = world.object_pose();
    let origin = object * Vector::from_array(j.origin);
    let axis = (object.rotation * Vector::from_array(j.axis)).normalize();
    Some((j.kind, origin, axis, j.limits))
}

/// The tool poses that carry a grasp at `grasp` with the part from joint position `q_from` to
/// `q_to`: one for a drawer, one per [`ExpertConfig::arc_step_rad`] along a door's arc (at
/// most [`parta_motion::MAX_WAYPOINTS`] − 2, leaving room for the release).
fn carry_path(
    grasp: &Pose,
    joint: (JointKind, Vector, Vector),
    q_from: f32,
    q_to: f32,
    cfg: &ExpertConfig,
) -> Vec<Pose> {
    let (kind, origin, axis) = joint;
    match kind {
        JointKind::Prismatic => {
            vec![Pose::from_parts(
                grasp.translation + axis * (q_to - q_from),
                grasp.rotation,
            )]
        }
        JointKind::Revolute => {
            let span = q_to - q_from;
            let max_steps = parta_motion::MAX_WAYPOINTS - 2;
            let steps = ((span / cfg.arc_step_rad).ceil() as usize).clamp(1, max_steps);
            (1..=steps)
                .map(|k| {
                    let turn = Rotation::from_axis_angle(axis, span * k as f32 / steps as f32);
                    Pose::from_parts(
                        origin + turn * (grasp.translation - origin),
                        (turn * grasp.rotation).normalize(),
                    )
                })
                .collect()
        }
    }
}

/// Opens `task`'s part in `world` (see the module docs). The world goes on from where the
/// attempt leaves it, so several attempts can share one episode.
pub fn open_part(world: &mut World, task: &Task, cfg: &ExpertConfig) -> Result<ExpertAttempt> {
    let annotation = world
        .annotation(task.part)
        .cloned()
        .ok_or_else(|| CollectError::Trajectory(format!("no part {}", task.part)))?;
    let link = annotation.link;
    let Some((kind, origin, axis, limits)) = world_joint(world, link) else {
        return Err(CollectError::Trajectory(format!(
            "part {} has no joint",
            task.part
        )));
    };
    let start_time = world.time();
    let fraction = |w: &World| w.part_open_fraction(task.part).unwrap_or(0.0);
    let max_fraction = std::cell::Cell::new(fraction(world));
    let attempt = |status, w: &World| ExpertAttempt {
        task: *task,
        status,
        max_fraction: max_fraction.get().max(fraction(w)),
        final_fraction: fraction(w),
        sim_time: (w.time() - start_time) as f32,
    };

    let q_now = world.joint_position(link).unwrap_or(limits[0]);
    let q_to = limits[0] + cfg.open_fraction * (limits[1] - limits[0]);
    let half_open = 0.5 * world.config().gripper.max_opening as f64;
    let g = world.config().gripper.clone();
    let pad_tip = g.pad_half_extents[2];

    // Grip point, approach normal and tool orientation.
    let (grasp, normal, fingers_closed) = match task.kind {
        TaskKind::Handle { handle } => {
            let Some((frame_pose, frame)) = world.part_frame_world(handle) else {
                return Err(CollectError::Trajectory(format!("no handle {handle}")));
            };
            let n = (frame_pose.rotation * Vector::X).normalize();
            let centres = part_shape_centres(world, handle);
            let outermost = centres
                .iter()
                .copied()
                .max_by(|a, b| a.dot(n).total_cmp(&b.dot(n)))
                .unwrap_or(frame_pose.translation);
            // The front face the handle stands on: the back of the handle's box.
            let face = frame_pose.translation.dot(n) - frame.half_extents[0];
            let depth = outermost.dot(n).max(face + pad_tip + cfg.face_clearance);
            let point = outermost + n * (depth - outermost.dot(n));
            let rot = gripper_orientation(n, frame_pose.rotation, 0.0);
            (Pose::from_parts(point, rot), n, 0.0)
        }
        TaskKind::AjarEdge => match reachable_hook(world, &annotation, cfg) {
            Some((pose, n)) => (pose, n, 0.0),
            None => return Ok(attempt(ExpertStatus::Unplannable, world)),
        },
    };
    let hooking = matches!(task.kind, TaskKind::AjarEdge);
    // A hook travels with closed fingers; a grasp approaches open.
    let approach_fingers = if hooking { fingers_closed } else { half_open };
    let pre = Pose::from_parts(
        grasp.translation + normal * cfg.approach_distance,
        grasp.rotation,
    );

    // Settle, parked at the approach start (it must be free to begin there; a hook's palm may
    // brush a neighbour, see `reachable_hook`).
    let free = if hooking {
        pads_clear(world, &pre)
    } else {
        gripper_clear(world, &pre, (2.0 * approach_fingers) as f32)
    };
    if !free {
        return Ok(attempt(ExpertStatus::Unplannable, world));
    }
    let mut driver = Driver::new(world, cfg, pre, approach_fingers)?;
    let mut watch = |w: &World| max_fraction.set(max_fraction.get().max(fraction(w)));

    let s = cfg.speed_scaling;
    if !matches!(
        driver.run(world, &[waypoint(&grasp, approach_fingers, s)], &mut watch),
        GoalEnd::Done
    ) {
        return Ok(attempt(ExpertStatus::Unplannable, world));
    }
    if !hooking {
        match driver.run(world, &[waypoint(&grasp, fingers_closed, 1.0)], &mut watch) {
            GoalEnd::Done => {}
            GoalEnd::Timeout => return Ok(attempt(ExpertStatus::Timeout, world)),
            _ => return Ok(attempt(ExpertStatus::Unplannable, world)),
        }
        driver.hold(world, cfg.close_dwell, &mut watch);
        let mut pads = [false; 2];
        for c in world.gripper_contacts() {
            let on_link = world
                .annotation(c.part_id)
                .is_some_and(|a| world.moves_with(a.link, link));
            match c.gripper_link {
                GripperLink::LeftFinger if on_link => pads[0] = true,
                GripperLink::RightFinger if on_link => pads[1] = true,
                _ => {}
            }
        }
        if !(pads[0] && pads[1]) {
            let back = Pose::from_parts(
                grasp.translation + normal * cfg.retreat_distance,
                grasp.rotation,
            );
            driver.run(
                world,
                &[
                    waypoint(&grasp, half_open, 1.0),
                    waypoint(&back, half_open, s),
                ],
                &mut watch,
            );
            return Ok(attempt(ExpertStatus::NoGrasp, world));
        }
    }

    // Carry the part open, from where the joint is now (it may have moved while grasping).
    let q_start = world.joint_position(link).unwrap_or(q_now);
    let path = carry_path(
        &grasp,
        (kind, origin, axis),
        q_start,
        q_to.max(q_start),
        cfg,
    );
    let mut waypoints: Vec<_> = path
        .iter()
        .map(|p| waypoint(p, fingers_closed, s))
        .collect();
    let end = path.last().copied().unwrap_or(grasp);
    let end_normal = (end.rotation * Vector::Z) * -1.0;
    let back = Pose::from_parts(
        end.translation + end_normal * cfg.retreat_distance,
        end.rotation,
    );
    waypoints.push(waypoint(&end, half_open, 1.0));
    waypoints.push(waypoint(&back, half_open, s));
    let ended = driver.run(world, &waypoints, &mut watch);
    driver.hold(world, cfg.final_settle, &mut watch);
    let status = match ended {
        GoalEnd::Refused => ExpertStatus::Unplannable,
        GoalEnd::Timeout => ExpertStatus::Timeout,
        GoalEnd::Done | GoalEnd::Stopped => {
            if fraction(world) >= cfg.success_fraction {
                ExpertStatus::Opened
            } else {
                ExpertStatus::NotOpened
            }
        }
    };
    Ok(attempt(status, world))
}

/// [`hook_pose`] if the closed fingers reach it: the two pads clear everything at the hook
/// pose and on the straight way down to it from [`ExpertConfig::approach_distance`] above (a
/// table top or a control strip above the edge blocks them). The palm is not checked: it sits
/// on a force-capped spring and may brush a neighbouring front.
fn reachable_hook(
    world: &World,
    a: &parta_world::PartAnnotation,
    cfg: &ExpertConfig,
) -> Option<(Pose, Vector)> {
    let (kind, origin, axis, _) = world_joint(world, a.link)?;
    let (pose, normal) = hook_pose(world, a, (kind, origin, axis), cfg)?;
    let clear = (0..=8).all(|k| {
        let lift = cfg.approach_distance * k as f32 / 8.0;
        let at = Pose::from_parts(pose.translation + normal * lift, pose.rotation);
        pads_clear(world, &at)
    });
    clear.then_some((pose, normal))
}

/// Whether the closed pads at TCP pose `tcp` keep 2 mm from every object and floor collider.
fn pads_clear(world: &World, tcp: &Pose) -> bool {
    use rapier3d::parry::shape::Cuboid;
    let [fx, fy, fz] = world.config().gripper.pad_half_extents;
    let m = 0.002;
    // Closed: the two pads side by side across the closing axis, as one box.
    let pads = Cuboid::new(Vector::new(fx + m, 2.0 * fy + m, fz + m));
    world.physics().colliders.iter().all(|(_, co)| {
        if co.user_data as u16 == parta_world::GRIPPER_LABEL {
            return true;
        }
        let pose = world.collider_pose(co);
        !rapier3d::parry::query::intersection_test(tcp, &pads, &pose, co.shape())
            .map(|r| r.intersecting)
            .unwrap_or(true)
    })
}

/// Where closed fingers hook a handle-less ajar part, coming down from above: behind a door
/// near the top of its free edge, or behind a drawer's front. The tool points down, its thin
/// side (the pads' 2 cm) across the panel. Returns the hook pose and the approach normal (up).
fn hook_pose(
    world: &World,
    a: &parta_world::PartAnnotation,
    joint: (JointKind, Vector, Vector),
    cfg: &ExpertConfig,
) -> Option<(Pose, Vector)> {
    let (frame_pose, frame) = world.part_frame_world(a.id)?;
    let (kind, origin, axis) = joint;
    let r = frame_pose.rotation;
    let (x, y, z) = (r * Vector::X, r * Vector::Y, r * Vector::Z);
    let c = frame_pose.translation;
    let h = Vector::from_array(frame.half_extents);
    let up = world.object_pose().rotation * Vector::Z;
    let pad = world.config().gripper.pad_half_extents[0];
    let behind = |face: Vector, thickness: f32| face - x * (thickness + 0.005 + pad);
    let point = match kind {
        JointKind::Revolute => {
            let radial = {
                let d = c - origin;
                (d - axis * d.dot(axis)).normalize_or_zero()
            };
            if radial.length() < 0.5 {
                return None;
            }
            // The panel axis the radial runs along, and the other one.
            let (along, across, ha, hb) = if y.dot(radial).abs() >= z.dot(radial).abs() {
                (y * y.dot(radial).signum(), z, h.y, h.z)
            } else {
                (z * z.dot(radial).signum(), y, h.z, h.y)
            };
            let mut edge = c + along * ha - along * cfg.hook_depth;
            // Toward the top of a vertical free edge (side hinges); a flap's edge is level.
            if across.dot(up).abs() > 0.5 {
                edge += across * across.dot(up).signum() * (hb - 0.02);
            }
            behind(edge + x * h.x, 2.0 * h.x) - up * 0.02
        }
        JointKind::Prismatic => {
            // Behind the front panel (the outermost 3 cm of the part), 2 cm below its top.
            let face = c + x * h.x;
            behind(face, 0.03) + up * (z.dot(up).signum() * h.z - 0.02)
        }
    };
    let tool_z = -up;
    let tool_x = (x - up * x.dot(up)).normalize_or_zero();
    if tool_x.length() < 0.5 {
        return None;
    }
    let tool_y = tool_z.cross(tool_x);
    let rot =
        Rotation::from_mat3(&rapier3d::math::Mat3::from_cols(tool_x, tool_y, tool_z)).normalize();
    Some((Pose::from_parts(point, rot), up))
}

/// One expert episode on `spec`: every task in turn in the same world (handles first) until
/// one part is open by the success fraction at the end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertEpisode {
    /// The object's tasks at the start.
    pub tasks: Vec<Task>,
    /// The attempts made, in order.
    pub attempts: Vec<ExpertAttempt>,
    /// Whether a task's part ended open by the success fraction.
    pub success: bool,
}

/// Runs the expert on `spec` in a fresh world built with `world_config`.
pub fn run_expert_episode(
    spec: &ObjectSpec,
    world_config: &parta_world::WorldConfig,
    cfg: &ExpertConfig,
    max_attempts: usize,
) -> Result<ExpertEpisode> {
    let world = World::from_spec(spec, world_config.clone())
        .map_err(|source| CollectError::World { scene: 0, source })?;
    run_expert_in(world, cfg, max_attempts).map(|(episode, _)| episode)
}

/// Holds the gripper where it starts for the config's settle time: the world settles before
/// the tasks are read off it and any grip point is computed from it.
pub fn settle(world: &mut World, cfg: &ExpertConfig) {
    let parked = world.gripper_state();
    world.set_gripper_target(parked.pose, parked.finger_width);
    let steps = (cfg.settle_time / world.config().dt).ceil() as usize;
    for _ in 0..steps {
        world.step();
    }
}

/// One expert episode in `world` (fresh: it settles first), as [`run_expert_episode`]; the
/// world comes back as the episode left it, for reading any part's final state.
pub fn run_expert_in(
    mut world: World,
    cfg: &ExpertConfig,
    max_attempts: usize,
) -> Result<(ExpertEpisode, World)> {
    settle(&mut world, cfg);
    let tasks = episode_tasks(&world, cfg);
    let mut attempts = Vec::new();
    for task in tasks.iter().take(max_attempts) {
        let attempt = open_part(&mut world, task, cfg)?;
        attempts.push(attempt);
        if attempt.status == ExpertStatus::Opened {
            break;
        }
    }
    let success = tasks.iter().any(|t| {
        world
            .part_open_fraction(t.part)
            .is_some_and(|f| f >= cfg.success_fraction)
    });
    Ok((
        ExpertEpisode {
            tasks,
            attempts,
            success,
        },
        world,
    ))
}

/// The expert on each task of an object alone: for every task of a fresh, settled world from
/// `build`, one attempt in a fresh world of its own, so each part's result depends on that
/// part only (which parts the gripper, the motion and the physics can open). In task order.
pub fn run_expert_per_task(
    build: impl Fn() -> Result<World>,
    cfg: &ExpertConfig,
) -> Result<Vec<ExpertAttempt>> {
    let mut first = build()?;
    settle(&mut first, cfg);
    let tasks = episode_tasks(&first, cfg);
    drop(first);
    tasks
        .iter()
        .map(|task| {
            let mut world = build()?;
            settle(&mut world, cfg);
            open_part(&mut world, task, cfg)
        })
        .collect()
}

/// One object of an expert evaluation: a generated object with the default world.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExpertJob {
    /// Category.
    pub category: parta_world::Category,
    /// Split.
    pub split: parta_world::Split,
    /// Object seed.
    pub seed: u64,
}

/// What the expert did on one [`ExpertJob`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertResult {
    /// The object.
    pub job: ExpertJob,
    /// The episode.
    pub episode: ExpertEpisode,
}

/// Runs the expert on every job in parallel on `threads` workers (all cores when `None`),
/// calling `on_done` as each finishes; results come back in job order. Each episode is
/// deterministic (one world per job, stepped on one thread), so the results do not depend on
/// the thread count.
pub fn run_expert_batch(
    jobs: &[ExpertJob],
    cfg: &ExpertConfig,
    threads: Option<usize>,
    on_done: impl Fn(&ExpertResult) + Sync,
) -> Result<Vec<ExpertResult>> {
    use rayon::prelude::*;
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n.max(1));
    }
    let pool = builder
        .build()
        .map_err(|e| crate::error::config_err("threads", e.to_string()))?;
    let generator = parta_world::Generator::new(parta_world::GeneratorConfig::default())
        .map_err(|source| CollectError::World { scene: 0, source })?;
    let world_config = parta_world::WorldConfig::default();
    pool.install(|| {
        jobs.par_iter()
            .map(|job| {
                let spec = generator.generate(job.category, job.split, job.seed);
                let episode = run_expert_episode(&spec, &world_config, cfg, 4)?;
                let result = ExpertResult { job: *job, episode };
                on_done(&result);
                Ok(result)
            })
            .collect()
    })
}

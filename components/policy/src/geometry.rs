//! Gripper frames and the waypoints of each primitive.
//!
//! The conventions are those `parta collect` recorded its trials with (so a trained
//! affordance transfers; the few lines are copied, not shared, to keep the policy free of the
//! simulator): the TCP's approach axis `+z` is `−n` (`n` the point's outward normal), its
//! closing axis `+y` is the acted part's canonical `y` projected onto the plane normal to `n`
//! (canonical `z` when that projection is shorter than 0.3, the normal's tangent `t` when that
//! vanishes too), `+x = y × z`. All waypoints of a step keep that orientation.
//!
//! Goals per primitive (`c` = contact speed, `i` = interaction speed, `t` = transit speed):
//!
//! - **pull**, goal 1 (*approach*): stand-off `p + n (d_pre + s)` open (t) → pre-contact
//!   `p + n d_pre` open (t) → grasp `p − n d_grasp` open (c, **stop on contact**). The
//!   trajectory ends a goal at the first contact (`Aborted`/`Contact`), so the close and pull
//!   that follow must be a second goal, planned from where the gripper stopped.
//!   Goal 2 (*interact*): close at the measured position `h` (i) → pull `h + d L_pull`
//!   closed (i) → release there, open (i) → retreat `h + d L_pull + n r` open (t).
//! - **push**, one goal: stand-off `p + n (tip + clearance + s)` closed (t) → pre-contact
//!   `p + n (tip + clearance)` closed (t) → contact `p + n (tip + gap)` closed (c) → push
//!   `contact + d L_push` closed (i) → retreat `+ n r` closed (t) → release there, open (i).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use parta_schemas::{MAX_WAYPOINTS, Pose, Primitive, Waypoint, segment_flags};

use crate::opening::Hinge;
use crate::settings::PolicySettings;

/// A world-frame vector, m or unitless.
pub type Vec3 = Vector3<f64>;
/// A world-frame rotation.
pub type Rotation = UnitQuaternion<f64>;

/// The tangent frame `(t, b)` of a unit normal, as `parta collect`'s direction scheme defines
/// it: `t = normalize(a × n)`, `b = n × t`, `a` = world `z`, or world `x` when `|n · z| > 0.9`.
pub fn tangent_frame(n: &Vec3) -> (Vec3, Vec3) {
    let a = if n.z.abs() > 0.9 {
        Vec3::x()
    } else {
        Vec3::z()
    };
    let t = a.cross(n).normalize();
    (t, n.cross(&t))
}

/// The TCP orientation for acting at a point with unit normal `n` on a part whose canonical
/// frame has world rotation `part` (see the module docs).
pub fn gripper_orientation(n: &Vec3, part: &Rotation) -> Rotation {
    let z = -n.normalize();
    let project = |v: Vec3| v - v.dot(&z) * z;
    let mut y = project(part * Vec3::y());
    if y.norm() < 0.3 {
        y = project(part * Vec3::z());
    }
    if y.norm() < 1e-3 {
        y = tangent_frame(&-z).0;
    }
    let y = y.normalize();
    let x = y.cross(&z);
    let m = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
}

/// How a pull moves once the fingers have closed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PullPath {
    /// Along the action's direction by this distance (m).
    Straight {
        /// Travel (m).
        distance: f64,
    },
    /// About a hinge by this angle (rad), the gripper turning with the part.
    Arc {
        /// The line to turn about (a positive angle opens).
        hinge: Hinge,
        /// The angle (rad).
        angle: f64,
    },
}

/// One chosen action, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Action {
    /// The interaction point (m).
    pub point: Vec3,
    /// Outward unit normal at the point.
    pub normal: Vec3,
    /// Unit direction of the motion after contact.
    pub direction: Vec3,
    /// Pull or push.
    pub primitive: Primitive,
    /// Rotation of the acted part's canonical frame.
    pub part_rotation: Rotation,
    /// The motion after a pull's grasp or a push's contact; `None`: along `direction` by
    /// [`PolicySettings::pull_distance_m`] or [`PolicySettings::push_distance_m`] (the
    /// trials' motions).
    pub path: Option<PullPath>,
    /// A hook ([`crate::hook`]): a push whose closed fingers come down (`normal` up) behind
    /// a panel with no handle and draw it open along `path`.
    pub hook: bool,
}

impl Action {
    /// The TCP orientation of every waypoint of this action.
    pub fn orientation(&self) -> Rotation {
        gripper_orientation(&self.normal, &self.part_rotation)
    }

    /// The pull's motion after the grasp, the trials' straight one when none was chosen.
    pub fn pull_path(&self, s: &PolicySettings) -> PullPath {
        self.path.unwrap_or(PullPath::Straight {
            distance: s.pull_distance_m,
        })
    }

    /// The push's motion after the contact, the trials' straight one when none was chosen.
    pub fn push_path(&self, s: &PolicySettings) -> PullPath {
        self.path.unwrap_or(PullPath::Straight {
            distance: s.push_distance_m,
        })
    }
}

/// What a goal is for; decides how its terminal status is judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalKind {
    /// Pull's approach: ends `Done` or `Aborted`/`Contact`, both fine.
    Approach,
    /// The motion along the direction, release and retreat.
    Interact,
    /// Open the fingers and back off after a failed interaction.
    Release,
    /// Stop where the gripper is (on abort).
    Hold,
    /// Back to where the episode started, out of the camera's way, before looking again.
    Park,
}

impl GoalKind {
    /// Lower-case name for logs.
    pub fn name(self) -> &'static str {
        match self {
            GoalKind::Approach => "approach",
            GoalKind::Interact => "interact",
            GoalKind::Release => "release",
            GoalKind::Hold => "hold",
            GoalKind::Park => "park",
        }
    }
}

/// Waypoints of one goal.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalPlan {
    /// What it is for.
    pub kind: GoalKind,
    /// 1..=16 waypoints.
    pub waypoints: Vec<Waypoint>,
}

/// Why a step's waypoints cannot be sent.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A waypoint lies outside the workspace box.
    #[error("waypoint {index} at {position:?} m is outside the workspace")]
    OutsideWorkspace {
        /// Index in the goal.
        index: usize,
        /// Its position.
        position: [f64; 3],
    },
}

fn waypoint(p: Vec3, q: &Rotation, fingers: f64, speed: f64, flags: u32) -> Waypoint {
    let c = q.coords;
    Waypoint {
        pose: Pose {
            position: [p.x, p.y, p.z],
            orientation: [c.x, c.y, c.z, c.w],
        },
        finger_targets: [fingers, fingers],
        speed_scale: speed,
        flags,
        reserved: 0,
    }
}

fn checked(
    kind: GoalKind,
    waypoints: Vec<Waypoint>,
    s: &PolicySettings,
) -> Result<GoalPlan, PlanError> {
    if let Some((index, w)) = waypoints
        .iter()
        .enumerate()
        .find(|(_, w)| !s.in_workspace(&w.pose.position))
    {
        return Err(PlanError::OutsideWorkspace {
            index,
            position: w.pose.position,
        });
    }
    Ok(GoalPlan { kind, waypoints })
}

/// Pull, goal 1: to the approach line, then to the grasp pose (stopping at the first contact
/// with [`PolicySettings::pull_stops_on_contact`]).
pub fn pull_approach(a: &Action, s: &PolicySettings) -> Result<GoalPlan, PlanError> {
    let (p, n, q) = (a.point, a.normal, a.orientation());
    let open = s.finger_open_m;
    let pre = p + n * s.pre_grasp_distance_m;
    let waypoints = vec![
        waypoint(
            pre + n * s.approach_standoff_m,
            &q,
            open,
            s.transit_speed_scale,
            0,
        ),
        waypoint(pre, &q, open, s.transit_speed_scale, 0),
        waypoint(
            p - n * s.grasp_depth_m,
            &q,
            open,
            s.contact_speed_scale,
            if s.pull_stops_on_contact {
                segment_flags::STOP_ON_CONTACT
            } else {
                0
            },
        ),
    ];
    checked(GoalKind::Approach, waypoints, s)
}

/// Largest angle between two waypoints of an arc (rad): a chord of a 0.1 rad step is within
/// 0.13 % of the arc, so the grasped handle follows the door's swing.
pub const ARC_STEP_RAD: f64 = 0.1;

/// The waypoints of `path` from `start` (TCP orientation `q`, fingers at `fingers`, moving
/// along `direction` when straight), appended to `waypoints`, which keeps `reserve` of the
/// goal's [`MAX_WAYPOINTS`] free for what follows; returns where the motion ends and how the
/// gripper turned on the way. An arc is cut short before its first waypoint whose own retreat
/// along the turned `normal` would leave the workspace (the part opens less, the step is not
/// lost); refused only when not even its first step fits.
fn follow_path(
    path: PullPath,
    (start, q, direction, normal): (&Vec3, &Rotation, &Vec3, &Vec3),
    (fingers, reserve): (f64, usize),
    waypoints: &mut Vec<Waypoint>,
    s: &PolicySettings,
) -> Result<(Vec3, Rotation), PlanError> {
    let speed = s.interaction_speed_scale;
    match path {
        PullPath::Straight { distance } => {
            let end = start + direction * distance;
            waypoints.push(waypoint(end, q, fingers, speed, 0));
            Ok((end, Rotation::identity()))
        }
        PullPath::Arc { hinge, angle } => {
            let room = MAX_WAYPOINTS
                .saturating_sub(waypoints.len() + reserve)
                .max(1);
            let steps = ((angle.abs() / ARC_STEP_RAD).ceil() as usize).clamp(1, room);
            let inside = |p: &Vec3| s.in_workspace(&[p.x, p.y, p.z]);
            let first = waypoints.len();
            let mut last = None;
            for k in 1..=steps {
                let (r, t) = hinge.motion(angle * k as f64 / steps as f64);
                let p = r * start + t;
                // The arc may end here only if the retreat from here stays inside too.
                if !(inside(&p) && inside(&(p + r * normal * s.retreat_distance_m))) {
                    break;
                }
                waypoints.push(waypoint(p, &(r * q), fingers, speed, 0));
                last = Some((p, r));
            }
            last.ok_or_else(|| {
                let (r, t) = hinge.motion(angle / steps as f64);
                let p = r * start + t;
                PlanError::OutsideWorkspace {
                    index: first,
                    position: [p.x, p.y, p.z],
                }
            })
        }
    }
}

/// Pull, goal 2: close where the approach ended (`here`, measured), pull along the action's
/// path ([`follow_path`]), release, retreat.
pub fn pull_interaction(
    a: &Action,
    here: &Vec3,
    s: &PolicySettings,
) -> Result<GoalPlan, PlanError> {
    let q = a.orientation();
    let (open, closed) = (s.finger_open_m, s.finger_closed_m);
    let speed = s.interaction_speed_scale;
    let mut waypoints = vec![waypoint(*here, &q, closed, speed, 0)];
    // The release and retreat take two more of the goal's waypoints.
    let (end, turned) = follow_path(
        a.pull_path(s),
        (here, &q, &a.direction, &a.normal),
        (closed, 2),
        &mut waypoints,
        s,
    )?;
    let end_q = turned * q;
    waypoints.push(waypoint(end, &end_q, open, speed, 0));
    waypoints.push(waypoint(
        end + turned * a.normal * s.retreat_distance_m,
        &end_q,
        open,
        s.transit_speed_scale,
        0,
    ));
    checked(GoalKind::Interact, waypoints, s)
}

/// Push, the one goal: closed fingers to just off the surface, along the action's path
/// ([`follow_path`]), retreat, release.
pub fn push_motion(a: &Action, s: &PolicySettings) -> Result<GoalPlan, PlanError> {
    let (p, n, q) = (a.point, a.normal, a.orientation());
    let (open, closed) = (s.finger_open_m, s.finger_closed_m);
    let pre = p + n * (s.finger_tip_offset_m + s.push_clearance_m);
    let contact = p + n * (s.finger_tip_offset_m + s.push_contact_gap_m);
    let mut waypoints = vec![
        waypoint(
            pre + n * s.approach_standoff_m,
            &q,
            closed,
            s.transit_speed_scale,
            0,
        ),
        waypoint(pre, &q, closed, s.transit_speed_scale, 0),
        waypoint(contact, &q, closed, s.contact_speed_scale, 0),
    ];
    // The retreat and release take two more of the goal's waypoints.
    let (end, turned) = follow_path(
        a.push_path(s),
        (&contact, &q, &a.direction, &n),
        (closed, 2),
        &mut waypoints,
        s,
    )?;
    let end_q = turned * q;
    let retreat = end + turned * n * s.retreat_distance_m;
    waypoints.push(waypoint(retreat, &end_q, closed, s.transit_speed_scale, 0));
    waypoints.push(waypoint(
        retreat,
        &end_q,
        open,
        s.interaction_speed_scale,
        0,
    ));
    checked(GoalKind::Interact, waypoints, s)
}

/// After a failed interaction: open the fingers where the gripper is (`here`), then back off
/// along the normal, so the next approach does not drag a grasped part.
pub fn release(a: &Action, here: &Vec3, s: &PolicySettings) -> Result<GoalPlan, PlanError> {
    let q = a.orientation();
    let waypoints = vec![
        waypoint(*here, &q, s.finger_open_m, s.interaction_speed_scale, 0),
        waypoint(
            here + a.normal * s.retreat_distance_m,
            &q,
            s.finger_open_m,
            s.transit_speed_scale,
            0,
        ),
    ];
    checked(GoalKind::Release, waypoints, s)
}

/// After a step: back off along the action's normal, then to `home` (the gripper's pose at the
/// first observation) with open fingers, so the next observation sees the part, not the gripper.
pub fn park(
    a: &Action,
    here: &Vec3,
    home: &Pose,
    s: &PolicySettings,
) -> Result<GoalPlan, PlanError> {
    let q = rotation(home);
    let open = s.finger_open_m;
    let waypoints = vec![
        waypoint(
            here + a.normal * s.retreat_distance_m,
            &a.orientation(),
            open,
            s.transit_speed_scale,
            0,
        ),
        waypoint(position(home), &q, open, s.transit_speed_scale, 0),
    ];
    checked(GoalKind::Park, waypoints, s)
}

/// The first goal of a step: pull's approach, or the whole push.
pub fn first_goal(a: &Action, s: &PolicySettings) -> Result<GoalPlan, PlanError> {
    match a.primitive {
        Primitive::Pull => pull_approach(a, s),
        Primitive::Push => push_motion(a, s),
    }
}

/// A goal that stops the gripper at `pose` with the fingers where they are (clamped to the
/// open..closed range the policy commands). Not workspace-checked: it is where the robot is.
pub fn hold(pose: &Pose, fingers: [f64; 2], s: &PolicySettings) -> GoalPlan {
    let clamp = |f: f64| f.clamp(s.finger_closed_m, s.finger_open_m);
    GoalPlan {
        kind: GoalKind::Hold,
        waypoints: vec![Waypoint {
            pose: *pose,
            finger_targets: fingers.map(clamp),
            speed_scale: 1.0,
            flags: 0,
            reserved: 0,
        }],
    }
}

/// Takes the points inside the gripper's own volume (`min`..`max` in the frame of `tcp`) out
/// of every part (instance −1); returns how many. The camera sees the gripper wherever it
/// stopped after a step, and the segmentation gives it a part of its own.
pub fn remove_gripper_points(
    points: &mut [parta_schemas::PointAffordance],
    tcp: &Pose,
    min: &[f64; 3],
    max: &[f64; 3],
) -> usize {
    if (0..3).any(|i| min[i] >= max[i]) {
        return 0;
    }
    let (origin, to_tcp) = (position(tcp), rotation(tcp).inverse());
    let mut removed = 0;
    for p in points.iter_mut().filter(|p| p.instance >= 0) {
        let local = to_tcp * (crate::opening::point_position(p) - origin);
        if (0..3).all(|i| local[i] >= min[i] && local[i] <= max[i]) {
            p.instance = -1;
            removed += 1;
        }
    }
    removed
}

/// A pose's position as a vector.
pub fn position(p: &Pose) -> Vec3 {
    Vec3::from(p.position)
}

/// A pose's orientation as a rotation (normalized).
pub fn rotation(p: &Pose) -> Rotation {
    let [x, y, z, w] = p.orientation;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn door_action(primitive: Primitive) -> Action {
        Action {
            point: Vec3::new(0.6, 0.1, 0.8),
            normal: Vec3::x(),
            direction: Vec3::new(0.6, -0.8, 0.0),
            primitive,
            part_rotation: Rotation::identity(),
            path: None,
            hook: false,
        }
    }

    fn pos(w: &Waypoint) -> Vec3 {
        Vec3::from(w.pose.position)
    }

    fn rot(w: &Waypoint) -> Rotation {
        rotation(&w.pose)
    }

    #[test]
    fn approach_is_against_the_normal_and_closing_axis_across_it() {
        for n in [
            Vec3::x(),
            Vec3::new(0.3, -0.8, 0.2).normalize(),
            Vec3::z(),
            -Vec3::y(),
        ] {
            let part = Rotation::from_euler_angles(0.3, -0.2, 0.9);
            let q = gripper_orientation(&n, &part);
            assert!((q * Vec3::z() + n).norm() < 1e-9, "approach for {n:?}");
            let y = q * Vec3::y();
            assert!(y.dot(&n).abs() < 1e-9, "closing axis ⟂ n for {n:?}");
            let x = q * Vec3::x();
            assert!(
                (x - y.cross(&(q * Vec3::z()))).norm() < 1e-9,
                "right-handed"
            );
            // The closing axis follows the part's canonical y where it can.
            let py = part * Vec3::y();
            let projected = py - py.dot(&n) * n;
            if projected.norm() >= 0.3 {
                assert!((y - projected.normalize()).norm() < 1e-9);
            }
        }
        // A door facing +x with an identity canonical frame: fingers close along world y.
        let q = gripper_orientation(&Vec3::x(), &Rotation::identity());
        assert!((q * Vec3::y() - Vec3::y()).norm() < 1e-9);
    }

    #[test]
    fn pull_waypoints_sit_at_the_offsets_with_the_right_fingers() {
        let s = PolicySettings::default();
        let a = door_action(Primitive::Pull);
        let g = pull_approach(&a, &s).unwrap();
        assert_eq!(g.kind, GoalKind::Approach);
        assert_eq!(g.waypoints.len(), 3);
        let p = a.point;
        let pre = p + Vec3::x() * s.pre_grasp_distance_m;
        assert!((pos(&g.waypoints[0]) - (pre + Vec3::x() * s.approach_standoff_m)).norm() < 1e-12);
        assert!((pos(&g.waypoints[1]) - pre).norm() < 1e-12);
        assert!((pos(&g.waypoints[2]) - (p - Vec3::x() * s.grasp_depth_m)).norm() < 1e-12);
        for w in &g.waypoints {
            assert_eq!(w.finger_targets, [s.finger_open_m; 2], "approach open");
            assert!((rot(w) * Vec3::z() + a.normal).norm() < 1e-9);
        }
        assert_eq!(g.waypoints[2].flags, segment_flags::STOP_ON_CONTACT);
        assert_eq!(g.waypoints[0].flags | g.waypoints[1].flags, 0);
        let compliant = PolicySettings {
            pull_stops_on_contact: false,
            ..PolicySettings::default()
        };
        let g_through = pull_approach(&a, &compliant).unwrap();
        assert_eq!(
            g_through.waypoints[2].flags, 0,
            "to the grasp pose, through contact"
        );
        assert_eq!(
            g_through.waypoints[..2],
            g.waypoints[..2],
            "the same way in otherwise"
        );

        let here = Vec3::new(0.595, 0.1, 0.8);
        let g = pull_interaction(&a, &here, &s).unwrap();
        let fingers: Vec<f64> = g.waypoints.iter().map(|w| w.finger_targets[0]).collect();
        assert_eq!(
            fingers,
            [
                s.finger_closed_m,
                s.finger_closed_m,
                s.finger_open_m,
                s.finger_open_m
            ]
        );
        assert!((pos(&g.waypoints[0]) - here).norm() < 1e-12);
        let end = here + a.direction * s.pull_distance_m;
        assert!((pos(&g.waypoints[1]) - end).norm() < 1e-12);
        assert!((pos(&g.waypoints[2]) - end).norm() < 1e-12);
        assert!((pos(&g.waypoints[3]) - (end + a.normal * s.retreat_distance_m)).norm() < 1e-12);
        assert!(g.waypoints.iter().all(|w| w.flags == 0));
    }

    #[test]
    fn push_keeps_fingers_closed_until_the_release() {
        let s = PolicySettings::default();
        let a = door_action(Primitive::Push);
        let g = first_goal(&a, &s).unwrap();
        assert_eq!(g.waypoints.len(), 6);
        let contact = a.point + a.normal * (s.finger_tip_offset_m + s.push_contact_gap_m);
        assert!((pos(&g.waypoints[2]) - contact).norm() < 1e-12);
        let end = contact + a.direction * s.push_distance_m;
        assert!((pos(&g.waypoints[3]) - end).norm() < 1e-12);
        for w in &g.waypoints[..5] {
            assert_eq!(w.finger_targets, [s.finger_closed_m; 2]);
        }
        assert_eq!(g.waypoints[5].finger_targets, [s.finger_open_m; 2]);
        // Pre-contact is the clearance in front of the contact pose.
        let gap = (pos(&g.waypoints[1]) - contact).dot(&a.normal);
        assert!((gap - (s.push_clearance_m - s.push_contact_gap_m)).abs() < 1e-12);
        assert!(g.waypoints.iter().all(|w| w.flags == 0));
    }

    #[test]
    fn the_grippers_own_points_leave_their_part() {
        // The gripper pointing down (+z of the TCP toward −z of the world) at 0.5 m height.
        let tcp = Pose {
            position: [0.3, 0.0, 0.5],
            orientation: [1.0, 0.0, 0.0, 0.0],
        };
        let at = |x: f32, y: f32, z: f32, instance: i16| parta_schemas::PointAffordance {
            position: [x, y, z],
            instance,
            ..Default::default()
        };
        let mut points = [
            at(0.3, 0.0, 0.5, 3),   // the TCP itself
            at(0.3, 0.1, 0.56, 3),  // the palm's end, above the TCP (TCP z −0.06, y 0.1)
            at(0.3, 0.0, 0.465, 3), // 3.5 cm below the TCP: past the finger tips, inside
            at(0.3, 0.0, 0.45, 2),  // 5 cm below: the surface the gripper backed off from
            at(0.36, 0.0, 0.5, 2),  // 6 cm to the side along the TCP's x
            at(0.3, 0.0, 0.5, -1),  // already no part's
        ];
        use crate::settings::{SIM_GRIPPER_BOX_MAX_M, SIM_GRIPPER_BOX_MIN_M};
        let removed = remove_gripper_points(
            &mut points,
            &tcp,
            &SIM_GRIPPER_BOX_MIN_M,
            &SIM_GRIPPER_BOX_MAX_M,
        );
        assert_eq!(removed, 3);
        let instances: Vec<i16> = points.iter().map(|p| p.instance).collect();
        assert_eq!(instances, [-1, -1, -1, 2, 2, -1]);
        // Equal corners filter nothing.
        let mut again = [at(0.3, 0.0, 0.5, 3)];
        assert_eq!(
            remove_gripper_points(&mut again, &tcp, &[0.0; 3], &[0.0; 3]),
            0
        );
        assert_eq!(again[0].instance, 3);
    }

    #[test]
    fn waypoints_outside_the_workspace_are_refused() {
        let s = PolicySettings::default();
        let mut a = door_action(Primitive::Pull);
        a.point = Vec3::new(1.99, 0.0, 0.5);
        assert!(matches!(
            pull_approach(&a, &s),
            Err(PlanError::OutsideWorkspace { index: 0, .. })
        ));
    }

    #[test]
    fn an_arc_pull_turns_the_grasp_about_the_hinge_and_stops_at_the_workspace() {
        let s = PolicySettings::default();
        let hinge = Hinge {
            point: Vec3::new(0.6, 0.5, 0.8),
            axis: Vec3::z(),
        };
        let mut a = door_action(Primitive::Pull);
        a.path = Some(PullPath::Arc { hinge, angle: 1.0 });
        let here = Vec3::new(0.595, 0.1, 0.8);
        let g = pull_interaction(&a, &here, &s).unwrap();
        // Close, ten arc steps of 0.1 rad, release, retreat.
        assert_eq!(g.waypoints.len(), 13);
        let radius = (here - hinge.point).norm();
        let q0 = a.orientation();
        for (k, w) in g.waypoints[1..11].iter().enumerate() {
            let p = pos(w);
            assert!(
                ((p - hinge.point).norm() - radius).abs() < 1e-9,
                "on the circle"
            );
            assert!(
                (p.z - here.z).abs() < 1e-12,
                "in the plane normal to the axis"
            );
            let angle = 0.1 * (k + 1) as f64;
            let turned = Rotation::from_axis_angle(&Vector3::z_axis(), angle) * q0;
            assert!(
                rot(w).angle_to(&turned) < 1e-9,
                "the gripper turns with the door"
            );
            assert_eq!(w.finger_targets, [s.finger_closed_m; 2]);
        }
        let end = pos(&g.waypoints[10]);
        assert!(end.x > here.x + 0.3, "swung out: {end:?}");
        assert!((pos(&g.waypoints[11]) - end).norm() < 1e-12);
        assert_eq!(g.waypoints[11].finger_targets, [s.finger_open_m; 2]);
        let turned_normal = Rotation::from_axis_angle(&Vector3::z_axis(), 1.0) * a.normal;
        let back = pos(&g.waypoints[12]) - end;
        assert!((back - turned_normal * s.retreat_distance_m).norm() < 1e-9);

        // A workspace ending at x = 0.75 cuts the arc where it would leave it.
        let s = PolicySettings {
            workspace_max_m: [0.75, 2.0, 2.0],
            ..PolicySettings::default()
        };
        let g = pull_interaction(&a, &here, &s).unwrap();
        assert!(
            g.waypoints.len() > 3 && g.waypoints.len() < 13,
            "{}",
            g.waypoints.len()
        );
        assert!(g.waypoints.iter().all(|w| s.in_workspace(&w.pose.position)));
        // Nothing of it inside: refused.
        let s = PolicySettings {
            workspace_max_m: [0.6, 2.0, 2.0],
            ..PolicySettings::default()
        };
        assert!(matches!(
            pull_interaction(&a, &here, &s),
            Err(PlanError::OutsideWorkspace { index: 1, .. })
        ));
    }

    #[test]
    fn arcs_past_the_goal_capacity_take_larger_steps() {
        let s = PolicySettings::default();
        let mut a = door_action(Primitive::Pull);
        a.path = Some(PullPath::Arc {
            hinge: Hinge {
                point: Vec3::new(0.6, 0.5, 0.8),
                axis: Vec3::z(),
            },
            angle: 3.0,
        });
        let g = pull_interaction(&a, &Vec3::new(0.6, 0.1, 0.8), &s).unwrap();
        assert_eq!(g.waypoints.len(), MAX_WAYPOINTS);
        let straight = PullPath::Straight { distance: 0.3 };
        a.path = Some(straight);
        let here = Vec3::new(0.6, 0.1, 0.8);
        let g = pull_interaction(&a, &here, &s).unwrap();
        assert_eq!(g.waypoints.len(), 4);
        assert!((pos(&g.waypoints[1]) - (here + a.direction * 0.3)).norm() < 1e-12);
    }

    #[test]
    fn park_backs_off_along_the_normal_then_goes_home_with_open_fingers() {
        let s = PolicySettings::default();
        let a = door_action(Primitive::Pull);
        let home = Pose {
            position: [1.5, 0.0, 1.2],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let here = Vec3::new(0.7, 0.1, 0.8);
        let g = park(&a, &here, &home, &s).unwrap();
        assert_eq!(g.kind, GoalKind::Park);
        assert_eq!(g.waypoints.len(), 2);
        let back = here + a.normal * s.retreat_distance_m;
        assert!((pos(&g.waypoints[0]) - back).norm() < 1e-12);
        assert!(rot(&g.waypoints[0]).angle_to(&a.orientation()) < 1e-9);
        assert_eq!(g.waypoints[1].pose, home);
        assert!(
            g.waypoints
                .iter()
                .all(|w| w.finger_targets == [s.finger_open_m; 2])
        );
        // A home outside the workspace is refused, not driven to.
        let far = Pose {
            position: [3.0, 0.0, 1.2],
            ..home
        };
        assert!(matches!(
            park(&a, &here, &far, &s),
            Err(PlanError::OutsideWorkspace { index: 1, .. })
        ));
    }
}

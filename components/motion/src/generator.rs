//! The 8-DoF motion generator: goals in, one setpoint per control cycle out.

use nalgebra::{UnitQuaternion, Vector3};

use crate::config::{ConfigError, TrajectoryConfig};
use crate::ffi::{ControlInterface, DOFS, RawInput, Ruckig8, Synchronization};
use crate::goal::{self, Goal, GoalError, MAX_WAYPOINTS, PlanFailure, Waypoint};
use crate::rotation;

/// Slack (m) allowed when checking planned position extrema against the workspace box and the
/// finger range: Ruckig's profiles end within ~1e-12 m of their targets.
const EXTREMA_TOLERANCE: f64 = 1e-9;

/// A gripper state at rest: where the generator starts, or re-synchronizes to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperPose {
    /// TCP position (m, world frame).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion (x, y, z, w), world frame.
    pub orientation: [f64; 4],
    /// Position of each finger (m from the centre plane).
    pub fingers: [f64; 2],
}

/// Why a [`GripperPose`] was refused by [`MotionGenerator::new`] or [`MotionGenerator::reset`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StateError {
    /// A value is NaN or infinite.
    #[error("gripper pose holds a non-finite value")]
    NonFinite,
    /// The quaternion's norm is not 1 within tolerance.
    #[error("gripper orientation quaternion has norm {0}, expected 1")]
    NotUnitQuaternion(f64),
    /// The position is outside the workspace box.
    #[error("gripper position {0:?} m is outside the workspace")]
    OutsideWorkspace([f64; 3]),
    /// A finger is outside the finger range.
    #[error("finger {finger} at {value} m is outside the finger range")]
    FingerOutOfRange {
        /// 0 or 1.
        finger: usize,
        /// Its position (m).
        value: f64,
    },
}

/// Why [`MotionGenerator::new`] failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InitError {
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The initial pose is invalid.
    #[error(transparent)]
    State(#[from] StateError),
    /// The C++ Ruckig instance could not be allocated.
    #[error("could not allocate the Ruckig instance")]
    Alloc,
}

/// Why the generator brakes (decelerates to rest within the limits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BrakeReason {
    /// The goal's deadline passed before its last waypoint was reached (detected by `update`).
    DeadlineMissed,
    /// The goal stream went stale: no fresh goal arrived in time (the caller's watchdog).
    GoalTooOld,
    /// The robot state stopped arriving or is implausible (the caller's watchdog).
    RobotStateLost,
    /// Contact was reported during a segment with `stop_on_contact` (detected by `update`).
    Contact,
    /// A later segment of the goal could not be planned (detected by `update`).
    PlanningFailed,
    /// Stop requested by the caller (operator, shutdown).
    Requested,
    /// A control cycle started much later than due (the caller's cycle watchdog).
    CycleOverrun,
    /// The goal publisher disappeared mid-motion (the caller's goal-stream watchdog).
    GoalStreamLost,
}

/// What the generator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionState {
    /// Holding the start (or reset) pose; no goal yet.
    Idle,
    /// Following a goal.
    Moving,
    /// The goal's last waypoint was reached; holding it.
    Done,
    /// Decelerating to rest; goals are refused until [`MotionState::Stopped`].
    Braking(BrakeReason),
    /// At rest after a brake; holding. A new goal may be set.
    Stopped(BrakeReason),
}

/// Progress report of the current goal, returned by every [`MotionGenerator::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// [`Goal::id`] of the current (or last) goal, 0 before the first goal.
    pub goal_id: u64,
    /// Index of the segment (= of its end waypoint) being followed.
    pub segment: usize,
    /// Number of segments of the goal.
    pub segment_count: usize,
    /// Elapsed fraction of the current segment's duration, in [0, 1].
    pub fraction: f64,
    /// Current state.
    pub state: MotionState,
}

impl Progress {
    /// Whether the goal's last waypoint was reached.
    pub fn done(&self) -> bool {
        self.state == MotionState::Done
    }
}

/// What one control cycle needs from outside. Plain data.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleInput {
    /// Current time (s), the clock of [`Goal::stamp`] and [`Goal::deadline`].
    pub now: f64,
    /// Contact detected by the caller (e.g. a finger or wrist force above its threshold).
    pub contact: bool,
}

/// One setpoint for the gripper, written by [`MotionGenerator::update`] into a caller-owned
/// value that is reused every cycle. Plain data.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// TCP position (m, world).
    pub position: [f64; 3],
    /// TCP linear velocity (m/s, world).
    pub linear_velocity: [f64; 3],
    /// TCP linear acceleration (m/s², world).
    pub linear_acceleration: [f64; 3],
    /// Orientation as a unit quaternion (x, y, z, w), world.
    pub orientation: [f64; 4],
    /// Angular velocity (rad/s, world).
    pub angular_velocity: [f64; 3],
    /// Angular acceleration (rad/s², world).
    pub angular_acceleration: [f64; 3],
    /// Finger positions (m).
    pub fingers: [f64; 2],
    /// Finger velocities (m/s).
    pub finger_velocity: [f64; 2],
    /// Finger accelerations (m/s²).
    pub finger_acceleration: [f64; 2],
    /// The 8 planning coordinates (x, y, z in m; rotation vector relative to the anchor in rad,
    /// world frame; fingers in m). The limits of the config hold on these, component-wise.
    pub coordinates: [f64; DOFS],
    /// Rate of [`Setpoint::coordinates`].
    pub coordinate_velocity: [f64; DOFS],
    /// Second rate of [`Setpoint::coordinates`].
    pub coordinate_acceleration: [f64; DOFS],
    /// Incremented whenever the rotation-vector anchor moves (only at rest); the rotation
    /// coordinates are continuous between two increments.
    pub anchor_epoch: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Plan {
    Hold,
    Segment,
    Brake,
}

/// Plan made into the spare Ruckig instance, not yet active.
struct Candidate {
    duration: f64,
    anchor: UnitQuaternion<f64>,
    reanchored: bool,
}

/// Jerk-limited, time-optimal 8-DoF gripper motion generator over Ruckig.
///
/// Coordinates: TCP position x, y, z (m, world); orientation as a rotation vector `r` (rad,
/// world) with `R = exp(r) · R_anchor`; finger 1 and finger 2 (m). See the crate docs for why.
///
/// Call [`MotionGenerator::update`] once per [`TrajectoryConfig::cycle_time`]; it allocates
/// nothing. [`MotionGenerator::set_goal`] and [`MotionGenerator::brake`] may be called between
/// cycles and allocate nothing either.
pub struct MotionGenerator {
    config: TrajectoryConfig,
    active: Ruckig8,
    spare: Ruckig8,
    input: RawInput,
    q: [f64; DOFS],
    qd: [f64; DOFS],
    qdd: [f64; DOFS],
    anchor: UnitQuaternion<f64>,
    anchor_epoch: u64,
    plan: Plan,
    state: MotionState,
    t: f64,
    duration: f64,
    goal_id: u64,
    deadline: f64,
    segment: usize,
    segment_count: usize,
    waypoints: [Waypoint; MAX_WAYPOINTS],
    orientations: [[f64; 4]; MAX_WAYPOINTS],
    scratch_orientations: [[f64; 4]; MAX_WAYPOINTS],
}

/// How far a *measured* finger opening may lie outside the finger range and still be taken
/// (clamped into it): measurements carry rounding, sensor noise and joint compliance: an f32
/// 0.04 m reads 0.040000003 m, and a freshly started sim's fingers, pressed open against
/// their limit, read 0.0406 m while they settle. Farther out than this the range does not
/// describe the gripper (a configuration error). Goals get no such slack.
pub const MEASURED_FINGER_TOLERANCE: f64 = 2e-3;

/// Checks a measured pose and returns its normalised orientation and its finger openings
/// clamped into the finger range.
fn check_pose(
    config: &TrajectoryConfig,
    pose: &GripperPose,
) -> Result<([f64; 4], [f64; 2]), StateError> {
    let all = pose
        .position
        .iter()
        .chain(&pose.orientation)
        .chain(&pose.fingers);
    if !all.clone().all(|v| v.is_finite()) {
        return Err(StateError::NonFinite);
    }
    let norm = pose.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > goal::QUATERNION_NORM_TOLERANCE {
        return Err(StateError::NotUnitQuaternion(norm));
    }
    if !config.workspace.contains(&pose.position, 0.0) {
        return Err(StateError::OutsideWorkspace(pose.position));
    }
    let range = config.finger_range;
    for (finger, &value) in pose.fingers.iter().enumerate() {
        if value < range.min - MEASURED_FINGER_TOLERANCE
            || value > range.max + MEASURED_FINGER_TOLERANCE
        {
            return Err(StateError::FingerOutOfRange { finger, value });
        }
    }
    Ok((
        pose.orientation.map(|v| v / norm),
        pose.fingers.map(|v| v.clamp(range.min, range.max)),
    ))
}

impl MotionGenerator {
    /// Creates a generator holding `initial` (at rest). Allocates the two Ruckig instances; the
    /// only allocations the generator ever makes.
    pub fn new(config: TrajectoryConfig, initial: &GripperPose) -> Result<Self, InitError> {
        config.validate()?;
        let (orientation, fingers) = check_pose(&config, initial)?;
        let active = Ruckig8::new(config.cycle_time).ok_or(InitError::Alloc)?;
        let spare = Ruckig8::new(config.cycle_time).ok_or(InitError::Alloc)?;
        let mut q = [0.0; DOFS];
        q[..3].copy_from_slice(&initial.position);
        q[6..].copy_from_slice(&fingers);
        Ok(Self {
            config,
            active,
            spare,
            input: RawInput::zeroed(),
            q,
            qd: [0.0; DOFS],
            qdd: [0.0; DOFS],
            anchor: rotation::quat_from_xyzw(&orientation),
            anchor_epoch: 0,
            plan: Plan::Hold,
            state: MotionState::Idle,
            t: 0.0,
            duration: 0.0,
            goal_id: 0,
            deadline: f64::INFINITY,
            segment: 0,
            segment_count: 0,
            waypoints: [Waypoint::default(); MAX_WAYPOINTS],
            orientations: [[0.0; 4]; MAX_WAYPOINTS],
            scratch_orientations: [[0.0; 4]; MAX_WAYPOINTS],
        })
    }

    /// The validated config.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.config
    }

    /// Jumps to `pose` at rest and drops any goal: for start-up and for re-synchronizing to the
    /// measured robot state after a fault, never while the robot moves.
    pub fn reset(&mut self, pose: &GripperPose) -> Result<(), StateError> {
        let (orientation, fingers) = check_pose(&self.config, pose)?;
        self.q = [0.0; DOFS];
        self.q[..3].copy_from_slice(&pose.position);
        self.q[6..].copy_from_slice(&fingers);
        self.qd = [0.0; DOFS];
        self.qdd = [0.0; DOFS];
        self.anchor = rotation::quat_from_xyzw(&orientation);
        self.anchor_epoch += 1;
        self.plan = Plan::Hold;
        self.state = MotionState::Idle;
        self.segment_count = 0;
        self.segment = 0;
        self.deadline = f64::INFINITY;
        Ok(())
    }

    /// Writes the present state into `out` without advancing: after [`Self::reset`], the
    /// setpoint at rest at the new pose, published on its own before a motion from there.
    pub fn current(&self, out: &mut Setpoint) {
        self.write(out);
    }

    /// The progress of the current goal.
    pub fn progress(&self) -> Progress {
        let fraction = match self.plan {
            Plan::Segment if self.duration > 0.0 => (self.t / self.duration).clamp(0.0, 1.0),
            Plan::Segment => 1.0,
            _ if self.state == MotionState::Done => 1.0,
            _ => 0.0,
        };
        Progress {
            goal_id: self.goal_id,
            segment: self.segment,
            segment_count: self.segment_count,
            fraction,
            state: self.state,
        }
    }

    fn at_rest(&self) -> bool {
        self.plan == Plan::Hold
    }

    fn current_orientation(&self) -> UnitQuaternion<f64> {
        rotation::exp(&Vector3::new(self.q[3], self.q[4], self.q[5])) * self.anchor
    }

    /// Plans the segment ending at `wp` (normalized `orientation`) from the current state into
    /// the spare instance, with the segment's speed scaling; `full_acceleration` keeps the
    /// scaled velocity limit but the unscaled acceleration and jerk limits.
    fn plan_segment(
        &mut self,
        wp: &Waypoint,
        orientation: &[f64; 4],
        from_rest: bool,
        full_acceleration: bool,
    ) -> Result<Candidate, PlanFailure> {
        let (anchor, current_r) = if from_rest {
            (self.current_orientation(), Vector3::zeros())
        } else {
            (self.anchor, Vector3::new(self.q[3], self.q[4], self.q[5]))
        };
        let target_r =
            rotation::target_rotvec(&rotation::quat_from_xyzw(orientation), &anchor, &current_r);
        let input = &mut self.input;
        input.control_interface = ControlInterface::Position;
        input.synchronization = Synchronization::Phase;
        input.current_position = self.q;
        input.current_velocity = self.qd;
        input.current_acceleration = self.qdd;
        if from_rest {
            input.current_position[3..6].copy_from_slice(current_r.as_slice());
        }
        input.target_position[..3].copy_from_slice(&wp.position);
        input.target_position[3..6].copy_from_slice(target_r.as_slice());
        input.target_position[6..].copy_from_slice(&wp.fingers);
        input.target_velocity = [0.0; DOFS];
        input.target_acceleration = [0.0; DOFS];
        let scaled = self.config.dof_limits(wp.speed_scaling);
        let full = self.config.dof_limits(1.0);
        for i in 0..DOFS {
            // A moving state may be outside what the scaled limits can handle: an acceleration
            // above the scaled one, or one that the scaled jerk cannot take back before the
            // velocity passes the scaled limit (v0 + a0·|a0|/2j). Ruckig would then overshoot
            // even the unscaled velocity limit; this DoF uses the unscaled acceleration and jerk
            // (which the previous, in-limit plan already respected) to settle.
            let (v0, a0, s) = (self.qd[i], self.qdd[i], &scaled[i]);
            let unsettled = a0.abs() > s.max_acceleration
                || (v0 + a0 * a0.abs() / (2.0 * s.max_jerk)).abs() > s.max_velocity;
            let aj = if full_acceleration || unsettled {
                &full[i]
            } else {
                &scaled[i]
            };
            input.max_velocity[i] = scaled[i].max_velocity;
            input.max_acceleration[i] = aj.max_acceleration;
            input.max_jerk[i] = aj.max_jerk;
        }
        let duration = self
            .spare
            .calculate_robust(&mut self.input)
            .map_err(PlanFailure::Ruckig)?;
        let (mut lo, mut hi) = ([0.0; DOFS], [0.0; DOFS]);
        self.spare.position_extrema(&mut lo, &mut hi);
        let ws = &self.config.workspace;
        if !(ws.contains(&[lo[0], lo[1], lo[2]], EXTREMA_TOLERANCE)
            && ws.contains(&[hi[0], hi[1], hi[2]], EXTREMA_TOLERANCE))
        {
            return Err(PlanFailure::LeavesWorkspace);
        }
        let fr = &self.config.finger_range;
        if (6..DOFS)
            .any(|i| lo[i] < fr.min - EXTREMA_TOLERANCE || hi[i] > fr.max + EXTREMA_TOLERANCE)
        {
            return Err(PlanFailure::LeavesFingerRange);
        }
        Ok(Candidate {
            duration,
            anchor,
            reanchored: from_rest,
        })
    }

    fn commit(&mut self, c: Candidate) {
        std::mem::swap(&mut self.active, &mut self.spare);
        if c.reanchored {
            self.anchor = c.anchor;
            self.anchor_epoch += 1;
            self.q[3..6].fill(0.0);
        }
        self.duration = c.duration;
        self.t = 0.0;
    }

    /// Sets a new goal, preempting the current one: the motion continues from the current
    /// position, velocity and acceleration without a jump. The first segment is planned here,
    /// so a goal that cannot be reached inside the workspace from the current state is refused.
    /// On any error the current motion goes on unchanged. Refused while braking.
    ///
    /// `now` (s) is the clock of [`Goal::stamp`] and [`Goal::deadline`].
    pub fn set_goal(&mut self, goal: &Goal<'_>, now: f64) -> Result<(), GoalError> {
        if let MotionState::Braking(reason) = self.state {
            return Err(GoalError::Braking(reason));
        }
        let mut scratch = self.scratch_orientations;
        goal::validate(goal, now, &self.config, &mut scratch)?;
        let from_rest = self.at_rest();
        let (wp, orientation) = (&goal.waypoints[0], &scratch[0]);
        let candidate = match self.plan_segment(wp, orientation, from_rest, false) {
            // A slow goal preempting a fast motion: with the scaled acceleration and jerk the
            // gripper may overshoot out of the workspace while slowing down. Slow down to the
            // scaled velocity with the full limits instead.
            Err(PlanFailure::LeavesWorkspace | PlanFailure::LeavesFingerRange)
                if !from_rest && wp.speed_scaling < 1.0 =>
            {
                self.plan_segment(wp, orientation, from_rest, true)
            }
            other => other,
        }
        .map_err(|reason| GoalError::Unplannable { index: 0, reason })?;
        self.commit(candidate);
        let n = goal.waypoints.len();
        self.waypoints[..n].copy_from_slice(goal.waypoints);
        self.orientations[..n].copy_from_slice(&scratch[..n]);
        self.scratch_orientations = scratch;
        self.segment_count = n;
        self.segment = 0;
        self.goal_id = goal.id;
        self.deadline = goal.deadline;
        self.plan = Plan::Segment;
        self.state = MotionState::Moving;
        Ok(())
    }

    /// Decelerates to rest as fast as the (unscaled) limits allow, each DoF independently
    /// (Ruckig's velocity interface, target velocity and acceleration 0, no synchronization:
    /// the shortest stop of every DoF). Already braking: the running brake goes on. At rest:
    /// stops at once. The goal is dropped; after the stop the state is
    /// [`MotionState::Stopped`] with `reason`.
    pub fn brake(&mut self, reason: BrakeReason) {
        match self.plan {
            Plan::Brake => {}
            Plan::Hold => {
                self.state = MotionState::Stopped(reason);
            }
            Plan::Segment => {
                let input = &mut self.input;
                input.control_interface = ControlInterface::Velocity;
                input.synchronization = Synchronization::None;
                input.current_position = self.q;
                input.current_velocity = self.qd;
                input.current_acceleration = self.qdd;
                input.target_position = self.q;
                input.target_velocity = [0.0; DOFS];
                input.target_acceleration = [0.0; DOFS];
                for (i, l) in self.config.dof_limits(1.0).iter().enumerate() {
                    input.max_velocity[i] = l.max_velocity;
                    input.max_acceleration[i] = l.max_acceleration;
                    input.max_jerk[i] = l.max_jerk;
                }
                match self.spare.calculate_robust(&mut self.input) {
                    Ok(duration) => {
                        std::mem::swap(&mut self.active, &mut self.spare);
                        self.duration = duration;
                        self.t = 0.0;
                        self.plan = Plan::Brake;
                        self.state = MotionState::Braking(reason);
                    }
                    // A velocity-interface stop from a finite state within the limits does not
                    // fail in practice; if Ruckig ever refuses it, finishing the current segment
                    // (itself a stop within the limits) is the safe fallback.
                    Err(_) => self.state = MotionState::Braking(reason),
                }
            }
        }
    }

    fn sample(&mut self, time: f64) {
        self.active
            .at_time(time, &mut self.q, &mut self.qd, &mut self.qdd);
    }

    fn settle(&mut self) {
        self.sample(self.duration);
        self.qd = [0.0; DOFS];
        self.qdd = [0.0; DOFS];
    }

    /// Advances one cycle and writes the setpoint for it into `out`. Allocation-free.
    ///
    /// Brakes on its own when the goal's deadline has passed ([`BrakeReason::DeadlineMissed`]),
    /// or on contact in a `stop_on_contact` segment ([`BrakeReason::Contact`]).
    pub fn update(&mut self, input: &CycleInput, out: &mut Setpoint) -> Progress {
        if self.plan == Plan::Segment && self.state == MotionState::Moving {
            if input.now > self.deadline {
                self.brake(BrakeReason::DeadlineMissed);
            } else if input.contact && self.waypoints[self.segment].stop_on_contact {
                self.brake(BrakeReason::Contact);
            }
        }
        let dt = self.config.cycle_time;
        match self.plan {
            Plan::Hold => {}
            Plan::Brake => {
                self.t += dt;
                if self.t >= self.duration {
                    self.settle();
                    self.plan = Plan::Hold;
                    if let MotionState::Braking(reason) = self.state {
                        self.state = MotionState::Stopped(reason);
                    }
                } else {
                    self.sample(self.t);
                }
            }
            Plan::Segment => {
                self.t += dt;
                // Bounded: each pass moves to the next waypoint.
                for _ in 0..=MAX_WAYPOINTS {
                    if self.t < self.duration {
                        self.sample(self.t);
                        break;
                    }
                    self.settle();
                    let leftover = self.t - self.duration;
                    let next = self.segment + 1;
                    // A brake that Ruckig refused (see `brake`) ends with the current segment.
                    let braking = matches!(self.state, MotionState::Braking(_));
                    if next >= self.segment_count || braking {
                        self.t = self.duration;
                        self.plan = Plan::Hold;
                        self.state = match self.state {
                            MotionState::Braking(r) => MotionState::Stopped(r),
                            _ => MotionState::Done,
                        };
                        break;
                    }
                    let (wp, orientation) = (self.waypoints[next], self.orientations[next]);
                    match self.plan_segment(&wp, &orientation, true, false) {
                        Ok(c) => {
                            self.commit(c);
                            self.segment = next;
                            self.t = leftover;
                        }
                        Err(_) => {
                            self.plan = Plan::Hold;
                            self.state = MotionState::Stopped(BrakeReason::PlanningFailed);
                            break;
                        }
                    }
                }
            }
        }
        self.write(out);
        self.progress()
    }

    fn write(&self, out: &mut Setpoint) {
        let (q, qd, qdd) = (&self.q, &self.qd, &self.qdd);
        out.position.copy_from_slice(&q[..3]);
        out.linear_velocity.copy_from_slice(&qd[..3]);
        out.linear_acceleration.copy_from_slice(&qdd[..3]);
        let r = Vector3::new(q[3], q[4], q[5]);
        let rd = Vector3::new(qd[3], qd[4], qd[5]);
        let rdd = Vector3::new(qdd[3], qdd[4], qdd[5]);
        out.orientation = rotation::quat_to_xyzw(&(rotation::exp(&r) * self.anchor));
        let (w, a) = rotation::angular_rates(&r, &rd, &rdd);
        out.angular_velocity = [w.x, w.y, w.z];
        out.angular_acceleration = [a.x, a.y, a.z];
        // Ruckig lands within float rounding of a target at the range's edge (-1.8e-9 m was
        // published once): a driver never gets an opening outside the range.
        let range = self.config.finger_range;
        for (published, &planned) in out.fingers.iter_mut().zip(&q[6..]) {
            *published = planned.clamp(range.min, range.max);
        }
        out.finger_velocity.copy_from_slice(&qd[6..]);
        out.finger_acceleration.copy_from_slice(&qdd[6..]);
        out.coordinates = *q;
        out.coordinate_velocity = *qd;
        out.coordinate_acceleration = *qdd;
        out.anchor_epoch = self.anchor_epoch;
    }
}

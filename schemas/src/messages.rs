//! Wire types: user headers and payload items of every topic.
//!
//! Frames: `world` is the sim's (or the robot base's) fixed frame, z up; `camera` looks along +z
//! with +x right and +y down in the image (OpenCV convention); a part's canonical frame is the
//! NPCS frame of that part in its rest pose.

use iceoryx2::prelude::ZeroCopySend;

use crate::{MessageHeader, Stamped, ValidationError};

/// The largest number of parts one perception message describes.
pub const MAX_PARTS: usize = 16;
/// The largest number of waypoints in one motion goal.
pub const MAX_WAYPOINTS: usize = 16;
/// Bytes of a fixed-size, NUL-padded name on the wire (node names, topic names).
pub const WIRE_NAME_LEN: usize = 32;

macro_rules! stamped {
    ($($ty:ty),* $(,)?) => {$(
        impl Stamped for $ty {
            fn message(&self) -> &MessageHeader { &self.message }
            fn message_mut(&mut self) -> &mut MessageHeader { &mut self.message }
        }
    )*};
}

/// A rigid transform: `position` (m) and unit quaternion `orientation` as `[x, y, z, w]`.
/// Which frames it maps between is said where it is used.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Pose {
    /// Translation, metres.
    pub position: [f64; 3],
    /// Unit quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose {
    /// No translation, no rotation.
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: [0.0, 0.0, 0.0, 1.0],
    };
}

/// Pinhole intrinsics of a depth image, in pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Intrinsics {
    /// Focal length along image x, pixels.
    pub fx: f64,
    /// Focal length along image y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

/// Header of `camera/depth`. Payload: `width * height` depths (f32, metres along the camera's +z,
/// row-major from the top-left pixel). `NaN` or `0` means no return.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct DepthFrameHeader {
    /// Common header; `origin_stamp_ns` is the exposure time.
    pub message: MessageHeader,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Pose of the camera frame in the world frame (world_from_camera).
    pub world_from_camera: Pose,
    /// Simulated time of the exposure (ns); 0 on hardware.
    pub sim_time_ns: u64,
}

/// Header of `camera/labels` (privileged sim truth). Payload: `width * height` part ids (u16,
/// 0 = background or no part), the same pixel order as the depth frame with the same sequence.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct LabelFrameHeader {
    /// Common header; `sequence` and `origin_stamp_ns` equal those of the matching depth frame.
    pub message: MessageHeader,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// Header of `perception/cloud`. Payload: [`CloudPoint`]s in the world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct CloudHeader {
    /// Common header; `origin_stamp_ns` is the depth frame's exposure.
    pub message: MessageHeader,
    /// Sequence number of the depth frame this cloud came from.
    pub frame_sequence: u64,
    /// Number of points in the payload (must equal the payload length).
    pub point_count: u32,
    /// 1 when `CloudPoint::label` carries sim labels, 0 otherwise.
    pub has_labels: u32,
    /// Pose of the camera in the world frame when the frame was taken.
    pub world_from_camera: Pose,
    /// Capture time in the driver's clock (the depth frame's `sim_time_ns`): lets consumers
    /// relate perception to `robot/state` and `motion/status` times, in either sim clock.
    pub driver_time_ns: u64,
}

/// One point of a cloud, world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct CloudPoint {
    /// Position, metres, world frame.
    pub position: [f32; 3],
    /// Unit surface normal, world frame, pointing toward the camera.
    pub normal: [f32; 3],
    /// Part id from the sim's label image (0 = none or unknown).
    pub label: u16,
    /// Reserved, always 0.
    pub reserved: u16,
}

/// GAPartNet's part classes, plus [`PartClass::Other`] for the body and non-actionable parts.
/// Travels as `u8` (the discriminant); serialises by its GAPartNet name (`line_fixed_handle`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum PartClass {
    /// Everything else: the object's body, control panels, legs, background.
    Other = 0,
    /// A straight fixed handle (bar).
    LineFixedHandle = 1,
    /// A round fixed handle (knob).
    RoundFixedHandle = 2,
    /// A push button on a slider.
    SliderButton = 3,
    /// A door on a revolute joint.
    HingeDoor = 4,
    /// A drawer on a prismatic joint.
    SliderDrawer = 5,
    /// A lid on a prismatic joint.
    SliderLid = 6,
    /// A lid on a revolute joint.
    HingeLid = 7,
    /// A knob on a revolute joint.
    HingeKnob = 8,
    /// A handle on a revolute joint.
    RevoluteHandle = 9,
}

impl PartClass {
    /// All classes, in wire order (`ALL[i] as u8 == i`).
    pub const ALL: [PartClass; 10] = [
        PartClass::Other,
        PartClass::LineFixedHandle,
        PartClass::RoundFixedHandle,
        PartClass::SliderButton,
        PartClass::HingeDoor,
        PartClass::SliderDrawer,
        PartClass::SliderLid,
        PartClass::HingeLid,
        PartClass::HingeKnob,
        PartClass::RevoluteHandle,
    ];
    /// Number of classes.
    pub const COUNT: usize = Self::ALL.len();

    /// The class's wire value, also its index for networks' class heads.
    pub fn index(self) -> u8 {
        self as u8
    }

    /// The name GAPartNet's annotation files use (e.g. `line_fixed_handle`).
    pub fn gapartnet_name(self) -> &'static str {
        match self {
            PartClass::Other => "other",
            PartClass::LineFixedHandle => "line_fixed_handle",
            PartClass::RoundFixedHandle => "round_fixed_handle",
            PartClass::SliderButton => "slider_button",
            PartClass::HingeDoor => "hinge_door",
            PartClass::SliderDrawer => "slider_drawer",
            PartClass::SliderLid => "slider_lid",
            PartClass::HingeLid => "hinge_lid",
            PartClass::HingeKnob => "hinge_knob",
            PartClass::RevoluteHandle => "revolute_handle",
        }
    }

    /// The class for a GAPartNet name; `None` for unknown names.
    pub fn from_gapartnet_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|c| c.gapartnet_name() == name.trim())
    }

    /// Whether a gripper acts on parts of this class (handles, doors, drawers, lids...).
    pub fn is_actionable(self) -> bool {
        self != PartClass::Other
    }
}

impl TryFrom<u8> for PartClass {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        PartClass::ALL.get(value as usize).copied().ok_or(value)
    }
}

/// One detected part instance, part of [`PartsHeader`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PartInstance {
    /// Instance index, equal to its index in `PartsHeader::parts`.
    pub instance: u16,
    /// [`PartClass`] as `u8`.
    pub class: u8,
    /// Reserved, always 0.
    pub reserved: u8,
    /// Number of cloud points assigned to this instance.
    pub point_count: u32,
    /// Class confidence in [0, 1].
    pub confidence: f32,
    /// Uniform scale of the part's canonical frame (m per NPCS unit: the box diagonal).
    pub scale: f32,
    /// Pose of the part's canonical (NPCS) frame in the world frame: world = scale * R * npcs + t.
    pub world_from_part: Pose,
}

/// Header of `perception/parts`. Payload: one [`PointPart`] per cloud point, in cloud order.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PartsHeader {
    /// Common header, origin stamp carried from the cloud.
    pub message: MessageHeader,
    /// Sequence number of the cloud these parts were computed from.
    pub cloud_sequence: u64,
    /// Number of valid entries in `parts`.
    pub part_count: u32,
    /// 1 when the segmentation came from sim labels (oracle), 0 when it was predicted.
    pub oracle: u32,
    /// Capture time of the cloud in the driver's clock (carried from [`CloudHeader`]).
    pub driver_time_ns: u64,
    /// Detected parts; entries past `part_count` are zero.
    pub parts: [PartInstance; MAX_PARTS],
}

/// Per-point segmentation result.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PointPart {
    /// Instance index into `PartsHeader::parts`, or -1 for no instance.
    pub instance: i16,
    /// Predicted [`PartClass`] as `u8`.
    pub class: u8,
    /// Reserved, always 0.
    pub reserved: u8,
    /// Predicted NPCS coordinates in the instance's canonical frame (unitless, in [-0.5, 0.5]).
    pub npcs: [f32; 3],
}

/// Score of one part, part of [`AffordanceHeader`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PartScore {
    /// Instance index (as in the parts message).
    pub instance: u16,
    /// [`PartClass`] as `u8`.
    pub class: u8,
    /// [`Primitive`] as `u8`: the primitive `score` is for (the part's better one).
    pub primitive: u8,
    /// Part-level affordance score in [0, 1] (higher = better part to interact with).
    pub score: f32,
    /// Index into the payload of the best point on this part.
    pub best_point: u32,
    /// Reserved, always 0.
    pub reserved2: u32,
    /// Pose of the part's canonical frame in the world frame (carried from the parts message).
    pub world_from_part: Pose,
    /// Scale of the canonical frame (m per NPCS unit).
    pub scale: f32,
    /// Reserved, always 0.
    pub reserved3: u32,
}

/// Header of `perception/affordance`. Payload: one [`PointAffordance`] per cloud point.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct AffordanceHeader {
    /// Common header, origin stamp carried from the cloud.
    pub message: MessageHeader,
    /// Sequence number of the cloud these scores were computed from.
    pub cloud_sequence: u64,
    /// Number of valid entries in `parts`.
    pub part_count: u32,
    /// 1 when computed on oracle segmentation.
    pub oracle: u32,
    /// Capture time of the cloud in the driver's clock (carried from [`CloudHeader`]).
    pub driver_time_ns: u64,
    /// Part scores; entries past `part_count` are zero.
    pub parts: [PartScore; MAX_PARTS],
}

/// Per-point affordance.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PointAffordance {
    /// Position, metres, world frame (copied from the cloud so the policy needs one topic).
    pub position: [f32; 3],
    /// Surface normal, world frame.
    pub normal: [f32; 3],
    /// Proposed interaction direction, unit vector, world frame.
    pub direction: [f32; 3],
    /// Final score A = A_pre + A_res.
    pub score: f32,
    /// First-stage (per-part, canonical frame) score A_pre.
    pub score_pre: f32,
    /// Instance index, or -1.
    pub instance: i16,
    /// [`Primitive`] as `u8`: the primitive `score` and `direction` are for (the point's
    /// better one).
    pub primitive: u8,
    /// Reserved, always 0.
    pub reserved: u8,
}

/// How the gripper acts on a point: the two primitives of the paper (Where2Act's pull and push).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Primitive {
    /// Approach, close the fingers on the point, move along the direction.
    Pull = 0,
    /// Approach with closed fingers, move along the direction without grasping.
    Push = 1,
}

impl Primitive {
    /// Both primitives, in wire order (also the column order of the model's outputs and of
    /// the dataset's `[.., 2]` tensors).
    pub const ALL: [Primitive; 2] = [Primitive::Pull, Primitive::Push];

    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Primitive::Pull => "pull",
            Primitive::Push => "push",
        }
    }
}

impl TryFrom<u8> for Primitive {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        Primitive::ALL.get(value as usize).copied().ok_or(value)
    }
}

/// Flags of one motion segment.
pub mod segment_flags {
    /// Stop the segment (and the goal) when the fingers or palm touch something.
    pub const STOP_ON_CONTACT: u32 = 1;
    /// All defined bits.
    pub const ALL: u32 = STOP_ON_CONTACT;
}

/// One gripper waypoint of a motion goal, world frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Waypoint {
    /// Target pose of the gripper (palm frame) in the world frame.
    pub pose: Pose,
    /// Target opening of each finger, metres from the centre line.
    pub finger_targets: [f64; 2],
    /// Fraction of the configured limits to move with, in (0, 1].
    pub speed_scale: f64,
    /// [`segment_flags`] bits.
    pub flags: u32,
    /// Reserved, always 0.
    pub reserved: u32,
}

/// Header of `motion/goal`. Payload: 1..=[`MAX_WAYPOINTS`] waypoints followed in order.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct MotionGoalHeader {
    /// Common header; origin stamp of the perception result the goal was planned from.
    pub message: MessageHeader,
    /// Identifies the goal in `motion/status`; a new id preempts the running goal.
    pub goal_id: u64,
    /// The goal must start before this `CLOCK_MONOTONIC` time (ns), or it is rejected as stale.
    /// 0 = no deadline.
    pub start_deadline_ns: u64,
}

/// State of a goal, in `motion/status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MotionState {
    /// No goal is running. Before any goal; and from a lockstep trajectory once per freeze
    /// (the scene has settled and the driver stands still at the status's `driver_time_ns`),
    /// naming the newest accepted goal.
    Idle = 0,
    /// The goal was accepted and is running.
    Running = 1,
    /// The goal reached its last waypoint.
    Done = 2,
    /// The goal was rejected before it started (see the reason).
    Rejected = 3,
    /// The goal was stopped mid-motion (see the reason); the gripper brakes.
    Aborted = 4,
    /// A newer goal replaced this one.
    Preempted = 5,
}

impl TryFrom<u8> for MotionState {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        Ok(match value {
            0 => Self::Idle,
            1 => Self::Running,
            2 => Self::Done,
            3 => Self::Rejected,
            4 => Self::Aborted,
            5 => Self::Preempted,
            other => return Err(other),
        })
    }
}

/// Why a goal was rejected or aborted, in `motion/status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MotionReason {
    /// Nothing went wrong.
    None = 0,
    /// A waypoint had NaN or infinite values.
    NonFinite = 1,
    /// A waypoint lies outside the workspace.
    OutsideWorkspace = 2,
    /// A finger target or speed scale was out of range.
    OutOfRange = 3,
    /// The goal arrived after its start deadline.
    Stale = 4,
    /// A control cycle missed its deadline.
    CycleDeadlineMissed = 5,
    /// `robot/state` stopped arriving.
    RobotStateLost = 6,
    /// Contact stopped a stop-on-contact segment.
    Contact = 7,
    /// The goal stream stopped (publisher died) mid-motion.
    GoalStreamLost = 8,
    /// The message failed schema validation.
    Invalid = 9,
}

impl TryFrom<u8> for MotionReason {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        Ok(match value {
            0 => Self::None,
            1 => Self::NonFinite,
            2 => Self::OutsideWorkspace,
            3 => Self::OutOfRange,
            4 => Self::Stale,
            5 => Self::CycleDeadlineMissed,
            6 => Self::RobotStateLost,
            7 => Self::Contact,
            8 => Self::GoalStreamLost,
            9 => Self::Invalid,
            other => return Err(other),
        })
    }
}

/// Payload item of `motion/status` (exactly one per message).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct MotionStatus {
    /// The goal this status is about (0 = none).
    pub goal_id: u64,
    /// [`MotionState`] as `u8`.
    pub state: u8,
    /// [`MotionReason`] as `u8`.
    pub reason: u8,
    /// Reserved, always 0.
    pub reserved: u16,
    /// Index of the segment being followed.
    pub segment: u32,
    /// Progress through the whole goal, in [0, 1].
    pub progress: f64,
    /// `driver_time_ns` of the `robot/state` of the cycle this status was decided in (the
    /// driver's clock: sim time in lockstep).
    pub driver_time_ns: u64,
}

/// Payload item of `robot/setpoint` (exactly one per message): where the gripper should be now.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct RobotSetpoint {
    /// Palm pose, world frame.
    pub pose: Pose,
    /// Linear velocity, m/s, world frame.
    pub linear_velocity: [f64; 3],
    /// Angular velocity, rad/s, world frame.
    pub angular_velocity: [f64; 3],
    /// Finger openings, metres from the centre line.
    pub finger_positions: [f64; 2],
}

/// Payload item of `robot/state` (exactly one per message): what the gripper is doing.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct RobotState {
    /// Palm pose, world frame.
    pub pose: Pose,
    /// Linear velocity, m/s, world frame.
    pub linear_velocity: [f64; 3],
    /// Angular velocity, rad/s, world frame.
    pub angular_velocity: [f64; 3],
    /// Finger openings, metres from the centre line.
    pub finger_positions: [f64; 2],
    /// Grip force measured on the fingers, N (0 when unknown).
    pub grip_force: f64,
    /// 1 when the gripper touches anything, 0 otherwise.
    pub in_contact: u32,
    /// Reserved, always 0.
    pub reserved: u32,
    /// Driver time of the sample (ns): simulated time in the sim, monotonic on hardware.
    pub driver_time_ns: u64,
}

/// Joint types of an articulated part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum JointKind {
    /// Rotates about an axis (doors, lids); positions in radians.
    Revolute = 0,
    /// Slides along an axis (drawers); positions in metres.
    Prismatic = 1,
}

impl TryFrom<u8> for JointKind {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        match value {
            0 => Ok(Self::Revolute),
            1 => Ok(Self::Prismatic),
            other => Err(other),
        }
    }
}

/// Header of `sim/object_state` (privileged sim truth). Payload: one [`PartJointState`] per
/// articulated part.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct ObjectStateHeader {
    /// Common header.
    pub message: MessageHeader,
    /// Simulated time (ns).
    pub sim_time_ns: u64,
}

/// State of one articulated part's joint.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct PartJointState {
    /// Part id, as in label images.
    pub part_id: u16,
    /// [`JointKind`] as `u8`.
    pub joint: u8,
    /// [`PartClass`] as `u8`.
    pub class: u8,
    /// Reserved, always 0.
    pub reserved: u32,
    /// Joint position (rad or m), 0 = closed.
    pub position: f64,
    /// Lower limit (rad or m).
    pub lower: f64,
    /// Upper limit (rad or m), fully open.
    pub upper: f64,
    /// Joint velocity (rad/s or m/s).
    pub velocity: f64,
}

/// What paces a graph; one per graph (the launch file's `[graph] clock`), handed to every
/// node by the launcher (`PARTA_CLOCK`) and reported by every node on `health`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum GraphClock {
    /// The wall clock: the driver runs at its own rate (real robots, the sim in realtime).
    #[default]
    Realtime = 1,
    /// The driver steps only when a setpoint arrives; the trajectory paces the graph and
    /// freezes the scene between motions, so episodes are deterministic (sim only).
    Lockstep = 2,
}

impl GraphClock {
    /// The name in launch files and `PARTA_CLOCK`.
    pub fn as_str(self) -> &'static str {
        match self {
            GraphClock::Realtime => "realtime",
            GraphClock::Lockstep => "lockstep",
        }
    }
}

impl core::str::FromStr for GraphClock {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(GraphClock::Realtime),
            "lockstep" => Ok(GraphClock::Lockstep),
            other => Err(format!(
                "unknown clock {other:?}: expected \"lockstep\" or \"realtime\""
            )),
        }
    }
}

impl TryFrom<u8> for GraphClock {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        match value {
            1 => Ok(Self::Realtime),
            2 => Ok(Self::Lockstep),
            other => Err(other),
        }
    }
}

/// What a [`HealthReport`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum HealthKind {
    /// Periodic sign of life with the running counters.
    Heartbeat = 0,
    /// A deadline was missed (the counters include it).
    DeadlineMiss = 1,
    /// A received message was dropped because it failed validation.
    InvalidMessage = 2,
}

impl TryFrom<u8> for HealthKind {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        match value {
            0 => Ok(Self::Heartbeat),
            1 => Ok(Self::DeadlineMiss),
            2 => Ok(Self::InvalidMessage),
            other => Err(other),
        }
    }
}

/// Payload item of `health` (exactly one per message), published by every node.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct HealthReport {
    /// Node name, NUL-padded UTF-8.
    pub node: [u8; WIRE_NAME_LEN],
    /// What the deadline or message was about (a topic or a stage), NUL-padded UTF-8.
    pub subject: [u8; WIRE_NAME_LEN],
    /// [`HealthKind`] as `u8`.
    pub kind: u8,
    /// The clock the node runs on: [`GraphClock`] as `u8`.
    pub clock: u8,
    /// Reserved, always 0.
    pub reserved: [u8; 6],
    /// Deadline misses counted by this node since it started.
    pub deadline_misses: u64,
    /// Invalid messages dropped by this node since it started.
    pub invalid_messages: u64,
    /// Process id of the node.
    pub pid: u32,
    /// Reserved, always 0.
    pub reserved2: u32,
    /// Bytes the node's process holds live on its heap when it reports (counted by its global
    /// allocator, `parta_runtime::heap`); 0 when the binary does not count its heap. Unlike
    /// resident memory it does not include what the allocator keeps for reuse, so growth here
    /// is a leak.
    pub heap_live_bytes: u64,
    /// The most bytes the process has held live at once since it started (0: not counted).
    pub heap_peak_bytes: u64,
}

/// The most stages one `stats` message describes.
pub const MAX_STAGES: usize = 8;

/// What a stage of a [`StatsHeader`] measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StageKind {
    /// The node's own work per frame, from taking its input to publishing the result; the
    /// stage's name is the topic the result goes out on.
    Compute = 0,
    /// Publish-to-receive latency (the IPC of one hop) of the messages the node took from the
    /// topic the stage names.
    Receive = 1,
}

impl TryFrom<u8> for StageKind {
    type Error = u8;
    fn try_from(value: u8) -> Result<Self, u8> {
        match value {
            0 => Ok(Self::Compute),
            1 => Ok(Self::Receive),
            other => Err(other),
        }
    }
}

/// One stage of a `stats` message: what it measures and where its histogram lies in the
/// payload.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct StageHistogram {
    /// Topic the stage is about, NUL-padded UTF-8 (see [`StageKind`]).
    pub name: [u8; WIRE_NAME_LEN],
    /// [`StageKind`] as `u8`.
    pub kind: u8,
    /// Reserved, always 0.
    pub reserved: [u8; 3],
    /// First payload byte of the stage's histogram.
    pub offset: u32,
    /// Bytes of the stage's histogram.
    pub len: u32,
    /// Reserved, always 0.
    pub reserved2: u32,
    /// Values the histogram holds (also inside the encoding; here so a reader can skip empty
    /// stages without decoding).
    pub count: u64,
}

/// Header of `stats`: one node's latency histograms over one report interval, so a profiler
/// merges the intervals of a window exactly instead of averaging percentiles. Payload: bytes;
/// stage `i`'s histogram of nanosecond durations, in HdrHistogram's V2 encoding (uncompressed,
/// the format every HdrHistogram implementation reads), at
/// `stages[i].offset .. stages[i].offset + stages[i].len`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct StatsHeader {
    /// Common header.
    pub message: MessageHeader,
    /// Node name, NUL-padded UTF-8.
    pub node: [u8; WIRE_NAME_LEN],
    /// Process id of the node.
    pub pid: u32,
    /// Stages in use (`stages[..stage_count]`), at most [`MAX_STAGES`].
    pub stage_count: u32,
    /// Start of the interval the histograms cover (ns, `CLOCK_MONOTONIC`).
    pub interval_start_ns: u64,
    /// End of the interval (ns, `CLOCK_MONOTONIC`).
    pub interval_end_ns: u64,
    /// The stages.
    pub stages: [StageHistogram; MAX_STAGES],
}

/// Header of fixed-size topics (setpoint, state, status, health): the common header only.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct PlainHeader {
    /// Common header.
    pub message: MessageHeader,
}

stamped!(
    DepthFrameHeader,
    LabelFrameHeader,
    CloudHeader,
    PartsHeader,
    AffordanceHeader,
    MotionGoalHeader,
    ObjectStateHeader,
    StatsHeader,
    PlainHeader,
);

/// Encodes `text` as a NUL-padded wire name, cutting it at a character boundary if too long.
pub fn wire_name(text: &str) -> [u8; WIRE_NAME_LEN] {
    let mut out = [0u8; WIRE_NAME_LEN];
    let mut end = text.len().min(WIRE_NAME_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

/// Decodes a NUL-padded wire name.
pub fn name_from_wire(bytes: &[u8; WIRE_NAME_LEN]) -> Result<&str, ValidationError> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    core::str::from_utf8(&bytes[..end]).map_err(|_| ValidationError::NotUtf8 {
        topic: "wire name",
        field: "name",
    })
}

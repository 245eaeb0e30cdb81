//! The topics of the graph (see DESIGN.md's graph) and the invariants a receiver checks.

use crate::messages::*;
use crate::validate::{self, ValidationError};
use crate::{Stamped, Topic};

/// The largest depth image a publisher may send by default: 1280×1024.
pub const MAX_DEPTH_PIXELS: usize = 1280 * 1024;
/// Default capacity of a cloud, in points.
pub const MAX_CLOUD_POINTS: usize = 65_536;

fn pose(topic: &'static str, field: &'static str, pose: &Pose) -> Result<(), ValidationError> {
    validate::finite(topic, field, 0, pose.position)?;
    validate::finite(topic, field, 0, pose.orientation)?;
    let norm = pose.orientation.iter().map(|q| q * q).sum::<f64>().sqrt();
    validate::in_range(
        topic,
        field,
        norm,
        (norm - 1.0).abs() < 1e-3,
        "quaternion norm within 1e-3 of 1",
    )
}

fn one_item<T>(topic: &'static str, items: &[T]) -> Result<(), ValidationError> {
    validate::length(topic, "payload length", 1, items.len())
}

fn image(topic: &'static str, width: u32, height: u32, len: usize) -> Result<(), ValidationError> {
    if width == 0 || height == 0 {
        return Err(ValidationError::Empty {
            topic,
            field: "width x height",
        });
    }
    validate::length(topic, "width * height", width as u64 * height as u64, len)
}

/// `camera/depth`: depth images from the driver.
pub struct DepthTopic;
impl Topic for DepthTopic {
    const NAME: &'static str = "camera/depth";
    const LATCHED: bool = true;
    const DEFAULT_MAX_LEN: usize = MAX_DEPTH_PIXELS;
    type Header = DepthFrameHeader;
    type Item = f32;

    /// Checks the header only: pixel values are the sensor's to judge (NaN means no return).
    fn validate(header: &DepthFrameHeader, items: &[f32]) -> Result<(), ValidationError> {
        const T: &str = DepthTopic::NAME;
        validate::schema_version(T, header.message())?;
        image(T, header.width, header.height, items.len())?;
        let k = header.intrinsics;
        validate::finite(T, "intrinsics", 0, [k.fx, k.fy, k.cx, k.cy])?;
        validate::in_range(T, "intrinsics.fx", k.fx, k.fx > 0.0, "> 0")?;
        validate::in_range(T, "intrinsics.fy", k.fy, k.fy > 0.0, "> 0")?;
        pose(T, "world_from_camera", &header.world_from_camera)
    }
}

/// `camera/labels`: per-pixel part ids (privileged sim truth).
pub struct LabelTopic;
impl Topic for LabelTopic {
    const NAME: &'static str = "camera/labels";
    const LATCHED: bool = true;
    const DEFAULT_MAX_LEN: usize = MAX_DEPTH_PIXELS;
    type Header = LabelFrameHeader;
    type Item = u16;

    fn validate(header: &LabelFrameHeader, items: &[u16]) -> Result<(), ValidationError> {
        validate::schema_version(Self::NAME, header.message())?;
        image(Self::NAME, header.width, header.height, items.len())
    }
}

/// `perception/cloud`: the sensor's point cloud, world frame.
pub struct CloudTopic;
impl Topic for CloudTopic {
    const NAME: &'static str = "perception/cloud";
    const LATCHED: bool = true;
    const DEFAULT_MAX_LEN: usize = MAX_CLOUD_POINTS;
    type Header = CloudHeader;
    type Item = CloudPoint;

    fn validate(header: &CloudHeader, items: &[CloudPoint]) -> Result<(), ValidationError> {
        const T: &str = CloudTopic::NAME;
        validate::schema_version(T, header.message())?;
        validate::length(T, "point_count", header.point_count as u64, items.len())?;
        if items.is_empty() {
            return Err(ValidationError::Empty {
                topic: T,
                field: "points",
            });
        }
        for (i, p) in items.iter().enumerate() {
            validate::finite(T, "position", i, p.position.map(f64::from))?;
            validate::finite(T, "normal", i, p.normal.map(f64::from))?;
        }
        pose(T, "world_from_camera", &header.world_from_camera)
    }
}

fn part_slots(
    topic: &'static str,
    count: u32,
    classes: impl Iterator<Item = u8>,
) -> Result<(), ValidationError> {
    validate::in_range(
        topic,
        "part_count",
        count as f64,
        count as usize <= MAX_PARTS,
        "0..=MAX_PARTS",
    )?;
    for class in classes.take(count as usize) {
        validate::enum_value::<PartClass>(topic, "parts[].class", class)?;
    }
    Ok(())
}

fn instance_index(
    topic: &'static str,
    instance: i16,
    part_count: u32,
) -> Result<(), ValidationError> {
    validate::in_range(
        topic,
        "instance",
        instance as f64,
        instance >= -1 && (instance as i64) < part_count as i64,
        "-1 or an index below part_count",
    )
}

/// `perception/parts`: segmentation, NPCS and part poses.
pub struct PartsTopic;
impl Topic for PartsTopic {
    const NAME: &'static str = "perception/parts";
    const LATCHED: bool = true;
    const DEFAULT_MAX_LEN: usize = MAX_CLOUD_POINTS;
    type Header = PartsHeader;
    type Item = PointPart;

    fn validate(header: &PartsHeader, items: &[PointPart]) -> Result<(), ValidationError> {
        const T: &str = PartsTopic::NAME;
        validate::schema_version(T, header.message())?;
        part_slots(T, header.part_count, header.parts.iter().map(|p| p.class))?;
        for part in &header.parts[..header.part_count as usize] {
            pose(T, "parts[].world_from_part", &part.world_from_part)?;
            validate::finite(T, "parts[].scale", 0, [part.scale as f64])?;
        }
        for (i, p) in items.iter().enumerate() {
            instance_index(T, p.instance, header.part_count)?;
            validate::enum_value::<PartClass>(T, "class", p.class)?;
            validate::finite(T, "npcs", i, p.npcs.map(f64::from))?;
        }
        Ok(())
    }
}

/// `perception/affordance`: per-point affordance, directions and part scores.
pub struct AffordanceTopic;
impl Topic for AffordanceTopic {
    const NAME: &'static str = "perception/affordance";
    const LATCHED: bool = true;
    const DEFAULT_MAX_LEN: usize = MAX_CLOUD_POINTS;
    type Header = AffordanceHeader;
    type Item = PointAffordance;

    fn validate(
        header: &AffordanceHeader,
        items: &[PointAffordance],
    ) -> Result<(), ValidationError> {
        const T: &str = AffordanceTopic::NAME;
        validate::schema_version(T, header.message())?;
        part_slots(T, header.part_count, header.parts.iter().map(|p| p.class))?;
        for part in &header.parts[..header.part_count as usize] {
            validate::finite(T, "parts[].score", 0, [part.score as f64])?;
            validate::enum_value::<Primitive>(T, "parts[].primitive", part.primitive)?;
            validate::in_range(
                T,
                "parts[].best_point",
                part.best_point as f64,
                (part.best_point as usize) < items.len(),
                "an index into the payload",
            )?;
            pose(T, "parts[].world_from_part", &part.world_from_part)?;
        }
        for (i, p) in items.iter().enumerate() {
            instance_index(T, p.instance, header.part_count)?;
            validate::finite(T, "position", i, p.position.map(f64::from))?;
            validate::finite(T, "normal", i, p.normal.map(f64::from))?;
            validate::finite(T, "direction", i, p.direction.map(f64::from))?;
            validate::finite(T, "score", i, [p.score as f64, p.score_pre as f64])?;
            validate::enum_value::<Primitive>(T, "primitive", p.primitive)?;
        }
        Ok(())
    }
}

/// `motion/goal`: waypoints for the trajectory process.
pub struct MotionGoalTopic;
impl Topic for MotionGoalTopic {
    const NAME: &'static str = "motion/goal";
    const DEFAULT_MAX_LEN: usize = MAX_WAYPOINTS;
    type Header = MotionGoalHeader;
    type Item = Waypoint;

    /// Checks the wire format. Whether the poses are reachable (workspace, limits) is the
    /// trajectory process's decision, which it reports on `motion/status`.
    fn validate(header: &MotionGoalHeader, items: &[Waypoint]) -> Result<(), ValidationError> {
        const T: &str = MotionGoalTopic::NAME;
        validate::schema_version(T, header.message())?;
        if items.is_empty() {
            return Err(ValidationError::Empty {
                topic: T,
                field: "waypoints",
            });
        }
        validate::in_range(
            T,
            "waypoints",
            items.len() as f64,
            items.len() <= MAX_WAYPOINTS,
            "1..=MAX_WAYPOINTS",
        )?;
        for (i, w) in items.iter().enumerate() {
            validate::finite(T, "waypoint.pose.position", i, w.pose.position)?;
            validate::finite(T, "waypoint.pose.orientation", i, w.pose.orientation)?;
            validate::finite(T, "waypoint.finger_targets", i, w.finger_targets)?;
            validate::finite(T, "waypoint.speed_scale", i, [w.speed_scale])?;
            if w.flags & !segment_flags::ALL != 0 {
                return Err(ValidationError::UnknownEnum {
                    topic: T,
                    field: "waypoint.flags",
                    value: w.flags as u64,
                });
            }
        }
        Ok(())
    }
}

/// `motion/status`: progress of the running goal.
pub struct MotionStatusTopic;
impl Topic for MotionStatusTopic {
    const NAME: &'static str = "motion/status";
    const DEFAULT_MAX_LEN: usize = 1;
    type Header = PlainHeader;
    type Item = MotionStatus;

    fn validate(header: &PlainHeader, items: &[MotionStatus]) -> Result<(), ValidationError> {
        const T: &str = MotionStatusTopic::NAME;
        validate::schema_version(T, header.message())?;
        one_item(T, items)?;
        validate::enum_value::<MotionState>(T, "state", items[0].state)?;
        validate::enum_value::<MotionReason>(T, "reason", items[0].reason)?;
        validate::finite(T, "progress", 0, [items[0].progress])
    }
}

/// `robot/setpoint`: the trajectory's command to the driver, at the control rate.
pub struct RobotSetpointTopic;
impl Topic for RobotSetpointTopic {
    const NAME: &'static str = "robot/setpoint";
    const DEFAULT_MAX_LEN: usize = 1;
    type Header = PlainHeader;
    type Item = RobotSetpoint;

    fn validate(header: &PlainHeader, items: &[RobotSetpoint]) -> Result<(), ValidationError> {
        const T: &str = RobotSetpointTopic::NAME;
        validate::schema_version(T, header.message())?;
        one_item(T, items)?;
        let s = &items[0];
        pose(T, "pose", &s.pose)?;
        validate::finite(T, "linear_velocity", 0, s.linear_velocity)?;
        validate::finite(T, "angular_velocity", 0, s.angular_velocity)?;
        validate::finite(T, "finger_positions", 0, s.finger_positions)
    }
}

/// `robot/state`: the driver's measured gripper state.
pub struct RobotStateTopic;
impl Topic for RobotStateTopic {
    const NAME: &'static str = "robot/state";
    const DEFAULT_MAX_LEN: usize = 1;
    type Header = PlainHeader;
    type Item = RobotState;

    fn validate(header: &PlainHeader, items: &[RobotState]) -> Result<(), ValidationError> {
        const T: &str = RobotStateTopic::NAME;
        validate::schema_version(T, header.message())?;
        one_item(T, items)?;
        let s = &items[0];
        pose(T, "pose", &s.pose)?;
        validate::finite(T, "linear_velocity", 0, s.linear_velocity)?;
        validate::finite(T, "angular_velocity", 0, s.angular_velocity)?;
        validate::finite(T, "finger_positions", 0, s.finger_positions)?;
        validate::finite(T, "grip_force", 0, [s.grip_force])
    }
}

/// `sim/object_state`: joint states of the object's parts (privileged sim truth, for evaluation).
pub struct ObjectStateTopic;
impl Topic for ObjectStateTopic {
    const NAME: &'static str = "sim/object_state";
    const DEFAULT_MAX_LEN: usize = 64;
    type Header = ObjectStateHeader;
    type Item = PartJointState;

    fn validate(
        header: &ObjectStateHeader,
        items: &[PartJointState],
    ) -> Result<(), ValidationError> {
        const T: &str = ObjectStateTopic::NAME;
        validate::schema_version(T, header.message())?;
        for (i, p) in items.iter().enumerate() {
            validate::enum_value::<JointKind>(T, "joint", p.joint)?;
            validate::enum_value::<PartClass>(T, "class", p.class)?;
            validate::finite(T, "position", i, [p.position, p.lower, p.upper, p.velocity])?;
        }
        Ok(())
    }
}

/// `health`: heartbeats and deadline misses of every node.
pub struct HealthTopic;
impl Topic for HealthTopic {
    const NAME: &'static str = "health";
    const DEFAULT_MAX_LEN: usize = 1;
    // Every node of a graph reports here, each possibly overlapping its restarted self.
    const MAX_PUBLISHERS: usize = 32;
    type Header = PlainHeader;
    type Item = HealthReport;

    fn validate(header: &PlainHeader, items: &[HealthReport]) -> Result<(), ValidationError> {
        const T: &str = HealthTopic::NAME;
        validate::schema_version(T, header.message())?;
        one_item(T, items)?;
        validate::enum_value::<HealthKind>(T, "kind", items[0].kind)?;
        validate::enum_value::<GraphClock>(T, "clock", items[0].clock)?;
        for (field, name) in [("node", &items[0].node), ("subject", &items[0].subject)] {
            name_from_wire(name).map_err(|_| ValidationError::NotUtf8 { topic: T, field })?;
        }
        Ok(())
    }
}

/// The payload capacity of `stats`: 8 stages of HdrHistogram V2 (a few hundred bytes each
/// for latencies spread over three decades; 2 KiB for the widest spread a 10-minute range
/// at 3 significant digits can take).
pub const MAX_STATS_BYTES: usize = MAX_STAGES * 2048;

/// `stats`: every node's latency histograms per report interval (compute and receive
/// stages), what `parta profile` reads.
pub struct StatsTopic;
impl Topic for StatsTopic {
    const NAME: &'static str = "stats";
    const DEFAULT_MAX_LEN: usize = MAX_STATS_BYTES;
    // As `health`: every node of a graph reports here.
    const MAX_PUBLISHERS: usize = 32;
    type Header = StatsHeader;
    type Item = u8;

    fn validate(header: &StatsHeader, items: &[u8]) -> Result<(), ValidationError> {
        const T: &str = StatsTopic::NAME;
        validate::schema_version(T, header.message())?;
        name_from_wire(&header.node).map_err(|_| ValidationError::NotUtf8 {
            topic: T,
            field: "node",
        })?;
        validate::in_range(
            T,
            "stage_count",
            header.stage_count as f64,
            header.stage_count as usize <= MAX_STAGES,
            "0..=MAX_STAGES",
        )?;
        validate::in_range(
            T,
            "interval_end_ns",
            header.interval_end_ns as f64,
            header.interval_end_ns >= header.interval_start_ns,
            ">= interval_start_ns",
        )?;
        for stage in &header.stages[..header.stage_count as usize] {
            name_from_wire(&stage.name).map_err(|_| ValidationError::NotUtf8 {
                topic: T,
                field: "stages[].name",
            })?;
            validate::enum_value::<StageKind>(T, "stages[].kind", stage.kind)?;
            let end = stage.offset as u64 + stage.len as u64;
            validate::in_range(
                T,
                "stages[].offset + len",
                end as f64,
                end <= items.len() as u64,
                "within the payload",
            )?;
        }
        Ok(())
    }
}

/// Every topic of a manipulation graph (the driver's, perception's, motion's and `health`),
/// in the order of the chain from camera to setpoint; tools (recorders, profilers) iterate it.
pub const GRAPH_TOPICS: [&str; 11] = [
    DepthTopic::NAME,
    LabelTopic::NAME,
    CloudTopic::NAME,
    PartsTopic::NAME,
    AffordanceTopic::NAME,
    MotionGoalTopic::NAME,
    MotionStatusTopic::NAME,
    RobotSetpointTopic::NAME,
    RobotStateTopic::NAME,
    ObjectStateTopic::NAME,
    HealthTopic::NAME,
];

/// `bench/ipc`: opaque bytes for `parta bench ipc` (not part of the manipulation graph).
pub struct BenchTopic;
impl Topic for BenchTopic {
    const NAME: &'static str = "bench/ipc";
    const DEFAULT_MAX_LEN: usize = 8 << 20;
    type Header = PlainHeader;
    type Item = u8;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MessageHeader, SCHEMA_VERSION};

    fn msg() -> MessageHeader {
        MessageHeader::new(0, 1, 2)
    }

    fn depth_header(width: u32, height: u32) -> DepthFrameHeader {
        DepthFrameHeader {
            message: msg(),
            width,
            height,
            intrinsics: Intrinsics {
                fx: 500.0,
                fy: 500.0,
                cx: 2.0,
                cy: 1.5,
            },
            world_from_camera: Pose::IDENTITY,
            sim_time_ns: 0,
        }
    }

    #[test]
    fn depth_frame_accepts_good_and_names_each_fault() {
        let header = depth_header(4, 3);
        assert_eq!(DepthTopic::validate(&header, &[1.0; 12]), Ok(()));

        let mut wrong_version = header;
        wrong_version.message.schema_version = SCHEMA_VERSION + 1;
        assert!(matches!(
            DepthTopic::validate(&wrong_version, &[1.0; 12]),
            Err(ValidationError::SchemaVersion { found, .. }) if found == SCHEMA_VERSION + 1
        ));

        assert!(matches!(
            DepthTopic::validate(&header, &[1.0; 11]),
            Err(ValidationError::LengthMismatch {
                field: "width * height",
                declared: 12,
                actual: 11,
                ..
            })
        ));

        let mut nan_intrinsics = header;
        nan_intrinsics.intrinsics.fx = f64::NAN;
        assert!(matches!(
            DepthTopic::validate(&nan_intrinsics, &[1.0; 12]),
            Err(ValidationError::NonFinite {
                field: "intrinsics",
                ..
            })
        ));

        let mut negative_focal = header;
        negative_focal.intrinsics.fy = -1.0;
        assert!(matches!(
            DepthTopic::validate(&negative_focal, &[1.0; 12]),
            Err(ValidationError::OutOfRange {
                field: "intrinsics.fy",
                ..
            })
        ));

        let mut bad_pose = header;
        bad_pose.world_from_camera.orientation = [0.0, 0.0, 0.0, 2.0];
        assert!(matches!(
            DepthTopic::validate(&bad_pose, &[1.0; 12]),
            Err(ValidationError::OutOfRange {
                field: "world_from_camera",
                ..
            })
        ));

        assert!(matches!(
            DepthTopic::validate(&depth_header(0, 3), &[]),
            Err(ValidationError::Empty { .. })
        ));
    }

    #[test]
    fn error_messages_name_topic_and_field() {
        let text = DepthTopic::validate(&depth_header(4, 3), &[0.0; 5])
            .unwrap_err()
            .to_string();
        assert!(text.contains("camera/depth"), "{text}");
        assert!(text.contains("width * height"), "{text}");
    }

    fn cloud(points: &[CloudPoint]) -> CloudHeader {
        CloudHeader {
            message: msg(),
            point_count: points.len() as u32,
            ..Default::default()
        }
    }

    #[test]
    fn cloud_rejects_nan_empty_and_miscounted() {
        let good = [CloudPoint {
            position: [0.1, 0.2, 0.3],
            normal: [0.0, 0.0, 1.0],
            ..Default::default()
        }; 3];
        assert_eq!(CloudTopic::validate(&cloud(&good), &good), Ok(()));

        let mut with_nan = good;
        with_nan[2].position[1] = f32::NAN;
        assert!(matches!(
            CloudTopic::validate(&cloud(&with_nan), &with_nan),
            Err(ValidationError::NonFinite {
                field: "position",
                index: 2,
                ..
            })
        ));

        let mut with_inf = good;
        with_inf[1].normal[0] = f32::INFINITY;
        assert!(matches!(
            CloudTopic::validate(&cloud(&with_inf), &with_inf),
            Err(ValidationError::NonFinite {
                field: "normal",
                index: 1,
                ..
            })
        ));

        assert!(matches!(
            CloudTopic::validate(&cloud(&[]), &[]),
            Err(ValidationError::Empty {
                field: "points",
                ..
            })
        ));

        let mut miscounted = cloud(&good);
        miscounted.point_count = 4;
        assert!(matches!(
            CloudTopic::validate(&miscounted, &good),
            Err(ValidationError::LengthMismatch {
                field: "point_count",
                ..
            })
        ));
    }

    #[test]
    fn parts_reject_unknown_class_and_bad_instance() {
        let mut header = PartsHeader {
            message: msg(),
            part_count: 1,
            ..Default::default()
        };
        header.parts[0].class = PartClass::HingeDoor as u8;
        header.parts[0].scale = 0.5;
        let points = [PointPart {
            instance: 0,
            class: PartClass::HingeDoor as u8,
            ..Default::default()
        }];
        assert_eq!(PartsTopic::validate(&header, &points), Ok(()));

        let mut unknown_class = header;
        unknown_class.parts[0].class = 200;
        assert!(matches!(
            PartsTopic::validate(&unknown_class, &points),
            Err(ValidationError::UnknownEnum {
                field: "parts[].class",
                value: 200,
                ..
            })
        ));

        let bad_instance = [PointPart {
            instance: 1,
            ..points[0]
        }];
        assert!(matches!(
            PartsTopic::validate(&header, &bad_instance),
            Err(ValidationError::OutOfRange {
                field: "instance",
                ..
            })
        ));

        let mut too_many = header;
        too_many.part_count = MAX_PARTS as u32 + 1;
        assert!(matches!(
            PartsTopic::validate(&too_many, &points),
            Err(ValidationError::OutOfRange {
                field: "part_count",
                ..
            })
        ));
    }

    #[test]
    fn affordance_rejects_best_point_outside_payload() {
        let mut header = AffordanceHeader {
            message: msg(),
            part_count: 1,
            ..Default::default()
        };
        header.parts[0].best_point = 1;
        let points = [PointAffordance {
            instance: 0,
            ..Default::default()
        }];
        assert!(matches!(
            AffordanceTopic::validate(&header, &points),
            Err(ValidationError::OutOfRange {
                field: "parts[].best_point",
                ..
            })
        ));
        header.parts[0].best_point = 0;
        assert_eq!(AffordanceTopic::validate(&header, &points), Ok(()));
        header.parts[0].primitive = 2;
        assert!(matches!(
            AffordanceTopic::validate(&header, &points),
            Err(ValidationError::UnknownEnum {
                field: "parts[].primitive",
                value: 2,
                ..
            })
        ));
        header.parts[0].primitive = Primitive::Push as u8;
        let unknown_point_primitive = [PointAffordance {
            instance: 0,
            primitive: 7,
            ..Default::default()
        }];
        assert!(matches!(
            AffordanceTopic::validate(&header, &unknown_point_primitive),
            Err(ValidationError::UnknownEnum {
                field: "primitive",
                ..
            })
        ));
    }

    #[test]
    fn motion_goal_rejects_nan_empty_unknown_flags() {
        let header = MotionGoalHeader {
            message: msg(),
            goal_id: 1,
            start_deadline_ns: 0,
        };
        let good = [Waypoint {
            speed_scale: 1.0,
            ..Default::default()
        }];
        assert_eq!(MotionGoalTopic::validate(&header, &good), Ok(()));
        assert!(matches!(
            MotionGoalTopic::validate(&header, &[]),
            Err(ValidationError::Empty { .. })
        ));
        let mut nan = good;
        nan[0].pose.position[2] = f64::NAN;
        assert!(matches!(
            MotionGoalTopic::validate(&header, &nan),
            Err(ValidationError::NonFinite {
                field: "waypoint.pose.position",
                ..
            })
        ));
        let mut flags = good;
        flags[0].flags = 0x80;
        assert!(matches!(
            MotionGoalTopic::validate(&header, &flags),
            Err(ValidationError::UnknownEnum {
                field: "waypoint.flags",
                ..
            })
        ));
        let too_many = [good[0]; MAX_WAYPOINTS + 1];
        assert!(matches!(
            MotionGoalTopic::validate(&header, &too_many),
            Err(ValidationError::OutOfRange {
                field: "waypoints",
                ..
            })
        ));
    }

    #[test]
    fn fixed_size_topics_need_exactly_one_item_and_known_enums() {
        let header = PlainHeader { message: msg() };
        let status = MotionStatus {
            state: MotionState::Running as u8,
            ..Default::default()
        };
        assert_eq!(MotionStatusTopic::validate(&header, &[status]), Ok(()));
        assert!(matches!(
            MotionStatusTopic::validate(&header, &[status, status]),
            Err(ValidationError::LengthMismatch { .. })
        ));
        let bad_state = MotionStatus {
            state: 99,
            ..status
        };
        assert!(matches!(
            MotionStatusTopic::validate(&header, &[bad_state]),
            Err(ValidationError::UnknownEnum { field: "state", .. })
        ));
        let bad_reason = MotionStatus {
            reason: 99,
            ..status
        };
        assert!(matches!(
            MotionStatusTopic::validate(&header, &[bad_reason]),
            Err(ValidationError::UnknownEnum {
                field: "reason",
                ..
            })
        ));

        let state = RobotState::default();
        assert_eq!(RobotStateTopic::validate(&header, &[state]), Ok(()));
        let nan_state = RobotState {
            grip_force: f64::NAN,
            ..state
        };
        assert!(matches!(
            RobotStateTopic::validate(&header, &[nan_state]),
            Err(ValidationError::NonFinite {
                field: "grip_force",
                ..
            })
        ));

        let setpoint = RobotSetpoint {
            linear_velocity: [0.0, f64::INFINITY, 0.0],
            ..Default::default()
        };
        assert!(matches!(
            RobotSetpointTopic::validate(&header, &[setpoint]),
            Err(ValidationError::NonFinite {
                field: "linear_velocity",
                ..
            })
        ));

        let health = HealthReport {
            node: wire_name("sensor"),
            kind: 7,
            clock: GraphClock::Realtime as u8,
            ..Default::default()
        };
        assert!(matches!(
            HealthTopic::validate(&header, &[health]),
            Err(ValidationError::UnknownEnum { field: "kind", .. })
        ));

        // Found by tests/tests/fuzz.rs: the error named neither topic nor field.
        let mut subject = wire_name("policy/perception");
        subject[0] = 0xff;
        let health = HealthReport {
            subject,
            kind: 0,
            ..health
        };
        let e = HealthTopic::validate(&header, &[health]).expect_err("not UTF-8");
        assert_eq!(e.to_string(), "health: subject is not valid UTF-8");

        let health = HealthReport {
            subject: wire_name("policy/perception"),
            clock: 0,
            ..health
        };
        assert!(matches!(
            HealthTopic::validate(&header, &[health]),
            Err(ValidationError::UnknownEnum { field: "clock", .. })
        ));
        let lockstep = HealthReport {
            clock: GraphClock::Lockstep as u8,
            ..health
        };
        assert_eq!(HealthTopic::validate(&header, &[lockstep]), Ok(()));
    }

    #[test]
    fn object_state_rejects_unknown_joint_kind() {
        let header = ObjectStateHeader {
            message: msg(),
            sim_time_ns: 0,
        };
        let part = PartJointState {
            joint: JointKind::Prismatic as u8,
            upper: 0.3,
            ..Default::default()
        };
        assert_eq!(ObjectStateTopic::validate(&header, &[part]), Ok(()));
        let bad = PartJointState { joint: 5, ..part };
        assert!(matches!(
            ObjectStateTopic::validate(&header, &[bad]),
            Err(ValidationError::UnknownEnum { field: "joint", .. })
        ));
    }

    #[test]
    fn wire_names_round_trip_and_truncate_on_char_boundary() {
        assert_eq!(name_from_wire(&wire_name("segmenter")), Ok("segmenter"));
        let long = "é".repeat(20);
        let encoded = wire_name(&long);
        let decoded = name_from_wire(&encoded).expect("valid utf-8");
        assert_eq!(decoded, "é".repeat(16));
    }

    #[test]
    fn enums_round_trip_through_their_wire_value() {
        for class in PartClass::ALL {
            assert_eq!(PartClass::try_from(class as u8), Ok(class));
        }
        assert_eq!(
            PartClass::try_from(PartClass::COUNT as u8),
            Err(PartClass::COUNT as u8)
        );
    }

    #[test]
    fn stats_rejects_stages_outside_the_payload_and_unknown_kinds() {
        let mut header = StatsHeader {
            message: msg(),
            node: wire_name("segmenter"),
            stage_count: 2,
            interval_start_ns: 10,
            interval_end_ns: 20,
            ..Default::default()
        };
        header.stages[0] = StageHistogram {
            name: wire_name("perception/parts"),
            kind: StageKind::Compute as u8,
            offset: 0,
            len: 40,
            ..Default::default()
        };
        header.stages[1] = StageHistogram {
            name: wire_name("perception/cloud"),
            kind: StageKind::Receive as u8,
            offset: 40,
            len: 60,
            ..Default::default()
        };
        let payload = [0u8; 100];
        assert_eq!(StatsTopic::validate(&header, &payload), Ok(()));
        assert!(matches!(
            StatsTopic::validate(&header, &payload[..99]),
            Err(ValidationError::OutOfRange {
                field: "stages[].offset + len",
                ..
            })
        ));
        let mut bad = header;
        bad.stages[1].kind = 2;
        assert!(matches!(
            StatsTopic::validate(&bad, &payload),
            Err(ValidationError::UnknownEnum {
                field: "stages[].kind",
                ..
            })
        ));
        let mut bad = header;
        bad.stage_count = MAX_STAGES as u32 + 1;
        assert!(matches!(
            StatsTopic::validate(&bad, &payload),
            Err(ValidationError::OutOfRange {
                field: "stage_count",
                ..
            })
        ));
        let mut bad = header;
        bad.interval_end_ns = 9;
        assert!(matches!(
            StatsTopic::validate(&bad, &payload),
            Err(ValidationError::OutOfRange {
                field: "interval_end_ns",
                ..
            })
        ));
        // Stages past stage_count are not looked at.
        let mut unused = header;
        unused.stages[2].kind = 9;
        assert_eq!(StatsTopic::validate(&unused, &payload), Ok(()));
        for kind in [StageKind::Compute, StageKind::Receive] {
            assert_eq!(StageKind::try_from(kind as u8), Ok(kind));
        }
    }
}

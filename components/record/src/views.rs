//! Foxglove's view of parta messages: the schemas its panels draw (point clouds with the
//! affordance as a colour field, the depth image, transforms of the camera, the gripper and
//! each part, joint states), written beside the raw channels.

use std::sync::Arc;

use foxglove::messages::packed_element_field::NumericType;
use foxglove::messages::{
    FrameTransform, FrameTransforms, JointState, JointStates, PackedElementField, PointCloud,
    Quaternion, RawImage, Timestamp, Vector3,
};
use foxglove::{Channel, ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use parta_schemas::{
    AffordanceHeader, CloudHeader, CloudPoint, DepthFrameHeader, MotionGoalHeader, MotionStatus,
    ObjectStateHeader, PartJointState, PartsHeader, PlainHeader, PointAffordance, PointPart, Pose,
    RobotState, Waypoint,
};

/// The world frame's name in the recording's transforms.
pub const WORLD_FRAME: &str = "world";

fn timestamp(unix_ns: u64) -> Timestamp {
    Timestamp::new(
        (unix_ns / 1_000_000_000) as u32,
        (unix_ns % 1_000_000_000) as u32,
    )
}

fn transform(unix_ns: u64, child: String, pose: &Pose) -> FrameTransform {
    let [x, y, z] = pose.position;
    let [qx, qy, qz, qw] = pose.orientation;
    FrameTransform {
        timestamp: Some(timestamp(unix_ns)),
        parent_frame_id: WORLD_FRAME.into(),
        child_frame_id: child,
        translation: Some(Vector3 { x, y, z }),
        rotation: Some(Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        }),
    }
}

fn field(name: &str, offset: u32) -> PackedElementField {
    PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    }
}

/// A cloud of `f32` fields, packed in the order of `names`.
fn point_cloud(unix_ns: u64, names: &[&str], data: Vec<u8>) -> PointCloud {
    PointCloud {
        timestamp: Some(timestamp(unix_ns)),
        frame_id: WORLD_FRAME.into(),
        pose: None,
        point_stride: 4 * names.len() as u32,
        fields: names
            .iter()
            .enumerate()
            .map(|(i, n)| field(n, 4 * i as u32))
            .collect(),
        data: data.into(),
    }
}

fn json_schema(name: &str) -> Schema {
    // Any JSON object: the fields are the wire type's, documented in parta-schemas.
    Schema::new(name, "jsonschema", br#"{"type":"object"}"#.to_vec())
}

/// The view channels of one recording.
pub struct Views {
    depth: Channel<RawImage>,
    cloud: Channel<PointCloud>,
    affordance: Channel<PointCloud>,
    transforms: Channel<FrameTransforms>,
    gripper: Channel<JointStates>,
    joints: Channel<JointStates>,
    goal: Arc<RawChannel>,
    status: Arc<RawChannel>,
    health: Arc<RawChannel>,
    /// Write a depth image per frame (the raw channel has the frame anyway).
    pub depth_image: bool,
    /// CLOCK_REALTIME − CLOCK_MONOTONIC at the start: Foxglove's timeline is Unix time.
    pub unix_offset_ns: i128,
}

impl Views {
    /// Creates the channels in `ctx`.
    pub fn new(
        ctx: &Arc<Context>,
        depth_image: bool,
        unix_offset_ns: i128,
    ) -> Result<Self, foxglove::FoxgloveError> {
        let json = |topic: &str, schema: &str| {
            ChannelBuilder::new(topic)
                .context(ctx)
                .message_encoding("json")
                .schema(json_schema(schema))
                .build_raw()
        };
        Ok(Self {
            depth: ChannelBuilder::new("/camera/depth").context(ctx).build(),
            cloud: ChannelBuilder::new("/perception/cloud")
                .context(ctx)
                .build(),
            affordance: ChannelBuilder::new("/perception/affordance")
                .context(ctx)
                .build(),
            transforms: ChannelBuilder::new("/tf").context(ctx).build(),
            gripper: ChannelBuilder::new("/robot/gripper").context(ctx).build(),
            joints: ChannelBuilder::new("/sim/object_state")
                .context(ctx)
                .build(),
            goal: json("/motion/goal", "parta.MotionGoal")?,
            status: json("/motion/status", "parta.MotionStatus")?,
            health: json("/health", "parta.HealthReport")?,
            depth_image,
            unix_offset_ns,
        })
    }

    /// A monotonic stamp on Foxglove's (Unix) timeline.
    pub fn unix(&self, monotonic_ns: u64) -> u64 {
        (monotonic_ns as i128 + self.unix_offset_ns).max(0) as u64
    }

    fn meta(&self, monotonic_ns: u64) -> PartialMetadata {
        PartialMetadata {
            log_time: Some(self.unix(monotonic_ns)),
        }
    }

    /// `camera/depth`: the image (32-bit float metres) and the camera's pose.
    pub fn depth(&self, h: &DepthFrameHeader, depths: &[f32]) {
        let t = self.unix(h.message.origin_stamp_ns);
        self.transforms.log_with_meta(
            &FrameTransforms {
                transforms: vec![transform(t, "camera".into(), &h.world_from_camera)],
            },
            self.meta(h.message.publish_stamp_ns),
        );
        if self.depth_image && self.depth.has_sinks() {
            let bytes: Vec<u8> = depths.iter().flat_map(|d| d.to_le_bytes()).collect();
            self.depth.log_with_meta(
                &RawImage {
                    timestamp: Some(timestamp(t)),
                    frame_id: "camera".into(),
                    width: h.width,
                    height: h.height,
                    encoding: "32FC1".into(),
                    step: h.width * 4,
                    data: bytes.into(),
                },
                self.meta(h.message.publish_stamp_ns),
            );
        }
    }

    /// `perception/cloud`: positions and normals, world frame.
    pub fn cloud(&self, h: &CloudHeader, points: &[CloudPoint]) {
        // A live view with no client on the channel: nothing would be sent.
        if !self.cloud.has_sinks() {
            return;
        }
        let mut data = Vec::with_capacity(points.len() * 24);
        for p in points {
            for v in p.position.iter().chain(&p.normal) {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.cloud.log_with_meta(
            &point_cloud(
                self.unix(h.message.origin_stamp_ns),
                &["x", "y", "z", "normal_x", "normal_y", "normal_z"],
                data,
            ),
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `perception/parts`: each part's pose as a transform (`part_<i>_<class>`).
    pub fn parts(&self, h: &PartsHeader, _points: &[PointPart]) {
        let t = self.unix(h.message.origin_stamp_ns);
        let transforms = h.parts[..(h.part_count as usize).min(h.parts.len())]
            .iter()
            .enumerate()
            .map(|(i, part)| {
                let class = parta_schemas::PartClass::try_from(part.class)
                    .map_or("unknown", |c| c.gapartnet_name());
                transform(t, format!("part_{i}_{class}"), &part.world_from_part)
            })
            .collect();
        self.transforms.log_with_meta(
            &FrameTransforms { transforms },
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `perception/affordance`: the points with their score (colour by `affordance`), first
    /// stage score and primitive.
    pub fn affordance(&self, h: &AffordanceHeader, points: &[PointAffordance]) {
        if !self.affordance.has_sinks() {
            return;
        }
        let mut data = Vec::with_capacity(points.len() * 24);
        for p in points {
            let values = [
                p.position[0],
                p.position[1],
                p.position[2],
                p.score,
                p.score_pre,
                p.primitive as f32,
            ];
            for v in values {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.affordance.log_with_meta(
            &point_cloud(
                self.unix(h.message.origin_stamp_ns),
                &["x", "y", "z", "affordance", "affordance_pre", "primitive"],
                data,
            ),
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `robot/state`: the gripper's pose as a transform and its fingers as joints.
    pub fn robot_state(&self, h: &PlainHeader, states: &[RobotState]) {
        let Some(s) = states.first() else { return };
        let t = self.unix(h.message.origin_stamp_ns);
        let meta = self.meta(h.message.publish_stamp_ns);
        self.transforms.log_with_meta(
            &FrameTransforms {
                transforms: vec![transform(t, "gripper".into(), &s.pose)],
            },
            meta,
        );
        let joint = |name: &str, position: f64| JointState {
            name: name.into(),
            position: Some(position),
            ..Default::default()
        };
        self.gripper.log_with_meta(
            &JointStates {
                timestamp: Some(timestamp(t)),
                joints: vec![
                    joint("finger_left", s.finger_positions[0]),
                    joint("finger_right", s.finger_positions[1]),
                ],
            },
            meta,
        );
    }

    /// `sim/object_state`: the object's joints (sim truth).
    pub fn object_state(&self, h: &ObjectStateHeader, parts: &[PartJointState]) {
        let t = self.unix(h.message.origin_stamp_ns);
        self.joints.log_with_meta(
            &JointStates {
                timestamp: Some(timestamp(t)),
                joints: parts
                    .iter()
                    .map(|p| JointState {
                        name: format!("part_{}", p.part_id),
                        position: Some(p.position),
                        velocity: Some(p.velocity),
                        ..Default::default()
                    })
                    .collect(),
            },
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `motion/goal` as JSON.
    pub fn goal(&self, h: &MotionGoalHeader, waypoints: &[Waypoint]) {
        let value = serde_json::json!({
            "goal_id": h.goal_id,
            "origin_stamp_ns": h.message.origin_stamp_ns,
            "waypoints": waypoints.iter().map(|w| serde_json::json!({
                "position": w.pose.position,
                "orientation": w.pose.orientation,
                "finger_targets": w.finger_targets,
                "speed_scale": w.speed_scale,
                "flags": w.flags,
            })).collect::<Vec<_>>(),
        });
        self.goal.log_with_meta(
            value.to_string().as_bytes(),
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `motion/status` as JSON.
    pub fn status(&self, h: &PlainHeader, statuses: &[MotionStatus]) {
        let Some(s) = statuses.first() else { return };
        let value = serde_json::json!({
            "goal_id": s.goal_id,
            "state": format!("{:?}", parta_schemas::MotionState::try_from(s.state).ok()),
            "reason": s.reason,
            "segment": s.segment,
            "progress": s.progress,
            "driver_time_ns": s.driver_time_ns,
        });
        self.status.log_with_meta(
            value.to_string().as_bytes(),
            self.meta(h.message.publish_stamp_ns),
        );
    }

    /// `health` as JSON.
    pub fn health(&self, h: &PlainHeader, reports: &[parta_schemas::HealthReport]) {
        let Some(r) = reports.first() else { return };
        let name = |b: &[u8; parta_schemas::WIRE_NAME_LEN]| {
            parta_schemas::name_from_wire(b).unwrap_or("?").to_string()
        };
        let value = serde_json::json!({
            "node": name(&r.node),
            "subject": name(&r.subject),
            "kind": r.kind,
            "deadline_misses": r.deadline_misses,
            "invalid_messages": r.invalid_messages,
            "pid": r.pid,
            "heap_live_bytes": r.heap_live_bytes,
        });
        self.health.log_with_meta(
            value.to_string().as_bytes(),
            self.meta(h.message.publish_stamp_ns),
        );
    }
}

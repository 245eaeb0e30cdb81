//! # parta-sim
//!
//! The physics process and the reference implementation of the driver contract
//! (`docs/driver-contract.md`): it publishes `camera/depth` (+ `camera/labels`), `robot/state`
//! and `sim/object_state`, and follows `robot/setpoint`.
//!
//! Two clocks, the graph's ([`GraphClock`](parta_schemas::GraphClock), `[graph] clock` in the
//! launch file):
//! - **realtime**: physics steps at a fixed rate paced by the wall clock (catching up after a
//!   render, within a bound); the newest setpoint is applied before each batch of steps.
//! - **lockstep**: the sim advances only when setpoints arrive: each setpoint is applied and
//!   followed by `steps_per_setpoint` physics steps, then the sim publishes what it owes
//!   (camera frames that came due, object state, and last `robot/state`, which is the peer's
//!   cue to send the next setpoint). The same seed and setpoint sequence give bit-identical
//!   streams. While no setpoint arrives, a heartbeat repeats `robot/state` every
//!   `heartbeat_ms`; the first heartbeat that finds the sim idle after it stepped past its last
//!   camera frame publishes a frame first, so a peer that stops stepping (the trajectory node's
//!   settle-and-freeze) finds the frozen state in the newest frame, and exactly one frame
//!   shows a time at or after the moment it froze. That forced frame leaves the periodic camera
//!   schedule alone: a peer that merely stalls adds a frame, it never shifts the others.
//!
//! [`Scene::build`] (object, world and camera from [`SimSettings`]) is shared with
//! `parta render` and data collection, so every tool sees the same scene for the same settings.

#![warn(missing_docs)]

mod convert;
mod scene;

use std::time::{Duration, Instant};

use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, HealthReporter, Publisher, ReceiveError,
    Runtime, RuntimeError, SendError, Stopped, Subscriber, now_ns,
};
use parta_schemas::topics::{
    DepthTopic, LabelTopic, ObjectStateTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{
    DepthFrameHeader, GraphClock, Intrinsics as WireIntrinsics, JointKind as WireJointKind,
    LabelFrameHeader, ObjectStateHeader, PartJointState, PlainHeader, RobotSetpoint, RobotState,
};
use parta_world::{Camera, JointKind, World, WorldError};
use tracing::{info, warn};

pub use convert::{pose_from_wire, pose_to_wire};
pub use scene::{CameraSettings, ObjectSettings, Scene, SimSettings};

/// Failures of the sim process.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A setting is invalid; names the key.
    #[error("settings.{field}: {message}")]
    Settings {
        /// Dotted key.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The object or world could not be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// Runtime setup failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Publishing failed.
    #[error(transparent)]
    Send(#[from] SendError),
    /// Receiving failed (other than an invalid message, which is dropped and counted).
    #[error(transparent)]
    Receive(#[from] ReceiveError),
}

/// Runs the sim process: settings from the launcher, until SIGINT/SIGTERM.
pub fn run_node(rt: &Runtime, settings: &SimSettings) -> anyhow::Result<()> {
    let scene = Scene::build(settings)?;
    info!(
        object = %scene.object_name,
        clock = rt.clock().as_str(),
        physics_hz = settings.physics_hz,
        camera_hz = settings.camera_hz,
        width = settings.camera.width,
        height = settings.camera.height,
        "sim up"
    );
    let result = run(rt, settings, scene)?;
    info!("stopping: {result:?}");
    Ok(())
}

/// Publishers and the world: what one sim step touches.
struct Core {
    scene: Scene,
    depth: Publisher<DepthTopic>,
    labels: Option<Publisher<LabelTopic>>,
    state: Publisher<RobotStateTopic>,
    object_state: Publisher<ObjectStateTopic>,
    steps: u64,
    dt: f64,
    camera_period_steps: u64,
    next_frame_step: u64,
    /// Step count at the last published frame.
    last_frame_step: Option<u64>,
    previous_positions: Vec<f64>,
    joint_states: Vec<PartJointState>,
    label_scratch: Vec<u16>,
}

impl Core {
    fn new(rt: &Runtime, settings: &SimSettings, scene: Scene) -> Result<Self, SimError> {
        let pixels = settings.camera.width as usize * settings.camera.height as usize;
        let depth = rt.publisher::<DepthTopic>().max_len(pixels).create()?;
        let labels = if settings.publish_labels {
            Some(rt.publisher::<LabelTopic>().max_len(pixels).create()?)
        } else {
            None
        };
        let state = rt.publisher::<RobotStateTopic>().create()?;
        let object_state = rt.publisher::<ObjectStateTopic>().create()?;
        let dt = 1.0 / settings.physics_hz;
        let camera_period_steps =
            (settings.physics_hz / settings.camera_hz).round().max(1.0) as u64;
        let joint_states = joint_states(&scene.world);
        let previous_positions = joint_states.iter().map(|j| j.position).collect();
        Ok(Self {
            scene,
            depth,
            labels,
            state,
            object_state,
            steps: 0,
            dt,
            camera_period_steps,
            next_frame_step: 0,
            last_frame_step: None,
            previous_positions,
            joint_states,
            label_scratch: Vec::new(),
        })
    }

    fn sim_time_ns(&self) -> u64 {
        sim_time_ns(self.steps, self.dt)
    }

    fn apply(&mut self, setpoint: &RobotSetpoint) {
        apply_setpoint(&mut self.scene.world, setpoint);
    }

    fn step(&mut self) {
        self.scene.world.step();
        self.steps += 1;
    }

    /// Publishes a camera frame (labels first, then depth) if one is due or `force`d.
    fn publish_frame_if_due(&mut self, force: bool) -> Result<(), SimError> {
        if !force && self.steps < self.next_frame_step {
            return Ok(());
        }
        self.next_frame_step = self.steps + self.camera_period_steps;
        self.publish_frame()
    }

    /// Lockstep: gives a subscriber that connected since the last frame (a sensor restarted
    /// while the scene is frozen) that frame; labels first, as in [`Self::publish_frame`].
    fn serve_late_subscribers(&mut self) {
        if let Some(labels) = &mut self.labels {
            labels.serve_late_subscribers();
        }
        self.depth.serve_late_subscribers();
    }

    /// Lockstep idle: publishes a frame of the current state unless the last frame already
    /// shows it, without moving the periodic schedule.
    fn publish_frame_if_stale(&mut self) -> Result<(), SimError> {
        if self.last_frame_step == Some(self.steps) {
            return Ok(());
        }
        self.publish_frame()
    }

    fn publish_frame(&mut self) -> Result<(), SimError> {
        self.last_frame_step = Some(self.steps);
        let k = self.scene.camera.intrinsics;
        let pixels = k.width as usize * k.height as usize;
        let exposure = now_ns();
        let sim_time_ns = self.sim_time_ns();
        let mut depth = self.depth.loan(pixels)?;
        match &mut self.labels {
            Some(label_publisher) => {
                let mut labels = label_publisher.loan(pixels)?;
                self.scene.camera.render_into(
                    &self.scene.world,
                    depth.payload_mut(),
                    labels.payload_mut(),
                );
                *labels.user_header_mut() = LabelFrameHeader {
                    width: k.width,
                    height: k.height,
                    ..Default::default()
                };
                label_publisher.send(labels, exposure)?;
            }
            None => {
                // The ray caster produces labels anyway; without a publisher they go nowhere.
                self.label_scratch.resize(pixels, 0);
                self.scene.camera.render_into(
                    &self.scene.world,
                    depth.payload_mut(),
                    &mut self.label_scratch,
                );
            }
        }
        *depth.user_header_mut() = depth_header(&self.scene.camera, sim_time_ns);
        if tracing::enabled!(tracing::Level::DEBUG) {
            // A fingerprint of the rendered frame: two runs that should see the same scene can
            // be compared frame by frame from their logs.
            let hash = depth
                .payload()
                .iter()
                .fold(0xcbf2_9ce4_8422_2325u64, |h, d| {
                    (h ^ d.to_bits() as u64).wrapping_mul(0x0100_0000_01b3)
                });
            tracing::debug!(sim_time_ns, hash = format_args!("{hash:016x}"), "frame");
        }
        self.depth.send(depth, exposure)?;
        Ok(())
    }

    fn publish_object_state(&mut self) -> Result<(), SimError> {
        let world = &self.scene.world;
        for (state, previous) in self
            .joint_states
            .iter_mut()
            .zip(&mut self.previous_positions)
        {
            let q = world.part_joint_position(state.part_id).unwrap_or(0.0) as f64;
            state.velocity = (q - *previous) / self.dt;
            state.position = q;
            *previous = q;
        }
        let header = ObjectStateHeader {
            sim_time_ns: self.sim_time_ns(),
            ..Default::default()
        };
        self.object_state
            .publish_copy(header, &self.joint_states, now_ns())?;
        Ok(())
    }

    fn publish_robot_state(&mut self) -> Result<(), SimError> {
        let state = robot_state(&self.scene.world, self.sim_time_ns());
        let now = now_ns();
        self.state
            .publish_copy(PlainHeader::default(), &[state], now)?;
        Ok(())
    }
}

/// The driver time after `steps` physics steps of `dt` seconds, ns.
pub fn sim_time_ns(steps: u64, dt: f64) -> u64 {
    (steps as f64 * dt * 1e9).round() as u64
}

/// Sets the gripper's targets from a `robot/setpoint` (what the sim does with each one).
pub fn apply_setpoint(world: &mut World, setpoint: &RobotSetpoint) {
    let pose = pose_from_wire(&setpoint.pose);
    let max = world.config().gripper.max_opening;
    let width =
        (setpoint.finger_positions[0] + setpoint.finger_positions[1]).clamp(0.0, max as f64);
    world.set_gripper_target(pose, width as f32);
}

/// The `robot/state` the sim publishes for `world` at `sim_time_ns`.
pub fn robot_state(world: &World, sim_time_ns: u64) -> RobotState {
    let g = world.gripper_state();
    let v = g.linear_velocity;
    let w = g.angular_velocity;
    RobotState {
        pose: pose_to_wire(&g.pose),
        linear_velocity: [v.x as f64, v.y as f64, v.z as f64],
        angular_velocity: [w.x as f64, w.y as f64, w.z as f64],
        finger_positions: g.finger_positions.map(f64::from),
        grip_force: 0.0,
        in_contact: u32::from(!world.gripper_contacts().is_empty()),
        driver_time_ns: sim_time_ns,
        ..Default::default()
    }
}

/// The `camera/depth` header of a frame rendered by `camera` at `sim_time_ns`; what the sim
/// publishes, and what in-process users of the sensor pipeline (render, collection) pass it.
pub fn depth_header(camera: &Camera, sim_time_ns: u64) -> DepthFrameHeader {
    let k = camera.intrinsics;
    DepthFrameHeader {
        width: k.width,
        height: k.height,
        intrinsics: WireIntrinsics {
            fx: k.fx as f64,
            fy: k.fy as f64,
            cx: k.cx as f64,
            cy: k.cy as f64,
        },
        world_from_camera: pose_to_wire(&camera.pose),
        sim_time_ns,
        ..Default::default()
    }
}

/// One [`PartJointState`] per annotated part that sits on a joint, in annotation order.
fn joint_states(world: &World) -> Vec<PartJointState> {
    world
        .annotations()
        .iter()
        .filter_map(|a| {
            let joint = a.joint.as_ref()?;
            Some(PartJointState {
                part_id: a.id,
                joint: match joint.kind {
                    JointKind::Revolute => WireJointKind::Revolute,
                    JointKind::Prismatic => WireJointKind::Prismatic,
                } as u8,
                class: a.class as u8,
                position: world.part_joint_position(a.id).unwrap_or(0.0) as f64,
                lower: joint.limits[0] as f64,
                upper: joint.limits[1] as f64,
                ..Default::default()
            })
        })
        .collect()
}

/// How often the sim beats on `health`.
const HEALTH_PERIOD: Duration = Duration::from_secs(1);

/// Runs the sim loop on `rt` until a termination request; returns how it ended.
pub fn run(rt: &Runtime, settings: &SimSettings, scene: Scene) -> Result<Stopped, SimError> {
    settings.validate()?;
    let mut core = Core::new(rt, settings, scene)?;
    // Realtime takes the newest setpoint at its own physics tick: a polling subscriber, so the
    // 1 kHz setpoint stream costs its publisher no wake-up syscalls. Lockstep waits for them.
    let setpoints = match rt.clock() {
        GraphClock::Realtime => rt.subscriber::<RobotSetpointTopic>().polling().create()?,
        GraphClock::Lockstep => rt.subscriber::<RobotSetpointTopic>().create()?,
    };
    let mut monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let events = EventLoop::new()?;
    let mut failure: Option<SimError> = None;

    core.publish_frame_if_due(true)?;
    core.publish_object_state()?;
    core.publish_robot_state()?;

    let stopped = match rt.clock() {
        GraphClock::Realtime => {
            let tick = events.every(Duration::from_secs_f64(core.dt))?;
            let mut clock_zero = Instant::now();
            let max_catch_up = settings.max_catch_up_steps.max(1) as u64;
            events.run(None, |woken| {
                if !woken.by(&tick) {
                    return CallbackProgression::Continue;
                }
                monitor.heartbeat_every(HEALTH_PERIOD);
                match newest_setpoint(&setpoints, &mut monitor) {
                    Ok(Some(setpoint)) => core.apply(&setpoint),
                    Ok(None) => {}
                    Err(e) => {
                        failure = Some(e);
                        return CallbackProgression::Stop;
                    }
                }
                let due = (clock_zero.elapsed().as_secs_f64() / core.dt) as u64;
                let mut stepped = 0;
                while core.steps < due && stepped < max_catch_up {
                    core.step();
                    stepped += 1;
                }
                if core.steps < due {
                    // Too far behind to catch up: re-anchor the clock instead of racing.
                    monitor.missed("physics step", Duration::from_secs_f64(core.dt));
                    clock_zero += Duration::from_secs_f64((due - core.steps) as f64 * core.dt);
                }
                let published = core
                    .publish_frame_if_due(false)
                    .and_then(|_| core.publish_object_state())
                    .and_then(|_| core.publish_robot_state());
                if let Err(e) = published {
                    failure = Some(e);
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            })
        }
        GraphClock::Lockstep => {
            let on_setpoint = events.on_message(&setpoints)?;
            let heartbeat = events.every(Duration::from_millis(settings.heartbeat_ms.max(1)))?;
            let mut stepped_since_heartbeat = false;
            events.run(None, |woken| {
                let outcome = (|| -> Result<(), SimError> {
                    if woken.by(&on_setpoint) {
                        while let Some(sample) = setpoints.try_next_valid(&mut monitor)? {
                            let setpoint = sample.payload()[0];
                            drop(sample);
                            core.apply(&setpoint);
                            for _ in 0..settings.steps_per_setpoint.max(1) {
                                core.step();
                            }
                            core.publish_frame_if_due(false)?;
                            core.publish_object_state()?;
                            core.publish_robot_state()?;
                            stepped_since_heartbeat = true;
                        }
                    }
                    if woken.by(&heartbeat) {
                        monitor.heartbeat_every(HEALTH_PERIOD);
                        core.serve_late_subscribers();
                        if !stepped_since_heartbeat {
                            // Idle: repeat the state (and, before the first step, the first
                            // frame) so peers that connected late can start. After steps, a
                            // frame of the state the sim stopped in first, so the newest frame
                            // shows it (a peer that froze the sim waits for that one).
                            if core.steps == 0 {
                                core.publish_frame_if_due(true)?;
                            } else {
                                core.publish_frame_if_stale()?;
                            }
                            core.publish_robot_state()?;
                        }
                        stepped_since_heartbeat = false;
                    }
                    Ok(())
                })();
                match outcome {
                    Ok(()) => CallbackProgression::Continue,
                    Err(e) => {
                        failure = Some(e);
                        CallbackProgression::Stop
                    }
                }
            })
        }
    }?;
    if let Some(e) = failure {
        return Err(e);
    }
    if monitor.misses() > 0 {
        warn!(misses = monitor.misses(), "sim fell behind the wall clock");
    }
    Ok(stopped)
}

fn newest_setpoint(
    setpoints: &Subscriber<RobotSetpointTopic>,
    monitor: &mut DeadlineMonitor,
) -> Result<Option<RobotSetpoint>, SimError> {
    Ok(setpoints
        .try_newest_valid(monitor)?
        .map(|sample| sample.payload()[0]))
}

//! # parta-sim
//!
//! The physics process and the reference implementation of the driver contract
//! (`docs/driver-contract.md`): a [`Driver`] (`parta-driver`) that publishes `camera/depth`
//! (+ `camera/labels`), `robot/state` and its own `sim/object_state`, and follows
//! `robot/setpoint`.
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

use std::time::Duration;

use parta_driver::{
    Advance, DeviceError, Driver, DriverError, DriverSpec, Frame, RunOptions, StateSample,
};
use parta_runtime::{Publisher, Runtime, RuntimeError, SendError, Stopped, now_ns};
use parta_schemas::topics::ObjectStateTopic;
use parta_schemas::{
    DepthFrameHeader, Intrinsics as WireIntrinsics, JointKind as WireJointKind, ObjectStateHeader,
    PartJointState, RobotSetpoint, RobotState,
};
use parta_world::{Camera, JointKind, World, WorldError};
use tracing::info;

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
    /// The driver loop failed.
    #[error(transparent)]
    Driver(#[from] DriverError),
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

/// The sim as a [`Driver`]: the world, its camera, and the sim's own `sim/object_state`.
pub struct SimDriver {
    scene: Scene,
    object_state: Publisher<ObjectStateTopic>,
    publish_labels: bool,
    steps: u64,
    dt: f64,
    steps_per_setpoint: u64,
    max_catch_up_steps: u64,
    heartbeat: Duration,
    setpoint_timeout: Duration,
    /// Realtime: physics steps given up on to re-anchor the clock after falling too far behind.
    skipped_steps: u64,
    camera_period_steps: u64,
    next_frame_step: u64,
    previous_positions: Vec<f64>,
    joint_states: Vec<PartJointState>,
    label_scratch: Vec<u16>,
}

impl SimDriver {
    /// The sim of `scene` with `settings`, publishing `sim/object_state` on `rt`.
    pub fn new(rt: &Runtime, settings: &SimSettings, scene: Scene) -> Result<Self, SimError> {
        settings.validate()?;
        let object_state = rt.publisher::<ObjectStateTopic>().create()?;
        let dt = 1.0 / settings.physics_hz;
        let camera_period_steps =
            (settings.physics_hz / settings.camera_hz).round().max(1.0) as u64;
        let joint_states = joint_states(&scene.world);
        let previous_positions = joint_states.iter().map(|j| j.position).collect();
        Ok(Self {
            scene,
            object_state,
            publish_labels: settings.publish_labels,
            steps: 0,
            dt,
            steps_per_setpoint: u64::from(settings.steps_per_setpoint.max(1)),
            max_catch_up_steps: u64::from(settings.max_catch_up_steps.max(1)),
            heartbeat: Duration::from_millis(settings.heartbeat_ms.max(1)),
            setpoint_timeout: Duration::from_millis(settings.setpoint_timeout_ms),
            skipped_steps: 0,
            camera_period_steps,
            next_frame_step: 0,
            previous_positions,
            joint_states,
            label_scratch: Vec::new(),
        })
    }

    fn sim_time_ns(&self) -> u64 {
        sim_time_ns(self.steps, self.dt)
    }
}

impl Driver for SimDriver {
    fn spec(&self) -> DriverSpec {
        let k = self.scene.camera.intrinsics;
        DriverSpec {
            width: k.width,
            height: k.height,
            labels: self.publish_labels,
            cycle: Duration::from_secs_f64(self.dt),
            cycle_subject: "physics step",
            lockstep: true,
            heartbeat: self.heartbeat,
            actuated: true,
            setpoint_timeout: self.setpoint_timeout,
        }
    }

    fn apply(&mut self, setpoint: &RobotSetpoint) -> Result<(), DeviceError> {
        apply_setpoint(&mut self.scene.world, setpoint);
        Ok(())
    }

    fn advance(&mut self, since_start: Duration) -> Result<Advance, DeviceError> {
        let due = ((since_start.as_secs_f64() / self.dt) as u64).saturating_sub(self.skipped_steps);
        let mut stepped = 0;
        while self.steps < due && stepped < self.max_catch_up_steps {
            self.scene.world.step();
            self.steps += 1;
            stepped += 1;
        }
        if self.steps < due {
            // Too far behind to catch up (a slow render): re-anchor the clock instead of
            // racing it.
            self.skipped_steps += due - self.steps;
            return Ok(Advance::Behind);
        }
        Ok(Advance::OnTime)
    }

    fn step(&mut self) -> Result<(), DeviceError> {
        for _ in 0..self.steps_per_setpoint {
            self.scene.world.step();
            self.steps += 1;
        }
        Ok(())
    }

    fn frame_due(&mut self) -> bool {
        if self.steps < self.next_frame_step {
            return false;
        }
        self.next_frame_step = self.steps + self.camera_period_steps;
        true
    }

    fn capture(
        &mut self,
        depth: &mut [f32],
        labels: Option<&mut [u16]>,
    ) -> Result<Frame, DeviceError> {
        let exposure_ns = now_ns();
        let labels = match labels {
            Some(labels) => labels,
            None => {
                // The ray caster produces labels anyway; without a publisher they go nowhere.
                self.label_scratch.resize(depth.len(), 0);
                &mut self.label_scratch
            }
        };
        self.scene
            .camera
            .render_into(&self.scene.world, depth, labels);
        let sim_time_ns = self.sim_time_ns();
        if tracing::enabled!(tracing::Level::DEBUG) {
            // A fingerprint of the rendered frame: two runs that should see the same scene can
            // be compared frame by frame from their logs.
            let hash = depth.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, d| {
                (h ^ d.to_bits() as u64).wrapping_mul(0x0100_0000_01b3)
            });
            tracing::debug!(sim_time_ns, hash = format_args!("{hash:016x}"), "frame");
        }
        Ok(Frame {
            header: depth_header(&self.scene.camera, sim_time_ns),
            exposure_ns,
        })
    }

    fn state(&mut self) -> Result<Option<StateSample>, DeviceError> {
        Ok(Some(StateSample {
            state: robot_state(&self.scene.world, self.sim_time_ns()),
            origin_ns: now_ns(),
        }))
    }

    fn driver_time_ns(&self) -> u64 {
        self.sim_time_ns()
    }

    fn publish_extras(&mut self) -> Result<(), DeviceError> {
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

/// Runs the sim on `rt` until a termination request; returns how it ended.
pub fn run(rt: &Runtime, settings: &SimSettings, scene: Scene) -> Result<Stopped, SimError> {
    let mut sim = SimDriver::new(rt, settings, scene)?;
    Ok(parta_driver::run(rt, &mut sim, &RunOptions::default())?)
}

//! A lockstep graph in one process: the sim's world and camera, the sensor pipeline, the
//! segmenter's and the affordance process's inference, the trajectory's motion generator and
//! the policy's step loop ([`parta_policy::episode`]), each from the library its process runs,
//! wired by function calls instead of iceoryx2, with the settings of a launch file.
//!
//! It keeps the lockstep protocol of the processes, so the same seeds and weights make the same
//! decisions as the launched graph (`parta eval --through-graph N` checks it):
//! - one motion-generator cycle per robot state, one setpoint per cycle, `steps_per_setpoint`
//!   physics steps per setpoint, the state after them is the next one served;
//! - the trajectory's settle and freeze: once no goal runs and the generator is at rest (at the
//!   driver time `T_end` of that cycle), states are served until one is `lockstep_settle_s`
//!   later; the driver stands still on it until the next goal is accepted;
//! - a goal is validated as the trajectory's subscriber and `set_goal` validate it, and ends
//!   with the status the trajectory would publish (driver time of the cycle it ended in);
//! - the observation is the frame of the frozen scene (first one: at least the policy's
//!   `settle_s` after time 0), through the sensor, the segmentation, the parts message's codec,
//!   the affordance and the same message checks as on the wire.
//!
//! What differs: no wall-clock deadline can be missed (nothing waits on another process), the
//! message stamps other than driver times are this process's clock, and goal ids count from 1.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use parta_model::infer::{CloudView, Perception};
use parta_motion::{
    CycleInput, Goal, GoalError, MAX_WAYPOINTS, MotionGenerator, MotionState, Setpoint,
};
use parta_policy::PolicySettings;
use parta_policy::episode::{GoalEnd, Interrupt, Link, Observation};
use parta_policy::geometry::GoalPlan;
use parta_schemas::GraphClock;
use parta_schemas::topics::{AffordanceTopic, MotionGoalTopic, PartsTopic};
use parta_schemas::{
    CloudPoint, LabelFrameHeader, MessageHeader, MotionGoalHeader, MotionReason, MotionStatus,
    PointPart, RobotState, Topic,
};
use parta_sim::{Scene, SimSettings};
use parta_trajectory::node::{NO_DEADLINE_S, TrajectorySettings, at_rest};
use parta_trajectory::wire;
use parta_world::World;
use serde::de::DeserializeOwned;
use tracing::{debug, warn};

use parta_affordance::node::AffordanceSettings;
use parta_segmenter::node::SegmenterSettings;
use parta_sensor::node::SensorSettings;
use parta_sensor::{LabelImage, Sensor};

/// The settings of every node of a launch file, each read with its node's own type.
#[derive(Debug, Clone)]
pub struct GraphSettings {
    /// `parta-sim`.
    pub sim: SimSettings,
    /// `parta-sensor`.
    pub sensor: SensorSettings,
    /// `parta-segmenter`.
    pub segmenter: SegmenterSettings,
    /// `parta-affordance`.
    pub affordance: AffordanceSettings,
    /// `parta-trajectory`.
    pub trajectory: TrajectorySettings,
    /// `parta-policy`.
    pub policy: PolicySettings,
    /// The graph's clock (`[graph] clock`).
    pub clock: GraphClock,
}

fn node_settings<T: DeserializeOwned>(
    doc: &toml::Table,
    executable: &str,
    file: &Path,
) -> Result<T> {
    let nodes = doc
        .get("node")
        .and_then(toml::Value::as_array)
        .ok_or_else(|| anyhow!("{}: no [[node]] tables", file.display()))?;
    let node = nodes
        .iter()
        .filter_map(toml::Value::as_table)
        .find(|n| {
            n.get("executable")
                .and_then(toml::Value::as_str)
                .is_some_and(|e| e == executable || e.ends_with(&format!("/{executable}")))
        })
        .ok_or_else(|| anyhow!("{}: no node runs {executable}", file.display()))?;
    let settings = node
        .get("settings")
        .cloned()
        .unwrap_or(toml::Value::Table(toml::Table::new()));
    settings
        .try_into()
        .with_context(|| format!("{}: settings of {executable}", file.display()))
}

impl GraphSettings {
    /// Reads every node's settings from a launch document (`file` names it in errors).
    pub fn from_document(doc: &toml::Table, file: &Path) -> Result<Self> {
        let clock = match doc
            .get("graph")
            .and_then(|g| g.get(parta_runtime::launch::CLOCK_KEY))
        {
            None => GraphClock::Realtime,
            Some(v) => v
                .as_str()
                .ok_or_else(|| anyhow!("{}: graph.clock is not a string", file.display()))?
                .parse()
                .map_err(|e: String| anyhow!("{}: graph.clock: {e}", file.display()))?,
        };
        let mut policy: PolicySettings = node_settings(doc, "parta-policy", file)?;
        policy.lockstep = clock == GraphClock::Lockstep;
        Ok(Self {
            clock,
            policy,
            sim: node_settings(doc, "parta-sim", file)?,
            sensor: node_settings(doc, "parta-sensor", file)?,
            segmenter: node_settings(doc, "parta-segmenter", file)?,
            affordance: node_settings(doc, "parta-affordance", file)?,
            trajectory: node_settings(doc, "parta-trajectory", file)?,
        })
    }

    /// Checks what a lockstep episode in one process needs: the graph's clock lockstep, the
    /// trajectory's cycle one setpoint's worth of physics ([`crate::graph_rules`]: derived
    /// when the file leaves it out), and valid policy and trajectory settings.
    pub fn check_lockstep(&mut self) -> Result<()> {
        if self.clock != GraphClock::Lockstep {
            bail!("in-process episodes run the lockstep clock: set [graph] clock = \"lockstep\"");
        }
        self.policy.lockstep = true;
        self.trajectory.control_rate_hz = crate::graph_rules::trajectory_rate(
            self.clock,
            &self.sim,
            self.trajectory.control_rate_hz,
        )
        .map_err(|e| anyhow!("trajectory: {e}"))?;
        self.policy.validate()?;
        self.trajectory.motion_config(self.clock)?;
        Ok(())
    }
}

/// The networks of the segmenter and the affordance process, loaded once per worker.
pub struct Models {
    segmenter: Perception,
    affordance: Perception,
    oracle: bool,
}

fn load(
    weights: Option<&Path>,
    config: &parta_model::infer::PerceptionConfig,
) -> Result<Perception> {
    let (perception, _) = parta_model::setup::load_perception(weights, config)?;
    Ok(perception)
}

impl Models {
    /// Loads the weights both perception nodes name (each with its own settings).
    pub fn load(settings: &GraphSettings) -> Result<Self> {
        Ok(Self {
            segmenter: load(
                settings.segmenter.weights.as_deref(),
                &settings.segmenter.perception,
            )
            .context("segmenter weights")?,
            affordance: load(
                settings.affordance.weights.as_deref(),
                &settings.affordance.perception,
            )
            .context("affordance weights")?,
            oracle: settings.segmenter.oracle,
        })
    }
}

/// The true state of one door or drawer over an episode.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PartTruth {
    /// Part id.
    pub part: u16,
    /// Its link's name (the URDF's, or the generator's).
    pub link: String,
    /// Its class.
    pub class: parta_world::PartClass,
    /// Open fraction at the first observation.
    pub initial: f32,
    /// Highest open fraction reached.
    pub max: f32,
    /// Open fraction at the end.
    pub last: f32,
}

/// One episode's graph, in one process.
pub struct InProcess<'m> {
    models: &'m Models,
    policy_settle_ns: u64,
    world: World,
    camera: parta_world::Camera,
    dt: f64,
    steps: u64,
    steps_per_setpoint: u32,
    publish_labels: bool,
    sensor: Sensor,
    cloud: Vec<CloudPoint>,
    depth: Vec<f32>,
    labels: Vec<u16>,
    generator: MotionGenerator,
    setpoint: Setpoint,
    settle_ns: u64,
    /// The newest robot state (the one the next cycle serves).
    state: RobotState,
    running: Option<u64>,
    idle_since_ns: Option<u64>,
    frozen: bool,
    t_end_ns: u64,
    last_used_ns: Option<u64>,
    next_goal_id: u64,
    sequence: u64,
    clock: Instant,
    truth: Vec<PartTruth>,
    tasks: Option<Vec<parta_collect::expert::Task>>,
    /// Each observation's depth frame and perception result, when kept ([`Self::keep_frames`]).
    pub frames: Vec<crate::pictures::Frame>,
    keep_frames: bool,
    /// True open fraction of the most open door or drawer at each observation (driver time ns,
    /// fraction).
    pub observed_truth: Vec<(u64, f32)>,
}

impl<'m> InProcess<'m> {
    /// The graph of `settings` (checked with [`GraphSettings::check_lockstep`]) on `models`.
    pub fn new(settings: &GraphSettings, models: &'m Models) -> Result<Self> {
        let mut settings = settings.clone();
        settings.check_lockstep()?;
        let settings = &settings;
        let scene = Scene::build(&settings.sim)?;
        let Scene { world, camera, .. } = scene;
        let sensor = Sensor::new(settings.sensor.sensor_config())?;
        let dt = 1.0 / settings.sim.physics_hz;
        let state = parta_sim::robot_state(&world, 0);
        let generator = MotionGenerator::new(
            settings.trajectory.motion_config(settings.clock)?,
            &wire::pose_from_state(&state),
        )
        .map_err(|e| anyhow!("motion generator at the start pose: {e}"))?;
        let truth = doors_and_drawers(&world)
            .into_iter()
            .map(|(part, link, class)| {
                let f = world.part_open_fraction(part).unwrap_or(0.0);
                PartTruth {
                    part,
                    link,
                    class,
                    initial: f,
                    max: f,
                    last: f,
                }
            })
            .collect();
        Ok(Self {
            models,
            policy_settle_ns: (settings.policy.settle_s * 1e9) as u64,
            world,
            camera,
            dt,
            steps: 0,
            steps_per_setpoint: settings.sim.steps_per_setpoint.max(1),
            publish_labels: settings.sim.publish_labels,
            sensor,
            cloud: Vec::new(),
            depth: Vec::new(),
            labels: Vec::new(),
            generator,
            setpoint: Setpoint::default(),
            settle_ns: (settings.trajectory.lockstep_settle_s * 1e9) as u64,
            state,
            running: None,
            idle_since_ns: None,
            frozen: false,
            t_end_ns: 0,
            last_used_ns: None,
            next_goal_id: 0,
            sequence: 0,
            clock: Instant::now(),
            truth,
            tasks: None,
            frames: Vec::new(),
            keep_frames: false,
            observed_truth: Vec::new(),
        })
    }

    /// Keeps every observation's frame in [`Self::frames`] (for pictures).
    pub fn keep_frames(&mut self) {
        self.keep_frames = true;
    }

    /// The camera.
    pub fn camera(&self) -> &parta_world::Camera {
        &self.camera
    }

    /// The world (sim truth).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The doors and drawers' true open fractions so far.
    pub fn truth(&self) -> &[PartTruth] {
        &self.truth
    }

    /// The object's tasks ([`parta_collect::expert::episode_tasks`]) when the scene first
    /// settled (empty before).
    pub fn first_tasks(&self) -> &[parta_collect::expert::Task] {
        self.tasks.as_deref().unwrap_or_default()
    }

    /// Driver time now, ns.
    pub fn driver_time_ns(&self) -> u64 {
        self.state.driver_time_ns
    }

    fn secs(&self, ns: u64) -> f64 {
        ns as f64 * 1e-9
    }

    /// The trajectory's `T_end` bookkeeping: the driver time of the cycle it became idle in.
    fn update_idle(&mut self) {
        let idle = self.running.is_none() && at_rest(&self.generator);
        if !idle {
            self.idle_since_ns = None;
        } else if self.idle_since_ns.is_none() {
            self.idle_since_ns = Some(self.state.driver_time_ns);
        }
    }

    fn status(
        &self,
        goal_id: u64,
        state: parta_schemas::MotionState,
        reason: MotionReason,
    ) -> MotionStatus {
        MotionStatus {
            goal_id,
            state: state as u8,
            reason: reason as u8,
            driver_time_ns: self.state.driver_time_ns,
            ..MotionStatus::default()
        }
    }

    /// Serves the newest state: one generator cycle, the running goal's terminal status if it
    /// ended in it, then the sim's steps for the setpoint.
    fn cycle(&mut self) -> Option<MotionStatus> {
        let t = self.state.driver_time_ns;
        let input = CycleInput {
            now: self.secs(t),
            contact: self.state.in_contact != 0,
        };
        let progress = self.generator.update(&input, &mut self.setpoint);
        let mut ended = None;
        if let Some(id) = self.running {
            use parta_schemas::MotionState as Wire;
            match progress.state {
                MotionState::Done => {
                    self.running = None;
                    ended = Some(self.status(id, Wire::Done, MotionReason::None));
                }
                MotionState::Braking(r) | MotionState::Stopped(r) => {
                    self.running = None;
                    ended = Some(self.status(id, Wire::Aborted, wire::reason_of_brake(r)));
                }
                _ => {}
            }
        }
        self.update_idle();
        parta_sim::apply_setpoint(&mut self.world, &wire::setpoint_to_wire(&self.setpoint));
        for _ in 0..self.steps_per_setpoint {
            self.world.step();
            self.steps += 1;
        }
        self.state =
            parta_sim::robot_state(&self.world, parta_sim::sim_time_ns(self.steps, self.dt));
        for p in &mut self.truth {
            let f = self.world.part_open_fraction(p.part).unwrap_or(p.last);
            p.last = f;
            p.max = p.max.max(f);
        }
        ended
    }

    /// Serves states until the trajectory would freeze the driver; returns the frozen time.
    fn settle(&mut self) -> u64 {
        loop {
            self.update_idle();
            if self.frozen {
                return self.state.driver_time_ns;
            }
            let t = self.state.driver_time_ns;
            if self
                .idle_since_ns
                .is_some_and(|t_end| t >= t_end.saturating_add(self.settle_ns))
            {
                self.frozen = true;
                debug!(driver_time_ns = t, "lockstep: settled, frozen");
                return t;
            }
            self.cycle();
        }
    }

    /// Renders the frozen scene and runs the perception chain on it; `None` where a process
    /// of the graph would drop the frame (the reason is logged).
    fn perceive(&mut self) -> Option<Observation> {
        let started = Instant::now();
        let t = self.state.driver_time_ns;
        let k = self.camera.intrinsics;
        let pixels = k.width as usize * k.height as usize;
        self.depth.resize(pixels, 0.0);
        self.labels.resize(pixels, 0);
        self.camera
            .render_into(&self.world, &mut self.depth, &mut self.labels);
        self.sequence += 1;
        let mut header = parta_sim::depth_header(&self.camera, t);
        header.message = MessageHeader::new(self.sequence, 0, 0);
        let label_header = LabelFrameHeader {
            width: k.width,
            height: k.height,
            ..Default::default()
        };
        let labels = self
            .publish_labels
            .then(|| LabelImage::new(&label_header, &self.labels));
        if let Err(e) = self
            .sensor
            .process(&header, &self.depth, labels, &mut self.cloud)
        {
            warn!("sensor: dropping depth frame: {e}");
            return None;
        }
        let positions: Vec<[f32; 3]> = self.cloud.iter().map(|p| p.position).collect();
        let normals: Vec<[f32; 3]> = self.cloud.iter().map(|p| p.normal).collect();
        let view = CloudView {
            positions: &positions,
            normals: &normals,
            camera: header.world_from_camera.position.map(|v| v as f32),
        };
        let models = self.models;
        let seg = if models.oracle {
            if !self.publish_labels {
                warn!("oracle: dropping cloud without labels (the sim's publish_labels is off)");
                return None;
            }
            let ids: Vec<u16> = self.cloud.iter().map(|p| p.label).collect();
            parta_model::setup::guarded(|| models.segmenter.segment_with_labels(view, &ids))
        } else {
            parta_model::setup::guarded(|| models.segmenter.segment(view))
        };
        let seg = match seg {
            Ok(seg) => seg,
            Err(e) => {
                warn!("segmenter: dropping cloud: {e}");
                return None;
            }
        };
        let mut parts_header =
            parta_model::wire::parts_header(&seg, self.sequence, t, models.oracle);
        parts_header.message = MessageHeader::new(self.sequence, 0, 0);
        let items: Vec<PointPart> = (0..positions.len())
            .map(|i| parta_model::wire::point_part(&seg, i))
            .collect();
        if let Err(e) = PartsTopic::validate(&parts_header, &items) {
            warn!("segmenter: model output is invalid: {e}");
            return None;
        }
        let seg = match parta_model::wire::decode(&parts_header, &items, positions.len()) {
            Ok(seg) => seg,
            Err(e) => {
                warn!("affordance: dropping parts: {e}");
                return None;
            }
        };
        let map = match parta_model::setup::guarded(|| models.affordance.affordance(view, &seg)) {
            Ok(map) => map,
            Err(e) => {
                warn!("affordance: dropping frame: {e}");
                return None;
            }
        };
        if map.points.len() != positions.len() || map.parts.len() != seg.parts.len() {
            warn!("affordance: the model's output does not match the cloud");
            return None;
        }
        let mut affordance_header = parta_affordance::affordance_header(&parts_header, &map);
        affordance_header.message = MessageHeader::new(self.sequence, 0, 0);
        let points: Vec<_> = (0..positions.len())
            .map(|i| {
                parta_affordance::point_affordance(
                    &map,
                    &positions,
                    &normals,
                    &seg.point_instance,
                    i,
                )
            })
            .collect();
        if let Err(e) = AffordanceTopic::validate(&affordance_header, &points) {
            warn!("affordance: model output is invalid: {e}");
            return None;
        }
        if self.keep_frames {
            self.frames.push(crate::pictures::Frame {
                driver_time_ns: t,
                depth: self.depth.clone(),
                points: points.clone(),
            });
        }
        let waited_ns = (started.elapsed().as_nanos() as u64).max(1);
        Some(Observation {
            header: affordance_header,
            points,
            received_ns: self.now_ns(),
            waited_ns,
        })
    }
}

fn doors_and_drawers(world: &World) -> Vec<(u16, String, parta_world::PartClass)> {
    use parta_world::PartClass;
    world
        .annotations()
        .iter()
        .filter(|a| {
            a.joint.is_some() && matches!(a.class, PartClass::HingeDoor | PartClass::SliderDrawer)
        })
        .map(|a| {
            let link = world.link_name(a.link).unwrap_or_default().to_owned();
            (a.id, link, a.class)
        })
        .collect()
}

/// The task part's joint and handle in the world frame, at debug level: what a policy's
/// perceived hinge and grasp are compared with when an episode is read.
fn log_task_truth(world: &World, task: &parta_collect::expert::Task) {
    let Some(a) = world.annotation(task.part) else {
        return;
    };
    let object = world.object_pose();
    let joint = world.link_joint(a.link).map(|j| {
        (
            object * parta_world::Vector::from_array(j.origin),
            (object.rotation * parta_world::Vector::from_array(j.axis)).normalize(),
        )
    });
    let handle = match task.kind {
        parta_collect::expert::TaskKind::Handle { handle } => {
            world.part_frame_world(handle).map(|(pose, frame)| {
                (
                    pose.translation,
                    pose.rotation * parta_world::Vector::Z,
                    frame.half_extents,
                )
            })
        }
        parta_collect::expert::TaskKind::AjarEdge => None,
    };
    debug!(
        part = task.part,
        class = ?task.class,
        initial = task.initial_fraction,
        joint = ?joint,
        handle_centre = ?handle,
        "task truth"
    );
}

impl Link for InProcess<'_> {
    fn start(&mut self) -> Result<(), Interrupt> {
        self.t_end_ns = 0;
        Ok(())
    }

    fn observe(&mut self) -> Result<Option<Observation>, Interrupt> {
        let t = self.settle();
        if self.tasks.is_none() {
            let cfg = parta_collect::expert::ExpertConfig::default();
            let tasks = parta_collect::expert::episode_tasks(&self.world, &cfg);
            for task in &tasks {
                log_task_truth(&self.world, task);
            }
            self.tasks = Some(tasks);
            for p in &mut self.truth {
                p.initial = p.last;
            }
        }
        let fresh_from = if self.last_used_ns.is_some() {
            self.t_end_ns
        } else {
            self.t_end_ns + self.policy_settle_ns
        };
        if t < fresh_from || self.last_used_ns.is_some_and(|used| t <= used) {
            // The graph's policy would wait for a frame that never comes.
            warn!(
                driver_time_ns = t,
                fresh_from, "no fresh frame: the frozen scene is older than the policy waits for"
            );
            return Ok(None);
        }
        let best = self.truth.iter().map(|p| p.last).fold(0.0f32, f32::max);
        self.observed_truth.push((t, best));
        let observation = self.perceive();
        if observation.is_some() {
            self.last_used_ns = Some(t);
        }
        Ok(observation)
    }

    fn run_goal(&mut self, plan: &GoalPlan, origin_ns: u64) -> Result<(u64, GoalEnd), Interrupt> {
        use parta_schemas::MotionState as Wire;
        self.settle();
        self.next_goal_id += 1;
        let id = self.next_goal_id;
        let header = MotionGoalHeader {
            message: MessageHeader::new(id, origin_ns, 0),
            goal_id: id,
            start_deadline_ns: 0,
        };
        let end = |status: MotionStatus, link: &mut Self| {
            link.t_end_ns = status.driver_time_ns;
            Ok((id, GoalEnd::Status(status)))
        };
        if let Err(e) = MotionGoalTopic::validate(&header, &plan.waypoints) {
            // The trajectory's subscriber drops it and reports it under id 0.
            let status = self.status(0, Wire::Rejected, wire::reason_of_validation(&e));
            return end(status, self);
        }
        let n = plan.waypoints.len().min(MAX_WAYPOINTS);
        let waypoints: Vec<_> = plan.waypoints[..n]
            .iter()
            .map(wire::waypoint_from_wire)
            .collect();
        let now = self.secs(self.state.driver_time_ns);
        let goal = Goal {
            id,
            stamp: now,
            deadline: now + NO_DEADLINE_S,
            waypoints: &waypoints,
        };
        if let Err(e) = self.generator.set_goal(&goal, now) {
            let status = self.status(id, Wire::Rejected, wire::reason_of_goal_error(&e));
            if matches!(e, GoalError::TooOld { .. }) {
                warn!("goal too old: cannot happen in lockstep");
            }
            return end(status, self);
        }
        self.running = Some(id);
        self.frozen = false;
        // Which parts each gripper body touched during the goal, for reading an episode at
        // debug level (a pull whose fingers never closed on the handle, a palm on the door).
        let watch_contacts = tracing::enabled!(tracing::Level::DEBUG);
        let mut touched: [Vec<u16>; 3] = Default::default();
        loop {
            self.update_idle();
            if watch_contacts {
                for c in self.world.gripper_contacts() {
                    let body = &mut touched[c.gripper_link as usize];
                    if !body.contains(&c.part_id) {
                        body.push(c.part_id);
                    }
                }
            }
            if let Some(status) = self.cycle() {
                if watch_contacts {
                    debug!(
                        goal = id,
                        kind = plan.kind.name(),
                        state = ?status.state,
                        palm = ?touched[0],
                        left_finger = ?touched[1],
                        right_finger = ?touched[2],
                        "goal ended"
                    );
                }
                return end(status, self);
            }
        }
    }

    fn wait_rest(&mut self) -> Result<bool, Interrupt> {
        self.settle();
        Ok(true)
    }

    fn robot(&self) -> Option<RobotState> {
        Some(self.state)
    }

    fn motion_end_ns(&self) -> u64 {
        self.t_end_ns
    }

    fn hold(&mut self) {
        // The episode ends here: nothing moves the gripper afterwards.
    }

    fn now_ns(&self) -> u64 {
        self.clock.elapsed().as_nanos() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_policy::geometry::{GoalKind, position};
    use parta_schemas::{MotionState as Wire, Waypoint};

    fn settings() -> GraphSettings {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let launch = root.join("launch/sim.toml");
        let weights = root.join("weights/parta-small.safetensors");
        let set = [
            format!("segmenter.weights={:?}", weights.display().to_string()),
            format!("affordance.weights={:?}", weights.display().to_string()),
        ];
        crate::methods::launch_document(&launch, &set).unwrap().1
    }

    /// A goal of one waypoint at `p` (the gripper's orientation at the start, fingers open).
    fn goal_to(state: &RobotState, p: [f64; 3]) -> GoalPlan {
        GoalPlan {
            kind: GoalKind::Approach,
            waypoints: vec![Waypoint {
                pose: parta_schemas::Pose {
                    position: p,
                    orientation: state.pose.orientation,
                },
                finger_targets: [0.04, 0.04],
                speed_scale: 0.5,
                flags: 0,
                reserved: 0,
            }],
        }
    }

    fn status(end: GoalEnd) -> MotionStatus {
        match end {
            GoalEnd::Status(s) => s,
            GoalEnd::DeadlineMissed => panic!("no deadline can be missed in process"),
        }
    }

    #[test]
    fn the_in_process_graph_keeps_the_lockstep_protocol() {
        let s = settings();
        let models = Models::load(&s).unwrap();
        let mut g = InProcess::new(&s, &models).unwrap();
        let settle = (s.trajectory.lockstep_settle_s * 1e9) as u64;
        g.start().unwrap();
        // The first observation is the frame of the scene frozen `settle` after time 0, with
        // the tasks read off the settled world.
        let first = g.observe().unwrap().expect("a frame");
        assert_eq!(first.driver_time_ns(), settle);
        assert_eq!(g.driver_time_ns(), settle);
        assert!(
            !g.first_tasks().is_empty(),
            "the default object has a door to open"
        );
        assert_eq!(first.points.len(), s.sensor.points);
        assert_eq!(g.observed_truth.len(), 1);
        // The scene stands still until a goal moves it: no second frame of it.
        assert!(g.observe().unwrap().is_none());

        // A goal 5 cm up runs to Done; its status carries the driver time of the cycle it
        // ended in, which becomes T_end.
        let here = position(&g.robot().unwrap().pose);
        let up = goal_to(&g.robot().unwrap(), [here.x, here.y, here.z + 0.05]);
        let (id, end) = g.run_goal(&up, 0).unwrap();
        let done = status(end);
        assert_eq!((id, done.goal_id, done.state), (1, 1, Wire::Done as u8));
        assert!(done.driver_time_ns > settle);
        assert_eq!(g.motion_end_ns(), done.driver_time_ns);
        // Rest: the trajectory settles `settle` after the idle cycle, then freezes.
        assert!(g.wait_rest().unwrap());
        let frozen = g.driver_time_ns();
        assert!(
            frozen >= done.driver_time_ns + settle,
            "{frozen} {}",
            done.driver_time_ns
        );
        assert!(frozen < done.driver_time_ns + settle + 2 * (1e9 / s.sim.physics_hz) as u64);
        let moved = position(&g.robot().unwrap().pose);
        assert!((moved.z - here.z - 0.05).abs() < 0.005, "{moved:?}");
        assert!(g.wait_rest().unwrap());
        assert_eq!(g.driver_time_ns(), frozen, "a frozen driver does not step");
        let next = g.observe().unwrap().expect("the frame after the motion");
        assert_eq!(next.driver_time_ns(), frozen);

        // A goal outside the trajectory's workspace is rejected at once: nothing steps, and
        // its status carries the frozen time.
        let away = goal_to(&g.robot().unwrap(), [here.x, here.y, -1.0]);
        let (id, end) = g.run_goal(&away, 0).unwrap();
        let rejected = status(end);
        assert_eq!(id, 2);
        assert_eq!(rejected.state, Wire::Rejected as u8);
        assert_eq!(rejected.driver_time_ns, frozen);
        assert_eq!(g.motion_end_ns(), frozen);
        assert_eq!(g.driver_time_ns(), frozen);
        // The policy's rule: a step that moved nothing acts on the same observation again.
        assert!(g.motion_end_ns() <= next.driver_time_ns());
    }

    #[test]
    fn in_process_episodes_need_the_lockstep_clock_and_matching_rates() {
        let mut s = settings();
        s.check_lockstep().unwrap();
        assert_eq!(
            s.trajectory.control_rate_hz,
            Some(s.sim.physics_hz),
            "derived from the sim"
        );
        s.trajectory.control_rate_hz = Some(1000.0);
        let e = s.check_lockstep().unwrap_err().to_string();
        assert!(e.contains("control_rate_hz"), "{e}");
        let mut s = settings();
        s.clock = GraphClock::Realtime;
        assert!(
            s.check_lockstep()
                .unwrap_err()
                .to_string()
                .contains("lockstep")
        );
    }
}

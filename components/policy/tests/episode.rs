//! End-to-end tests of the `parta-policy` process: the real binary runs as a child (namespace
//! and settings through the launcher's environment variables) and the test plays perception,
//! trajectory and robot: it publishes `robot/state` and `perception/affordance` (a door with a
//! bar handle, plus stale decoys that must never be acted on), answers goals with
//! `Running` → `Done` (or `Aborted`/`Contact` for stop-on-contact approaches) with driver
//! times, and swings the door open after each completed pull. Each test has its own namespace;
//! they run one at a time (2 shared cores).

use std::io::Read;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use nalgebra::{UnitQuaternion, Vector3};
use parta_runtime::{EventLoop, Publisher, Runtime, Subscriber, now_ns};
use parta_schemas::topics::{
    AffordanceTopic, HealthTopic, MotionGoalTopic, MotionStatusTopic, RobotStateTopic,
};
use parta_schemas::{
    AffordanceHeader, HealthKind, MotionGoalHeader, MotionReason, MotionState, MotionStatus,
    PartClass, PartScore, PlainHeader, PointAffordance, Pose, Primitive, RobotState, Waypoint,
    name_from_wire, segment_flags,
};

static SERIAL: Mutex<()> = Mutex::new(());

type Vec3 = Vector3<f64>;

const HINGE: [f64; 3] = [0.6, -0.2, 0.8];
/// Door angle added by each completed pull (rad).
const SWING_PER_PULL: f64 = 0.35;
/// Where the stale decoy handle sits relative to the real one (m).
const DECOY_OFFSET_Z: f64 = 0.5;
const SETTLE_S: f64 = 0.1;
const GRASP_DEPTH: f64 = 0.008;
const GOAL_DURATION: Duration = Duration::from_millis(30);

fn namespace(name: &str) -> String {
    format!("parta-test/policy-{}-{}", name, std::process::id())
}

fn temp_file(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("parta-policy-{}-{}.json", name, std::process::id()))
}

type Reader = std::thread::JoinHandle<String>;

/// The policy as a child process, its stdout and stderr collected by threads (a full pipe
/// would block it); SIGTERM + wait on drop if it is still running.
struct PolicyProcess {
    child: Child,
    stdout: Option<Reader>,
    stderr: Option<Reader>,
}

fn collect(mut pipe: impl Read + Send + 'static) -> Reader {
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = pipe.read_to_string(&mut text);
        text
    })
}

impl PolicyProcess {
    fn start(ns: &str, settings: &str) -> Self {
        Self::start_on(ns, settings, "realtime")
    }

    /// Started on the graph clock `clock` (what the launcher hands every node).
    fn start_on(ns: &str, settings: &str, clock: &str) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_parta-policy"))
            .env(parta_schemas::names::NAMESPACE_ENV, ns)
            .env(parta_schemas::names::CLOCK_ENV, clock)
            .env(parta_schemas::names::NODE_NAME_ENV, "policy")
            .env(parta_schemas::names::SETTINGS_ENV, settings)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn parta-policy");
        let stdout = child.stdout.take().map(collect);
        let stderr = child.stderr.take().map(collect);
        Self {
            child,
            stdout,
            stderr,
        }
    }

    fn exited(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().expect("try_wait")
    }

    /// Everything the process printed; call once it has exited (the readers end at EOF).
    fn output(&mut self) -> (String, String) {
        let join = |r: Option<Reader>| r.map(|r| r.join().unwrap_or_default()).unwrap_or_default();
        (join(self.stdout.take()), join(self.stderr.take()))
    }
}

impl Drop for PolicyProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // SAFETY: plain kill(2) on our own child.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let _ = self.child.wait();
        }
    }
}

fn door_rotation(angle: f64) -> UnitQuaternion<f64> {
    // The door swings out (+x) about the vertical hinge line on its left edge.
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -angle)
}

fn pose(t: Vec3, q: &UnitQuaternion<f64>) -> Pose {
    Pose {
        position: [t.x, t.y, t.z],
        orientation: [q.coords.x, q.coords.y, q.coords.z, q.coords.w],
    }
}

/// Index of the handle's best point in [`door_observation`]'s payload.
const HANDLE_BEST: u32 = 28;

/// A door (instance 0) with a bar handle (1) near its free edge and the cabinet body (2,
/// class other, highest score: must be ignored). `decoy` moves the handle up by
/// [`DECOY_OFFSET_Z`] so acting on it is visible in the goals.
fn door_observation(angle: f64, decoy: bool) -> (AffordanceHeader, Vec<PointAffordance>) {
    let hinge = Vec3::from(HINGE);
    let r = door_rotation(angle);
    let n = r * Vec3::x();
    let lift = if decoy { DECOY_OFFSET_Z } else { 0.0 };
    let mut points = Vec::new();
    let mut push = |p: Vec3, instance: i16| {
        points.push(PointAffordance {
            position: [p.x as f32, p.y as f32, p.z as f32],
            normal: [n.x as f32, n.y as f32, n.z as f32],
            direction: [n.x as f32, n.y as f32, n.z as f32],
            score: 0.5,
            score_pre: 0.5,
            instance,
            primitive: Primitive::Pull as u8,
            reserved: 0,
        })
    };
    for k in 0..9 {
        for z in [-0.1, 0.0, 0.1] {
            push(hinge + r * Vec3::new(0.0, 0.05 * k as f64, z), 0);
        }
    }
    for z in [-0.05, 0.0, 0.05] {
        push(hinge + r * Vec3::new(0.04, 0.35, z + lift), 1);
    }
    push(Vec3::new(0.3, -0.4, 0.8), 2);
    push(Vec3::new(0.3, 0.4, 0.8), 2);
    let mut header = AffordanceHeader {
        part_count: 3,
        ..Default::default()
    };
    header.parts[0] = PartScore {
        instance: 0,
        class: PartClass::HingeDoor as u8,
        primitive: Primitive::Pull as u8,
        score: 0.3,
        best_point: 13,
        world_from_part: pose(hinge + r * Vec3::new(0.0, 0.2, 0.0), &r),
        scale: 0.5,
        ..Default::default()
    };
    header.parts[1] = PartScore {
        instance: 1,
        class: PartClass::LineFixedHandle as u8,
        primitive: Primitive::Pull as u8,
        score: if decoy { 0.99 } else { 0.8 },
        best_point: HANDLE_BEST,
        world_from_part: pose(hinge + r * Vec3::new(0.04, 0.35, lift), &r),
        scale: 0.15,
        ..Default::default()
    };
    header.parts[2] = PartScore {
        instance: 2,
        class: PartClass::Other as u8,
        primitive: Primitive::Pull as u8,
        score: 0.95,
        best_point: 30,
        world_from_part: pose(Vec3::new(0.3, 0.0, 0.8), &UnitQuaternion::identity()),
        scale: 1.0,
        ..Default::default()
    };
    (header, points)
}

fn handle_point(angle: f64) -> Vec3 {
    Vec3::from(HINGE) + door_rotation(angle) * Vec3::new(0.04, 0.35, 0.0)
}

#[derive(Debug, Clone)]
struct GoalRx {
    header: MotionGoalHeader,
    waypoints: Vec<Waypoint>,
    door_angle: f64,
}

/// What the test listens to: the policy's goals and health reports (kept apart from [`World`]
/// so a WaitSet can hold their listeners while the world changes).
struct Taps {
    goals: Subscriber<MotionGoalTopic>,
    health: Subscriber<HealthTopic>,
}

/// The test's side of the graph: robot, perception and trajectory.
struct World {
    _rt: Runtime,
    states: Publisher<RobotStateTopic>,
    affordance: Publisher<AffordanceTopic>,
    status: Publisher<MotionStatusTopic>,
    t0: u64,
    robot: Pose,
    fingers: [f64; 2],
    door_angle: f64,
    /// The running goal: (id, waypoints, when it ends).
    running: Option<(u64, Vec<Waypoint>, Instant)>,
    /// Driver time of each terminal status sent.
    terminal_driver_ns: Vec<u64>,
    received_goals: Vec<GoalRx>,
    health_misses: Vec<(String, u64)>,
    next_affordance: Instant,
    affordance_sent: u64,
    decoys_sent: u64,
    publish_perception: bool,
    /// Set: the world runs like the lockstep sim and trajectory (see [`Lockstep`]).
    lockstep: Option<Lockstep>,
}

/// A lockstep driver and trajectory: driver time advances (1 ms per cycle) only while a goal
/// runs and while the scene settles for [`SETTLE_S`] after it; then the trajectory reports the
/// freeze (`Idle`) and perception shows the frozen scene, at the frozen driver time, until the
/// next goal. A rejected goal moves nothing: the scene stays frozen and no new frame comes.
#[derive(Debug, Default)]
struct Lockstep {
    driver_ns: u64,
    /// Driver time the settle ends at; `None` once frozen or while a goal runs.
    settle_until_ns: Option<u64>,
    frozen: bool,
    /// Goals (by arrival order, from 0) to reject as outside the workspace.
    reject: Vec<usize>,
    /// Goals that arrived while the driver was not frozen (stepping: a nondeterministic start).
    goals_while_stepping: u32,
    last_goal_id: u64,
}

impl World {
    fn new(ns: &str) -> (Self, Taps) {
        let rt = Runtime::builder("policy-test")
            .namespace(ns)
            .create()
            .expect("runtime");
        let states = rt.publisher::<RobotStateTopic>().create().unwrap();
        let affordance = rt
            .publisher::<AffordanceTopic>()
            .max_len(256)
            .create()
            .unwrap();
        let status = rt.publisher::<MotionStatusTopic>().create().unwrap();
        let goals = rt.subscriber::<MotionGoalTopic>().create().unwrap();
        let health = rt.subscriber::<HealthTopic>().create().unwrap();
        let world = Self {
            _rt: rt,
            states,
            affordance,
            status,
            t0: now_ns(),
            robot: Pose {
                position: [1.0, 0.0, 0.9],
                orientation: [0.0, 0.0, 0.0, 1.0],
            },
            fingers: [0.04; 2],
            door_angle: 0.0,
            running: None,
            terminal_driver_ns: Vec::new(),
            received_goals: Vec::new(),
            health_misses: Vec::new(),
            next_affordance: Instant::now(),
            affordance_sent: 0,
            decoys_sent: 0,
            publish_perception: true,
            lockstep: None,
        };
        (world, Taps { goals, health })
    }

    /// The driver clock: monotonic time since the test started, offset so it is never 0.
    fn driver_ns(&self) -> u64 {
        match &self.lockstep {
            Some(l) => l.driver_ns,
            None => now_ns() - self.t0 + 1_000_000_000,
        }
    }

    /// Runs like the lockstep graph, rejecting the goals at these arrival indices.
    fn make_lockstep(&mut self, reject: Vec<usize>) {
        self.lockstep = Some(Lockstep {
            settle_until_ns: Some((SETTLE_S * 1e9) as u64),
            reject,
            ..Default::default()
        });
    }

    /// Lockstep: one cycle's worth of driver time while stepping; the freeze at the settle's
    /// end (its `Idle` status). Returns whether the driver is frozen.
    fn lockstep_step(&mut self) -> bool {
        let running = self.running.is_some();
        let Some(l) = &mut self.lockstep else {
            return false;
        };
        if running || l.settle_until_ns.is_some() {
            l.driver_ns += 1_000_000;
        }
        if !running && l.settle_until_ns.is_some_and(|t| l.driver_ns >= t) {
            l.settle_until_ns = None;
            l.frozen = true;
            let id = l.last_goal_id;
            self.send_status(id, MotionState::Idle, MotionReason::None);
        }
        self.lockstep.as_ref().is_some_and(|l| l.frozen)
    }

    fn send_status(&mut self, goal_id: u64, state: MotionState, reason: MotionReason) -> u64 {
        let driver_time_ns = self.driver_ns();
        let status = MotionStatus {
            goal_id,
            state: state as u8,
            reason: reason as u8,
            progress: if state == MotionState::Done { 1.0 } else { 0.0 },
            driver_time_ns,
            ..Default::default()
        };
        self.status
            .publish_copy(PlainHeader::default(), &[status], now_ns())
            .unwrap();
        driver_time_ns
    }

    /// One cycle of the fake graph; waits at most 5 ms for a goal or health report.
    fn cycle(&mut self, events: &EventLoop, taps: &Taps) {
        events.wait_once(Duration::from_millis(5)).unwrap();
        let state = RobotState {
            pose: self.robot,
            finger_positions: self.fingers,
            driver_time_ns: self.driver_ns(),
            ..Default::default()
        };
        self.states
            .publish_copy(PlainHeader::default(), &[state], now_ns())
            .unwrap();

        while let Some(goal) = taps.goals.receive().expect("every goal passes validation") {
            let header = *goal.header();
            let waypoints = goal.payload().to_vec();
            self.received_goals.push(GoalRx {
                header,
                waypoints: waypoints.clone(),
                door_angle: self.door_angle,
            });
            if let Some(l) = &mut self.lockstep {
                let index = self.received_goals.len() - 1;
                if l.reject.contains(&index) {
                    self.send_status(
                        header.goal_id,
                        MotionState::Rejected,
                        MotionReason::OutsideWorkspace,
                    );
                    continue;
                }
                l.goals_while_stepping += u32::from(!l.frozen);
                l.frozen = false;
                l.settle_until_ns = None;
                l.last_goal_id = header.goal_id;
            }
            if let Some((old, _, _)) = self.running.take() {
                self.send_status(old, MotionState::Preempted, MotionReason::None);
            }
            self.send_status(header.goal_id, MotionState::Running, MotionReason::None);
            self.running = Some((header.goal_id, waypoints, Instant::now() + GOAL_DURATION));
        }
        while let Ok(Some(report)) = taps.health.receive() {
            let r = report.payload()[0];
            if r.kind == HealthKind::DeadlineMiss as u8 && name_from_wire(&r.node) == Ok("policy") {
                let subject = name_from_wire(&r.subject).unwrap().to_owned();
                self.health_misses.push((subject, r.deadline_misses));
            }
        }

        if let Some((id, waypoints, ends)) = self.running.clone()
            && Instant::now() >= ends
        {
            self.running = None;
            let contact = waypoints
                .iter()
                .position(|w| w.flags & segment_flags::STOP_ON_CONTACT != 0);
            let last = match contact {
                Some(i) => waypoints[i],
                None => *waypoints.last().unwrap(),
            };
            self.robot = last.pose;
            self.fingers = last.finger_targets;
            // A completed pull (closed fingers, then a move) swings the door open.
            let pulled = contact.is_none()
                && waypoints.len() >= 2
                && waypoints[0].finger_targets[0] == 0.0
                && waypoints[1].finger_targets[0] == 0.0;
            if pulled {
                self.door_angle += SWING_PER_PULL;
            }
            let driver = if contact.is_some() {
                self.send_status(id, MotionState::Aborted, MotionReason::Contact)
            } else {
                self.send_status(id, MotionState::Done, MotionReason::None)
            };
            self.terminal_driver_ns.push(driver);
            if let Some(l) = &mut self.lockstep {
                l.settle_until_ns = Some(driver + (SETTLE_S * 1e9) as u64);
            }
        }
        let frozen = self.lockstep_step();

        if self.publish_perception && Instant::now() >= self.next_affordance {
            self.next_affordance = Instant::now() + Duration::from_millis(25);
            let driver = self.driver_ns();
            let settled_from = self
                .terminal_driver_ns
                .last()
                .map_or(0, |t| t + (SETTLE_S * 1e9) as u64);
            // While a goal runs or the scene settles, everything perception sees is stale;
            // those messages show a decoy the policy must never act on.
            // Lockstep: only the frozen scene's frame is fresh (it is sent again and again with
            // the same driver time, as a frozen sim's frame is the newest for ever).
            let stale = match &self.lockstep {
                Some(_) => !frozen,
                None => self.running.is_some() || driver < settled_from,
            };
            let (mut header, points) = door_observation(self.door_angle, stale);
            header.driver_time_ns = if stale && self.decoys_sent % 2 == 1 && self.lockstep.is_none()
            {
                // Older than the last motion's end, not merely inside the settle window.
                self.terminal_driver_ns
                    .last()
                    .map_or(driver, |t| t.saturating_sub(50_000_000))
            } else {
                driver
            };
            header.cloud_sequence = self.affordance_sent;
            self.affordance
                .publish_copy(header, &points, now_ns().saturating_sub(20_000_000))
                .unwrap();
            self.affordance_sent += 1;
            self.decoys_sent += stale as u64;
        }
    }
}

fn run_until_exit(
    world: &mut World,
    taps: &Taps,
    policy: &mut PolicyProcess,
    timeout: Duration,
) -> ExitStatus {
    let events = EventLoop::new().unwrap();
    let _g1 = events.on_message(&taps.goals).unwrap();
    let _g2 = events.on_message(&taps.health).unwrap();
    let deadline = Instant::now() + timeout;
    loop {
        world.cycle(&events, taps);
        if let Some(status) = policy.exited() {
            return status;
        }
        assert!(
            Instant::now() <= deadline,
            "policy did not end within {timeout:?}"
        );
    }
}

fn read_summary(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("summary file written");
    let _ = std::fs::remove_file(path);
    serde_json::from_str(&text).expect("summary is JSON")
}

fn v(w: &Waypoint) -> Vec3 {
    Vec3::from(w.pose.position)
}

#[test]
fn pulls_the_door_open_on_fresh_perception_only() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("success");
    let summary_path = temp_file("success");
    let (mut world, taps) = World::new(&ns);
    // Informed: the pulls follow the door's swing (checked below).
    let settings = format!(
        "settle_s = {SETTLE_S}\nperception_deadline_s = 3.0\nmotion_deadline_s = 3.0\n\
         episode_deadline_s = 20.0\nsummary_file = {:?}\ninformed_actions = true\n",
        summary_path.display().to_string()
    );
    let started = Instant::now();
    let mut policy = PolicyProcess::start(&ns, &settings);
    let status = run_until_exit(&mut world, &taps, &mut policy, Duration::from_secs(30));
    let (stdout, stderr) = policy.output();
    eprintln!("{stdout}");
    assert_eq!(
        status.code(),
        Some(0),
        "exit 0 on success\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("policy episode: SUCCESS"), "{stdout}");
    let summary = read_summary(&summary_path);
    eprintln!("episode took {:?}", started.elapsed());

    assert_eq!(summary["outcome"], "success", "{summary:#}");
    assert_eq!(
        summary["steps"], 2,
        "two pulls of 0.35 rad pass 0.5 × 1.2 rad"
    );
    let progress = summary["progress"].as_f64().unwrap();
    assert!(
        (progress - 2.0 * SWING_PER_PULL / 1.2).abs() < 1e-3,
        "{progress}"
    );
    assert_eq!(
        summary["tracked"]["class"], "hinge_door",
        "handle → its door"
    );
    for step in summary["step_records"].as_array().unwrap() {
        assert_eq!(step["class"], "line_fixed_handle");
        assert_eq!(step["instance"], 1);
        assert_eq!(step["primitive"], "pull");
        assert_eq!(step["point_index"], HANDLE_BEST);
        assert_eq!(step["result"], "done");
    }
    assert!(summary["perception"]["stale_skipped"].as_u64().unwrap() > 0);
    assert_eq!(taps.goals.stats().invalid, 0, "every goal is schema-valid");

    // Approach + close-and-pull per step, each a fresh goal id with a start deadline.
    let goals = &world.received_goals;
    assert_eq!(goals.len(), 4, "{goals:#?}");
    let mut ids: Vec<u64> = goals.iter().map(|g| g.header.goal_id).collect();
    ids.dedup();
    assert_eq!(ids.len(), 4, "fresh goal ids");
    for g in goals {
        let h = &g.header;
        assert!(h.start_deadline_ns > h.message.publish_stamp_ns);
        assert!(h.start_deadline_ns < h.message.publish_stamp_ns + 1_000_000_000);
        for w in &g.waypoints {
            let decoy = handle_point(g.door_angle) + Vec3::new(0.0, 0.0, DECOY_OFFSET_Z);
            assert!(
                (v(w) - decoy).norm() > 0.3,
                "a goal aimed at the stale decoy: {w:?}"
            );
        }
    }
    for (step, pair) in goals.chunks(2).enumerate() {
        let (approach, pull) = (&pair[0], &pair[1]);
        let angle = approach.door_angle;
        assert!((angle - step as f64 * SWING_PER_PULL).abs() < 1e-9);
        let n = door_rotation(angle) * Vec3::x();
        let grasp = approach.waypoints.last().unwrap();
        assert_eq!(grasp.flags, segment_flags::STOP_ON_CONTACT);
        assert!(
            (v(grasp) - (handle_point(angle) - n * GRASP_DEPTH)).norm() < 1e-4,
            "step {step}: grasp at the chosen point: {grasp:?}"
        );
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            grasp.pose.orientation[3],
            grasp.pose.orientation[0],
            grasp.pose.orientation[1],
            grasp.pose.orientation[2],
        ));
        assert!((q * Vec3::z() + n).norm() < 1e-4, "approach along −n");
        assert!(
            approach
                .waypoints
                .iter()
                .all(|w| w.finger_targets == [0.04; 2])
        );
        // The pull closes where the approach stopped and swings the handle out about the
        // door's hinge, which the policy found from the door's points (the edge away from
        // the handle): every closed-finger waypoint stays at the grasp's distance from the
        // hinge line, and the first one moves along n.
        assert!((v(&pull.waypoints[0]) - v(grasp)).norm() < 1e-9);
        assert_eq!(pull.waypoints[0].finger_targets, [0.0; 2]);
        let hinge = Vec3::from(HINGE);
        let radius = |p: Vec3| (p - hinge).xy().norm();
        let closed: Vec<Vec3> = pull
            .waypoints
            .iter()
            .filter(|w| w.finger_targets == [0.0; 2])
            .map(v)
            .collect();
        assert!(closed.len() > 5, "an arc: {closed:?}");
        for p in &closed {
            assert!(
                (radius(*p) - radius(closed[0])).abs() < 0.01,
                "{p:?} off the swing"
            );
        }
        let first = (closed[1] - closed[0]).normalize();
        assert!(first.dot(&n) > 0.95, "{first:?}");
    }

    // Each step acted on an observation captured after the previous motion ended + settle.
    let records = summary["step_records"].as_array().unwrap();
    let second_obs = records[1]["observation_driver_time_ns"].as_u64().unwrap();
    let first_end = world.terminal_driver_ns[1];
    assert!(
        second_obs >= first_end + (SETTLE_S * 1e9) as u64,
        "step 2 used perception from {second_obs}, before {first_end} + settle"
    );
}

#[test]
fn withheld_perception_misses_deadlines_retries_then_aborts_with_a_hold() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("deadline");
    let summary_path = temp_file("deadline");
    let (mut world, taps) = World::new(&ns);
    world.publish_perception = false;
    let settings = format!(
        "perception_deadline_s = 0.3\nperception_deadline_reaction = \"retry\"\n\
         max_retries = 2\nsummary_file = {:?}\n",
        summary_path.display().to_string()
    );
    let started = Instant::now();
    let mut policy = PolicyProcess::start(&ns, &settings);
    let status = run_until_exit(&mut world, &taps, &mut policy, Duration::from_secs(20));
    let elapsed = started.elapsed();
    let (stdout, stderr) = policy.output();
    assert_eq!(
        status.code(),
        Some(3),
        "exit 3 on abort\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("policy episode: ABORTED"), "{stdout}");
    assert!(
        elapsed >= Duration::from_millis(900),
        "three 0.3 s waits: {elapsed:?}"
    );

    let perception_misses: Vec<_> = world
        .health_misses
        .iter()
        .filter(|(subject, _)| subject == "policy/perception")
        .collect();
    assert_eq!(
        perception_misses.len(),
        3,
        "two retries, then the abort: {:?}",
        world.health_misses
    );
    assert_eq!(perception_misses.last().unwrap().1, 3, "running count");

    let summary = read_summary(&summary_path);
    assert_eq!(summary["outcome"], "aborted");
    assert_eq!(summary["aborted"], true);
    assert!(
        summary["reason"].as_str().unwrap().contains("perception"),
        "{summary:#}"
    );
    assert_eq!(summary["deadline_misses"]["perception"], 3);
    assert_eq!(summary["retries"], 2);
    assert_eq!(summary["steps"], 0);

    // The abort holds the gripper where it is.
    let goals = &world.received_goals;
    assert_eq!(goals.len(), 1, "{goals:#?}");
    assert_eq!(goals[0].waypoints.len(), 1);
    assert_eq!(goals[0].waypoints[0].pose, world.robot);
}

#[test]
fn a_misspelled_setting_stops_the_node_naming_the_key() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("settings");
    let mut policy = PolicyProcess::start(&ns, "step_budgt = 3\n");
    // The readers reach EOF when the process exits: await that with a timeout.
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let stderr_reader = policy.stderr.take().expect("stderr piped");
    std::thread::spawn(move || done_tx.send(stderr_reader.join().unwrap_or_default()));
    let stderr = done_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("policy exits on a settings error");
    let status = policy.child.wait().expect("wait");
    // The configuration-error code, which the supervisor does not restart.
    assert_eq!(
        status.code(),
        Some(i32::from(parta_runtime::CONFIG_ERROR_EXIT)),
        "{stderr}"
    );
    assert!(stderr.contains("step_budgt"), "{stderr}");
    assert!(!stderr.contains("backtrace"), "{stderr}");
}

#[test]
fn lockstep_step_that_moves_nothing_acts_on_the_same_observation_again() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("lockstep");
    let summary_path = temp_file("lockstep");
    let (mut world, taps) = World::new(&ns);
    // The first approach is refused (outside the workspace): nothing moves, no frame comes.
    world.make_lockstep(vec![0]);
    // One missed perception deadline aborts: a policy that waited for a new frame after the
    // refused step would end there.
    let settings = format!(
        "settle_s = {SETTLE_S}\nperception_deadline_s = 2.0\n\
         perception_deadline_reaction = \"abort\"\nmotion_deadline_s = 3.0\n\
         episode_deadline_s = 30.0\nsummary_file = {:?}\n",
        summary_path.display().to_string()
    );
    let mut policy = PolicyProcess::start_on(&ns, &settings, "lockstep");
    let status = run_until_exit(&mut world, &taps, &mut policy, Duration::from_secs(40));
    let (stdout, stderr) = policy.output();
    assert_eq!(
        status.code(),
        Some(0),
        "exit 0 on success\n{stdout}\n{stderr}"
    );
    let summary = read_summary(&summary_path);
    assert_eq!(summary["outcome"], "success", "{summary:#}");
    assert_eq!(summary["deadline_misses"]["perception"], 0, "{summary:#}");
    let records = summary["step_records"].as_array().unwrap();
    assert_eq!(records.len(), 3, "refused, then two pulls: {summary:#}");
    let refused = &records[0];
    assert!(
        refused["result"]
            .as_str()
            .unwrap()
            .contains("Rejected/OutsideWorkspace"),
        "{refused:#}"
    );
    assert_eq!(refused["point_index"], HANDLE_BEST);
    // The next step acts on the same frame (nothing moved), at the next candidate: another
    // point of the same handle, not the refused one again.
    let next = &records[1];
    assert_eq!(
        next["observation_driver_time_ns"], refused["observation_driver_time_ns"],
        "{summary:#}"
    );
    assert_eq!(next["instance"], 1);
    assert_ne!(next["point_index"], HANDLE_BEST);
    assert_eq!(next["result"], "done");
    // After a motion the next frame is the frozen scene's, later than the first.
    assert!(
        records[2]["observation_driver_time_ns"].as_u64()
            > next["observation_driver_time_ns"].as_u64()
    );
    let lockstep = world.lockstep.as_ref().unwrap();
    assert_eq!(
        lockstep.goals_while_stepping, 0,
        "every goal was sent to a frozen driver (after its Idle report)"
    );
    // Refused approach, then approach + close-and-pull twice.
    assert_eq!(world.received_goals.len(), 5);
}

//! Lockstep end-to-end: the real `parta-sim` and `parta-trajectory` on the lockstep graph clock
//! (`PARTA_CLOCK=lockstep`, what `parta launch` hands them for `[graph] clock`) run as child processes in their own namespace; a recorder thread in
//! the test takes `robot/state`, `robot/setpoint`, `motion/status` and `camera/depth` as any
//! peer would, and goals come from the test (or from a child process that gets killed).
//!
//! `parta-sim` is another package's binary: these tests look for it beside the test binary's
//! profile directory (`target/release/parta-sim`), so build it first
//! (`cargo build --release -p parta-sim -p parta-trajectory`).
//!
//! The recorder's queues hold 4 messages and overflow safely, so on a loaded machine it may
//! miss some of the (fast) setpoint and state stream. The checks therefore key messages by
//! what identifies them (setpoint sequence numbers, driver times) and count what the node sent
//! from the sequence numbers, never from what happened to be received.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use parta_runtime::{Publisher, Runtime, now_ns};
use parta_schemas::GraphClock;
use parta_schemas::topics::RobotStateTopic;
use parta_schemas::topics::{DepthTopic, MotionGoalTopic, MotionStatusTopic, RobotSetpointTopic};
use parta_schemas::{
    MotionGoalHeader, MotionReason, MotionState, MotionStatus, Pose, RobotSetpoint, RobotState,
    Waypoint,
};
use parta_trajectory::node::TrajectorySettings;
use parta_trajectory::{CycleInput, Goal, GripperPose, MotionGenerator, Setpoint};

static SERIAL: Mutex<()> = Mutex::new(());
const CHILD_ENV: &str = "PARTA_TRAJ_LOCKSTEP_GOAL_CHILD";
/// The sim's default physics rate and one step per setpoint.
const RATE_HZ: f64 = 240.0;
const SETTLE_S: f64 = 0.3;
const SIM_SETTINGS: &str = "camera_hz = 10.0\npublish_labels = false\n\
                            [camera]\nwidth = 160\nheight = 120\n";
// A generous state timeout: on the shared 2-core machine the sim may wait for a core for a
// while, which is not what these tests are about. Few `Running` statuses (10 per second of
// driver time, about 10 ms of wall time apart while stepping): the recorder must not lose the
// statuses it compares, which 4 queued messages at the default 50 Hz do not ensure under load.
const TRAJECTORY_SETTINGS: &str = "control_rate_hz = 240.0\n\
                                   robot_state_timeout_ms = 2000.0\nstatus_rate_hz = 10.0\n";

fn period_ns() -> u64 {
    (1e9 / RATE_HZ).round() as u64
}

/// The sim's driver time after `steps` steps (its own formula, rounding included).
fn time_of(steps: u64) -> u64 {
    (steps as f64 * (1.0 / RATE_HZ) * 1e9).round() as u64
}

/// The step count of a driver time on the sim's grid.
fn step_of(t: u64) -> u64 {
    let k = (t as f64 * RATE_HZ * 1e-9).round() as u64;
    assert_eq!(time_of(k), t, "driver time {t} ns is off the step grid");
    k
}

fn settle_ns() -> u64 {
    (SETTLE_S * 1e9).round() as u64
}

fn namespace(name: &str) -> String {
    format!("parta-test/traj-ls-{}-{}", name, std::process::id())
}

/// `parta-sim` of the same profile: test binaries live in `target/<profile>/deps`.
fn sim_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let path = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test binary lives in target/<profile>/deps")
        .join("parta-sim");
    assert!(
        path.exists(),
        "{} is not built: run `cargo build --release -p parta-sim -p parta-trajectory` first",
        path.display()
    );
    path
}

/// A child process; SIGTERM, then SIGKILL after 3 s, on drop.
struct Process(Child);

impl Process {
    fn start(exe: PathBuf, ns: &str, node: &str, settings: &str, capture_stderr: bool) -> Self {
        let mut command = Command::new(exe);
        command
            .env(parta_schemas::names::NAMESPACE_ENV, ns)
            .env(parta_schemas::names::NODE_NAME_ENV, node)
            .env(parta_schemas::names::SETTINGS_ENV, settings)
            .env(parta_schemas::names::CLOCK_ENV, "lockstep")
            .env("RUST_LOG", "warn");
        if capture_stderr {
            command.stderr(Stdio::piped());
        }
        Self(command.spawn().expect("spawn child"))
    }

    fn sim(ns: &str) -> Self {
        Self::start(sim_binary(), ns, "sim", SIM_SETTINGS, false)
    }

    fn trajectory(ns: &str, settings: &str, capture_stderr: bool) -> Self {
        let exe = PathBuf::from(env!("CARGO_BIN_EXE_parta-trajectory"));
        Self::start(exe, ns, "trajectory", settings, capture_stderr)
    }

    /// Waits for the process to exit on its own.
    fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(status)) = self.0.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        // SAFETY: plain kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        if self.wait_exit(Duration::from_secs(3)).is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Everything the recorder received, in arrival order.
#[derive(Debug, Default, Clone)]
struct Record {
    /// Every state, heartbeat repeats included.
    states: Vec<RobotState>,
    /// (sequence number, setpoint).
    setpoints: Vec<(u64, RobotSetpoint)>,
    statuses: Vec<MotionStatus>,
    /// `sim_time_ns` of each depth frame.
    frames: Vec<u64>,
}

impl Record {
    fn newest_time(&self) -> Option<u64> {
        self.states.last().map(|s| s.driver_time_ns)
    }

    /// The sim is idle at a driver time of at least `at_least`: the state has been repeated
    /// by the heartbeat, which happens only when no setpoint came for a heartbeat period.
    fn frozen_at(&self, at_least: u64) -> Option<u64> {
        let n = self.states.len();
        let (a, b) = (self.states.get(n.wrapping_sub(2))?, self.states.last()?);
        (a.driver_time_ns == b.driver_time_ns && b.driver_time_ns >= at_least)
            .then_some(b.driver_time_ns)
    }

    fn status(&self, id: u64, state: MotionState) -> Option<MotionStatus> {
        self.statuses
            .iter()
            .find(|s| s.goal_id == id && s.state == state as u8)
            .copied()
    }

    /// Setpoints the node sent so far (sequence numbers start at 0).
    fn setpoints_sent(&self) -> u64 {
        self.setpoints.last().map_or(0, |(seq, _)| seq + 1)
    }
}

/// Receives the graph's streams on its own thread (iceoryx2 ports stay on the thread that made
/// them).
struct Recorder {
    record: Arc<Mutex<Record>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Recorder {
    fn start(ns: &str) -> Self {
        let record = Arc::new(Mutex::new(Record::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = {
            let (ns, record, stop) = (ns.to_owned(), record.clone(), stop.clone());
            std::thread::spawn(move || record_loop(&ns, &record, &stop, ready_tx))
        };
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("recorder ready");
        Self {
            record,
            stop,
            thread: Some(thread),
        }
    }

    fn get<R>(&self, f: impl FnOnce(&Record) -> R) -> R {
        f(&self.record.lock().expect("record lock"))
    }

    fn snapshot(&self) -> Record {
        self.get(Record::clone)
    }

    /// Waits until `cond` holds (checked every 2 ms), at most `timeout`.
    fn wait_for(&self, timeout: Duration, cond: impl Fn(&Record) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            if self.get(&cond) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits until the sim is idle at a driver time ≥ `at_least`; returns that time.
    fn wait_frozen(&self, at_least: u64, timeout: Duration) -> u64 {
        assert!(
            self.wait_for(timeout, |r| r.frozen_at(at_least).is_some()),
            "the sim never froze at a driver time >= {at_least} ns; newest state at {:?}",
            self.get(Record::newest_time)
        );
        self.get(|r| r.frozen_at(at_least)).expect("frozen")
    }

    fn wait_status(&self, id: u64, state: MotionState, timeout: Duration) -> MotionStatus {
        assert!(
            self.wait_for(timeout, |r| r.status(id, state).is_some()),
            "no {state:?} for goal {id}: {:?}",
            self.get(|r| r.statuses.clone())
        );
        self.get(|r| r.status(id, state)).expect("status")
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

fn record_loop(ns: &str, record: &Mutex<Record>, stop: &AtomicBool, ready: mpsc::Sender<()>) {
    let rt = Runtime::builder("recorder")
        .namespace(ns)
        .create()
        .expect("recorder runtime");
    let states = rt
        .subscriber::<RobotStateTopic>()
        .create()
        .expect("state subscriber");
    let setpoints = rt
        .subscriber::<RobotSetpointTopic>()
        .create()
        .expect("setpoint subscriber");
    let statuses = rt
        .subscriber::<MotionStatusTopic>()
        .create()
        .expect("status subscriber");
    let depth = rt
        .subscriber::<DepthTopic>()
        .create()
        .expect("depth subscriber");
    let events = parta_runtime::EventLoop::new().expect("event loop");
    let _wakes = [
        events.on_message(&states).expect("wake"),
        events.on_message(&setpoints).expect("wake"),
        events.on_message(&statuses).expect("wake"),
        events.on_message(&depth).expect("wake"),
    ];
    ready.send(()).expect("signal ready");
    let mut batch = Record::default();
    while !stop.load(Ordering::Relaxed) {
        let _ = events.wait_once(Duration::from_millis(10));
        loop {
            let mut any = false;
            if let Ok(Some(s)) = states.receive() {
                batch.states.push(s.payload()[0]);
                any = true;
            }
            if let Ok(Some(s)) = setpoints.receive() {
                batch
                    .setpoints
                    .push((s.header().message.sequence, s.payload()[0]));
                any = true;
            }
            if let Ok(Some(s)) = statuses.receive() {
                batch.statuses.push(s.payload()[0]);
                any = true;
            }
            if let Ok(Some(s)) = depth.receive() {
                batch.frames.push(s.header().sim_time_ns);
                any = true;
            }
            if !any {
                break;
            }
        }
        let mut r = record.lock().expect("record lock");
        r.states.append(&mut batch.states);
        r.setpoints.append(&mut batch.setpoints);
        r.statuses.append(&mut batch.statuses);
        r.frames.append(&mut batch.frames);
    }
}

/// Publishes goals from the test process.
struct GoalSender {
    publisher: Publisher<MotionGoalTopic>,
    // Declared last: dropped after the port.
    _rt: Runtime,
}

impl GoalSender {
    fn new(ns: &str) -> Self {
        let rt = Runtime::builder("fake-policy")
            .namespace(ns)
            .create()
            .expect("policy runtime");
        Self {
            publisher: rt.publisher().create().expect("goal publisher"),
            _rt: rt,
        }
    }

    fn send(&mut self, id: u64, waypoint: Waypoint) {
        let header = MotionGoalHeader {
            goal_id: id,
            ..Default::default()
        };
        self.publisher
            .publish_copy(header, &[waypoint], now_ns())
            .expect("publish goal");
    }
}

fn normalized(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

/// The pose the node holds: its last setpoint.
fn hold_pose(r: &Record) -> RobotSetpoint {
    r.setpoints.last().expect("setpoints").1
}

/// A waypoint `dz` above `from`, fingers at `fingers`.
fn waypoint_above(from: &RobotSetpoint, dz: f64, fingers: f64, speed_scale: f64) -> Waypoint {
    let mut position = from.pose.position;
    position[2] += dz;
    Waypoint {
        pose: Pose {
            position,
            orientation: normalized(from.pose.orientation),
        },
        finger_targets: [fingers; 2],
        speed_scale,
        flags: 0,
        reserved: 0,
    }
}

/// Cycles the generator needs from `from` (at rest) to `to`, at the lockstep cycle time.
fn planned_cycles(from: &RobotSetpoint, to: &Waypoint) -> u64 {
    let settings: TrajectorySettings =
        toml::from_str(TRAJECTORY_SETTINGS).expect("trajectory settings");
    let config = settings
        .motion_config(GraphClock::Lockstep)
        .expect("config");
    let start = GripperPose {
        position: from.pose.position,
        orientation: from.pose.orientation,
        fingers: from.finger_positions,
    };
    let mut generator = MotionGenerator::new(config, &start).expect("generator");
    let waypoints = [parta_trajectory::wire::waypoint_from_wire(to)];
    let goal = Goal {
        id: 1,
        stamp: 0.0,
        deadline: 1e9,
        waypoints: &waypoints,
    };
    generator.set_goal(&goal, 0.0).expect("plannable goal");
    let mut setpoint = Setpoint::default();
    for n in 1..100_000u64 {
        let input = CycleInput {
            now: n as f64 * config.cycle_time,
            contact: false,
        };
        if generator.update(&input, &mut setpoint).done() {
            return n;
        }
    }
    panic!("the planned motion never ended");
}

fn speed(sp: &RobotSetpoint) -> f64 {
    let l = sp.linear_velocity.iter().map(|v| v * v).sum::<f64>();
    let w = sp.angular_velocity.iter().map(|v| v * v).sum::<f64>();
    (l + w).sqrt()
}

/// Checks position and finger setpoints against the default (unscaled) limits by finite
/// differences at the lockstep cycle time, over runs of consecutive sequence numbers.
fn check_limits(setpoints: &[(u64, RobotSetpoint)]) {
    let s = TrajectorySettings::default();
    let dt = 1.0 / RATE_HZ;
    let x = |sp: &RobotSetpoint, dof: usize| {
        if dof < 3 {
            sp.pose.position[dof]
        } else {
            sp.finger_positions[dof - 3]
        }
    };
    let mut checked = 0;
    for w in setpoints.windows(4) {
        if (1..4).any(|i| w[i].0 != w[0].0 + i as u64) {
            continue;
        }
        checked += 1;
        for dof in 0..5 {
            let l = if dof < 3 { s.linear } else { s.finger };
            let p: Vec<f64> = w.iter().map(|(_, sp)| x(sp, dof)).collect();
            let v = (p[1] - p[0]) / dt;
            let a = (p[2] - 2.0 * p[1] + p[0]) / (dt * dt);
            let j = (p[3] - 3.0 * p[2] + 3.0 * p[1] - p[0]) / (dt * dt * dt);
            assert!(
                v.abs() <= l.max_velocity * (1.0 + 1e-6) + 1e-9,
                "seq {}: dof {dof} v {v}",
                w[0].0
            );
            assert!(
                a.abs() <= l.max_acceleration * (1.0 + 1e-6) + 1e-6,
                "seq {}: dof {dof} a {a}",
                w[0].0
            );
            // Same slack as the realtime tests: numerical error at a brake's switch.
            assert!(
                j.abs() <= l.max_jerk * (1.0 + 1e-4) + 1e-3,
                "seq {}: dof {dof} j {j}",
                w[0].0
            );
        }
    }
    assert!(checked > 0, "no four consecutive setpoints to check");
}

/// The lockstep graph of one test: recorder first (so it sees the first messages), then the
/// sim and the node.
struct Graph {
    recorder: Recorder,
    goals: GoalSender,
    _trajectory: Process,
    _sim: Process,
}

impl Graph {
    fn start(name: &str) -> Self {
        let ns = namespace(name);
        let recorder = Recorder::start(&ns);
        let goals = GoalSender::new(&ns);
        let sim = Process::sim(&ns);
        let trajectory = Process::trajectory(&ns, TRAJECTORY_SETTINGS, false);
        Self {
            recorder,
            goals,
            _trajectory: trajectory,
            _sim: sim,
        }
    }

    /// Waits for the settle-and-freeze at start: the first state at or after `lockstep_settle_s`.
    fn wait_initial_freeze(&self) -> u64 {
        let frozen = self
            .recorder
            .wait_frozen(settle_ns(), Duration::from_secs(30));
        assert!(
            frozen < settle_ns() + period_ns(),
            "froze at {frozen} ns, not at the first state after {} ns",
            settle_ns()
        );
        frozen
    }
}

/// One goal run from a frozen sim to the next freeze: (Running status, Done status, frozen
/// driver time).
fn run_goal(graph: &mut Graph, id: u64, waypoint: Waypoint) -> (MotionStatus, MotionStatus, u64) {
    graph.goals.send(id, waypoint);
    let running = graph
        .recorder
        .wait_status(id, MotionState::Running, Duration::from_secs(10));
    let done = graph
        .recorder
        .wait_status(id, MotionState::Done, Duration::from_secs(60));
    let frozen = graph
        .recorder
        .wait_frozen(done.driver_time_ns + settle_ns(), Duration::from_secs(30));
    (running, done, frozen)
}

#[test]
fn lockstep_goal_settles_freezes_and_resumes() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let started = Instant::now();
    let mut graph = Graph::start("freeze");
    let frozen0 = graph.wait_initial_freeze();
    let start = graph.recorder.get(hold_pose);
    let target = waypoint_above(&start, 0.1, 0.02, 1.0);
    let planned = planned_cycles(&start, &target);

    let (running, done, frozen) = run_goal(&mut graph, 1, target);
    // Accepted while frozen: decided on the frozen state, which is served first.
    assert_eq!(running.driver_time_ns, frozen0);
    let planned_ns = planned * period_ns();
    assert!(
        done.driver_time_ns >= planned_ns,
        "Done at driver time {} ns, the motion takes {planned_ns} ns",
        done.driver_time_ns
    );
    // Update k (from 1) runs on the state k − 1 steps after the frozen one.
    let took = step_of(done.driver_time_ns) - step_of(running.driver_time_ns);
    assert_eq!(took, planned - 1, "motion steps of driver time");
    let t_end = done.driver_time_ns;
    assert!(
        frozen >= t_end + settle_ns() && frozen < t_end + settle_ns() + period_ns(),
        "froze at {frozen} ns, T_end + settle = {} ns",
        t_end + settle_ns()
    );

    // Frozen: for a second of wall time the state stops advancing, while the sim's heartbeat
    // keeps repeating it.
    let heartbeats = graph.recorder.get(|r| r.states.len());
    assert!(
        !graph
            .recorder
            .wait_for(Duration::from_millis(1200), |r| r.newest_time()
                != Some(frozen)),
        "driver time advanced while frozen: {:?}",
        graph.recorder.get(Record::newest_time)
    );
    let r = graph.recorder.snapshot();
    assert!(r.states.len() > heartbeats + 5, "no heartbeat while frozen");
    let served = r.setpoints_sent();
    // One setpoint per served state: each advanced the sim by one step, and the frozen state
    // has none.
    assert_eq!(served, step_of(frozen));
    // The newest frame shows the frozen state, and it is the only one at or after T_end +
    // settle.
    let late: Vec<u64> = r
        .frames
        .iter()
        .copied()
        .filter(|&t| t >= t_end + settle_ns())
        .collect();
    assert_eq!(late, vec![frozen], "frames at or after T_end + settle");
    assert_eq!(r.frames.last(), Some(&frozen));
    // Each freeze is reported once, as an Idle status of the newest accepted goal (0 before
    // any) at the frozen driver time: what a policy waits for before its next goal.
    let idle: Vec<(u64, u64)> = r
        .statuses
        .iter()
        .filter(|s| s.state == MotionState::Idle as u8)
        .map(|s| (s.goal_id, s.driver_time_ns))
        .collect();
    assert_eq!(idle, vec![(0, frozen0), (1, frozen)], "Idle statuses");
    let hold = hold_pose(&r);
    for i in 0..3 {
        assert!((hold.pose.position[i] - target.pose.position[i]).abs() < 1e-9);
    }

    // A second goal resumes from the frozen state.
    let back = waypoint_above(&hold, -0.1, 0.04, 1.0);
    let (running2, done2, frozen2) = run_goal(&mut graph, 2, back);
    assert_eq!(running2.driver_time_ns, frozen);
    assert!(frozen2 > done2.driver_time_ns && done2.driver_time_ns > frozen);
    let r = graph.recorder.snapshot();
    assert_eq!(
        r.status(2, MotionState::Idle).map(|s| s.driver_time_ns),
        Some(frozen2),
        "the second freeze's Idle status"
    );
    check_limits(&r.setpoints);
    println!(
        "lockstep freeze: {} setpoints over {:.3} s of driver time, {} received, {:.2} s wall",
        r.setpoints_sent(),
        frozen2 as f64 * 1e-9,
        r.setpoints.len(),
        started.elapsed().as_secs_f64()
    );
}

/// One episode's streams, keyed so that two runs compare message by message.
#[derive(Debug, PartialEq)]
struct Episode {
    /// Setpoint sequence number → (driver time of the state it served, pose bits).
    setpoints: BTreeMap<u64, (u64, [u64; 7])>,
    /// Driver time → state pose bits.
    states: BTreeMap<u64, [u64; 7]>,
    /// Non-`Running` statuses and each goal's first `Running`: (goal, state, driver time).
    statuses: Vec<(u64, u8, u64)>,
    sent: u64,
    frozen: u64,
}

fn pose_bits(p: &Pose) -> [u64; 7] {
    let mut bits = [0; 7];
    for (b, v) in bits.iter_mut().zip(p.position.iter().chain(&p.orientation)) {
        *b = v.to_bits();
    }
    bits
}

fn episode() -> Episode {
    let mut graph = Graph::start("determinism");
    graph.wait_initial_freeze();
    let start = graph.recorder.get(hold_pose);
    let up = waypoint_above(&start, 0.1, 0.02, 1.0);
    let (_, _, frozen1) = run_goal(&mut graph, 1, up);
    let hold = graph.recorder.get(hold_pose);
    let mut back = waypoint_above(&hold, -0.1, 0.04, 0.5);
    back.pose.position[1] += 0.05;
    let (_, _, frozen) = run_goal(&mut graph, 2, back);
    assert!(frozen > frozen1);
    let r = graph.recorder.snapshot();
    // The sim advances one step per setpoint: setpoint k served the state at step k.
    let setpoints = r
        .setpoints
        .iter()
        .map(|(k, sp)| (*k, (time_of(*k), pose_bits(&sp.pose))))
        .collect();
    let states: BTreeMap<u64, [u64; 7]> = r
        .states
        .iter()
        .map(|s| (s.driver_time_ns, pose_bits(&s.pose)))
        .collect();
    for t in states.keys() {
        step_of(*t);
    }
    let mut statuses = Vec::new();
    for s in &r.statuses {
        let first_running = s.state == MotionState::Running as u8
            && !statuses
                .iter()
                .any(|&(id, st, _)| id == s.goal_id && st == s.state);
        if s.state != MotionState::Running as u8 || first_running {
            statuses.push((s.goal_id, s.state, s.driver_time_ns));
        }
    }
    Episode {
        setpoints,
        states,
        statuses,
        sent: r.setpoints_sent(),
        frozen,
    }
}

#[test]
fn lockstep_episodes_are_bit_identical() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let a = episode();
    let b = episode();
    assert_eq!(a.sent, b.sent, "setpoints sent");
    assert_eq!(a.frozen, b.frozen, "final frozen driver time");
    assert_eq!(a.statuses, b.statuses, "statuses");
    assert_eq!(
        a.statuses.len(),
        7,
        "an Idle per freeze (start and after each goal), Running + Done per goal: {:?}",
        a.statuses
    );
    let mut compared = 0;
    for (k, pa) in &a.setpoints {
        if let Some(pb) = b.setpoints.get(k) {
            assert_eq!(pa, pb, "setpoint {k}");
            compared += 1;
        }
    }
    let mut states = 0;
    for (t, pa) in &a.states {
        if let Some(pb) = b.states.get(t) {
            assert_eq!(pa, pb, "state at {t} ns");
            states += 1;
        }
    }
    // The frozen state is repeated by the heartbeat, so both runs have it for sure.
    assert_eq!(a.states.get(&a.frozen), b.states.get(&b.frozen));
    assert!(a.states.contains_key(&a.frozen));
    // Lost messages (queue overflow on a loaded machine) are skipped, not compared. The
    // observer has a queue of 4 while the sim steps as fast as setpoints come, so on two
    // loaded cores each run sees 60-85 % of the stream and both runs a common 40-85 %; a
    // tenth is plenty, since a decision that differed would differ in every later setpoint,
    // state and freeze time (the last two compared in full above).
    assert!(
        compared as u64 * 10 >= a.sent,
        "only {compared} of {} setpoints received in both runs",
        a.sent
    );
    println!(
        "determinism: {} setpoints sent per run, {compared} compared bit for bit, {states} \
         states compared",
        a.sent
    );
}

/// Not a test on its own: the goal publisher process of
/// `lockstep_killed_goal_publisher_brakes` (runs only with its env variable set).
#[test]
fn lockstep_goal_publisher_child() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let (ns, numbers) = spec.split_once('|').expect("ns|waypoint");
    let v: Vec<f64> = numbers
        .split(',')
        .map(|x| x.parse().expect("number"))
        .collect();
    let waypoint = Waypoint {
        pose: Pose {
            position: [v[0], v[1], v[2]],
            orientation: [v[3], v[4], v[5], v[6]],
        },
        finger_targets: [v[7]; 2],
        speed_scale: v[8],
        flags: 0,
        reserved: 0,
    };
    let mut sender = GoalSender::new(ns);
    sender.send(21, waypoint);
    std::thread::sleep(Duration::from_secs(30));
}

#[test]
fn lockstep_killed_goal_publisher_brakes() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("goalkill");
    let recorder = Recorder::start(&ns);
    let _sim = Process::sim(&ns);
    let _trajectory = Process::trajectory(&ns, TRAJECTORY_SETTINGS, false);
    recorder.wait_frozen(settle_ns(), Duration::from_secs(30));
    let start = recorder.get(hold_pose);
    // Long enough (about 1.7 s of driver time) for the kill to land mid-motion at speed.
    let target = waypoint_above(&start, 0.5, 0.04, 0.5);
    let p = target.pose;
    let spec = format!(
        "{ns}|{},{},{},{},{},{},{},{},{}",
        p.position[0],
        p.position[1],
        p.position[2],
        p.orientation[0],
        p.orientation[1],
        p.orientation[2],
        p.orientation[3],
        target.finger_targets[0],
        target.speed_scale
    );
    let mut policy = Command::new(std::env::current_exe().expect("test exe"))
        .args([
            "--exact",
            "lockstep_goal_publisher_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, spec)
        .spawn()
        .expect("spawn goal publisher");
    let moving = recorder.wait_for(Duration::from_secs(10), |r| {
        r.statuses
            .iter()
            .any(|s| s.goal_id == 21 && s.state == MotionState::Running as u8 && s.progress > 0.2)
    });
    // SIGKILL: no destructor runs, the publisher stays registered in iceoryx2.
    let _ = policy.kill();
    let _ = policy.wait();
    assert!(
        moving,
        "goal of the child never got going: {:?}",
        recorder.get(|r| r.statuses.clone())
    );
    let aborted = recorder.wait_status(21, MotionState::Aborted, Duration::from_secs(5));
    assert_eq!(aborted.reason, MotionReason::GoalStreamLost as u8);
    assert!(
        recorder.get(|r| r.status(21, MotionState::Done)).is_none(),
        "the goal was not interrupted"
    );
    // The brake runs over further cycles, then the node settles and freezes.
    let frozen = recorder.wait_frozen(
        aborted.driver_time_ns + settle_ns(),
        Duration::from_secs(30),
    );
    let r = recorder.snapshot();
    let last = hold_pose(&r);
    assert_eq!(speed(&last), 0.0, "still commanding motion: {last:?}");
    let short = target.pose.position[2] - last.pose.position[2];
    assert!(short > 0.05, "stopped only {short} m short of the target");
    let braking: Vec<_> = r
        .setpoints
        .iter()
        .filter(|(k, _)| time_of(*k) >= aborted.driver_time_ns)
        .collect();
    let brake_from = braking.iter().map(|(_, sp)| speed(sp)).fold(0.0, f64::max);
    assert!(
        brake_from > 0.1,
        "no brake from speed after the abort: at most {brake_from} m/s"
    );
    check_limits(&r.setpoints);
    let state = r.states.last().expect("state");
    let v = state
        .linear_velocity
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    assert!(v < 0.01, "gripper still moving at {v} m/s when frozen");
    println!(
        "lockstep goal-stream loss: aborted at {:.3} s driver time, braked from {brake_from:.3} \
         m/s, stopped {short:.3} m short, frozen at {:.3} s, final gripper speed {v:.2e} m/s",
        aborted.driver_time_ns as f64 * 1e-9,
        frozen as f64 * 1e-9
    );
}

#[test]
fn lockstep_rate_mismatch_exits_naming_control_rate_hz() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ns = namespace("mismatch");
    let _sim = Process::sim(&ns);
    let mut trajectory = Process::trajectory(&ns, "control_rate_hz = 1000.0\n", true);
    let status = trajectory
        .wait_exit(Duration::from_secs(30))
        .expect("parta-trajectory did not exit on a rate mismatch");
    let mut stderr = String::new();
    trajectory
        .0
        .stderr
        .take()
        .expect("piped")
        .read_to_string(&mut stderr)
        .expect("stderr");
    assert!(!status.success(), "exited with {status}");
    assert!(
        stderr.contains("control_rate_hz") && stderr.contains("4.16"),
        "message does not name control_rate_hz and the measured period: {stderr}"
    );
}

#[test]
fn lockstep_settings_parse_and_validate() {
    let s: TrajectorySettings = toml::from_str("lockstep_settle_s = 0.5\n").expect("settings");
    assert_eq!(s.lockstep_settle_s, 0.5);
    let d = TrajectorySettings::default();
    assert_eq!((d.control_rate_hz, d.lockstep_settle_s), (None, 0.3));
    assert_eq!(d.control_rate_hz(GraphClock::Realtime).ok(), Some(1000.0));
    let e = d
        .motion_config(GraphClock::Lockstep)
        .expect_err("lockstep needs the rate");
    assert!(e.to_string().contains("control_rate_hz"), "{e}");
    // The clock is the graph's, not a node setting.
    assert!(toml::from_str::<TrajectorySettings>("clock = \"lockstep\"").is_err());
    let bad: TrajectorySettings = toml::from_str("lockstep_settle_s = -0.1").expect("parses");
    assert!(bad.motion_config(GraphClock::Realtime).is_err());
}

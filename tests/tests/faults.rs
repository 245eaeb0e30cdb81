//! Fault injection on the launched main graph (`launch/sim.toml`, a smaller camera, a 3-step
//! budget, 2 in realtime): every process × {SIGKILL, SIGSTOP for 2 s, killed again and
//! again}, in lockstep and in realtime. Each case states what must happen and asserts it;
//! every case also asserts the graph ended on its own, no process of it is left,
//! `/dev/shm` holds the files it held before, and every setpoint the trajectory published
//! (recorded by an observer in the graph's namespace) kept the velocity, acceleration and
//! jerk limits, the workspace and the finger range, each brake stopping within the
//! jerk-limited bound. The table (fault, expected, observed, time to recover) is
//! printed whether the rows hold or not, and docs/reliability.md keeps a copy.
//!
//! The fault lands mid-episode: when the policy starts its second step. In lockstep a
//! perception node is killed at the worst moment: stopped during the step's motion and killed
//! once the scene froze, so it dies holding the frozen scene's only frame.
//!
//! The file check compares host-wide listings: nothing else may start or stop iceoryx2 nodes
//! on the host while this runs (cargo runs test binaries one at a time; the two tables take
//! turns).

use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use parta_e2e::{
    Launch, iceoryx2_files, launch_node, make_realtime, node_settings, process_alive, scratch_file,
    sim_launch, started_pid, unique_namespace, warm_up_iceoryx2, write_launch_doc,
};

/// Each case runs six processes; on a 2-core machine graphs must not overlap.
static ONE_GRAPH_AT_A_TIME: Mutex<()> = Mutex::new(());

const NODES: [&str; 6] = [
    "sim",
    "sensor",
    "segmenter",
    "affordance",
    "policy",
    "trajectory",
];
/// Stateless stages: restarted on failure, and what they hold is handed to them again.
const PERCEPTION: [&str; 3] = ["sensor", "segmenter", "affordance"];
/// Restart budget of every restartable node in these graphs.
const MAX_RESTARTS: u32 = 2;
const BACKOFF: Duration = Duration::from_millis(100);
const STOP_FOR: Duration = Duration::from_secs(2);
/// Longest a faulted episode may take on a loaded 2-core machine before it counts as hung.
const GRAPH_TIMEOUT: Duration = Duration::from_secs(180);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Clock {
    Lockstep,
    Realtime,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    Kill,
    Stop,
    KillRepeatedly,
}

impl Fault {
    fn describe(self) -> String {
        match self {
            Fault::Kill => "SIGKILL".into(),
            Fault::Stop => format!("SIGSTOP {} s, SIGCONT", STOP_FOR.as_secs()),
            Fault::KillRepeatedly => format!("SIGKILL × {} (each restart)", MAX_RESTARTS + 1),
        }
    }
}

/// The fault graph: the main graph with a 400×400 camera (a quarter of the rendering), three
/// steps (two in realtime, with the policy as written) whatever the policy perceives, a short
/// perception deadline (a lost frame shows as an abort in seconds, not minutes) and a restart
/// budget of two.
fn fault_graph(clock: Clock, summary: &Path) -> toml::Table {
    // The fault lands at step 2, so every run must reach it: a door perceived open at step 1
    // must not end the episode first.
    let mut doc = parta_e2e::keep_acting(sim_launch(summary), 3);
    let camera = node_settings(&mut doc, "sim")
        .get_mut("camera")
        .and_then(toml::Value::as_table_mut)
        .expect("sim camera settings");
    camera.insert("width".into(), 400.into());
    camera.insert("height".into(), 400.into());
    let policy = node_settings(&mut doc, "policy");
    policy.insert("perception_deadline_s".into(), 15.0.into());
    policy.insert("episode_deadline_s".into(), 150.0.into());
    for node in ["sim", "sensor", "segmenter", "affordance"] {
        let n = launch_node(&mut doc, node);
        n.insert("max_restarts".into(), i64::from(MAX_RESTARTS).into());
        n.insert("backoff_ms".into(), (BACKOFF.as_millis() as i64).into());
    }
    if clock == Clock::Realtime {
        make_realtime(&mut doc);
        // Realtime motions take wall-clock time: the informed grasp's pull along a door's arc
        // takes ~18 s at the trajectory's limits, the policy as written's push or pull a few.
        // The rows judge the runtime's reactions to faults, which do not depend on how the
        // policy acts; the lockstep table runs the main job's informed policy.
        parta_e2e::policy_as_written(&mut doc);
        // The fault lands at step 2 and the rows ask only for an episode that ends with an
        // outcome: the step after it would add wall time (realtime motions take seconds), not
        // information.
        node_settings(&mut doc, "policy").insert("step_budget".into(), 2.into());
    }
    doc
}

/// Every setpoint the trajectory published during a case, and every aborted motion's status,
/// recorded by an observer in the graph's namespace.
mod motion {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::thread::JoinHandle;
    use std::time::Duration;

    use parta_motion::{AxisLimits, TrajectoryConfig};
    use parta_runtime::{DeadlineMonitor, Runtime};
    use parta_schemas::topics::{MotionStatusTopic, RobotSetpointTopic};
    use parta_schemas::{MotionReason, MotionState, RobotSetpoint};

    /// One setpoint: its sequence number and due time (realtime: the cycle's grid time).
    #[derive(Debug, Clone, Copy)]
    pub struct Recorded {
        pub sequence: u64,
        pub due_ns: u64,
        pub setpoint: RobotSetpoint,
    }

    #[derive(Debug, Default)]
    pub struct Recording {
        pub setpoints: Vec<Recorded>,
        /// Publish stamps (ns) of `Aborted` statuses: the trajectory braking.
        pub aborts_ns: Vec<u64>,
        /// Publish stamps (ns) of the aborts for a cycle overrun.
        pub overrun_aborts_ns: Vec<u64>,
        /// Setpoints that went by unseen (the observer's queue overflowed).
        pub lost: u64,
    }

    pub struct Recorder {
        stop: Arc<AtomicBool>,
        thread: Option<JoinHandle<Recording>>,
    }

    impl Recorder {
        pub fn start(namespace: &str) -> Self {
            let stop = Arc::new(AtomicBool::new(false));
            let (ready_tx, ready_rx) = std::sync::mpsc::channel();
            let thread = {
                let (namespace, stop) = (namespace.to_owned(), stop.clone());
                std::thread::spawn(move || record(&namespace, &stop, ready_tx))
            };
            ready_rx
                .recv_timeout(Duration::from_secs(10))
                .expect("the setpoint recorder did not start");
            Self {
                stop,
                thread: Some(thread),
            }
        }

        /// Stops it and returns what it saw; its iceoryx2 node is gone when this returns.
        pub fn finish(mut self) -> Recording {
            self.stop.store(true, Ordering::Release);
            self.thread
                .take()
                .expect("running")
                .join()
                .expect("the setpoint recorder panicked")
        }
    }

    fn record(namespace: &str, stop: &AtomicBool, ready: std::sync::mpsc::Sender<()>) -> Recording {
        let rt = Runtime::builder("faults-motion-observer")
            .namespace(namespace)
            .create()
            .expect("observer runtime");
        let setpoints = rt
            .subscriber::<RobotSetpointTopic>()
            .polling()
            .create()
            .expect("setpoint subscriber");
        let status = rt
            .subscriber::<MotionStatusTopic>()
            .polling()
            .create()
            .expect("status subscriber");
        let _ = ready.send(());
        let mut monitor = DeadlineMonitor::new(None);
        let mut out = Recording::default();
        loop {
            let stopping = stop.load(Ordering::Acquire);
            while let Some(s) = setpoints.try_next_valid(&mut monitor).expect("setpoints") {
                out.setpoints.push(Recorded {
                    sequence: s.header().message.sequence,
                    due_ns: s.header().message.origin_stamp_ns,
                    setpoint: s.payload()[0],
                });
            }
            while let Some(s) = status.try_next_valid(&mut monitor).expect("status") {
                if s.payload()[0].state == MotionState::Aborted as u8 {
                    let stamp = s.header().message.publish_stamp_ns;
                    out.aborts_ns.push(stamp);
                    if s.payload()[0].reason == MotionReason::CycleDeadlineMissed as u8 {
                        out.overrun_aborts_ns.push(stamp);
                    }
                }
            }
            if stopping {
                break;
            }
            // 1 kHz setpoints into a queue of several: polling at 2 kHz keeps up.
            std::thread::sleep(Duration::from_micros(500));
        }
        out.lost = setpoints.stats().lost;
        out
    }

    fn at_rest(s: &RobotSetpoint) -> bool {
        s.linear_velocity
            .iter()
            .chain(&s.angular_velocity)
            .all(|&v| v == 0.0)
    }

    /// Upper bound (s) on a jerk-limited stop of one axis from speed `v` with any acceleration
    /// within the limits: ramp the acceleration to −a_max, decelerate, ramp back to 0.
    fn stop_time_bound(v: f64, l: AxisLimits) -> f64 {
        let (a, j) = (l.max_acceleration, l.max_jerk);
        3.0 * a / j + (v.abs() + a * a / (2.0 * j)) / a
    }

    /// What the stream did against the trajectory's limits (its default settings, which the
    /// fault graph keeps).
    #[derive(Debug, Default)]
    pub struct Verdict {
        pub setpoints: usize,
        /// Re-synchronisations to a measured pose: the stream jumps between two setpoints at
        /// rest (a restarted driver's robot is elsewhere). Not motions, so not checked as one.
        pub resyncs: usize,
        /// Cycle overruns (realtime): the trajectory was not run for longer than its
        /// `max_late_cycles`, braked, and went on one cycle after its last setpoint, stamped with
        /// the late cycle's due time.
        pub overruns: usize,
        /// Brakes and the longest stop against its bound, s.
        pub brakes: usize,
        pub worst_brake: Option<(f64, f64)>,
        pub failures: Vec<String>,
    }

    /// `period_ns`: the control period. Lockstep: a setpoint's time is its sequence number
    /// times the period (driver time, one cycle per setpoint). Realtime: the due time the
    /// trajectory stamps on it, except across a cycle overrun, where the trajectory advanced
    /// one period while the due time jumped.
    pub fn check(recording: &Recording, period_ns: u64, lockstep: bool) -> Verdict {
        let c = TrajectoryConfig::default();
        let mut v = Verdict {
            setpoints: recording.setpoints.len(),
            ..Verdict::default()
        };
        let s = &recording.setpoints;
        // Trajectory time (ns) of each setpoint. A late wake within `max_late_cycles` runs
        // every missed update, so the due times are the trajectory's; one beyond it is a
        // deadline miss: the trajectory brakes and runs a single update for the jump, with an
        // overrun abort published at that wake. A gap without such an abort stays a gap, and
        // the divided differences across it fail the check.
        let mut shift = 0u64;
        let mut times = Vec::with_capacity(s.len());
        for (i, r) in s.iter().enumerate() {
            if lockstep {
                times.push(r.sequence * period_ns);
                continue;
            }
            if i > 0 {
                let (prev, gap) = (s[i - 1].due_ns, r.due_ns.saturating_sub(s[i - 1].due_ns));
                let braked_there = recording
                    .overrun_aborts_ns
                    .iter()
                    .any(|&a| a > prev && a <= r.due_ns + gap);
                if gap > period_ns && braked_there {
                    v.overruns += 1;
                    shift += gap - period_ns;
                }
            }
            times.push(r.due_ns - shift);
        }
        // (trajectory time in s, setpoint)
        let timed: Vec<(f64, &Recorded)> = times
            .iter()
            .zip(s)
            .map(|(&t, r)| (t as f64 * 1e-9, r))
            .collect();
        for r in s {
            let p = r.setpoint.pose.position;
            if !c.workspace.contains(&p, 0.0) {
                v.failures.push(format!(
                    "setpoint {} at {p:?}: outside the workspace",
                    r.sequence
                ));
                break;
            }
            let f = r.setpoint.finger_positions;
            if f.iter()
                .any(|&x| x < c.finger_range.min - 1e-9 || x > c.finger_range.max + 1e-9)
            {
                v.failures.push(format!(
                    "setpoint {}: fingers {f:?} outside their range",
                    r.sequence
                ));
                break;
            }
        }
        // Segments between resyncs.
        let mut segments = Vec::new();
        let mut start = 0;
        for i in 1..timed.len() {
            let (a, b) = (&timed[i - 1].1.setpoint, &timed[i].1.setpoint);
            // The generator publishes exactly zero velocities at rest, and a motion's first
            // setpoint has j·dt²/2 > 0: a pose that changes between two setpoints at rest is
            // a jump, whatever its size. (A size threshold of j·dt³ over the pair's own dt
            // can let a small resync through where due times are uneven, and the divided
            // differences around it read a jerk far over the limit: the realtime sim-SIGSTOP
            // row failed so once, at rest, j −4 211 m/s³, 2026-12-24.)
            if at_rest(a) && at_rest(b) && (a.pose != b.pose) {
                v.resyncs += 1;
                segments.push(&timed[start..i]);
                start = i;
            }
        }
        segments.push(&timed[start..]);
        let limits = |dof: usize| if dof < 3 { c.linear } else { c.finger };
        let x = |(_, r): &(f64, &Recorded), dof: usize| {
            if dof < 3 {
                r.setpoint.pose.position[dof]
            } else {
                r.setpoint.finger_positions[dof - 3]
            }
        };
        'segments: for seg in segments {
            for w in seg.windows(2) {
                if w[1].0 <= w[0].0 {
                    v.failures.push(format!(
                        "setpoint {}: time does not increase",
                        w[1].1.sequence
                    ));
                    continue 'segments;
                }
            }
            for dof in 0..5 {
                let l = limits(dof);
                for w in seg.windows(4) {
                    type Timed<'a> = (f64, &'a Recorded);
                    let d1 = |a: &Timed, b: &Timed| (x(b, dof) - x(a, dof)) / (b.0 - a.0);
                    let d2 = |a: &Timed, b: &Timed, c: &Timed| (d1(b, c) - d1(a, b)) / (c.0 - a.0);
                    let vel = d1(&w[0], &w[1]);
                    let acc = 2.0 * d2(&w[0], &w[1], &w[2]);
                    let jerk = 6.0 * (d2(&w[1], &w[2], &w[3]) - d2(&w[0], &w[1], &w[2]))
                        / (w[3].0 - w[0].0);
                    // The slack of the trajectory's own limit tests (tests/node.rs): rounding,
                    // and the 1.3e-4 relative jerk overshoot at a brake's switch.
                    let over = vel.abs() > l.max_velocity * (1.0 + 1e-6) + 1e-9
                        || acc.abs() > l.max_acceleration * (1.0 + 1e-6) + 1e-6
                        || jerk.abs() > l.max_jerk * (1.0 + 5e-4) + 1e-3;
                    if over {
                        v.failures.push(format!(
                            "dof {dof} at setpoint {}: v {vel:.4}, a {acc:.4}, j {jerk:.2} \
                             (limits {}, {}, {})",
                            w[0].1.sequence, l.max_velocity, l.max_acceleration, l.max_jerk
                        ));
                        continue 'segments;
                    }
                }
            }
        }
        // Brakes (realtime: the abort's publish stamp and the setpoints' due times share the
        // monotonic clock): from the last setpoint due before the abort to the first at rest.
        if !lockstep {
            for &abort in &recording.aborts_ns {
                let Some(from) = s.iter().rposition(|r| r.due_ns <= abort) else {
                    continue;
                };
                let v0 = s[from].setpoint.linear_velocity;
                if v0.iter().all(|&x| x == 0.0) {
                    continue;
                }
                let bound = v0
                    .iter()
                    .map(|&x| stop_time_bound(x, c.linear))
                    .fold(0.0, f64::max);
                v.brakes += 1;
                // None: the graph stopped mid-brake, nothing after it to judge.
                if let Some(rest) = s[from..].iter().find(|r| at_rest(&r.setpoint)) {
                    let took = (rest.due_ns - s[from].due_ns) as f64 * 1e-9;
                    if v.worst_brake.is_none_or(|(t, _)| took > t) {
                        v.worst_brake = Some((took, bound));
                    }
                    if took > bound + 0.01 {
                        let speed = v0.iter().map(|x| x * x).sum::<f64>().sqrt();
                        v.failures.push(format!(
                            "a brake from {speed:.3} m/s took {took:.3} s, the limits allow \
                             {bound:.3} s"
                        ));
                    }
                }
            }
        }
        v
    }
}

/// What one case did.
struct Observed {
    exit: Option<i32>,
    summary: Option<serde_json::Value>,
    launch: Launch,
    /// Injection → the graph running its episode again (the next step, or the node back).
    recovered_after: Option<Duration>,
    /// Injection → the launcher's exit.
    ended_after: Duration,
    /// Pids started by the launcher that are still alive after it exited.
    orphans: Vec<i32>,
    /// iceoryx2 files present after the case that were not there before it.
    leftover: Vec<String>,
    kills: u32,
    /// The trajectory's setpoints against its limits, its workspace and its braking bound.
    motion: motion::Verdict,
}

impl Observed {
    fn restarts(&self, node: &str) -> usize {
        self.launcher_lines()
            .filter(|l| l.contains("restarting") && l.contains(&format!("node={node} ")))
            .count()
    }

    fn launcher_lines(&self) -> impl Iterator<Item = &str> {
        self.launch
            .seen
            .iter()
            .map(String::as_str)
            .filter(|l| !l.starts_with('['))
    }

    fn graph_reason(&self) -> String {
        self.launcher_lines()
            .find(|l| l.contains("graph stopped"))
            .unwrap_or("(no \"graph stopped\" line)")
            .to_owned()
    }

    fn policy_reason(&self) -> String {
        self.summary
            .as_ref()
            .and_then(|s| s["reason"].as_str())
            .unwrap_or("(no summary)")
            .to_owned()
    }

    fn outcome(&self) -> String {
        self.summary
            .as_ref()
            .and_then(|s| s["outcome"].as_str())
            .unwrap_or("none")
            .to_owned()
    }

    /// The steps as decided: part, primitive, point and result, without timings.
    fn decisions(&self) -> Vec<String> {
        decisions(self.summary.as_ref())
    }
}

fn decisions(summary: Option<&serde_json::Value>) -> Vec<String> {
    summary
        .and_then(|s| s["step_records"].as_array())
        .map(|steps| {
            steps
                .iter()
                .map(|s| {
                    format!(
                        "{} {} {} #{} {}",
                        s["index"], s["instance"], s["primitive"], s["point_index"], s["result"]
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

fn pid(launch: &mut Launch, node: &str) -> i32 {
    launch
        .pid_of(node, Duration::from_secs(10))
        .unwrap_or_else(|| panic!("no pid logged for {node}:\n{}", launch.transcript()))
}

fn signal(pid: i32, signal: i32) {
    // SAFETY: a plain syscall on a process this test's graph started.
    unsafe { libc::kill(pid, signal) };
}

fn acting(step: u32) -> impl Fn(&str) -> bool {
    let marker = format!("acting step={step} ");
    move |l: &str| l.starts_with("[policy]") && l.contains(&marker)
}

/// Runs one case: launches the fault graph, injects `fault` into `node` (none for the
/// baseline) when the policy starts step 2, and waits for the graph to end.
fn run_case(clock: Clock, node: Option<&str>, fault: Fault) -> Observed {
    let tag = format!("faults-{clock:?}-{}-{fault:?}", node.unwrap_or("baseline")).to_lowercase();
    let summary = scratch_file("e2e-faults", &format!("{tag}.json"));
    let file = write_launch_doc("e2e-faults", &fault_graph(clock, &summary), &tag);
    warm_up_iceoryx2(&tag);
    let files_before = iceoryx2_files();
    let namespace = unique_namespace(&tag);
    let recorder = motion::Recorder::start(&namespace);
    let mut launch = Launch::start(&file, &namespace);
    let step2 = launch.wait_for(GRAPH_TIMEOUT, acting(2));
    assert!(
        step2.is_some(),
        "{tag}: the episode never reached step 2:\n{}",
        launch.transcript()
    );
    let injected = Instant::now();
    let mut kills = 0;
    let mut recovered_after = None;
    if let Some(node) = node {
        let target = pid(&mut launch, node);
        match fault {
            Fault::Stop => {
                signal(target, libc::SIGSTOP);
                std::thread::sleep(STOP_FOR);
                signal(target, libc::SIGCONT);
                if launch.wait_for(GRAPH_TIMEOUT, acting(3)).is_some() {
                    recovered_after = Some(injected.elapsed());
                }
            }
            Fault::Kill if clock == Clock::Lockstep && PERCEPTION.contains(&node) => {
                // Killed holding the frozen scene's only frame: stopped during the motion,
                // killed once the trajectory froze the sim and no further goal followed.
                signal(target, libc::SIGSTOP);
                loop {
                    let froze = launch.wait_for(GRAPH_TIMEOUT, |l| {
                        l.starts_with("[trajectory]") && l.contains("settled, freezing")
                    });
                    assert!(
                        froze.is_some(),
                        "{tag}: no freeze:\n{}",
                        launch.transcript()
                    );
                    let resumed = launch.wait_for(Duration::from_millis(1500), |l| {
                        l.starts_with("[trajectory]") && l.contains("goal accepted")
                    });
                    if resumed.is_none() {
                        break;
                    }
                }
                signal(target, libc::SIGKILL);
                kills = 1;
                let killed = Instant::now();
                if launch.wait_for(GRAPH_TIMEOUT, acting(3)).is_some() {
                    recovered_after = Some(killed.elapsed());
                }
            }
            Fault::Kill => {
                signal(target, libc::SIGKILL);
                kills = 1;
                let back = launch.wait_for(Duration::from_secs(10), |l| {
                    started_pid(l, node).is_some_and(|p| p != target)
                });
                if back.is_some() {
                    recovered_after = Some(injected.elapsed());
                }
            }
            Fault::KillRepeatedly => {
                let mut target = target;
                loop {
                    signal(target, libc::SIGKILL);
                    kills += 1;
                    let next = launch.wait_for(Duration::from_secs(10), |l| {
                        started_pid(l, node).is_some_and(|p| p != target)
                            || l.contains("graph stopped")
                    });
                    match next.as_deref().and_then(|l| started_pid(l, node)) {
                        Some(restarted) => {
                            target = restarted;
                            // Up and running before the next kill (weights loaded, ports
                            // made), so each kill is a crash of a working node.
                            std::thread::sleep(Duration::from_millis(500));
                        }
                        None => break,
                    }
                }
            }
        }
    }
    let exit = launch.finish(GRAPH_TIMEOUT);
    let ended_after = injected.elapsed();
    let orphans = launch
        .seen
        .iter()
        .filter_map(|l| NODES.iter().find_map(|n| started_pid(l, n)))
        .filter(|&p| process_alive(p))
        .collect();
    let recording = recorder.finish();
    // The control period: the trajectory logs its rate when it starts (in lockstep the rate
    // `parta launch` derived, one setpoint per cycle of driver time).
    let rate_hz: f64 = launch
        .seen
        .iter()
        .filter(|l| l.starts_with("[trajectory]"))
        .find_map(|l| {
            l.split_whitespace()
                .find_map(|w| w.strip_prefix("rate_hz="))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or_else(|| panic!("{tag}: the trajectory logged no rate_hz"));
    let period_ns = (1e9 / rate_hz).round() as u64;
    let motion = motion::check(&recording, period_ns, clock == Clock::Lockstep);
    let files_after = iceoryx2_files();
    let leftover = files_after
        .into_iter()
        .filter(|f| !files_before.contains(f))
        .collect();
    let summary = std::fs::read_to_string(&summary)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    Observed {
        exit,
        summary,
        launch,
        recovered_after,
        ended_after,
        orphans,
        leftover,
        kills,
        motion,
    }
}

/// One row: what must happen, checked against what did.
struct Row {
    fault: String,
    expected: String,
    observed: String,
    recovery: String,
    failures: Vec<String>,
}

fn check(failures: &mut Vec<String>, holds: bool, what: impl Into<String>) {
    if !holds {
        failures.push(what.into());
    }
}

/// What the run without faults did: its decisions and the launcher's exit code.
struct Baseline {
    decisions: Vec<String>,
    exit: Option<i32>,
}

fn judge(clock: Clock, node: &str, fault: Fault, o: &Observed, baseline: &Baseline) -> Row {
    let mut f = Vec::new();
    check(
        &mut f,
        o.ended_after < GRAPH_TIMEOUT,
        format!("the graph did not end within {GRAPH_TIMEOUT:?}"),
    );
    check(
        &mut f,
        o.orphans.is_empty(),
        format!("processes left: {:?}", o.orphans),
    );
    check(
        &mut f,
        o.leftover.is_empty(),
        format!("iceoryx2 files left: {:?}", o.leftover),
    );
    check(
        &mut f,
        o.summary.is_some(),
        "the policy wrote no summary (it must end its episode with a reason)",
    );
    for failure in &o.motion.failures {
        check(&mut f, false, format!("motion: {failure}"));
    }
    check(
        &mut f,
        o.motion.setpoints > 0,
        "no setpoint was recorded: the motion was not checked",
    );
    let restarts = o.restarts(node);
    let gave_up = o
        .launcher_lines()
        .any(|l| l.contains("gave up") && l.contains(&format!("node={node} ")));
    let same = o.decisions() == baseline.decisions;
    let check_as_without_the_fault = |f: &mut Vec<String>, o: &Observed, b: &Baseline| {
        check(f, same, "decisions differ from the run without the fault");
        check(
            f,
            o.exit == b.exit,
            format!("exit {:?}, without the fault {:?}", o.exit, b.exit),
        );
    };
    let check_graph_failed = |f: &mut Vec<String>, o: &Observed| {
        check(
            f,
            o.exit == Some(1),
            format!("exit {:?}, expected 1", o.exit),
        );
        check(
            f,
            o.ended_after < Duration::from_secs(20),
            "the graph took more than 20 s to end",
        );
    };
    let expected;
    match (fault, node) {
        (Fault::Stop, _) => {
            check(&mut f, restarts == 0, format!("{restarts} restarts"));
            if clock == Clock::Lockstep {
                expected = "nothing is restarted; the episode goes on with the same decisions \
                            as without the fault (lockstep waits for the stalled process)"
                    .to_owned();
                check_as_without_the_fault(&mut f, o, baseline);
            } else {
                expected = "nothing is restarted; the episode ends with an outcome and a reason"
                    .to_owned();
            }
        }
        (Fault::Kill, n) if PERCEPTION.contains(&n) => {
            check(
                &mut f,
                restarts == 1,
                format!("{restarts} restarts, expected 1"),
            );
            if clock == Clock::Lockstep {
                expected = "restarted once; the restarted node gets the frame it died holding \
                            from its upstream (latched topics) and the episode goes on with the \
                            same decisions"
                    .to_owned();
                check_as_without_the_fault(&mut f, o, baseline);
            } else {
                expected = "restarted once; frames flow again and the episode ends with an \
                            outcome and a reason, never a perception-deadline abort"
                    .to_owned();
                check(
                    &mut f,
                    !o.policy_reason().contains("perception deadline"),
                    "the policy waited for perception past its deadline",
                );
            }
        }
        (Fault::KillRepeatedly, n) if PERCEPTION.contains(&n) => {
            expected = format!(
                "restarted {MAX_RESTARTS} times with backoff, then the supervisor gives up and \
                 stops the graph (status failure, reason naming the node)"
            );
            check(
                &mut f,
                restarts == MAX_RESTARTS as usize,
                format!("{restarts} restarts, expected {MAX_RESTARTS}"),
            );
            check(&mut f, gave_up, "no \"gave up\" line");
            check(
                &mut f,
                o.exit == Some(1),
                format!("exit {:?}, expected 1", o.exit),
            );
            check(
                &mut f,
                o.graph_reason().contains(&format!("node \"{n}\"")),
                "the graph's reason does not name the node",
            );
        }
        (Fault::Kill | Fault::KillRepeatedly, "sim") => {
            expected = "restarted (a fresh scene); the policy aborts the episode at the new \
                        driver's first state (driver time went back) and the graph ends"
                .to_owned();
            check(
                &mut f,
                o.policy_reason().contains("driver restarted")
                    || (fault == Fault::KillRepeatedly && gave_up),
                "the policy did not end the episode on the driver restart",
            );
            check_graph_failed(&mut f, o);
        }
        (_, n) => {
            // policy, trajectory: restart = never, on_exit = stop-graph.
            expected = format!(
                "not restarted (restart = never): the supervisor stops the graph, status \
                 failure, reason naming {n}; {}{}",
                if n == "policy" {
                    "the trajectory brakes a running motion (asserted in tests/tests/episode.rs)"
                } else {
                    "the policy ends its episode with a reason"
                },
                if fault == Fault::KillRepeatedly {
                    "; nothing is left to kill a second time"
                } else {
                    ""
                }
            );
            check(&mut f, restarts == 0, format!("{restarts} restarts"));
            check_graph_failed(&mut f, o);
            check(
                &mut f,
                o.graph_reason().contains(n) && o.graph_reason().contains("signal 9"),
                "the graph's reason does not name the killed node",
            );
            if n == "policy" {
                // The policy's summary dies with it.
                f.retain(|e| !e.starts_with("the policy wrote no summary"));
            }
        }
    }
    let m = &o.motion;
    let motion = format!(
        "{} setpoints{}{}{}{}",
        m.setpoints,
        if m.failures.is_empty() {
            " within the limits and the workspace"
        } else {
            " OVER A LIMIT"
        },
        match m.worst_brake {
            Some((took, bound)) => format!(
                ", {} brake(s), the longest {took:.2} s (bound {bound:.2} s)",
                m.brakes
            ),
            None => String::new(),
        },
        if m.resyncs > 0 {
            format!(", {} resync(s) to the measured pose", m.resyncs)
        } else {
            String::new()
        },
        if m.overruns > 0 {
            format!(", {} cycle overrun(s), braked", m.overruns)
        } else {
            String::new()
        }
    );
    let observed = format!(
        "{} kill(s), {} restart(s){}; {}; exit {}; episode {}: {}; {motion}{}",
        o.kills,
        restarts,
        if gave_up { ", gave up" } else { "" },
        if same {
            "same decisions"
        } else {
            "other decisions"
        },
        o.exit.map_or("none".into(), |c| c.to_string()),
        o.outcome(),
        o.policy_reason(),
        if o.orphans.is_empty() && o.leftover.is_empty() {
            "; nothing left behind"
        } else {
            "; LEFT BEHIND"
        }
    );
    Row {
        fault: format!("{node}: {}", fault.describe()),
        expected: format!(
            "{expected}; every setpoint within the trajectory's limits and workspace, every \
             brake within its jerk-limited bound"
        ),
        observed,
        recovery: match o.recovered_after {
            Some(d) => format!("{:.1} s", d.as_secs_f64()),
            None => format!("ended after {:.1} s", o.ended_after.as_secs_f64()),
        },
        failures: f,
    }
}

fn fault_table(clock: Clock) {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let baseline_run = run_case(clock, None, Fault::Kill);
    let baseline = Baseline {
        decisions: baseline_run.decisions(),
        exit: baseline_run.exit,
    };
    assert!(
        !baseline.decisions.is_empty(),
        "the run without faults decided nothing:\n{}",
        baseline_run.launch.transcript()
    );
    drop(baseline_run);
    let mut rows = Vec::new();
    let mut transcripts = Vec::new();
    for node in NODES {
        let never_restarted = matches!(node, "policy" | "trajectory");
        for fault in [Fault::Kill, Fault::Stop, Fault::KillRepeatedly] {
            if fault == Fault::KillRepeatedly && never_restarted {
                // restart = never: the first kill ends the graph, so this row is judged on
                // the SIGKILL run.
                continue;
            }
            let o = run_case(clock, Some(node), fault);
            let mut judged = vec![judge(clock, node, fault, &o, &baseline)];
            if fault == Fault::Kill && never_restarted {
                let mut again = judge(clock, node, Fault::KillRepeatedly, &o, &baseline);
                again.observed = format!("(the SIGKILL run) {}", again.observed);
                judged.push(again);
            }
            if judged.iter().any(|r| !r.failures.is_empty()) {
                transcripts.push((judged[0].fault.clone(), o.launch.transcript()));
            }
            rows.extend(judged);
        }
    }
    println!("\n### {clock:?}\n");
    println!("| fault | expected | observed | time to recover | holds |");
    println!("|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {} |",
            r.fault,
            r.expected,
            r.observed,
            r.recovery,
            if r.failures.is_empty() {
                "yes".to_owned()
            } else {
                format!("**no**: {}", r.failures.join("; "))
            }
        );
    }
    let failed: Vec<_> = rows.iter().filter(|r| !r.failures.is_empty()).collect();
    if !failed.is_empty() {
        for (fault, transcript) in &transcripts {
            eprintln!("===== {fault}\n{transcript}");
        }
        panic!(
            "{} of {} rows do not hold: {}",
            failed.len(),
            rows.len(),
            failed
                .iter()
                .map(|r| format!("{} ({})", r.fault, r.failures.join("; ")))
                .collect::<Vec<_>>()
                .join(" | ")
        );
    }
}

#[test]
fn fault_table_lockstep_every_process_killed_stopped_and_killed_repeatedly() {
    fault_table(Clock::Lockstep);
}

#[test]
fn fault_table_realtime_every_process_killed_stopped_and_killed_repeatedly() {
    fault_table(Clock::Realtime);
}

/// A motion of 0.15 s at 1 kHz at jerk 30 m/s³ along x (within the default limits), as the
/// realtime trajectory stamps it, with the trajectory starved for 30 ms after its 100th
/// setpoint when `starved`: it then goes on one period after its last setpoint, stamped with
/// the late cycle's due time.
fn smooth_stream(starved: bool) -> motion::Recording {
    let (period, jerk) = (1_000_000u64, 30.0);
    let mut recording = motion::Recording::default();
    let mut due = 5_000_000_000u64;
    for k in 0..150u64 {
        let t = (k + 1) as f64 * 1e-3;
        let mut setpoint = parta_schemas::RobotSetpoint::default();
        setpoint.pose.position = [1.0 + jerk * t.powi(3) / 6.0, 0.0, 1.0];
        setpoint.linear_velocity = [jerk * t * t / 2.0, 0.0, 0.0];
        setpoint.finger_positions = [0.04; 2];
        due += if starved && k == 100 {
            30 * period
        } else {
            period
        };
        recording.setpoints.push(motion::Recorded {
            sequence: k,
            due_ns: due,
            setpoint,
        });
    }
    recording
}

#[test]
fn the_motion_check_follows_the_trajectory_time_across_an_overrun_it_braked_for() {
    let period = 1_000_000;
    let smooth = motion::check(&smooth_stream(false), period, false);
    assert!(smooth.failures.is_empty(), "{:?}", smooth.failures);
    assert_eq!((smooth.overruns, smooth.setpoints), (0, 150));

    // The same positions with a 30 ms hole in the due times: over the due times the motion
    // stalls and resumes, a jerk far over the limit.
    let starved = smooth_stream(true);
    let unexplained = motion::check(&starved, period, false);
    assert_eq!(unexplained.overruns, 0);
    assert!(
        unexplained.failures.iter().any(|f| f.contains("dof 0")),
        "{:?}",
        unexplained.failures
    );

    // The trajectory said it overran (its abort, published at the late wake): one overrun,
    // and over the trajectory's own time the motion is the smooth one.
    let late_due = starved.setpoints[101].due_ns;
    let mut reported = starved;
    reported.overrun_aborts_ns.push(late_due + 40_000);
    let explained = motion::check(&reported, period, false);
    assert!(explained.failures.is_empty(), "{:?}", explained.failures);
    assert_eq!(explained.overruns, 1);

    // An overrun abort long after the hole explains nothing.
    let mut elsewhere = smooth_stream(true);
    elsewhere.overrun_aborts_ns.push(late_due + 500 * period);
    let v = motion::check(&elsewhere, period, false);
    assert_eq!(v.overruns, 0);
    assert!(!v.failures.is_empty());
}

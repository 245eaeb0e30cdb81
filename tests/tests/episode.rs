//! Whole episodes of the main graph (`launch/sim.toml`: sim → sensor → segmenter → affordance →
//! policy → trajectory → sim) with the shipped weights, judged by what the sim reports on
//! `sim/object_state` (joint positions the policy never sees) and by the trajectory's and the
//! robot's streams, not by the policy's own verdict.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, mpsc};
use std::time::{Duration, Instant};

use parta_e2e::{Launch, unique_namespace};
use parta_runtime::{ReceiveError, Runtime};
use parta_schemas::topics::{
    HealthTopic, MotionStatusTopic, ObjectStateTopic, RobotSetpointTopic, RobotStateTopic,
};
use parta_schemas::{
    HealthKind, HealthReport, MotionReason, MotionState, MotionStatus, PartJointState, RobotState,
    Topic as _, name_from_wire,
};

/// Each test launches six processes; on a 2-core machine graphs must not overlap.
static ONE_GRAPH_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_graph_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Longest wall time of one lockstep episode on a loaded 2-core machine.
const EPISODE_TIMEOUT: Duration = Duration::from_secs(240);
/// The trajectory node's default linear limit per axis (m/s); the launch file keeps it.
const LINEAR_LIMIT: f64 = 1.0;
/// The sim's palm follows its setpoint through a spring: it may overshoot the setpoint's
/// velocity a little, never by this much.
const STATE_SPEED_TOLERANCE: f64 = 0.05;
/// The policy's `rest_speed`: slower than this is at rest.
const REST_SPEED: f64 = 0.01;

fn base_launch(summary: &Path) -> toml::Table {
    parta_e2e::sim_launch(summary)
}

fn node<'a>(doc: &'a mut toml::Table, name: &str) -> &'a mut toml::Table {
    parta_e2e::launch_node(doc, name)
}

fn settings<'a>(doc: &'a mut toml::Table, name: &str) -> &'a mut toml::Table {
    parta_e2e::node_settings(doc, name)
}

fn scratch(name: &str) -> PathBuf {
    parta_e2e::scratch_file("e2e-episode", name)
}

fn write_launch(doc: &toml::Table, name: &str) -> PathBuf {
    parta_e2e::write_launch_doc("e2e-episode", doc, name)
}

fn target_open_fraction(doc: &mut toml::Table) -> f64 {
    settings(doc, "policy")
        .get("target_open_fraction")
        .and_then(toml::Value::as_float)
        .unwrap_or(0.5)
}

/// One articulated part as the sim reported it.
#[derive(Debug, Clone, Copy)]
struct PartSeen {
    initial_fraction: f64,
    max_fraction: f64,
    last: PartJointState,
}

fn fraction(s: &PartJointState) -> f64 {
    let range = s.upper - s.lower;
    if range > 0.0 {
        (s.position - s.lower) / range
    } else {
        0.0
    }
}

fn axis_speed(v: &[f64; 3]) -> f64 {
    v.iter().fold(0.0f64, |m, c| m.max(c.abs()))
}

fn norm(v: &[f64; 3]) -> f64 {
    v.iter().map(|c| c * c).sum::<f64>().sqrt()
}

/// Everything the test's own subscribers saw of one graph.
#[derive(Debug, Default)]
struct Seen {
    parts: BTreeMap<u16, PartSeen>,
    object_states: u64,
    statuses: Vec<(Instant, MotionStatus)>,
    states: Vec<(Instant, RobotState)>,
    max_state_axis_speed: f64,
    max_setpoint_axis_speed: f64,
    setpoints: u64,
    health: Vec<HealthReport>,
    /// Messages lost to queue overflow, per topic (maxima may then be slightly under).
    lost: BTreeMap<&'static str, u64>,
}

impl Seen {
    fn best_part(&self) -> Option<(u16, PartSeen)> {
        self.parts
            .iter()
            .map(|(&id, &p)| (id, p))
            .max_by(|a, b| a.1.max_fraction.total_cmp(&b.1.max_fraction))
    }

    fn describe_parts(&self) -> String {
        self.parts
            .iter()
            .map(|(id, p)| {
                format!(
                    "part {id} (joint {}, class {}): open {:.3} → max {:.3}, last {:.3}",
                    p.last.joint,
                    p.last.class,
                    p.initial_fraction,
                    p.max_fraction,
                    fraction(&p.last)
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }

    fn health_misses(&self, node: &str) -> Vec<String> {
        self.health
            .iter()
            .filter(|h| h.kind == HealthKind::DeadlineMiss as u8)
            .filter(|h| name_from_wire(&h.node) == Ok(node))
            .map(|h| name_from_wire(&h.subject).unwrap_or("?").to_owned())
            .collect()
    }
}

/// Subscribers in the graph's namespace on a thread of their own, polled: the sim publishes
/// `sim/object_state` and `robot/state` every physics step, and listeners would cost it a
/// wake-up syscall each.
struct Recorder {
    shared: Arc<(Mutex<Seen>, Condvar)>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Recorder {
    /// Returns once every subscriber exists, so nothing the graph publishes later is missed.
    fn start(namespace: &str) -> Self {
        let shared = Arc::new((Mutex::new(Seen::default()), Condvar::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = {
            let (shared, stop, namespace) = (shared.clone(), stop.clone(), namespace.to_owned());
            std::thread::spawn(move || record(&namespace, &shared, &stop, ready_tx))
        };
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("the recorder's subscribers did not come up");
        Recorder {
            shared,
            stop,
            thread: Some(thread),
        }
    }

    /// Waits up to `timeout` for `f` to find something in what was seen so far.
    fn wait_for<T>(&self, timeout: Duration, mut f: impl FnMut(&Seen) -> Option<T>) -> Option<T> {
        let (lock, changed) = &*self.shared;
        let until = Instant::now() + timeout;
        let mut seen = lock.lock().unwrap();
        loop {
            if let Some(found) = f(&seen) {
                return Some(found);
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            seen = changed.wait_timeout(seen, left).unwrap().0;
        }
    }

    fn finish(mut self) -> Seen {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.join().expect("recorder thread");
        }
        std::mem::take(&mut *self.shared.0.lock().unwrap())
    }
}

fn record(
    namespace: &str,
    shared: &(Mutex<Seen>, Condvar),
    stop: &AtomicBool,
    ready: mpsc::Sender<()>,
) {
    let rt = Runtime::builder("episode-test-recorder")
        .namespace(namespace)
        .create()
        .expect("runtime");
    let objects = rt
        .subscriber::<ObjectStateTopic>()
        .polling()
        .create()
        .expect("object_state subscriber");
    let states = rt
        .subscriber::<RobotStateTopic>()
        .polling()
        .create()
        .expect("robot/state subscriber");
    let setpoints = rt
        .subscriber::<RobotSetpointTopic>()
        .polling()
        .create()
        .expect("robot/setpoint subscriber");
    let statuses = rt
        .subscriber::<MotionStatusTopic>()
        .polling()
        .create()
        .expect("motion/status subscriber");
    let health = rt
        .subscriber::<HealthTopic>()
        .polling()
        .create()
        .expect("health subscriber");
    let _ = ready.send(());
    fn drain<T: parta_schemas::Topic>(
        sub: &parta_runtime::Subscriber<T>,
        mut each: impl FnMut(&parta_runtime::Received<T>),
    ) -> bool {
        let mut any = false;
        loop {
            match sub.receive() {
                Ok(Some(sample)) => {
                    any = true;
                    each(&sample);
                }
                Ok(None) => return any,
                Err(ReceiveError::Invalid(e)) => panic!("{}: invalid message: {e}", T::NAME),
                Err(e) => panic!("{e}"),
            }
        }
    }
    let (lock, changed) = shared;
    loop {
        let stopping = stop.load(Ordering::Acquire);
        let mut any = false;
        {
            let mut seen = lock.lock().unwrap();
            let now = Instant::now();
            any |= drain(&objects, |m| {
                seen.object_states += 1;
                for s in m.payload() {
                    let f = fraction(s);
                    let part = seen.parts.entry(s.part_id).or_insert(PartSeen {
                        initial_fraction: f,
                        max_fraction: f,
                        last: *s,
                    });
                    part.max_fraction = part.max_fraction.max(f);
                    part.last = *s;
                }
            });
            any |= drain(&states, |m| {
                let s = m.payload()[0];
                seen.max_state_axis_speed = seen
                    .max_state_axis_speed
                    .max(axis_speed(&s.linear_velocity));
                seen.states.push((now, s));
            });
            any |= drain(&setpoints, |m| {
                let s = m.payload()[0];
                seen.setpoints += 1;
                seen.max_setpoint_axis_speed = seen
                    .max_setpoint_axis_speed
                    .max(axis_speed(&s.linear_velocity));
            });
            any |= drain(&statuses, |m| seen.statuses.push((now, m.payload()[0])));
            any |= drain(&health, |m| seen.health.push(m.payload()[0]));
            seen.lost = BTreeMap::from([
                (ObjectStateTopic::NAME, objects.stats().lost),
                (RobotStateTopic::NAME, states.stats().lost),
                (RobotSetpointTopic::NAME, setpoints.stats().lost),
                (MotionStatusTopic::NAME, statuses.stats().lost),
                (HealthTopic::NAME, health.stats().lost),
            ]);
        }
        if any {
            changed.notify_all();
        }
        if stopping {
            return;
        }
        // Polling period: a 4-deep queue against a message per physics step.
        std::thread::sleep(Duration::from_micros(300));
    }
}

/// Lines the launcher itself logged (node output is prefixed with `[name] `).
fn launcher_lines(launch: &Launch) -> impl Iterator<Item = &str> {
    launch
        .seen
        .iter()
        .map(String::as_str)
        .filter(|l| !l.starts_with('['))
}

/// `key=value` of a node's summary line, as a number.
fn counter(line: &str, key: &str) -> Option<u64> {
    line.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .and_then(|v| v.parse().ok())
}

/// Asserts no node but the policy exited or was restarted before the policy's exit, and that
/// the perception nodes' stop summaries report nothing lost or invalid. Returns notes for the
/// assertion messages (unpaired parts).
fn assert_graph_stayed_whole(launch: &Launch) -> String {
    let transcript = launch.transcript();
    let mut policy_exited = false;
    for line in launcher_lines(launch) {
        if line.contains("exited:") && line.contains("node=policy") {
            policy_exited = true;
        }
        assert!(
            !line.contains("restarting"),
            "a node was restarted: {line}\n{transcript}"
        );
        if !policy_exited {
            assert!(
                !line.contains("exited:") && !line.contains("gave up"),
                "a node ended before the policy did: {line}\n{transcript}"
            );
        }
    }
    assert!(policy_exited, "the policy never exited:\n{transcript}");
    let mut notes = String::new();
    for node in ["sensor", "segmenter", "affordance"] {
        let prefix = format!("[{node}] ");
        let marker = format!("{node} stopping:");
        let line = launch
            .seen
            .iter()
            .find(|l| l.starts_with(&prefix) && l.contains(&marker))
            .unwrap_or_else(|| panic!("no stop summary from {node}:\n{transcript}"));
        for key in ["lost", "invalid"] {
            assert_eq!(
                counter(line, key),
                Some(0),
                "{node}: {key} must be 0: {line}\n{transcript}"
            );
        }
        if node == "affordance" {
            match counter(line, "unpaired") {
                Some(0) => {}
                Some(n) => notes.push_str(&format!(
                    " (affordance could not pair {n} parts messages with their clouds: {line})"
                )),
                None => panic!("affordance summary without unpaired: {line}"),
            }
        }
    }
    notes
}

fn read_summary(path: &Path, launch: &Launch) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| {
        panic!(
            "no policy summary at {}: {e}\n{}",
            path.display(),
            launch.transcript()
        )
    });
    serde_json::from_str(&text).expect("summary JSON")
}

/// What one default-configured episode produced.
struct Episode {
    launch: Launch,
    exit: Option<i32>,
    seen: Seen,
    summary: serde_json::Value,
    target: f64,
    wall: Duration,
}

/// Runs one episode of `doc` to its end (the policy's exit stops the graph).
fn run_episode(mut doc: toml::Table, name: &str, summary: &Path) -> Episode {
    let target = target_open_fraction(&mut doc);
    let file = write_launch(&doc, name);
    let namespace = unique_namespace(name);
    let recorder = Recorder::start(&namespace);
    let started = Instant::now();
    let mut launch = Launch::start(&file, &namespace);
    let exit = launch.finish(EPISODE_TIMEOUT);
    let wall = started.elapsed();
    let seen = recorder.finish();
    let summary = read_summary(summary, &launch);
    println!(
        "{name}: launcher exit {exit:?} after {:.1} s; {}; policy: {} ({}), {} steps; \
         object_state msgs {}, lost {:?}",
        wall.as_secs_f64(),
        seen.describe_parts(),
        summary["outcome"],
        summary["reason"],
        summary["steps"],
        seen.object_states,
        seen.lost
    );
    Episode {
        launch,
        exit,
        seen,
        summary,
        target,
        wall,
    }
}

fn policy_exit_line(launch: &Launch) -> Option<String> {
    launcher_lines(launch)
        .find(|l| l.contains("exited:") && l.contains("node=policy"))
        .map(str::to_owned)
}

/// The learned policy opened the object and knows it: in the sim's own joint state (which the
/// policy never sees) a part reached the policy's target fraction of its range and is still
/// there when the episode ends, the policy perceived the success and the launcher exited 0,
/// with every process up and nothing lost. This holds for the shipped weights and the seeds
/// below, deterministically (lockstep); other weights or seeds may well fail it.
fn assert_opened(ep: &Episode) {
    let transcript = ep.launch.transcript();
    let notes = assert_graph_stayed_whole(&ep.launch);
    let policy_exit = policy_exit_line(&ep.launch).unwrap_or_default();
    let outcome = ep.summary["outcome"]
        .as_str()
        .unwrap_or_default()
        .to_owned();
    assert!(
        outcome == "success" && ep.exit == Some(0),
        "the policy did not perceive a success ({policy_exit}; launcher exit {:?}; summary \
         {outcome} / {}); sim truth: {}{notes}\n{transcript}",
        ep.exit,
        ep.summary["reason"],
        ep.seen.describe_parts()
    );
    let (id, best) = ep.seen.best_part().expect("object_state with parts");
    let last = fraction(&best.last);
    assert!(
        best.max_fraction >= ep.target && last >= ep.target,
        "the sim's most opened part {id} reached {:.3} and ended at {last:.3} of its range \
         (target {:.3}); all parts: {}; policy {outcome}, progress {}{notes}\n{transcript}",
        best.max_fraction,
        ep.target,
        ep.seen.describe_parts(),
        ep.summary["progress"]
    );
    println!(
        "opened part {id} from {:.3} to {:.3} of its range (ends at {last:.3}) in {:.1} s; the \
         policy perceived: {outcome}, progress {}{notes}",
        best.initial_fraction,
        best.max_fraction,
        ep.wall.as_secs_f64(),
        ep.summary["progress"]
    );
}

#[test]
fn learned_policy_opens_the_default_object_door_in_lockstep() {
    let _serial = one_graph_at_a_time();
    let summary = scratch("default.json");
    let ep = run_episode(base_launch(&summary), "episode-default", &summary);
    assert_opened(&ep);
}

#[test]
fn learned_policy_opens_test_split_microwave_17_in_lockstep() {
    let _serial = one_graph_at_a_time();
    let summary = scratch("test-split.json");
    let mut doc = base_launch(&summary);
    let object = settings(&mut doc, "sim")
        .entry("object")
        .or_insert_with(|| toml::Table::new().into())
        .as_table_mut()
        .expect("object table");
    object.insert("split".into(), "test".into());
    object.insert("category".into(), TEST_OBJECT.0.into());
    object.insert("seed".into(), toml::Value::Integer(TEST_OBJECT.1));
    settings(&mut doc, "sim").insert("seed".into(), toml::Value::Integer(TEST_OBJECT.1));
    let ep = run_episode(doc, "episode-test-split", &summary);
    assert_opened(&ep);
}

/// The test-split object (held-out shape and handle style): with the shipped weights the
/// learned policy opens its hinged door from 0.20 to 0.54 of its range in one pull and
/// perceives it, on every run.
const TEST_OBJECT: (&str, i64) = ("microwave", 17);

/// Busy threads that compete with the graph for both cores until dropped.
struct CpuLoad {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl CpuLoad {
    fn start(threads: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..threads)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut spins = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        spins = std::hint::black_box(spins.wrapping_add(1));
                    }
                    spins
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[test]
fn same_seed_same_decisions_idle_and_under_load() {
    let _serial = one_graph_at_a_time();
    let runs: Vec<Episode> = (0..2)
        .map(|i| {
            // The second run shares the 2 cores with two busy threads: a lockstep episode must
            // not depend on how fast its processes get to run.
            let _load = (i == 1).then(|| CpuLoad::start(2));
            let summary = scratch(&format!("twice-{i}.json"));
            run_episode(
                base_launch(&summary),
                &format!("episode-twice-{i}"),
                &summary,
            )
        })
        .collect();
    let (a, b) = (&runs[0], &runs[1]);
    let both = format!(
        "--- run 1 ---\n{}\n--- run 2 ---\n{}",
        a.launch.transcript(),
        b.launch.transcript()
    );
    // What the policy decided, step by step; wall-clock fields (latencies, waits) may differ.
    let decisions = |s: &serde_json::Value| {
        let steps: Vec<serde_json::Value> = s["step_records"]
            .as_array()
            .expect("step_records")
            .iter()
            .map(|r| {
                serde_json::json!({
                    "instance": r["instance"],
                    "class": r["class"],
                    "primitive": r["primitive"],
                    "point_index": r["point_index"],
                    "point": r["point"],
                    "score": r["score"],
                    "result": r["result"],
                    "progress_after": r["progress_after"],
                    "observation_driver_time_ns": r["observation_driver_time_ns"],
                })
            })
            .collect();
        serde_json::json!({
            "outcome": s["outcome"],
            "reason": s["reason"],
            "progress": s["progress"],
            "tracked": s["tracked"],
            "steps": s["steps"],
            "step_records": steps,
        })
    };
    let (da, db) = (decisions(&a.summary), decisions(&b.summary));
    assert_eq!(
        da,
        db,
        "two lockstep runs of the same seed (idle, then loaded) decided differently:\nrun 1: \
         {}\nrun 2: {}\n{both}",
        serde_json::to_string_pretty(&da).unwrap(),
        serde_json::to_string_pretty(&db).unwrap()
    );
    assert_eq!(
        a.seen.parts.keys().collect::<Vec<_>>(),
        b.seen.parts.keys().collect::<Vec<_>>()
    );
    for (id, pa) in &a.seen.parts {
        let pb = &b.seen.parts[id];
        assert!(
            (pa.last.position - pb.last.position).abs() <= 1e-9,
            "part {id} ended at {} in run 1 and {} in run 2\n{both}",
            pa.last.position,
            pb.last.position
        );
    }
}

/// Statuses of the last goal, and whether it is still running.
fn last_goal_running(seen: &Seen) -> Option<MotionStatus> {
    let (_, last) = seen.statuses.last()?;
    (MotionState::try_from(last.state) == Ok(MotionState::Running)).then_some(*last)
}

fn assert_within_limits(seen: &Seen, transcript: &str) {
    assert!(
        seen.max_setpoint_axis_speed <= LINEAR_LIMIT * (1.0 + 1e-6),
        "a setpoint moved at {:.4} m/s on an axis, over the {LINEAR_LIMIT} m/s limit\n{transcript}",
        seen.max_setpoint_axis_speed
    );
    assert!(
        seen.max_state_axis_speed <= LINEAR_LIMIT * (1.0 + STATE_SPEED_TOLERANCE),
        "robot/state reported {:.4} m/s on an axis, over the {LINEAR_LIMIT} m/s limit\n{transcript}",
        seen.max_state_axis_speed
    );
}

#[test]
fn slow_affordance_misses_deadlines_and_the_reaction_is_taken() {
    let _serial = one_graph_at_a_time();
    let summary_path = scratch("slow-affordance.json");
    let mut doc = base_launch(&summary_path);
    // 1.5 s per affordance result against the policy's 1 s wait: the first wait is missed
    // before any result can arrive, and the reaction is to abort.
    settings(&mut doc, "affordance").insert("extra_latency_ms".into(), 1500.into());
    let policy = settings(&mut doc, "policy");
    policy.insert("perception_deadline_s".into(), 1.0.into());
    policy.insert("perception_deadline_reaction".into(), "abort".into());
    let ep = run_episode(doc, "episode-slow-affordance", &summary_path);
    let transcript = ep.launch.transcript();

    let summary = &ep.summary;
    assert_eq!(
        summary["aborted"], true,
        "summary: {summary:#}\n{transcript}"
    );
    let reason = summary["reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("perception deadline"),
        "aborted for another reason: {reason}\n{transcript}"
    );
    assert!(
        summary["deadline_misses"]["perception"].as_u64() >= Some(1),
        "summary: {summary:#}"
    );
    let policy_misses = ep.seen.health_misses("policy");
    assert!(
        policy_misses.iter().any(|s| s == "policy/perception"),
        "no policy/perception deadline miss on health (policy misses: {policy_misses:?})\n{transcript}"
    );
    println!(
        "health deadline misses: policy {:?}, affordance {:?}",
        policy_misses,
        ep.seen.health_misses("affordance")
    );
    assert_ne!(ep.exit, Some(0), "an aborted episode is a failed graph");

    let last_status = ep.seen.statuses.last().map(|(_, s)| *s);
    assert!(
        last_status.is_some_and(|s| MotionState::try_from(s.state) != Ok(MotionState::Running)),
        "the last motion/status is {last_status:?}: a goal was left running\n{transcript}"
    );
    let (_, last_state) = ep.seen.states.last().expect("robot/state seen");
    let (v, w) = (
        norm(&last_state.linear_velocity),
        norm(&last_state.angular_velocity),
    );
    assert!(
        v < REST_SPEED && w < REST_SPEED,
        "the gripper still moves at the end: {v:.4} m/s, {w:.4} rad/s\n{transcript}"
    );
    assert_within_limits(&ep.seen, &transcript);
}

#[test]
fn killing_the_policy_mid_motion_brakes_the_trajectory() {
    let _serial = one_graph_at_a_time();
    let summary_path = scratch("kill-policy.json");
    let mut doc = base_launch(&summary_path);
    // The graph outlives the policy, so the trajectory's reaction can be watched.
    node(&mut doc, "policy").insert("on_exit".into(), "continue".into());
    let file = write_launch(&doc, "episode-kill-policy");
    let namespace = unique_namespace("episode-kill-policy");
    let recorder = Recorder::start(&namespace);
    let mut launch = Launch::start(&file, &namespace);

    let running = recorder.wait_for(Duration::from_secs(120), |seen| {
        last_goal_running(seen).filter(|s| (0.05..0.5).contains(&s.progress))
    });
    let Some(running) = running else {
        let _ = launch.wait_for(Duration::from_millis(500), |_| false);
        let policy_end = std::fs::read_to_string(&summary_path)
            .map_or("the policy is still running".to_owned(), |t| {
                format!("the policy ended first: {t}")
            });
        panic!(
            "no goal ran mid-motion within the wait ({policy_end})\n{}",
            launch.transcript()
        );
    };
    let pid = launch
        .pid_of("policy", Duration::from_secs(5))
        .expect("the launcher logged the policy's pid");
    // SAFETY: plain syscall on a pid the launcher reported for its child.
    assert_eq!(
        unsafe { libc::kill(pid, libc::SIGKILL) },
        0,
        "kill -9 {pid}"
    );
    let killed = Instant::now();
    println!(
        "killed the policy (pid {pid}) during goal {} at progress {:.3}",
        running.goal_id, running.progress
    );

    let aborted = recorder.wait_for(Duration::from_secs(5), |seen| {
        seen.statuses.iter().find_map(|(at, s)| {
            (s.goal_id == running.goal_id
                && MotionState::try_from(s.state) != Ok(MotionState::Running))
            .then_some((*at, *s))
        })
    });
    let _ = launch.wait_for(Duration::from_millis(200), |_| false);
    let transcript = launch.transcript();
    let (at, status) = aborted.unwrap_or_else(|| {
        panic!(
            "goal {} never ended after the policy was killed\n{transcript}",
            running.goal_id
        )
    });
    assert_eq!(
        (
            MotionState::try_from(status.state),
            MotionReason::try_from(status.reason)
        ),
        (Ok(MotionState::Aborted), Ok(MotionReason::GoalStreamLost)),
        "goal {} ended otherwise: {status:?}\n{transcript}",
        running.goal_id
    );
    let reaction = at.saturating_duration_since(killed);
    println!(
        "Aborted/GoalStreamLost {:.1} ms after the kill",
        reaction.as_secs_f64() * 1e3
    );
    assert!(
        reaction <= Duration::from_secs(1),
        "the brake came {:.3} s after the kill",
        reaction.as_secs_f64()
    );

    let at_rest = recorder.wait_for(Duration::from_secs(10), |seen| {
        seen.states.iter().find_map(|(t, s)| {
            (*t > at
                && norm(&s.linear_velocity) < REST_SPEED
                && norm(&s.angular_velocity) < REST_SPEED)
                .then_some(*t)
        })
    });
    assert!(
        at_rest.is_some(),
        "the gripper did not come to rest after the brake\n{transcript}"
    );

    launch.signal(libc::SIGINT);
    let exit = launch.finish(Duration::from_secs(20));
    let seen = recorder.finish();
    let transcript = launch.transcript();
    assert_within_limits(&seen, &transcript);
    // The killed policy makes the launcher report a failure; nothing else may have ended
    // before the SIGINT.
    assert_eq!(exit, Some(1), "launcher exit\n{transcript}");
    for line in launcher_lines(&launch) {
        if line.contains("SIGINT") {
            break;
        }
        let other_exit = line.contains("exited:") && !line.contains("node=policy");
        assert!(
            !line.contains("restarting") && !other_exit,
            "another node ended: {line}\n{transcript}"
        );
    }
    let policy_exit = policy_exit_line(&launch).unwrap_or_default();
    assert!(
        policy_exit.contains("killed by signal 9"),
        "policy exit: {policy_exit}"
    );
    // The killed policy never wrote a summary.
    assert!(!summary_path.exists());
}

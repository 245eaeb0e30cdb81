//! Cycle-cost benchmark of the generator, for `parta bench trajectory`.
//!
//! ```
//! let stats = parta_trajectory::bench::cycle_costs(2_000);
//! assert_eq!(stats.update.samples, 2_000);
//! ```

use std::time::Instant;

use crate::{CycleInput, Goal, GripperPose, MotionGenerator, Setpoint, TrajectoryConfig, Waypoint};

/// Distribution of the compute time of one call (ns).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CostStats {
    /// Calls measured.
    pub samples: usize,
    /// Median (ns).
    pub p50_ns: u64,
    /// 99th percentile (ns).
    pub p99_ns: u64,
    /// Largest (ns).
    pub max_ns: u64,
    /// Mean (ns).
    pub mean_ns: f64,
}

impl CostStats {
    fn from_samples(samples: &mut [u64]) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        samples.sort_unstable();
        let pick = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Self {
            samples: samples.len(),
            p50_ns: pick(0.5),
            p99_ns: pick(0.99),
            max_ns: samples[samples.len() - 1],
            mean_ns: samples.iter().sum::<u64>() as f64 / samples.len() as f64,
        }
    }
}

/// Costs measured by [`cycle_costs`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleCosts {
    /// [`MotionGenerator::update`], every cycle (sampling cycles and the cycles that plan the
    /// next segment).
    pub update: CostStats,
    /// Only the cycles in which `update` planned a new segment (a Ruckig calculation).
    pub update_with_plan: CostStats,
    /// [`MotionGenerator::set_goal`] (validation + first-segment plan), mostly preempting.
    pub set_goal: CostStats,
}

impl std::fmt::Display for CycleCosts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, s) in [
            ("update", &self.update),
            ("update (planning)", &self.update_with_plan),
            ("set_goal", &self.set_goal),
        ] {
            writeln!(
                f,
                "{name:>18}: n={:>7} p50={:>6} ns p99={:>6} ns max={:>7} ns mean={:>8.1} ns",
                s.samples, s.p50_ns, s.p99_ns, s.max_ns, s.mean_ns
            )?;
        }
        Ok(())
    }
}

/// Runs `n_cycles` cycles of the default config over a repeating scenario — 3-waypoint goals
/// with position, orientation and finger changes, every other one preempted by the next after
/// 400 cycles — and measures the wall-clock cost of each call. Allocates only before measuring.
pub fn cycle_costs(n_cycles: usize) -> CycleCosts {
    let config = TrajectoryConfig::default();
    let start = GripperPose {
        position: [0.3, 0.0, 0.5],
        orientation: [0.0, 0.0, 0.0, 1.0],
        fingers: [0.04, 0.04],
    };
    let Ok(mut generator) = MotionGenerator::new(config, &start) else {
        return CycleCosts::default();
    };
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let goals: [[Waypoint; 3]; 2] = [
        [
            Waypoint {
                position: [0.45, 0.1, 0.4],
                orientation: [s, 0.0, 0.0, s],
                fingers: [0.04, 0.04],
                ..Waypoint::default()
            },
            Waypoint {
                position: [0.5, 0.1, 0.35],
                orientation: [s, 0.0, 0.0, s],
                fingers: [0.01, 0.01],
                speed_scaling: 0.5,
                stop_on_contact: false,
            },
            Waypoint {
                position: [0.3, 0.1, 0.35],
                orientation: [0.0, 0.0, s, s],
                fingers: [0.01, 0.01],
                ..Waypoint::default()
            },
        ],
        [
            Waypoint {
                position: [0.2, -0.2, 0.6],
                orientation: [0.0, 0.0, 0.0, 1.0],
                fingers: [0.03, 0.03],
                ..Waypoint::default()
            },
            Waypoint {
                position: [0.25, -0.1, 0.55],
                orientation: [0.0, s, 0.0, s],
                fingers: [0.04, 0.04],
                ..Waypoint::default()
            },
            Waypoint {
                position: [0.3, 0.0, 0.5],
                orientation: [0.0, 0.0, 0.0, 1.0],
                fingers: [0.04, 0.04],
                ..Waypoint::default()
            },
        ],
    ];
    let dt = config.cycle_time;
    let mut update_ns = Vec::with_capacity(n_cycles);
    let mut plan_ns = Vec::with_capacity(n_cycles);
    let mut goal_ns = Vec::with_capacity(n_cycles / 100 + 2);
    let mut setpoint = Setpoint::default();
    let mut now = 0.0;
    let mut next_goal = 0usize;
    let mut since_goal = usize::MAX;
    let mut last_segment = (0u64, 0usize);
    for _ in 0..n_cycles {
        now += dt;
        // Odd goals are preempted after 400 cycles, even ones run to the end.
        let preempt = next_goal.is_multiple_of(2) && since_goal >= 400;
        if since_goal == usize::MAX || preempt || generator.progress().done() {
            let goal = Goal {
                id: next_goal as u64 + 1,
                stamp: now,
                deadline: now + 60.0,
                waypoints: &goals[next_goal % goals.len()],
            };
            let t0 = Instant::now();
            let accepted = generator.set_goal(&goal, now);
            goal_ns.push(t0.elapsed().as_nanos() as u64);
            if accepted.is_ok() {
                since_goal = 0;
            }
            next_goal += 1;
        }
        let input = CycleInput {
            now,
            contact: false,
        };
        let t0 = Instant::now();
        let progress = generator.update(&input, &mut setpoint);
        let ns = t0.elapsed().as_nanos() as u64;
        update_ns.push(ns);
        if (progress.goal_id, progress.segment) != last_segment && progress.segment > 0 {
            plan_ns.push(ns);
        }
        last_segment = (progress.goal_id, progress.segment);
        since_goal = since_goal.saturating_add(1);
    }
    CycleCosts {
        update: CostStats::from_samples(&mut update_ns),
        update_with_plan: CostStats::from_samples(&mut plan_ns),
        set_goal: CostStats::from_samples(&mut goal_ns),
    }
}

/// Result of [`run_process_bench`]: the node's own per-cycle measurements plus what a driver
/// on the other end of `robot/setpoint` saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProcessBench {
    /// Seconds measured.
    pub seconds: f64,
    /// Control rate the node ran at (Hz).
    pub control_rate_hz: f64,
    /// SCHED_FIFO priority requested for the node (0 = normal scheduler).
    pub realtime_priority: u8,
    /// The node's report: cycles, overruns, jitter (wake − due) and compute per tick.
    pub node: crate::node::NodeReport,
    /// Setpoints the driver received per second.
    pub received_rate_hz: f64,
    /// Publish-to-receive latency of `robot/setpoint` at the driver (ns).
    pub setpoint_hop: parta_runtime::LatencySummary,
    /// Goals that reached `Done` during the run.
    pub goals_done: u64,
}

impl std::fmt::Display for ProcessBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let us = |ns: u64| ns as f64 / 1e3;
        let n = &self.node;
        writeln!(
            f,
            "parta bench trajectory: {:.1} s at {:.0} Hz, {} (parta-trajectory process + fake \
             driver process)",
            self.seconds,
            self.control_rate_hz,
            if self.realtime_priority > 0 {
                format!("SCHED_FIFO {}", self.realtime_priority)
            } else {
                "normal scheduler".to_owned()
            }
        )?;
        writeln!(
            f,
            "{:>28} {:>10} {:>10} {:>10} {:>10}",
            "", "p50 µs", "p99 µs", "p99.9 µs", "max µs"
        )?;
        for (name, s) in [
            ("cycle compute", &n.compute),
            ("cycle jitter (wake - due)", &n.jitter),
            ("setpoint hop at driver", &self.setpoint_hop),
        ] {
            writeln!(
                f,
                "{name:>28} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
                us(s.p50_ns),
                us(s.p99_ns),
                us(s.p999_ns),
                us(s.max_ns)
            )?;
        }
        writeln!(
            f,
            "ticks={} setpoints={} catch-up updates={} overruns(>{}x period)={} received={:.1} Hz goals done={}",
            n.cycles,
            n.setpoints,
            n.catch_up_updates,
            crate::node::TrajectorySettings::default().max_late_cycles,
            n.deadline_misses,
            self.received_rate_hz,
            self.goals_done
        )
    }
}

/// Why [`run_process_bench`] failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The driver's ports or WaitSet could not be set up.
    #[error(transparent)]
    Runtime(#[from] parta_runtime::RuntimeError),
    /// The node failed.
    #[error(transparent)]
    Node(#[from] crate::node::NodeError),
    /// The driver could not publish a robot state.
    #[error("driver: robot/state not published: {0}")]
    Publish(String),
    /// The node never produced a setpoint.
    #[error("the node produced no setpoint within 5 s")]
    NoSetpoints,
    /// The node process could not be started or waited for.
    #[error("node process: {0}")]
    Spawn(String),
    /// The node's exit report is missing or malformed.
    #[error("node report: {0}")]
    Report(String),
}

/// Runs the real `parta-trajectory` binary at `exe` as a child process (its own iceoryx2 node
/// in a private namespace) against a fake driver in this process (`robot/state` from its own
/// 1 kHz WaitSet interval, integrating every setpoint; goals back and forth between two
/// 3-waypoint poses, each sent when the previous one is done) for `seconds`, then stops the
/// node with SIGTERM and reads the per-tick compute and jitter it measured from its exit
/// report (`PARTA_REPORT_FILE`). The numbers are of this machine under its current load.
pub fn run_process_bench(
    exe: &std::path::Path,
    seconds: f64,
    settings: &crate::node::TrajectorySettings,
) -> Result<ProcessBench, BenchError> {
    use parta_runtime::{CallbackProgression, Runtime, now_ns};
    use parta_schemas::topics::{
        MotionGoalTopic, MotionStatusTopic, RobotSetpointTopic, RobotStateTopic,
    };
    use parta_schemas::{MotionGoalHeader, MotionState as Wire, PlainHeader, Pose, RobotState};
    use std::time::Duration;

    let namespace = format!(
        "parta-bench/traj-{}-{}",
        std::process::id(),
        now_ns() % 1_000_000_007
    );
    let report_path = std::env::temp_dir().join(format!(
        "parta-bench-trajectory-{}.json",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&report_path);
    let settings_text =
        toml::to_string(settings).map_err(|e| BenchError::Report(format!("settings: {e}")))?;
    let mut child = std::process::Command::new(exe)
        .env(parta_schemas::names::NAMESPACE_ENV, &namespace)
        .env(parta_schemas::names::NODE_NAME_ENV, "trajectory")
        .env(parta_schemas::names::SETTINGS_ENV, settings_text)
        .env(parta_runtime::telemetry::REPORT_FILE_ENV, &report_path)
        .env("RUST_LOG", "warn")
        .spawn()
        .map_err(|e| BenchError::Spawn(format!("{}: {e}", exe.display())))?;
    let rt = Runtime::builder("bench-driver")
        .namespace(&namespace)
        .create()?;
    let mut states = rt.publisher::<RobotStateTopic>().create()?;
    let mut goals = rt.publisher::<MotionGoalTopic>().create()?;
    // Like a driver at its control rate: takes setpoints at its own tick (no wake-ups).
    let setpoints = rt.subscriber::<RobotSetpointTopic>().polling().create()?;
    let status = rt.subscriber::<MotionStatusTopic>().create()?;
    let mut robot = RobotState {
        pose: Pose {
            position: [0.3, 0.0, 0.5],
            orientation: [0.0, 0.0, 0.0, 1.0],
        },
        finger_positions: [0.04, 0.04],
        ..Default::default()
    };
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let wp = |p: [f64; 3], q: [f64; 4], f: f64| parta_schemas::Waypoint {
        pose: Pose {
            position: p,
            orientation: q,
        },
        finger_targets: [f; 2],
        speed_scale: 1.0,
        flags: 0,
        reserved: 0,
    };
    let plans = [
        [
            wp([0.45, 0.1, 0.4], [s, 0.0, 0.0, s], 0.04),
            wp([0.5, 0.1, 0.35], [s, 0.0, 0.0, s], 0.01),
            wp([0.3, 0.1, 0.35], [0.0, 0.0, s, s], 0.01),
        ],
        [
            wp([0.2, -0.2, 0.6], [0.0, 0.0, 0.0, 1.0], 0.03),
            wp([0.25, -0.1, 0.55], [0.0, s, 0.0, s], 0.04),
            wp([0.3, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0], 0.04),
        ],
    ];
    let events = parta_runtime::EventLoop::new()?;
    let tick = events.every(Duration::from_millis(1))?;
    let on_status = events.on_message(&status)?;
    let start = now_ns();
    let mut first_setpoint = None::<u64>;
    let mut received = 0u64;
    let mut goal_id = 0u64;
    let mut idle = true;
    let mut goals_done = 0u64;
    let mut next_goal_ns = 0u64;
    let mut failed = None;
    let end_ns = |first: u64| first + (seconds * 1e9) as u64;
    let result = events.run(None, |woken| {
        let now = now_ns();
        if woken.by(&tick) {
            robot.driver_time_ns = now;
            if let Err(e) = states.publish_copy(PlainHeader::default(), &[robot], now) {
                failed = Some(e.to_string());
                return CallbackProgression::Stop;
            }
        }
        if woken.by(&tick) {
            while let Ok(Some(sp)) = setpoints.receive() {
                if let Some(item) = sp.payload().first() {
                    robot.pose = item.pose;
                    robot.linear_velocity = item.linear_velocity;
                    robot.angular_velocity = item.angular_velocity;
                    robot.finger_positions = item.finger_positions;
                }
                if first_setpoint.is_none() {
                    first_setpoint = Some(now);
                    setpoints.reset_latency();
                }
                received += 1;
            }
        }
        if woken.by(&on_status) {
            while let Ok(Some(st)) = status.receive() {
                if let Some(item) = st.payload().first()
                    && item.goal_id == goal_id
                    && item.state != Wire::Running as u8
                {
                    let done = item.state == Wire::Done as u8;
                    goals_done += u64::from(done);
                    idle = true;
                    // After a refusal or an abort (a brake), give the node time to stop
                    // instead of flooding it with goals it must refuse while braking.
                    if !done {
                        next_goal_ns = now + 100_000_000;
                    }
                }
            }
        }
        if first_setpoint.is_some() && idle && now >= next_goal_ns {
            goal_id += 1;
            let header = MotionGoalHeader {
                goal_id,
                ..Default::default()
            };
            let plan = &plans[(goal_id % 2) as usize];
            if goals.publish_copy(header, plan, now).is_ok() {
                idle = false;
            }
        }
        match first_setpoint {
            Some(first) if now >= end_ns(first) => CallbackProgression::Stop,
            None if now > start + 5_000_000_000 => CallbackProgression::Stop,
            _ => CallbackProgression::Continue,
        }
    });
    let span = first_setpoint.map(|f| now_ns().saturating_sub(f));
    // SAFETY: signalling the child this function spawned and has not reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child
        .wait()
        .map_err(|e| BenchError::Spawn(format!("waiting for the node: {e}")))?;
    if !status.success() {
        return Err(BenchError::Report(format!("the node exited with {status}")));
    }
    let node: crate::node::NodeReport = std::fs::read_to_string(&report_path)
        .map_err(|e| BenchError::Report(format!("{}: {e}", report_path.display())))
        .and_then(|text| {
            serde_json::from_str(&text)
                .map_err(|e| BenchError::Report(format!("{}: {e}", report_path.display())))
        })?;
    let _ = std::fs::remove_file(&report_path);
    result?;
    if let Some(e) = failed {
        return Err(BenchError::Publish(e));
    }
    let Some(span) = span else {
        return Err(BenchError::NoSetpoints);
    };
    Ok(ProcessBench {
        seconds: span as f64 * 1e-9,
        control_rate_hz: settings
            .control_rate_hz(parta_schemas::GraphClock::Realtime)
            .map_err(crate::node::NodeError::from)?,
        realtime_priority: settings.realtime_priority,
        node,
        received_rate_hz: received as f64 / (span as f64 * 1e-9),
        setpoint_hop: setpoints.stats().hop,
        goals_done,
    })
}

//! A complete parta node, the shape every process of the graph has: typed settings checked
//! before anything starts, ports, and one loop over the node kit ([`parta_runtime::kit`]).
//! Copy it to start a node of your own.
//!
//! `hold` subscribes to `robot/state` and, for each newest state, publishes a `robot/setpoint`
//! that holds the measured pose (a stand-in for a controller's compute). Each frame, state
//! taken → setpoint sent, is timed against `deadline_ms`; a miss is reported on `health`.
//! Invalid states are dropped and counted on `health` by the kit; a failing send is logged
//! once per streak. SIGINT/SIGTERM end it cleanly.
//!
//! Beside a driver (the sim, say, in a graph namespace `parta/demo`):
//! ```sh
//! PARTA_NAMESPACE=parta/demo PARTA_SETTINGS='deadline_ms = 2' \
//!     cargo run --release -p parta-runtime --example minimal_node
//! ```
//! or as a `[[node]]` of a launch file (`executable = "target/release/examples/minimal_node"`).
//! `runtime/tests/example_node.rs` runs it.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use parta_runtime::kit::quantile_ms;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, FrameTimer, HealthReporter, NodeSettings,
    Runtime, RuntimeError, SendLatch,
};
use parta_schemas::topics::{RobotSetpointTopic, RobotStateTopic};
use parta_schemas::{PlainHeader, RobotSetpoint, Topic};
use tracing::info;

/// Settings (`[node.settings]` of a launch file). `deny_unknown_fields`: a misspelled key is
/// an error, not a silent default.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoldSettings {
    /// Deadline from taking a state to publishing its setpoint, ms. Default 1.
    pub deadline_ms: f64,
    /// Period of the info summary and the `health` heartbeat, s. Default 5.
    pub report_every_s: f64,
}

impl Default for HoldSettings {
    fn default() -> Self {
        Self {
            deadline_ms: 1.0,
            report_every_s: 5.0,
        }
    }
}

impl NodeSettings for HoldSettings {
    fn check(&self) -> Result<(), String> {
        for (key, value) in [
            ("deadline_ms", self.deadline_ms),
            ("report_every_s", self.report_every_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!("{key} = {value} must be finite and > 0"));
            }
        }
        Ok(())
    }
}

/// What a run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HoldReport {
    /// States taken (the newest of each wake).
    pub states: u64,
    /// Setpoints published.
    pub setpoints: u64,
    /// States dropped as invalid.
    pub invalid: u64,
    /// Frames over the deadline.
    pub deadline_misses: u64,
    /// Setpoints that could not be sent.
    pub send_failures: u64,
}

/// Runs the node until SIGINT/SIGTERM or until `stop` is set.
pub fn run(
    rt: &Runtime,
    settings: &HoldSettings,
    stop: Option<&AtomicBool>,
) -> Result<HoldReport, RuntimeError> {
    // Ports first, then the loop: a subscriber on robot/state means the node is ready.
    let states = rt.subscriber::<RobotStateTopic>().newest_only().create()?;
    let mut setpoints = rt.publisher::<RobotSetpointTopic>().create()?;
    let mut monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let deadline = Duration::from_secs_f64(settings.deadline_ms * 1e-3);
    let mut frames = FrameTimer::new(RobotSetpointTopic::NAME, deadline);
    let mut sends = SendLatch::default();
    let mut report = HoldReport::default();

    let events = EventLoop::new()?;
    let on_state = events.on_message(&states)?;
    let on_report = events.every(Duration::from_secs_f64(settings.report_every_s))?;
    info!(clock = rt.clock().as_str(), "hold: waiting for robot/state");
    let stopped = events.run(stop, |woken| {
        if woken.by(&on_state)
            && let Some(state) = states.newest_valid(&mut monitor)
        {
            let started = Instant::now();
            report.states += 1;
            let origin = state.header().message.origin_stamp_ns;
            let measured = state.payload()[0];
            // Release the publisher's memory before computing: it has few samples to lend.
            drop(state);
            let hold = RobotSetpoint {
                pose: measured.pose,
                finger_positions: measured.finger_positions,
                ..RobotSetpoint::default()
            };
            match setpoints.publish_copy(PlainHeader::default(), &[hold], origin) {
                Ok(_) => {
                    report.setpoints += 1;
                    sends.sent();
                }
                Err(e) => sends.failed(RobotSetpointTopic::NAME, report.states, &e),
            }
            frames.finish(started, &mut monitor);
        }
        if woken.by(&on_report) {
            info!(
                states = report.states,
                setpoints = report.setpoints,
                p50_ms = quantile_ms(frames.interval(), 0.5),
                max_ms = quantile_ms(frames.interval(), 1.0),
                "hold summary"
            );
            frames.next_interval();
            monitor.heartbeat();
        }
        CallbackProgression::Continue
    })?;
    report.invalid = states.stats().invalid;
    report.deadline_misses = frames.misses();
    report.send_failures = sends.failures();
    info!(stopped = stopped.as_str(), ?report, "hold stopping");
    Ok(report)
}

fn main() -> ExitCode {
    parta_runtime::node_main("hold", |rt, settings: HoldSettings| {
        let report = run(rt, &settings, None)?;
        println!("{report:?}");
        Ok::<_, RuntimeError>(ExitCode::SUCCESS)
    })
}

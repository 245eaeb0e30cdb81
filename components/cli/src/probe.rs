//! The runtime test graph's nodes: a source of 800×800 depth-sized frames and a sink that
//! validates every pixel and reports latency. They exercise launch, pub/sub, deadlines and
//! restarts before any manipulation component exists (`launch/runtime-test.toml`).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::Subcommand;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, HealthReporter, Runtime, now_ns,
};
use parta_schemas::Topic;
use parta_schemas::topics::DepthTopic;
use parta_schemas::{DepthFrameHeader, Intrinsics, Pose};
use serde::Deserialize;
use tracing::{info, warn};

/// Which probe node to run.
#[derive(Subcommand)]
pub enum ProbeNode {
    /// Publishes synthetic depth frames on camera/depth at a fixed rate.
    Source,
    /// Receives camera/depth, checks every pixel, prints latency per report interval.
    Sink,
}

/// Settings of `probe source` (launch file `[node.settings]`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SourceSettings {
    /// Frames per second.
    pub rate_hz: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Default for SourceSettings {
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            width: 800,
            height: 800,
        }
    }
}

/// Settings of `probe sink`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SinkSettings {
    /// Seconds between latency reports.
    pub report_every_s: f64,
    /// A frame must arrive within this many ms of the previous one.
    pub deadline_ms: u64,
    /// Exit (status 0) after this many valid frames; 0 = run until stopped.
    pub frames: u64,
}

impl Default for SinkSettings {
    fn default() -> Self {
        Self {
            report_every_s: 1.0,
            deadline_ms: 200,
            frames: 0,
        }
    }
}

/// The depth every pixel of frame `sequence` carries, so the sink can check content end to end.
pub fn probe_depth(sequence: u64, pixel: usize) -> f32 {
    1.0 + (sequence % 1000) as f32 * 1e-3 + (pixel % 7) as f32 * 1e-4
}

/// Runs the probe node `node` until SIGINT/SIGTERM (the sink also after `frames` frames).
pub fn run(node: ProbeNode) -> anyhow::Result<ExitCode> {
    match node {
        ProbeNode::Source => source(),
        ProbeNode::Sink => sink(),
    }
}

fn source() -> anyhow::Result<ExitCode> {
    let _telemetry = parta_runtime::telemetry::init("probe-source");
    let rt = Runtime::builder("probe-source").create()?;
    let settings: SourceSettings = rt.settings()?;
    anyhow::ensure!(
        settings.rate_hz > 0.0 && settings.rate_hz.is_finite(),
        "settings.rate_hz must be > 0, got {}",
        settings.rate_hz
    );
    let pixels = settings.width as usize * settings.height as usize;
    let mut publisher = rt.publisher::<DepthTopic>().max_len(pixels).create()?;
    let events = EventLoop::new()?;
    let tick = events.every(Duration::from_secs_f64(1.0 / settings.rate_hz))?;
    let header = DepthFrameHeader {
        width: settings.width,
        height: settings.height,
        intrinsics: Intrinsics {
            fx: settings.width as f64,
            fy: settings.width as f64,
            cx: settings.width as f64 / 2.0,
            cy: settings.height as f64 / 2.0,
        },
        world_from_camera: Pose::IDENTITY,
        ..Default::default()
    };
    info!(
        rate_hz = settings.rate_hz,
        width = settings.width,
        height = settings.height,
        "publishing {}",
        rt.service_name(DepthTopic::NAME)
    );
    let mut failure = None;
    let stopped = events.run(None, |woken| {
        if woken.by(&tick) {
            let exposure = now_ns();
            let sequence = publisher.next_sequence();
            let sent = publisher.loan_uninit(pixels).and_then(|mut sample| {
                *sample.user_header_mut() = header;
                let sample = sample.write_from_fn(|i| probe_depth(sequence, i));
                publisher.send(sample, exposure)
            });
            if let Err(e) = sent {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    })?;
    if let Some(e) = failure {
        return Err(e).context("publishing a frame");
    }
    info!("stopping: {}", stopped.as_str());
    Ok(ExitCode::SUCCESS)
}

fn sink() -> anyhow::Result<ExitCode> {
    let _telemetry = parta_runtime::telemetry::init("probe-sink");
    let rt = Runtime::builder("probe-sink").create()?;
    let settings: SinkSettings = rt.settings()?;
    let subscriber = rt.subscriber::<DepthTopic>().create()?;
    let mut monitor = DeadlineMonitor::new(Some(HealthReporter::new(&rt)?));
    let events = EventLoop::new()?;
    let deadline = Duration::from_millis(settings.deadline_ms.max(1));
    let frames = events.on_message_within(&subscriber, deadline)?;
    let report = events.every(Duration::from_secs_f64(settings.report_every_s.max(0.05)))?;
    let mut valid_frames = 0u64;
    let mut corrupt_frames = 0u64;
    let stopped = events.run(None, |woken| {
        if woken.by(&frames) {
            while let Some(frame) = subscriber.next_valid(&mut monitor) {
                let sequence = frame.header().message.sequence;
                let intact = frame
                    .payload()
                    .iter()
                    .enumerate()
                    .all(|(i, &d)| d == probe_depth(sequence, i));
                if intact {
                    valid_frames += 1;
                } else {
                    corrupt_frames += 1;
                    warn!(
                        sequence,
                        "frame content does not match what the source wrote"
                    );
                }
            }
            if settings.frames > 0 && valid_frames >= settings.frames {
                return CallbackProgression::Stop;
            }
        } else if woken.missed(&frames) {
            monitor.missed(DepthTopic::NAME, deadline);
        }
        if woken.by(&report) {
            let stats = subscriber.stats();
            println!(
                "camera/depth: frames={valid_frames} corrupt={corrupt_frames} lost={} invalid={} deadline_misses={} | hop {} | end-to-end {}",
                stats.lost,
                stats.invalid,
                monitor.misses(),
                stats.hop,
                stats.end_to_end
            );
            subscriber.reset_latency();
            monitor.heartbeat();
        }
        CallbackProgression::Continue
    })?;
    let stats = subscriber.stats();
    println!(
        "probe-sink summary: frames={valid_frames} corrupt={corrupt_frames} lost={} invalid={} deadline_misses={}",
        stats.lost,
        stats.invalid,
        monitor.misses()
    );
    info!("stopping: {}", stopped.as_str());
    Ok(if corrupt_frames == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

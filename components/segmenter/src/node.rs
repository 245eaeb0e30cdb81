//! The `parta-segmenter` process: `perception/cloud` in, `perception/parts` out.
//!
//! ## Loop
//! One thread, one WaitSet: the cloud subscriber's listener, and an interval of
//! [`SegmenterSettings::report_every_s`] for the info summary and the `health` heartbeat. On a
//! cloud notification the node takes the **newest** cloud (`receive_latest`): clouds that queued
//! while the model ran are skipped and counted, never worked off late. It copies positions and
//! normals (and labels in oracle mode) out of shared memory, releases the sample, runs
//! [`Perception::segment`] (or [`Perception::segment_with_labels`] with `oracle = true`), and
//! publishes the parts message: origin stamp, `cloud_sequence` (the cloud message's sequence) and
//! `driver_time_ns` carried from the cloud, the `oracle` flag, at most `MAX_PARTS` parts with
//! their poses, and one [`PointPart`](parta_schemas::PointPart) per cloud point.
//!
//! ## Faults
//! Clouds failing schema validation (NaN, empty, length mismatch) are dropped by the runtime and
//! counted on `health`; clouds the model refuses (`InvalidInput`), clouds over `max_points`, and
//! label-less clouds in oracle mode are dropped with an error log and counted the same way. A
//! frame whose handling (take → publish) exceeds `deadline_ms` is a deadline miss on `health`.
//! The loop goes on in every case; SIGINT/SIGTERM end it cleanly.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use parta_model::infer::{CloudView, Perception, PerceptionConfig, Segmentation};
use parta_model::setup::{PerceptionStart, SetupError, guarded};
use parta_model::wire;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, FrameCounts, FrameTimer, HealthReporter,
    Publisher, Runtime, RuntimeError, SendLatch, Subscriber,
};
use parta_schemas::Topic;
use parta_schemas::topics::{CloudTopic, PartsTopic};
use serde::{Deserialize, Serialize};
use tracing::{debug, error, info, warn};

/// Default of [`SegmenterSettings::max_points`].
pub const DEFAULT_MAX_POINTS: usize = parta_model::setup::DEFAULT_MAX_POINTS;

/// Settings of the `parta-segmenter` node (launch file `[node.settings]`, TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmenterSettings {
    /// Weights file written by `parta train` (its `.json` sidecar beside it). Required. A
    /// relative path is resolved against the working directory (see [`parta_model::setup::resolve_path`]).
    pub weights: Option<PathBuf>,
    /// Segment from the cloud's sim labels instead of predicting instances. Default false.
    pub oracle: bool,
    /// Clustering and pose-fit settings. Default [`PerceptionConfig::default`].
    pub perception: PerceptionConfig,
    /// Per-frame deadline from taking a cloud to publishing its parts, ms. Default 150.
    pub deadline_ms: f64,
    /// Period of the info summary and the `health` heartbeat, s. Default 5.
    pub report_every_s: f64,
    /// Largest cloud accepted, points (sizes the shared memory of `perception/parts`).
    /// Default 8192.
    pub max_points: usize,
}

impl Default for SegmenterSettings {
    fn default() -> Self {
        Self {
            weights: None,
            oracle: false,
            perception: PerceptionConfig::default(),
            deadline_ms: 150.0,
            report_every_s: 5.0,
            max_points: DEFAULT_MAX_POINTS,
        }
    }
}

impl parta_runtime::NodeSettings for SegmenterSettings {
    fn check(&self) -> Result<(), String> {
        parta_model::setup::check_perception_node(
            self.weights.as_deref(),
            &self.perception,
            (self.report_every_s, self.deadline_ms, self.max_points),
        )
        .map_err(|e| e.to_string())
    }
}

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Node, service or port setup failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// Weights or settings are unusable.
    #[error(transparent)]
    Setup(#[from] SetupError),
}

/// What one run of the node did; returned when it stops (and written to `$PARTA_REPORT_FILE`
/// by the binary).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct NodeReport {
    /// Whether the node ran as the oracle.
    pub oracle: bool,
    /// Clouds taken for processing.
    pub clouds: u64,
    /// Parts messages published.
    pub published: u64,
    /// Clouds the model refused or failed on, or over `max_points`.
    pub dropped: u64,
    /// Clouds without labels refused in oracle mode.
    pub unlabelled: u64,
    /// Clouds invalid, skipped or lost; frames over `deadline_ms`; parts messages not
    /// published; per-frame time from taking the cloud to publishing.
    #[serde(flatten)]
    pub counts: FrameCounts,
}

impl std::fmt::Display for NodeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "oracle={} clouds={} published={} dropped={} unlabelled={} {}",
            self.oracle, self.clouds, self.published, self.dropped, self.unlabelled, self.counts
        )
    }
}

struct Core {
    perception: Perception,
    oracle: bool,
    max_points: usize,
    parts: Publisher<PartsTopic>,
    monitor: DeadlineMonitor,
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    labels: Vec<u16>,
    frames: FrameTimer,
    sends: SendLatch,
    report: NodeReport,
}

impl Core {
    fn drop_cloud(&mut self, sequence: u64, reason: &dyn std::fmt::Display) {
        self.report.dropped += 1;
        error!(
            topic = CloudTopic::NAME,
            sequence,
            oracle = self.oracle,
            "dropping cloud: {reason}"
        );
        self.monitor.invalid_message(CloudTopic::NAME, reason);
    }

    fn on_cloud(&mut self, clouds: &Subscriber<CloudTopic>) {
        let Some(cloud) = clouds.newest_valid(&mut self.monitor) else {
            return;
        };
        let start = Instant::now();
        self.report.clouds += 1;
        let header = *cloud.header();
        let (sequence, origin) = (header.message.sequence, header.message.origin_stamp_ns);
        let points = cloud.payload();
        if points.len() > self.max_points {
            drop(cloud);
            let reason = format!("{} points exceed max_points", self.max_points);
            self.drop_cloud(sequence, &reason);
            return;
        }
        if self.oracle && header.has_labels == 0 {
            drop(cloud);
            self.report.unlabelled += 1;
            error!(
                topic = CloudTopic::NAME,
                sequence,
                oracle = true,
                "oracle: dropping cloud without labels (has_labels = 0)"
            );
            self.monitor
                .invalid_message(CloudTopic::NAME, &"oracle mode needs labelled clouds");
            return;
        }
        self.positions.clear();
        self.normals.clear();
        self.labels.clear();
        self.positions.extend(points.iter().map(|p| p.position));
        self.normals.extend(points.iter().map(|p| p.normal));
        if self.oracle {
            self.labels.extend(points.iter().map(|p| p.label));
        }
        // Release the sensor's memory before the long part: it has few samples to lend.
        drop(cloud);

        let view = CloudView {
            positions: &self.positions,
            normals: &self.normals,
            camera: header.world_from_camera.position.map(|v| v as f32),
        };
        let perception = &self.perception;
        let labels = &self.labels;
        let result = if self.oracle {
            guarded(|| perception.segment_with_labels(view, labels))
        } else {
            guarded(|| perception.segment(view))
        };
        let model_ns = start.elapsed().as_nanos() as u64;
        let seg = match result {
            Ok(seg) => seg,
            Err(e) => {
                self.drop_cloud(sequence, &e);
                return;
            }
        };
        self.publish(&seg, &header, origin);
        let elapsed = self.frames.finish(start, &mut self.monitor);
        debug!(
            sequence,
            points = self.positions.len(),
            parts = seg.parts.len(),
            oracle = self.oracle,
            model_ms = model_ns as f64 * 1e-6,
            compute_ms = elapsed.as_secs_f64() * 1e3,
            "parts"
        );
    }

    fn publish(&mut self, seg: &Segmentation, cloud: &parta_schemas::CloudHeader, origin: u64) {
        let header = wire::parts_header(
            seg,
            cloud.message.sequence,
            cloud.driver_time_ns,
            self.oracle,
        );
        let n = self.positions.len();
        let parts = &mut self.parts;
        let sent = parts.loan_uninit(n).and_then(|mut sample| {
            *sample.user_header_mut() = header;
            let sample = sample.write_from_fn(|i| wire::point_part(seg, i));
            // Subscribers would drop an invalid message anyway; catching it here names the
            // producer (a model returning NaN poses, say) instead of blaming the wire.
            match PartsTopic::validate(sample.user_header(), sample.payload()) {
                Ok(()) => parts.send(sample, origin).map(Ok),
                Err(e) => Ok(Err(e)),
            }
        });
        match sent {
            Ok(Err(invalid)) => {
                let sequence = cloud.message.sequence;
                self.drop_cloud(
                    sequence,
                    &format_args!("model output is invalid: {invalid}"),
                );
            }
            Ok(Ok(_)) => {
                self.report.published += 1;
                self.sends.sent();
            }
            Err(e) => self
                .sends
                .failed(PartsTopic::NAME, cloud.message.sequence, &e),
        }
    }

    fn update_counters(&mut self, clouds: &Subscriber<CloudTopic>) {
        self.report
            .counts
            .update(&clouds.stats(), &[], &self.frames, &self.sends);
    }

    fn summary(&mut self, clouds: &Subscriber<CloudTopic>) {
        self.update_counters(clouds);
        let r = &self.report;
        r.counts.end_interval(
            if r.oracle {
                "segmenter summary (ORACLE)"
            } else {
                "segmenter summary"
            },
            &format_args!(
                "oracle={} clouds={} published={} dropped={} unlabelled={}",
                r.oracle, r.clouds, r.published, r.dropped, r.unlabelled
            ),
            clouds,
            &mut self.frames,
            &mut self.monitor,
        );
    }
}

/// Runs the node until SIGINT/SIGTERM (or until `stop` is set; it is checked on every wake-up,
/// at least every `report_every_s`), then returns what it did.
pub fn run(
    rt: &Runtime,
    settings: &SegmenterSettings,
    stop: Option<&AtomicBool>,
) -> Result<NodeReport, NodeError> {
    let PerceptionStart {
        perception,
        weights,
        report_every,
        deadline,
    } = parta_model::setup::start_perception_node(
        settings.weights.as_deref(),
        &settings.perception,
        (
            settings.report_every_s,
            settings.deadline_ms,
            settings.max_points,
        ),
    )?;
    let clouds = rt.subscriber::<CloudTopic>().newest_only().create()?;
    let parts = rt
        .publisher::<PartsTopic>()
        .max_len(settings.max_points)
        .create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let events = EventLoop::new()?;
    let on_cloud = events.on_message(&clouds)?;
    let on_report = events.every(report_every)?;
    let on_late_check = events.every(parta_runtime::LATE_SUBSCRIBER_CHECK)?;
    let mut core = Core {
        perception,
        oracle: settings.oracle,
        max_points: settings.max_points,
        parts,
        monitor,
        positions: Vec::with_capacity(settings.max_points),
        normals: Vec::with_capacity(settings.max_points),
        labels: Vec::with_capacity(settings.max_points),
        frames: FrameTimer::new(PartsTopic::NAME, deadline),
        sends: SendLatch::default(),
        report: NodeReport {
            oracle: settings.oracle,
            ..NodeReport::default()
        },
    };
    if settings.oracle {
        warn!(
            weights = %weights.display(),
            "segmenter running as the ORACLE: instances come from sim labels"
        );
    }
    info!(
        weights = %weights.display(),
        oracle = settings.oracle,
        deadline_ms = settings.deadline_ms,
        namespace = rt.namespace(),
        "segmenter: waiting for {}",
        rt.service_name(CloudTopic::NAME)
    );
    let stopped = events.run(stop, |woken| {
        if woken.by(&on_cloud) {
            core.on_cloud(&clouds);
        }
        if woken.by(&on_report) {
            core.summary(&clouds);
        }
        if woken.by(&on_late_check) {
            // A downstream node (re)started since gets the last result: in lockstep the
            // frozen scene yields one, and nothing else would reach it.
            core.parts.serve_late_subscribers();
        }
        CallbackProgression::Continue
    })?;
    core.update_counters(&clouds);
    info!(
        stopped = stopped.as_str(),
        "segmenter stopping: {}", core.report
    );
    Ok(core.report)
}

//! The `parta-sensor` process: `camera/depth` (+ `camera/labels`) in, `perception/cloud` out.
//!
//! ## Loop
//! One thread, one WaitSet. The `camera/depth` subscriber's listener is attached as a
//! notification; an interval of [`SensorSettings::report_every_s`] logs a summary, sends a
//! heartbeat on `health` and checks the stop flag. On a depth notification the node:
//! 1. takes the **newest** depth frame (`receive_latest`): older queued frames are skipped,
//!    never processed late;
//! 2. drains `camera/labels` into a ring of the last [`LABEL_RING`] label frames, held in place
//!    in shared memory (no copy). The driver contract publishes a frame's labels *before* its
//!    depth, so by the time the depth frame is read its labels are queued; draining after taking
//!    the depth frame (not before) is what makes that hold;
//! 3. pairs the depth frame with the label frame of the same `sequence` and `origin_stamp_ns`
//!    (both must match: a restarted label publisher restarts its sequence), if one arrived;
//! 4. runs [`Sensor::process`] and publishes the cloud: `CloudHeader { frame_sequence,
//!    point_count, has_labels, world_from_camera, driver_time_ns }`, origin stamp = the depth frame's.
//!
//! A frame the sensor refuses ([`FrameError`](crate::FrameError): bad intrinsics, all NaN,
//! nothing in the workspace, label size mismatch, ...) is dropped with an error log saying why
//! and counted by [`DeadlineMonitor::invalid_message`] (→ `health`); messages that fail schema
//! validation are counted the same way. The loop goes on in both cases. SIGINT/SIGTERM end the
//! WaitSet and so the process, cleanly.
//!
//! Per frame the node logs the compute time at debug level; every `report_every_s` it logs
//! frames, clouds, dropped and skipped frames and the compute-time percentiles at info level.

use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, FrameCounts, FrameTimer, HealthReporter,
    Publisher, Received, Runtime, RuntimeError, SendLatch, Subscriber,
};
use parta_schemas::topics::{CloudTopic, DepthTopic, LabelTopic};
use parta_schemas::{CloudHeader, CloudPoint, Topic};
use serde::{Deserialize, Serialize};
use tracing::{debug, error, info};

use crate::{ConfigError, LabelImage, Sensor, SensorConfig};

/// Label frames kept while waiting for their depth frames.
pub const LABEL_RING: usize = 2;

/// Settings of the `parta-sensor` node (launch file `[node.settings]`, TOML). Every key is
/// optional; the pipeline keys and defaults are those of [`SensorConfig`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSettings {
    /// Points per cloud (see [`SensorConfig::points`]). Default 2048.
    pub points: usize,
    /// Voxel edge, m (see [`SensorConfig::voxel_size_m`]). Default 0.005.
    pub voxel_size_m: f32,
    /// Workspace box lower corner, m, world frame. Default `[-1.5, -1.5, 0.005]`.
    pub workspace_min_m: [f32; 3],
    /// Workspace box upper corner, m, world frame. Default `[1.5, 1.5, 2.5]`.
    pub workspace_max_m: [f32; 3],
    /// Nearest depth kept, m. Default 0.05.
    pub min_depth_m: f32,
    /// Farthest depth kept, m. Default 5.0.
    pub max_depth_m: f32,
    /// Neighbour distance for normals, pixels. Default 2.
    pub normal_step_px: u32,
    /// Steepest surface still one surface for normals, degrees. Default 85.
    pub max_incidence_deg: f32,
    /// Period of the info summary and the `health` heartbeat, s. Default 5.
    pub report_every_s: f64,
}

impl Default for SensorSettings {
    fn default() -> Self {
        let c = SensorConfig::default();
        Self {
            points: c.points,
            voxel_size_m: c.voxel_size_m,
            workspace_min_m: c.workspace_min_m,
            workspace_max_m: c.workspace_max_m,
            min_depth_m: c.min_depth_m,
            max_depth_m: c.max_depth_m,
            normal_step_px: c.normal_step_px,
            max_incidence_deg: c.max_incidence_deg,
            report_every_s: 5.0,
        }
    }
}

impl SensorSettings {
    /// The pipeline config these settings describe (not yet validated: [`Sensor::new`] does).
    pub fn sensor_config(&self) -> SensorConfig {
        SensorConfig {
            points: self.points,
            voxel_size_m: self.voxel_size_m,
            workspace_min_m: self.workspace_min_m,
            workspace_max_m: self.workspace_max_m,
            min_depth_m: self.min_depth_m,
            max_depth_m: self.max_depth_m,
            normal_step_px: self.normal_step_px,
            max_incidence_deg: self.max_incidence_deg,
        }
    }
}

impl parta_runtime::NodeSettings for SensorSettings {
    fn check(&self) -> Result<(), String> {
        if !(self.report_every_s.is_finite() && self.report_every_s > 0.0) {
            return Err(NodeError::ReportPeriod(self.report_every_s).to_string());
        }
        self.sensor_config().validate().map_err(|e| e.to_string())
    }
}

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Node, service or port setup failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The pipeline settings are invalid.
    #[error("settings: {0}")]
    Config(#[from] ConfigError),
    /// `report_every_s` is not finite and > 0.
    #[error("settings.report_every_s = {0} must be finite and > 0")]
    ReportPeriod(f64),
}

/// What one run of the node did; returned when it stops.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NodeReport {
    /// Depth frames taken for processing.
    pub frames: u64,
    /// Clouds published.
    pub clouds: u64,
    /// Of those, clouds with labels.
    pub labelled_clouds: u64,
    /// Frames the sensor refused (see [`FrameError`](crate::FrameError)).
    pub dropped: u64,
    /// Depth and label messages invalid or lost, depth frames skipped, clouds not published,
    /// and `Sensor::process` time per frame (no deadline).
    pub counts: FrameCounts,
}

impl std::fmt::Display for NodeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frames={} clouds={} labelled={} dropped={} {}",
            self.frames, self.clouds, self.labelled_clouds, self.dropped, self.counts
        )
    }
}

/// Everything the callbacks mutate. Subscribers live outside (the WaitSet borrows them).
struct Core {
    sensor: Sensor,
    clouds: Publisher<CloudTopic>,
    monitor: DeadlineMonitor,
    labels: VecDeque<Received<LabelTopic>>,
    cloud: Vec<CloudPoint>,
    compute: FrameTimer,
    sends: SendLatch,
    report: NodeReport,
}

impl Core {
    fn on_depth(&mut self, depth: &Subscriber<DepthTopic>, labels: &Subscriber<LabelTopic>) {
        let Some(frame) = depth.newest_valid(&mut self.monitor) else {
            return;
        };
        self.drain_labels(labels);
        self.report.frames += 1;
        let header = *frame.header();
        let (sequence, origin) = (header.message.sequence, header.message.origin_stamp_ns);
        let label_frame = self.labels.iter().find(|l| {
            let m = l.header().message;
            m.sequence == sequence && m.origin_stamp_ns == origin
        });
        let label_image = label_frame.map(|l| LabelImage::new(l.header(), l.payload()));

        let start = Instant::now();
        let result = self
            .sensor
            .process(&header, frame.payload(), label_image, &mut self.cloud);
        let compute = start.elapsed();
        drop(frame);
        // Label frames of this or older sequences have no depth frame left to meet.
        self.labels
            .retain(|l| l.header().message.sequence > sequence);
        let info = match result {
            Ok(info) => info,
            Err(e) => {
                self.report.dropped += 1;
                error!(sequence, "dropping depth frame: {e}");
                self.monitor.invalid_message(DepthTopic::NAME, &e);
                return;
            }
        };
        self.compute.record(compute, &mut self.monitor);
        debug!(
            sequence,
            compute_us = compute.as_secs_f64() * 1e6,
            deproject_us = info.deproject_ns as f64 * 1e-3,
            voxel_us = info.voxel_ns as f64 * 1e-3,
            sample_us = info.sample_ns as f64 * 1e-3,
            valid = info.valid_pixels,
            in_workspace = info.in_workspace,
            voxels = info.voxels,
            points = info.points,
            labels = info.has_labels,
            "cloud"
        );

        let cloud_header = CloudHeader {
            frame_sequence: sequence,
            point_count: info.points as u32,
            has_labels: info.has_labels as u32,
            world_from_camera: header.world_from_camera,
            driver_time_ns: header.sim_time_ns,
            ..CloudHeader::default()
        };
        let clouds = &mut self.clouds;
        let sent = clouds.loan_uninit(self.cloud.len()).and_then(|mut sample| {
            *sample.user_header_mut() = cloud_header;
            let sample = sample.write_from_slice(&self.cloud);
            clouds.send(sample, origin)
        });
        match sent {
            Ok(_) => {
                self.report.clouds += 1;
                self.report.labelled_clouds += info.has_labels as u64;
                self.sends.sent();
            }
            Err(e) => self.sends.failed(CloudTopic::NAME, sequence, &e),
        }
    }

    /// Moves every queued label frame into the ring, dropping the oldest when full.
    fn drain_labels(&mut self, labels: &Subscriber<LabelTopic>) {
        while let Some(frame) = labels.next_valid(&mut self.monitor) {
            if self.labels.len() == LABEL_RING {
                self.labels.pop_front();
            }
            self.labels.push_back(frame);
        }
    }

    fn summary(&mut self, depth: &Subscriber<DepthTopic>, labels: &Subscriber<LabelTopic>) {
        self.update_counters(depth, labels);
        let r = &self.report;
        r.counts.end_interval(
            "sensor summary",
            &format_args!(
                "frames={} clouds={} dropped={}",
                r.frames, r.clouds, r.dropped
            ),
            depth,
            &mut self.compute,
            &mut self.monitor,
        );
    }

    fn update_counters(&mut self, depth: &Subscriber<DepthTopic>, labels: &Subscriber<LabelTopic>) {
        self.report.counts.update(
            &depth.stats(),
            &[labels.stats()],
            &self.compute,
            &self.sends,
        );
    }
}

/// Runs the node until SIGINT/SIGTERM (or until `stop` is set; it is checked on every wake-up,
/// at least every `report_every_s`), then returns what it did.
pub fn run(
    rt: &Runtime,
    settings: &SensorSettings,
    stop: Option<&AtomicBool>,
) -> Result<NodeReport, NodeError> {
    if !(settings.report_every_s.is_finite() && settings.report_every_s > 0.0) {
        return Err(NodeError::ReportPeriod(settings.report_every_s));
    }
    let config = settings.sensor_config();
    let sensor = Sensor::new(config)?;
    let depth = rt.subscriber::<DepthTopic>().newest_only().create()?;
    let labels = rt.subscriber::<LabelTopic>().newest_only().create()?;
    let clouds = rt
        .publisher::<CloudTopic>()
        .max_len(config.points)
        .create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let events = EventLoop::new()?;
    let on_depth = events.on_message(&depth)?;
    let on_report = events.every(Duration::from_secs_f64(settings.report_every_s))?;
    let on_late_check = events.every(parta_runtime::LATE_SUBSCRIBER_CHECK)?;
    let mut core = Core {
        sensor,
        clouds,
        monitor,
        labels: VecDeque::with_capacity(LABEL_RING),
        cloud: Vec::with_capacity(config.points),
        compute: FrameTimer::without_deadline(CloudTopic::NAME),
        sends: SendLatch::default(),
        report: NodeReport::default(),
    };
    info!(
        points = config.points,
        voxel_size_m = config.voxel_size_m,
        namespace = rt.namespace(),
        "sensor: waiting for {}",
        rt.service_name(DepthTopic::NAME)
    );
    let stopped = events.run(stop, |woken| {
        if woken.by(&on_depth) {
            core.on_depth(&depth, &labels);
        }
        if woken.by(&on_report) {
            core.summary(&depth, &labels);
        }
        if woken.by(&on_late_check) {
            // A downstream node (re)started since gets the last result: in lockstep the
            // frozen scene yields one, and nothing else would reach it.
            core.clouds.serve_late_subscribers();
        }
        CallbackProgression::Continue
    })?;
    core.update_counters(&depth, &labels);
    info!(
        stopped = stopped.as_str(),
        "sensor stopping: {}", core.report
    );
    Ok(core.report)
}

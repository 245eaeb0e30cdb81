//! The `parta-affordance` process: `perception/cloud` + `perception/parts` in,
//! `perception/affordance` out.
//!
//! ## Loop
//! One thread, one WaitSet with both subscribers' listeners and a report interval.
//! - A cloud notification copies every queued cloud's positions and normals (what the model
//!   reads, as separate arrays) into a ring of the last [`CLOUD_RING`] clouds, and releases the
//!   shared-memory sample at once. Copying is no extra cost — the model needs the arrays split
//!   out anyway — and it decouples the ring's depth from the sample-borrow limit of the
//!   subscriber (4): in lockstep the sim can run many frames ahead of the segmenter.
//! - A parts notification first drains the clouds (a cloud is published before the parts made
//!   from it, so its notification may not have been handled yet), then takes the **newest**
//!   parts message (older ones are skipped and counted) and pairs it with the ring's cloud of
//!   the same sequence (`cloud_sequence`) **and** origin stamp (a restarted sensor restarts its
//!   sequence). Unpaired parts (the cloud left the ring, or never came) are dropped, counted
//!   and logged. A pair becomes a [`Segmentation`](parta_model::infer::Segmentation)
//!   ([`parta_model::wire::decode`]), then [`Perception::affordance`] runs and the result is
//!   published: origin stamp, `cloud_sequence`, `driver_time_ns` and `oracle` carried; per part
//!   its better primitive with that primitive's part score and best point; per point the
//!   cloud's position and normal and its better primitive's scores and direction.
//!
//! ## Faults
//! Invalid messages (schema validation, NaN, empty) and results the model refuses are dropped
//! and counted on `health`; a frame whose handling (take → publish) exceeds `deadline_ms` is a
//! deadline miss on `health`. `extra_latency_ms` delays every publication on purpose (fault
//! injection for deadline tests). SIGINT/SIGTERM end the loop cleanly.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use parta_model::infer::{AffordanceMap, CloudView, Perception, PerceptionConfig};
use parta_model::setup::{PerceptionStart, SetupError, guarded};
use parta_model::wire;
use parta_runtime::{
    CallbackProgression, DeadlineMonitor, EventLoop, FrameCounts, FrameTimer, HealthReporter,
    Publisher, Runtime, RuntimeError, SendLatch, Subscriber,
};
use parta_schemas::topics::{AffordanceTopic, CloudTopic, PartsTopic};
use parta_schemas::{PartsHeader, PointPart, Topic};
use serde::{Deserialize, Serialize};
use tracing::{debug, error, info, warn};

/// Clouds kept while waiting for their parts. The subscriber may hold four samples at once;
/// one stays free for the receive that precedes evicting the oldest.
pub const CLOUD_RING: usize = 16;

/// Default of [`AffordanceSettings::max_points`].
pub const DEFAULT_MAX_POINTS: usize = parta_model::setup::DEFAULT_MAX_POINTS;

/// Settings of the `parta-affordance` node (launch file `[node.settings]`, TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AffordanceSettings {
    /// Weights file written by `parta train`. Required; relative paths are resolved against
    /// the working directory (see [`parta_model::setup::resolve_path`]).
    pub weights: Option<PathBuf>,
    /// Non-learned settings of the inference API. Default [`PerceptionConfig::default`].
    pub perception: PerceptionConfig,
    /// Per-frame deadline from taking a parts message to publishing its affordance, ms.
    /// Default 150.
    pub deadline_ms: f64,
    /// Period of the info summary and the `health` heartbeat, s. Default 5.
    pub report_every_s: f64,
    /// Fault injection: sleep this long before publishing each result, ms. Default 0. For
    /// deadline tests only; a non-zero value is logged at warn at start.
    pub extra_latency_ms: f64,
    /// Largest cloud accepted, points (sizes the shared memory of `perception/affordance`).
    /// Default 8192.
    pub max_points: usize,
}

impl Default for AffordanceSettings {
    fn default() -> Self {
        Self {
            weights: None,
            perception: PerceptionConfig::default(),
            deadline_ms: 150.0,
            report_every_s: 5.0,
            extra_latency_ms: 0.0,
            max_points: DEFAULT_MAX_POINTS,
        }
    }
}

impl parta_runtime::NodeSettings for AffordanceSettings {
    fn check(&self) -> Result<(), String> {
        self.extra_latency()
            .and_then(|_| {
                parta_model::setup::check_perception_node(
                    self.weights.as_deref(),
                    &self.perception,
                    (self.report_every_s, self.deadline_ms, self.max_points),
                )
            })
            .map_err(|e| e.to_string())
    }
}

impl AffordanceSettings {
    fn extra_latency(&self) -> Result<Duration, SetupError> {
        let ms = self.extra_latency_ms;
        if ms.is_finite() && ms >= 0.0 {
            Ok(Duration::from_secs_f64(ms * 1e-3))
        } else {
            Err(SetupError::Setting {
                key: "extra_latency_ms",
                value: ms.to_string(),
                expected: "must be finite and >= 0",
            })
        }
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
    /// Parts messages taken for processing.
    pub parts: u64,
    /// Affordance messages published.
    pub published: u64,
    /// Of those, computed on oracle segmentations.
    pub oracle: u64,
    /// Parts messages whose cloud was not in the ring.
    pub unpaired: u64,
    /// Pairs the model refused or failed on, or that did not fit together.
    pub dropped: u64,
    /// Cloud and parts messages invalid or lost, parts messages skipped; frames over
    /// `deadline_ms`; affordance messages not published; per-frame time from taking the parts
    /// to publishing (including `extra_latency_ms`).
    #[serde(flatten)]
    pub counts: FrameCounts,
}

impl std::fmt::Display for NodeReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "parts={} published={} oracle={} unpaired={} dropped={} {}",
            self.parts, self.published, self.oracle, self.unpaired, self.dropped, self.counts
        )
    }
}

/// The cloud data a result needs, copied out of shared memory.
#[derive(Default)]
struct CloudCopy {
    sequence: u64,
    origin_stamp_ns: u64,
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    camera: [f32; 3],
}

struct Core {
    perception: Perception,
    extra_latency: Duration,
    max_points: usize,
    out: Publisher<AffordanceTopic>,
    monitor: DeadlineMonitor,
    ring: VecDeque<CloudCopy>,
    /// Buffers of clouds that left the ring, reused so steady state allocates nothing.
    spare: Vec<CloudCopy>,
    cloud: CloudCopy,
    instances: Vec<i16>,
    /// A parts message whose cloud has not arrived yet, and its payload.
    waiting: Option<PartsHeader>,
    waiting_payload: Vec<PointPart>,
    /// Origin stamp of the newest cloud received: parts for an older one wait for nothing.
    newest_cloud_origin_ns: u64,
    frames: FrameTimer,
    sends: SendLatch,
    report: NodeReport,
}

impl Core {
    fn drain_clouds(&mut self, clouds: &Subscriber<CloudTopic>) {
        while let Some(cloud) = clouds.next_valid(&mut self.monitor) {
            let points = cloud.payload();
            if points.len() > self.max_points {
                let reason = format!(
                    "{} points exceed max_points {}",
                    points.len(),
                    self.max_points
                );
                self.report.dropped += 1;
                error!(
                    sequence = cloud.header().message.sequence,
                    "dropping cloud: {reason}"
                );
                self.monitor.invalid_message(CloudTopic::NAME, &reason);
                continue;
            }
            if self.ring.len() == CLOUD_RING
                && let Some(old) = self.ring.pop_front()
            {
                self.spare.push(old);
            }
            let mut copy = self.spare.pop().unwrap_or_default();
            let m = cloud.header().message;
            copy.sequence = m.sequence;
            copy.origin_stamp_ns = m.origin_stamp_ns;
            copy.camera = cloud.header().world_from_camera.position.map(|v| v as f32);
            self.newest_cloud_origin_ns = self.newest_cloud_origin_ns.max(m.origin_stamp_ns);
            copy.positions.clear();
            copy.normals.clear();
            copy.positions.extend(points.iter().map(|p| p.position));
            copy.normals.extend(points.iter().map(|p| p.normal));
            self.ring.push_back(copy);
        }
    }

    fn drop_frame(&mut self, cloud_sequence: u64, reason: &dyn std::fmt::Display) {
        self.report.dropped += 1;
        error!(cloud_sequence, "dropping parts: {reason}");
        self.monitor.invalid_message(PartsTopic::NAME, reason);
    }

    fn on_parts(&mut self, parts: &Subscriber<PartsTopic>, clouds: &Subscriber<CloudTopic>) {
        self.drain_clouds(clouds);
        let Some(msg) = parts.newest_valid(&mut self.monitor) else {
            return;
        };
        self.report.parts += 1;
        let header: PartsHeader = *msg.header();
        if let Some(older) = self.waiting.take() {
            self.unpaired(&older, "a newer parts message came first");
        }
        if self.pair_with_cloud(&header) {
            self.compute(&header, msg.payload());
        } else if header.message.origin_stamp_ns > self.newest_cloud_origin_ns {
            // Its cloud may still come: a restarted node gets its upstreams' newest messages
            // (latched topics) in whichever order their publishers get to it.
            self.waiting_payload.clear();
            self.waiting_payload.extend_from_slice(msg.payload());
            self.waiting = Some(header);
        } else {
            self.unpaired(&header, "gone or never seen");
        }
    }

    /// Pairs the parts message waiting for its cloud once that cloud arrived; drops it once a
    /// newer cloud shows its own will not.
    fn on_cloud_for_waiting_parts(&mut self) {
        let Some(header) = self.waiting.take() else {
            return;
        };
        if self.pair_with_cloud(&header) {
            let payload = std::mem::take(&mut self.waiting_payload);
            self.compute(&header, &payload);
            self.waiting_payload = payload;
        } else if self
            .ring
            .back()
            .is_some_and(|c| c.origin_stamp_ns > header.message.origin_stamp_ns)
        {
            self.unpaired(&header, "a newer cloud came instead");
        } else {
            self.waiting = Some(header);
        }
    }

    fn unpaired(&mut self, header: &PartsHeader, why: &str) {
        self.report.unpaired += 1;
        warn!(
            cloud_sequence = header.cloud_sequence,
            origin_stamp_ns = header.message.origin_stamp_ns,
            ring = self.ring.len(),
            total = self.report.unpaired,
            "dropping parts: their cloud is not in the ring ({why})"
        );
    }

    /// Moves the cloud `header`'s segmentation was computed on from the ring to `self.cloud`,
    /// dropping the clouds before it (no parts are left to meet them: origin stamps are
    /// monotonic across sensor restarts; sequences are not). False when it is not in the ring.
    fn pair_with_cloud(&mut self, header: &PartsHeader) -> bool {
        let (cloud_sequence, origin) = (header.cloud_sequence, header.message.origin_stamp_ns);
        let Some(index) = self
            .ring
            .iter()
            .position(|c| c.sequence == cloud_sequence && c.origin_stamp_ns == origin)
        else {
            return false;
        };
        if let Some(paired) = self.ring.remove(index) {
            let previous = std::mem::replace(&mut self.cloud, paired);
            self.spare.push(previous);
        }
        while self
            .ring
            .front()
            .is_some_and(|c| c.origin_stamp_ns <= origin)
        {
            if let Some(old) = self.ring.pop_front() {
                self.spare.push(old);
            }
        }
        true
    }

    /// Affordance of the paired cloud (now `self.cloud`) and its segmentation.
    fn compute(&mut self, header: &PartsHeader, payload: &[PointPart]) {
        let start = Instant::now();
        let (cloud_sequence, origin) = (header.cloud_sequence, header.message.origin_stamp_ns);
        let header = *header;
        let seg = wire::decode(&header, payload, self.cloud.positions.len());
        let seg = match seg {
            Ok(seg) => seg,
            Err(e) => {
                self.drop_frame(cloud_sequence, &e);
                return;
            }
        };
        self.instances.clear();
        self.instances.extend_from_slice(&seg.point_instance);
        let view = CloudView {
            positions: &self.cloud.positions,
            normals: &self.cloud.normals,
            camera: self.cloud.camera,
        };
        let perception = &self.perception;
        let map = match guarded(|| perception.affordance(view, &seg)) {
            Ok(map) => map,
            Err(e) => {
                self.drop_frame(cloud_sequence, &e);
                return;
            }
        };
        let model_ns = start.elapsed().as_nanos() as u64;
        if map.points.len() != self.cloud.positions.len() || map.parts.len() != seg.parts.len() {
            let reason = format!(
                "model returned {} point and {} part scores for {} points and {} parts",
                map.points.len(),
                map.parts.len(),
                self.cloud.positions.len(),
                seg.parts.len()
            );
            self.drop_frame(cloud_sequence, &reason);
            return;
        }
        if !self.extra_latency.is_zero() {
            // Fault injection (extra_latency_ms), not synchronisation.
            std::thread::sleep(self.extra_latency);
        }
        self.publish(&header, &map, origin);
        let elapsed = self.frames.finish(start, &mut self.monitor);
        debug!(
            cloud_sequence,
            points = self.cloud.positions.len(),
            parts = seg.parts.len(),
            oracle = header.oracle != 0,
            model_ms = model_ns as f64 * 1e-6,
            compute_ms = elapsed.as_secs_f64() * 1e3,
            "affordance"
        );
    }

    fn publish(&mut self, parts: &PartsHeader, map: &AffordanceMap, origin: u64) {
        let header = crate::affordance_header(parts, map);
        let cloud = &self.cloud;
        let instances = &self.instances;
        let out = &mut self.out;
        let sent = out
            .loan_uninit(cloud.positions.len())
            .and_then(|mut sample| {
                *sample.user_header_mut() = header;
                let sample = sample.write_from_fn(|i| {
                    crate::point_affordance(map, &cloud.positions, &cloud.normals, instances, i)
                });
                // Subscribers would drop an invalid message anyway; catching it here names
                // the producer (a model returning NaN scores, say) instead of the wire.
                match AffordanceTopic::validate(sample.user_header(), sample.payload()) {
                    Ok(()) => out.send(sample, origin).map(Ok),
                    Err(e) => Ok(Err(e)),
                }
            });
        match sent {
            Ok(Err(invalid)) => {
                let reason = format!("model output is invalid: {invalid}");
                self.drop_frame(parts.cloud_sequence, &reason);
            }
            Ok(Ok(_)) => {
                self.report.published += 1;
                self.report.oracle += (parts.oracle != 0) as u64;
                self.sends.sent();
            }
            Err(e) => self
                .sends
                .failed(AffordanceTopic::NAME, parts.cloud_sequence, &e),
        }
    }

    fn update_counters(&mut self, parts: &Subscriber<PartsTopic>, clouds: &Subscriber<CloudTopic>) {
        self.report
            .counts
            .update(&parts.stats(), &[clouds.stats()], &self.frames, &self.sends);
    }

    fn summary(&mut self, parts: &Subscriber<PartsTopic>, clouds: &Subscriber<CloudTopic>) {
        self.update_counters(parts, clouds);
        let r = &self.report;
        r.counts.end_interval(
            if r.oracle > 0 {
                "affordance summary (incl. ORACLE segmentations)"
            } else {
                "affordance summary"
            },
            &format_args!(
                "parts={} published={} oracle={} unpaired={} dropped={}",
                r.parts, r.published, r.oracle, r.unpaired, r.dropped
            ),
            parts,
            &mut self.frames,
            &mut self.monitor,
        );
    }
}

/// Runs the node until SIGINT/SIGTERM (or until `stop` is set; it is checked on every wake-up,
/// at least every `report_every_s`), then returns what it did.
pub fn run(
    rt: &Runtime,
    settings: &AffordanceSettings,
    stop: Option<&AtomicBool>,
) -> Result<NodeReport, NodeError> {
    let extra_latency = settings.extra_latency()?;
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
    let parts = rt.subscriber::<PartsTopic>().newest_only().create()?;
    let out = rt
        .publisher::<AffordanceTopic>()
        .max_len(settings.max_points)
        .create()?;
    let monitor = DeadlineMonitor::new(Some(HealthReporter::new(rt)?));
    let events = EventLoop::new()?;
    let on_cloud = events.on_message(&clouds)?;
    let on_parts = events.on_message(&parts)?;
    let on_report = events.every(report_every)?;
    let on_late_check = events.every(parta_runtime::LATE_SUBSCRIBER_CHECK)?;
    let mut core = Core {
        perception,
        extra_latency,
        max_points: settings.max_points,
        out,
        monitor,
        ring: VecDeque::with_capacity(CLOUD_RING),
        spare: Vec::with_capacity(CLOUD_RING + 1),
        cloud: CloudCopy::default(),
        instances: Vec::with_capacity(settings.max_points),
        waiting: None,
        waiting_payload: Vec::with_capacity(settings.max_points),
        newest_cloud_origin_ns: 0,
        frames: FrameTimer::new(AffordanceTopic::NAME, deadline),
        sends: SendLatch::default(),
        report: NodeReport::default(),
    };
    if !extra_latency.is_zero() {
        warn!(
            extra_latency_ms = settings.extra_latency_ms,
            deadline_ms = settings.deadline_ms,
            "fault injection: every result is delayed by extra_latency_ms"
        );
    }
    info!(
        weights = %weights.display(),
        deadline_ms = settings.deadline_ms,
        namespace = rt.namespace(),
        "affordance: waiting for {}",
        rt.service_name(PartsTopic::NAME)
    );
    let stopped = events.run(stop, |woken| {
        if woken.by(&on_cloud) {
            core.drain_clouds(&clouds);
            core.on_cloud_for_waiting_parts();
        }
        if woken.by(&on_parts) {
            core.on_parts(&parts, &clouds);
        }
        if woken.by(&on_report) {
            core.summary(&parts, &clouds);
        }
        if woken.by(&on_late_check) {
            // A downstream node (re)started since gets the last result: in lockstep the
            // frozen scene yields one, and nothing else would reach it.
            core.out.serve_late_subscribers();
        }
        CallbackProgression::Continue
    })?;
    core.update_counters(&parts, &clouds);
    info!(
        stopped = stopped.as_str(),
        "affordance stopping: {}", core.report
    );
    Ok(core.report)
}

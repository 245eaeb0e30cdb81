//! # parta-replay
//!
//! A driver that is a recording: it publishes the raw driver messages of an MCAP file
//! (`parta record`'s `parta/camera/depth`, `parta/camera/labels`, `parta/robot/state`) on the
//! driver's services at their recorded timing (or `rate` times faster), so a launch file
//! swaps the sim for it and nothing downstream changes. Each message goes out as it was
//! recorded but for its stamps: the publish stamp is the replay's, and every origin stamp is
//! moved by one constant (replay start − the recording's first message), so latencies down the
//! graph are live latencies while the driver times (`sim_time_ns`, `driver_time_ns`) stay the
//! recording's. Perception on a replay therefore sees the very frames the live graph saw and
//! gives the same parts and affordance, bit for bit (`tests/tests/replay.rs`).
//!
//! Replay is a realtime driver: it does not follow setpoints (there is no robot), and it ends
//! (exit 0) when the recording does.

#![warn(missing_docs)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use parta_record::raw;
use parta_record::reader::Recording;
use parta_runtime::{Publisher, Runtime, RuntimeError, now_ns};
use parta_schemas::topics::{DepthTopic, LabelTopic, RobotStateTopic};
use parta_schemas::{Stamped, Topic};
use tracing::{info, warn};

/// Settings of `parta-replay` (`[node.settings]`).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplaySettings {
    /// The recording (`parta record --out FILE`).
    pub file: PathBuf,
    /// Playback speed: 1 = the recorded timing, 2 = twice as fast.
    pub rate: f64,
    /// Wait for this many subscribers on `camera/depth` before the first frame (so the
    /// sensor, started after the driver, sees the recording from its first frame), at most
    /// `wait_for_subscribers_s`.
    pub wait_for_subscribers: usize,
    /// How long to wait for them, s.
    pub wait_for_subscribers_s: f64,
    /// Largest depth image the recording may hold, pixels.
    pub max_depth_pixels: usize,
}

impl Default for ReplaySettings {
    fn default() -> Self {
        Self {
            file: PathBuf::new(),
            rate: 1.0,
            wait_for_subscribers: 1,
            wait_for_subscribers_s: 30.0,
            max_depth_pixels: parta_schemas::topics::MAX_DEPTH_PIXELS,
        }
    }
}

impl parta_runtime::settings::NodeSettings for ReplaySettings {
    fn check(&self) -> Result<(), String> {
        if self.file.as_os_str().is_empty() {
            return Err("file: the recording to play is required".into());
        }
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return Err(format!("rate = {}: must be finite and > 0", self.rate));
        }
        if !(self.wait_for_subscribers_s.is_finite() && self.wait_for_subscribers_s >= 0.0) {
            return Err(format!(
                "wait_for_subscribers_s = {}: must be finite and >= 0",
                self.wait_for_subscribers_s
            ));
        }
        if self.max_depth_pixels == 0 {
            return Err("max_depth_pixels: must be > 0".into());
        }
        Ok(())
    }
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording could not be read.
    #[error("{0}")]
    Recording(#[from] parta_record::RecordError),
    /// A port could not be created.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The recording holds no driver message.
    #[error(
        "{0}: no camera/depth, camera/labels or robot/state messages (record them with `parta record`)"
    )]
    Empty(String),
    /// A recorded message is not valid for its topic.
    #[error("{file}: {topic} message at {log_time_ns}: {detail}")]
    Message {
        /// The recording.
        file: String,
        /// The topic.
        topic: String,
        /// Its log time.
        log_time_ns: u64,
        /// Why.
        detail: String,
    },
}

/// What a replay did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplaySummary {
    /// Messages published.
    pub published: u64,
    /// Messages of topics a driver does not publish (perception, commands), not replayed.
    pub skipped: u64,
    /// Wall time, s.
    pub seconds: f64,
}

fn republish<T: Topic>(
    publisher: &mut Publisher<T>,
    bytes: &[u8],
    origin_shift_ns: i128,
) -> Result<(), String> {
    let (header, items) = raw::decode::<T>(bytes).map_err(|e| e.to_string())?;
    let origin = header.message().origin_stamp_ns as i128 + origin_shift_ns;
    publisher
        .publish_copy(header, &items, origin.max(0) as u64)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Plays `settings.file` until its end (or until `stop` is set, or SIGINT/SIGTERM).
pub fn run(
    rt: &Runtime,
    settings: &ReplaySettings,
    stop: Option<&AtomicBool>,
) -> Result<ReplaySummary, ReplayError> {
    let file = settings.file.display().to_string();
    let recording = Recording::open(&settings.file)?;
    let driver_topics = [DepthTopic::NAME, LabelTopic::NAME, RobotStateTopic::NAME];
    let messages: Vec<_> = recording
        .messages
        .iter()
        .filter(|m| driver_topics.contains(&m.topic.as_str()))
        .collect();
    let skipped = (recording.messages.len() - messages.len()) as u64;
    let Some(first) = messages.first() else {
        return Err(ReplayError::Empty(file));
    };
    let has = |topic: &str| messages.iter().any(|m| m.topic == topic);
    let mut depth = rt
        .publisher::<DepthTopic>()
        .max_len(settings.max_depth_pixels)
        .create()?;
    let mut labels = if has(LabelTopic::NAME) {
        Some(
            rt.publisher::<LabelTopic>()
                .max_len(settings.max_depth_pixels)
                .create()?,
        )
    } else {
        None
    };
    let mut state = rt.publisher::<RobotStateTopic>().create()?;
    let mut monitor =
        parta_runtime::DeadlineMonitor::new(Some(parta_runtime::HealthReporter::new(rt)?));
    let stopped = || {
        parta_runtime::termination_requested() || stop.is_some_and(|s| s.load(Ordering::Relaxed))
    };

    let waited = Instant::now();
    while depth.subscriber_count() < settings.wait_for_subscribers
        && waited.elapsed().as_secs_f64() < settings.wait_for_subscribers_s
        && !stopped()
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    info!(
        file,
        messages = messages.len(),
        skipped,
        subscribers = depth.subscriber_count(),
        rate = settings.rate,
        "replay starts"
    );
    // The recording's log times are Unix ns of its publish stamps; its origin stamps are
    // CLOCK_MONOTONIC of the recording host. One shift for all keeps their spacing.
    let start_wall = Instant::now();
    let start_mono = now_ns();
    let first_origin = match first.topic.as_str() {
        DepthTopic::NAME => {
            raw::decode::<DepthTopic>(&first.bytes).map(|(h, _)| h.message.origin_stamp_ns)
        }
        LabelTopic::NAME => {
            raw::decode::<LabelTopic>(&first.bytes).map(|(h, _)| h.message.origin_stamp_ns)
        }
        _ => raw::decode::<RobotStateTopic>(&first.bytes).map(|(h, _)| h.message.origin_stamp_ns),
    }
    .map_err(|e| ReplayError::Message {
        file: file.clone(),
        topic: first.topic.clone(),
        log_time_ns: first.log_time_ns,
        detail: e.to_string(),
    })?;
    let origin_shift_ns = start_mono as i128 - first_origin as i128;
    let mut summary = ReplaySummary {
        skipped,
        ..Default::default()
    };
    for m in &messages {
        let due = Duration::from_nanos(
            ((m.log_time_ns - first.log_time_ns) as f64 / settings.rate) as u64,
        );
        loop {
            if stopped() {
                summary.seconds = start_wall.elapsed().as_secs_f64();
                return Ok(summary);
            }
            let left = due.saturating_sub(start_wall.elapsed());
            if left.is_zero() {
                break;
            }
            std::thread::sleep(left.min(Duration::from_millis(20)));
        }
        let sent = match m.topic.as_str() {
            DepthTopic::NAME => republish(&mut depth, &m.bytes, origin_shift_ns),
            LabelTopic::NAME => match &mut labels {
                Some(p) => republish(p, &m.bytes, origin_shift_ns),
                None => Ok(()),
            },
            _ => republish(&mut state, &m.bytes, origin_shift_ns),
        };
        sent.map_err(|detail| ReplayError::Message {
            file: file.clone(),
            topic: m.topic.clone(),
            log_time_ns: m.log_time_ns,
            detail,
        })?;
        summary.published += 1;
        monitor.heartbeat_every(Duration::from_secs(1));
    }
    if summary.published == 0 {
        warn!(file, "nothing published");
    }
    summary.seconds = start_wall.elapsed().as_secs_f64();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_runtime::settings::{NodeSettings, parse_settings};

    #[test]
    fn settings_name_what_is_wrong() {
        let ok: ReplaySettings = parse_settings("file = \"run.mcap\"").unwrap();
        assert_eq!(ok.rate, 1.0);
        assert_eq!(ok.wait_for_subscribers, 1);
        for (text, key) in [
            ("rate = 1.0", "file"),
            ("file = \"a\"\nrate = 0.0", "rate"),
            ("file = \"a\"\nrate = inf", "rate"),
            (
                "file = \"a\"\nwait_for_subscribers_s = -1.0",
                "wait_for_subscribers_s",
            ),
            ("file = \"a\"\nmax_depth_pixels = 0", "max_depth_pixels"),
            ("file = \"a\"\nspeed = 2.0", "speed"),
        ] {
            let err = parse_settings::<ReplaySettings>(text).unwrap_err();
            assert!(err.contains(key), "{text:?}: {err}");
        }
        assert!(ok.check().is_ok());
    }

    #[test]
    fn a_missing_recording_names_the_file() {
        let rt = Runtime::builder("replay-test")
            .namespace(&format!("parta-replay-test-{}", std::process::id()))
            .create()
            .unwrap();
        let settings = ReplaySettings {
            file: "/nonexistent/run.mcap".into(),
            ..Default::default()
        };
        let err = run(&rt, &settings, None).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/run.mcap"), "{err}");
    }
}

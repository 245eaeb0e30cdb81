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

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use parta_driver::{
    Advance, DeviceError, Driver, DriverError, DriverSpec, Frame, RunOptions, StateSample,
};
use parta_record::raw;
use parta_record::reader::Recording;
use parta_runtime::{Runtime, now_ns};
use parta_schemas::topics::{DepthTopic, LabelTopic, RobotStateTopic};
use parta_schemas::{RobotSetpoint, Topic};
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
    /// The driver loop failed.
    #[error(transparent)]
    Driver(#[from] DriverError),
    /// The recording holds no camera frame.
    #[error("{0}: no camera/depth messages (record them with `parta record`)")]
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
    /// Depth frames published.
    pub frames: u64,
    /// Robot states published.
    pub states: u64,
    /// Robot states that came due in the same cycle as a newer one and were passed over (the
    /// newest state wins, as on a live driver).
    pub states_passed_over: u64,
    /// Depth frames whose recorded labels were missing (published with no part labelled).
    pub frames_without_labels: u64,
    /// Messages of topics a driver does not publish (perception, commands), not replayed.
    pub skipped: u64,
}

/// A recording as a [`Driver`]: a realtime driver without a robot (setpoints are ignored).
pub struct ReplayDriver {
    file: String,
    recording: Recording,
    /// Indices into the recording's messages, driver topics only, in log order.
    driver_messages: Vec<usize>,
    rate: f64,
    width: u32,
    height: u32,
    labels: bool,
    first_log_ns: u64,
    /// The smallest (log time − origin stamp) of the driver's messages, ns.
    log_minus_origin_ns: i128,
    /// When the replay started, this host's CLOCK_MONOTONIC ns.
    replay_start_ns: Option<i128>,
    cursor: usize,
    pending_depth: VecDeque<usize>,
    pending_labels: VecDeque<usize>,
    pending_state: VecDeque<usize>,
    summary: ReplaySummary,
}

impl ReplayDriver {
    /// Opens `settings.file` and reads what it holds.
    pub fn open(settings: &ReplaySettings) -> Result<Self, ReplayError> {
        let file = settings.file.display().to_string();
        let recording = Recording::open(&settings.file)?;
        let driver_topics = [DepthTopic::NAME, LabelTopic::NAME, RobotStateTopic::NAME];
        let driver_messages: Vec<usize> = (0..recording.messages.len())
            .filter(|&i| driver_topics.contains(&recording.messages[i].topic.as_str()))
            .collect();
        let skipped = (recording.messages.len() - driver_messages.len()) as u64;
        let first_depth = driver_messages
            .iter()
            .map(|&i| &recording.messages[i])
            .find(|m| m.topic == DepthTopic::NAME)
            .ok_or_else(|| ReplayError::Empty(file.clone()))?;
        let bad = |m: &parta_record::reader::RawMessage, detail: String| ReplayError::Message {
            file: file.clone(),
            topic: m.topic.clone(),
            log_time_ns: m.log_time_ns,
            detail,
        };
        let (depth_header, _) = raw::decode::<DepthTopic>(&first_depth.bytes)
            .map_err(|e| bad(first_depth, e.to_string()))?;
        let pixels = depth_header.width as usize * depth_header.height as usize;
        if pixels > settings.max_depth_pixels {
            return Err(bad(
                first_depth,
                format!(
                    "a {}×{} frame is larger than max_depth_pixels = {}",
                    depth_header.width, depth_header.height, settings.max_depth_pixels
                ),
            ));
        }
        let first = &recording.messages[driver_messages[0]];
        // Log times are the recording host's Unix time of each publish, origin stamps its
        // CLOCK_MONOTONIC: the smallest (log − origin) over the driver's messages converts
        // one into the other (the clock offset plus the fastest message's latency), so no
        // replayed origin stamp lands after its message is published again.
        let mut log_minus_origin_ns = i128::MAX;
        for &i in &driver_messages {
            let m = &recording.messages[i];
            let origin = origin_of(&m.bytes).map_err(|e| bad(m, e))?;
            log_minus_origin_ns = log_minus_origin_ns.min(m.log_time_ns as i128 - origin as i128);
        }
        let labels = driver_messages
            .iter()
            .any(|&i| recording.messages[i].topic == LabelTopic::NAME);
        Ok(Self {
            first_log_ns: first.log_time_ns,
            log_minus_origin_ns,
            file,
            driver_messages,
            rate: settings.rate,
            width: depth_header.width,
            height: depth_header.height,
            labels,
            replay_start_ns: None,
            cursor: 0,
            pending_depth: VecDeque::new(),
            pending_labels: VecDeque::new(),
            pending_state: VecDeque::new(),
            summary: ReplaySummary {
                skipped,
                ..Default::default()
            },
            recording,
        })
    }

    /// What the replay has done so far.
    pub fn summary(&self) -> &ReplaySummary {
        &self.summary
    }

    fn error(&self, index: usize, detail: String) -> DeviceError {
        let m = &self.recording.messages[index];
        ReplayError::Message {
            file: self.file.clone(),
            topic: m.topic.clone(),
            log_time_ns: m.log_time_ns,
            detail,
        }
        .into()
    }

    /// A recorded origin stamp on this host's clock: on the replay's timeline (log times
    /// relative to the first, at `rate`), where it is never after its message's release, and
    /// never after now (it is stamped just before publishing).
    fn shifted(&self, origin_ns: u64) -> u64 {
        let Some(start) = self.replay_start_ns else {
            return origin_ns;
        };
        let timeline = Timeline {
            log_minus_origin_ns: self.log_minus_origin_ns,
            first_log_ns: self.first_log_ns,
            replay_start_ns: start,
            rate: self.rate,
        };
        timeline.origin(origin_ns, now_ns())
    }
}

/// How recorded stamps map onto the replay's clock.
struct Timeline {
    /// The smallest (log time − origin stamp) of the recording's driver messages.
    log_minus_origin_ns: i128,
    first_log_ns: u64,
    /// This host's CLOCK_MONOTONIC when the replay's elapsed time was zero.
    replay_start_ns: i128,
    rate: f64,
}

impl Timeline {
    /// A recorded origin stamp on the replay's clock, at most `now_ns`.
    fn origin(&self, origin_ns: u64, now_ns: u64) -> u64 {
        let on_log_clock = origin_ns as i128 + self.log_minus_origin_ns - self.first_log_ns as i128;
        let on_replay_clock =
            (self.replay_start_ns + (on_log_clock as f64 / self.rate) as i128).max(0) as u64;
        // The replay's start is read a moment after the loop measured its elapsed time, so it
        // can lie a preemption late; the message whose origin maps onto its own release would
        // then be stamped after its publish (seen under load).
        on_replay_clock.min(now_ns)
    }
}

/// The origin stamp of a recorded driver message, read in place: every topic's header begins
/// with its `MessageHeader` (the payload is validated when the message is replayed).
fn origin_of(bytes: &[u8]) -> Result<u64, String> {
    let at = std::mem::offset_of!(parta_schemas::MessageHeader, origin_stamp_ns);
    bytes
        .get(at..at + 8)
        .map(|b| u64::from_ne_bytes(b.try_into().expect("8 bytes")))
        .ok_or_else(|| format!("{} bytes, too short for a message header", bytes.len()))
}

impl Driver for ReplayDriver {
    fn spec(&self) -> DriverSpec {
        DriverSpec {
            width: self.width,
            height: self.height,
            labels: self.labels,
            cycle: CYCLE,
            cycle_subject: "replay cycle",
            lockstep: false,
            heartbeat: Duration::from_secs(1),
            // A recording cannot be pushed: nothing subscribes to robot/setpoint.
            actuated: false,
            setpoint_timeout: Duration::ZERO,
        }
    }

    fn apply(&mut self, _setpoint: &RobotSetpoint) -> Result<(), DeviceError> {
        // A recording cannot be pushed.
        Ok(())
    }

    fn advance(&mut self, since_start: Duration) -> Result<Advance, DeviceError> {
        if self.replay_start_ns.is_none() {
            self.replay_start_ns = Some(now_ns() as i128 - since_start.as_nanos() as i128);
            info!(
                file = self.file,
                messages = self.driver_messages.len(),
                skipped = self.summary.skipped,
                rate = self.rate,
                "replay starts"
            );
        }
        let replay_ns = since_start.as_nanos() as f64 * self.rate;
        while let Some(&index) = self.driver_messages.get(self.cursor) {
            let m = &self.recording.messages[index];
            if (m.log_time_ns.saturating_sub(self.first_log_ns)) as f64 > replay_ns {
                break;
            }
            match m.topic.as_str() {
                DepthTopic::NAME => self.pending_depth.push_back(index),
                LabelTopic::NAME => self.pending_labels.push_back(index),
                _ => self.pending_state.push_back(index),
            }
            self.cursor += 1;
        }
        Ok(Advance::OnTime)
    }

    fn frame_due(&mut self) -> bool {
        !self.pending_depth.is_empty()
    }

    fn capture(
        &mut self,
        depth: &mut [f32],
        labels: Option<&mut [u16]>,
    ) -> Result<Frame, DeviceError> {
        let index = self
            .pending_depth
            .pop_front()
            .ok_or("capture without a due frame")?;
        let (header, items) = raw::decode::<DepthTopic>(&self.recording.messages[index].bytes)
            .map_err(|e| self.error(index, e.to_string()))?;
        if items.len() != depth.len() {
            return Err(self.error(
                index,
                format!(
                    "{} pixels, but the recording's first frame has {}",
                    items.len(),
                    depth.len()
                ),
            ));
        }
        depth.copy_from_slice(&items);
        let origin = header.message.origin_stamp_ns;
        if let Some(labels) = labels {
            // The recorded labels of this frame carry its origin stamp; older ones belong to
            // frames the recorder missed.
            let mut found = false;
            while let Some(&l) = self.pending_labels.front() {
                let (label_header, label_items) =
                    raw::decode::<LabelTopic>(&self.recording.messages[l].bytes)
                        .map_err(|e| self.error(l, e.to_string()))?;
                if label_header.message.origin_stamp_ns > origin {
                    break;
                }
                self.pending_labels.pop_front();
                if label_header.message.origin_stamp_ns == origin
                    && label_items.len() == labels.len()
                {
                    labels.copy_from_slice(&label_items);
                    found = true;
                    break;
                }
            }
            if !found {
                labels.fill(0);
                self.summary.frames_without_labels += 1;
            }
        }
        self.summary.frames += 1;
        Ok(Frame {
            header,
            exposure_ns: self.shifted(origin),
        })
    }

    fn state(&mut self) -> Result<Option<StateSample>, DeviceError> {
        let Some(index) = self.pending_state.pop_back() else {
            return Ok(None);
        };
        self.summary.states_passed_over += self.pending_state.len() as u64;
        self.pending_state.clear();
        let (header, items) = raw::decode::<RobotStateTopic>(&self.recording.messages[index].bytes)
            .map_err(|e| self.error(index, e.to_string()))?;
        let state = *items
            .first()
            .ok_or_else(|| self.error(index, "no state in the message".into()))?;
        self.summary.states += 1;
        Ok(Some(StateSample {
            state,
            origin_ns: self.shifted(header.message.origin_stamp_ns),
        }))
    }

    fn driver_time_ns(&self) -> u64 {
        0
    }

    fn finished(&self) -> bool {
        self.cursor == self.driver_messages.len()
            && self.pending_depth.is_empty()
            && self.pending_state.is_empty()
    }
}

/// How often the replay looks for messages that came due: its timing resolution.
const CYCLE: Duration = Duration::from_millis(1);

/// Plays `settings.file` until its end (or SIGINT/SIGTERM).
pub fn run(rt: &Runtime, settings: &ReplaySettings) -> Result<ReplaySummary, ReplayError> {
    let mut replay = ReplayDriver::open(settings)?;
    let options = RunOptions {
        wait_for_subscribers: settings.wait_for_subscribers,
        wait_for: Duration::from_secs_f64(settings.wait_for_subscribers_s),
    };
    parta_driver::run(rt, &mut replay, &options)?;
    if replay.summary.frames == 0 {
        warn!(file = replay.file, "no frame published");
    }
    Ok(replay.summary)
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
    fn origins_keep_their_distance_to_the_log_at_the_rate_and_never_pass_now() {
        // Recorded: origin 1_000, logged (Unix) 5_000_300, the first log time 5_000_000.
        let timeline = |rate| Timeline {
            log_minus_origin_ns: 5_000_300 - 1_000,
            first_log_ns: 5_000_000,
            replay_start_ns: 70_000,
            rate,
        };
        assert_eq!(timeline(1.0).origin(1_000, u64::MAX), 70_300);
        assert_eq!(
            timeline(1.0).origin(900, u64::MAX),
            70_200,
            "100 ns earlier"
        );
        assert_eq!(
            timeline(2.0).origin(1_000, u64::MAX),
            70_150,
            "twice as fast"
        );
        assert_eq!(
            timeline(1.0).origin(1_000, 70_250),
            70_250,
            "a late replay start never stamps an origin after now"
        );
        assert_eq!(
            Timeline {
                replay_start_ns: -1_000_000,
                ..timeline(1.0)
            }
            .origin(1_000, u64::MAX),
            0,
            "never before the clock's zero"
        );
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
        let err = run(&rt, &settings).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/run.mcap"), "{err}");
    }
}

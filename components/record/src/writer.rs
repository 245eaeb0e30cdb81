//! `parta record`: subscribe to a graph's topics and write them to an MCAP file, each message
//! twice — its exact wire bytes on `parta/<topic>` (what replay and tests read) and, for the
//! topics Foxglove can draw, its view ([`crate::views`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use foxglove::{
    ChannelBuilder, Context, McapCompression, McapWriteOptions, McapWriter, PartialMetadata,
    RawChannel, Schema,
};
use parta_schemas::Topic;
use parta_schemas::topics::*;

use crate::RecordError;
use crate::capture::{CaptureOptions, Captured, capture};
pub use crate::capture::{RECORDABLE_TOPICS, default_topics};
use crate::raw::{self, RAW_ENCODING};
use crate::views::Views;

/// The raw channel name of a topic.
pub fn raw_channel(topic: &str) -> String {
    format!("parta/{topic}")
}

/// What a recording holds.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordSummary {
    /// Messages written, by topic.
    pub messages: BTreeMap<String, u64>,
    /// Raw bytes written (before compression), by topic.
    pub raw_bytes: BTreeMap<String, u64>,
    /// Messages the recorder's subscribers missed (queue overflow), by topic.
    pub lost: BTreeMap<String, u64>,
    /// Messages received but dropped because the writer was [`IN_FLIGHT`] messages behind.
    pub writer_behind: BTreeMap<String, u64>,
    /// Wall time recorded, s.
    pub seconds: f64,
    /// Size of the file, bytes.
    pub file_bytes: u64,
}

fn raw_channel_for<T: Topic>(ctx: &Arc<Context>) -> Result<Arc<RawChannel>, RecordError> {
    ChannelBuilder::new(raw_channel(T::NAME))
        .context(ctx)
        .message_encoding(RAW_ENCODING)
        .schema(Schema::new(
            std::any::type_name::<T>(),
            RAW_ENCODING,
            format!(
                "parta schema version {}: {} ({} bytes) then [{}] ({} bytes each), repr(C), little-endian",
                parta_schemas::SCHEMA_VERSION,
                std::any::type_name::<T::Header>(),
                size_of::<T::Header>(),
                std::any::type_name::<T::Item>(),
                size_of::<T::Item>()
            )
            .into_bytes(),
        ))
        .add_metadata("schema_version", &parta_schemas::SCHEMA_VERSION.to_string())
        .build_raw()
        .map_err(|e| RecordError::Mcap(e.to_string()))
}

type View<T> = fn(&Views, &<T as Topic>::Header, &[<T as Topic>::Item]);

/// A count per topic.
type PerTopic = BTreeMap<String, u64>;

/// The writing side: raw channels by topic (when `with_raw`), the views, and the typed view of
/// each message.
pub(crate) struct Sink {
    ctx: Arc<Context>,
    with_raw: bool,
    raw: BTreeMap<&'static str, Arc<RawChannel>>,
    views: Views,
}

impl Sink {
    pub fn new(ctx: Arc<Context>, views: Views, with_raw: bool) -> Self {
        Self {
            ctx,
            with_raw,
            raw: BTreeMap::new(),
            views,
        }
    }

    fn log<T: Topic>(
        &mut self,
        captured: &Captured,
        view: Option<View<T>>,
    ) -> Result<(), RecordError> {
        if self.with_raw {
            let channel = match self.raw.get(T::NAME) {
                Some(c) => c.clone(),
                None => {
                    let c = raw_channel_for::<T>(&self.ctx)?;
                    self.raw.insert(T::NAME, c.clone());
                    c
                }
            };
            channel.log_with_meta(
                &captured.bytes,
                PartialMetadata {
                    log_time: Some(self.views.unix(captured.publish_ns)),
                },
            );
        }
        if let Some(view) = view {
            // The bytes were a valid message a moment ago: decoding cannot fail but for a bug.
            let (header, items) =
                raw::decode::<T>(&captured.bytes).map_err(|e| RecordError::Message {
                    channel: raw_channel(T::NAME),
                    index: 0,
                    detail: e.to_string(),
                })?;
            view(&self.views, &header, &items);
        }
        Ok(())
    }

    pub fn write(&mut self, c: &Captured) -> Result<(), RecordError> {
        match c.topic {
            DepthTopic::NAME => self.log::<DepthTopic>(c, Some(Views::depth)),
            LabelTopic::NAME => self.log::<LabelTopic>(c, None),
            CloudTopic::NAME => self.log::<CloudTopic>(c, Some(Views::cloud)),
            PartsTopic::NAME => self.log::<PartsTopic>(c, Some(Views::parts)),
            AffordanceTopic::NAME => self.log::<AffordanceTopic>(c, Some(Views::affordance)),
            MotionGoalTopic::NAME => self.log::<MotionGoalTopic>(c, Some(Views::goal)),
            MotionStatusTopic::NAME => self.log::<MotionStatusTopic>(c, Some(Views::status)),
            RobotSetpointTopic::NAME => self.log::<RobotSetpointTopic>(c, None),
            RobotStateTopic::NAME => self.log::<RobotStateTopic>(c, Some(Views::robot_state)),
            ObjectStateTopic::NAME => self.log::<ObjectStateTopic>(c, Some(Views::object_state)),
            HealthTopic::NAME => self.log::<HealthTopic>(c, Some(Views::health)),
            other => Err(RecordError::UnknownTopic(other.to_string())),
        }
    }
}

pub(crate) fn unix_offset_ns() -> i128 {
    let read = |clock| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes the timespec it is given.
        unsafe { libc::clock_gettime(clock, &mut ts) };
        ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128
    };
    read(libc::CLOCK_REALTIME) - read(libc::CLOCK_MONOTONIC)
}

/// Options of a recording.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Topics to record (names from [`RECORDABLE_TOPICS`]).
    pub topics: Vec<String>,
    /// Also write each depth frame as a Foxglove image (doubles the depth's share of the file;
    /// the raw channel has it anyway).
    pub depth_image: bool,
    /// Stop after this long; `None` runs until `stop` is set (Ctrl-C) or the graph ends.
    pub duration: Option<Duration>,
    /// Stop once no recorded topic has had a live publisher for a second, after one had
    /// (the graph ended).
    pub until_graph_ends: bool,
}

/// Messages in flight between the receiving thread and the writing one: ~1.5 s of the main
/// graph's depth frames (2.56 MB each), far more of the small ones.
const IN_FLIGHT: usize = 4096;

/// Records `namespace` to `path` until `options.duration` passes or `stop` is set.
pub fn record(
    namespace: &str,
    path: &Path,
    options: &RecordOptions,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    crate::capture::check_topics(&options.topics)?;
    let ctx = Context::new();
    let writer = McapWriter::with_options(
        McapWriteOptions::default().compression(Some(McapCompression::Lz4)),
    )
    .context(&ctx)
    .create_new_buffered_file(path)
    .map_err(|e| RecordError::Mcap(format!("{}: {e}", path.display())))?;
    let views = Views::new(&ctx, options.depth_image, unix_offset_ns())
        .map_err(|e| RecordError::Mcap(e.to_string()))?;
    let mut sink = Sink::new(ctx, views, true);
    let file = path.display().to_string();
    let write = move |from_receiver: crossbeam::channel::Receiver<Captured>| {
        let mut counts = Counts::default();
        for captured in from_receiver {
            sink.write(&captured)
                .map_err(|e| RecordError::Mcap(format!("{file}: {e}")))?;
            counts.add(&captured);
        }
        drop(sink);
        writer
            .close()
            .map_err(|e| RecordError::Mcap(format!("{file}: {e}")))?;
        Ok(counts)
    };
    let capture_options = CaptureOptions {
        topics: options.topics.clone(),
        duration: options.duration,
        until_graph_ends: options.until_graph_ends,
        max_rate_hz: None,
    };
    let (stats, counts) = capture(
        &format!("parta-recorder-{}", std::process::id()),
        namespace,
        &capture_options,
        stop,
        IN_FLIGHT,
        write,
    )?;
    Ok(RecordSummary {
        messages: counts.messages,
        raw_bytes: counts.bytes,
        lost: stats.lost,
        writer_behind: stats.consumer_behind,
        seconds: stats.seconds,
        file_bytes: std::fs::metadata(path).map(|m| m.len()).unwrap_or(0),
    })
}

/// Messages and raw bytes by topic.
#[derive(Debug, Default)]
pub(crate) struct Counts {
    pub messages: PerTopic,
    pub bytes: PerTopic,
}

impl Counts {
    pub fn add(&mut self, captured: &Captured) {
        *self.messages.entry(captured.topic.to_string()).or_default() += 1;
        *self.bytes.entry(captured.topic.to_string()).or_default() += captured.bytes.len() as u64;
    }
}

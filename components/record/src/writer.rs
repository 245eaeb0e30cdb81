//! `parta record`: subscribe to a graph's topics and write them to an MCAP file, each message
//! twice — its exact wire bytes on `parta/<topic>` (what replay and tests read) and, for the
//! topics Foxglove can draw, its view ([`crate::views`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use std::time::{Duration, Instant};

use foxglove::{
    ChannelBuilder, Context, McapCompression, McapWriteOptions, McapWriter, PartialMetadata,
    RawChannel, Schema,
};
use parta_runtime::{CallbackProgression, DeadlineMonitor, EventLoop, Runtime, Subscriber, Wake};
use parta_schemas::topics::*;
use parta_schemas::{Stamped, Topic};

use crate::RecordError;
use crate::raw::{self, RAW_ENCODING};
use crate::views::Views;

/// Every topic `parta record` can record: the graph's ([`GRAPH_TOPICS`]).
pub const RECORDABLE_TOPICS: [&str; GRAPH_TOPICS.len()] = GRAPH_TOPICS;

/// Topics recorded by default: the whole graph but the sim's label images (privileged truth,
/// as large as the depth frames).
pub fn default_topics() -> Vec<&'static str> {
    GRAPH_TOPICS
        .into_iter()
        .filter(|&t| t != LabelTopic::NAME)
        .collect()
}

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

/// One message taken off a subscriber, on its way to the file.
struct Captured {
    topic: &'static str,
    publish_ns: u64,
    bytes: Vec<u8>,
}

/// Messages in flight between the receiving thread and the writing one: ~1.5 s of the main
/// graph's depth frames (2.56 MB each), far more of the small ones.
const IN_FLIGHT: usize = 4096;

trait Track {
    fn topic(&self) -> &'static str;
    fn attach<'w, 'a>(&'a self, events: &'w EventLoop) -> Result<Wake<'w, 'a>, RecordError>;
    /// Copies every queued message out of shared memory and hands it to the writer; returns
    /// how many the writer could not take (it fell behind by [`IN_FLIGHT`] messages).
    fn drain(
        &self,
        monitor: &mut DeadlineMonitor,
        since_ns: u64,
        to_writer: &crossbeam::channel::Sender<Captured>,
    ) -> u64;
    fn lost(&self) -> u64;
    fn live_publishers(&self) -> usize;
}

struct Typed<T: Topic> {
    subscriber: Subscriber<T>,
}

impl<T: Topic> Track for Typed<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn attach<'w, 'a>(&'a self, events: &'w EventLoop) -> Result<Wake<'w, 'a>, RecordError> {
        events
            .on_message(&self.subscriber)
            .map_err(|e| RecordError::Ipc(format!("{}: {e}", T::NAME)))
    }

    fn drain(
        &self,
        monitor: &mut DeadlineMonitor,
        since_ns: u64,
        to_writer: &crossbeam::channel::Sender<Captured>,
    ) -> u64 {
        let mut refused = 0;
        while let Some(m) = self.subscriber.next_valid(monitor) {
            let stamps = *m.header().message();
            // A latched topic hands over its newest message, older than the recording.
            if stamps.publish_stamp_ns < since_ns {
                continue;
            }
            let mut bytes = Vec::with_capacity(size_of::<T::Header>() + size_of_val(m.payload()));
            raw::encode::<T>(m.header(), m.payload(), &mut bytes);
            let captured = Captured {
                topic: T::NAME,
                publish_ns: stamps.publish_stamp_ns,
                bytes,
            };
            if to_writer.try_send(captured).is_err() {
                refused += 1;
            }
        }
        refused
    }

    fn lost(&self) -> u64 {
        self.subscriber.stats().lost
    }

    fn live_publishers(&self) -> usize {
        self.subscriber.live_publishers()
    }
}

fn track<T: Topic>(rt: &Runtime) -> Result<Box<dyn Track>, RecordError> {
    let subscriber = rt
        .subscriber::<T>()
        .create()
        .map_err(|e| RecordError::Ipc(format!("{}: {e}", T::NAME)))?;
    Ok(Box::new(Typed::<T> { subscriber }))
}

fn tracks(rt: &Runtime, topics: &[&str]) -> Result<Vec<Box<dyn Track>>, RecordError> {
    topics
        .iter()
        .map(|&topic| match topic {
            DepthTopic::NAME => track::<DepthTopic>(rt),
            LabelTopic::NAME => track::<LabelTopic>(rt),
            CloudTopic::NAME => track::<CloudTopic>(rt),
            PartsTopic::NAME => track::<PartsTopic>(rt),
            AffordanceTopic::NAME => track::<AffordanceTopic>(rt),
            MotionGoalTopic::NAME => track::<MotionGoalTopic>(rt),
            MotionStatusTopic::NAME => track::<MotionStatusTopic>(rt),
            RobotSetpointTopic::NAME => track::<RobotSetpointTopic>(rt),
            RobotStateTopic::NAME => track::<RobotStateTopic>(rt),
            ObjectStateTopic::NAME => track::<ObjectStateTopic>(rt),
            HealthTopic::NAME => track::<HealthTopic>(rt),
            other => Err(RecordError::UnknownTopic(format!(
                "{other:?}; recordable: {}",
                RECORDABLE_TOPICS.join(", ")
            ))),
        })
        .collect()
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

/// The writing side: raw channels by topic, the views, and the typed view of each message.
struct Sink {
    ctx: Arc<Context>,
    raw: BTreeMap<&'static str, Arc<RawChannel>>,
    views: Views,
}

impl Sink {
    fn log<T: Topic>(
        &mut self,
        captured: &Captured,
        view: Option<View<T>>,
    ) -> Result<(), RecordError> {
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

    fn write(&mut self, c: &Captured) -> Result<(), RecordError> {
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

fn unix_offset_ns() -> i128 {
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

/// How long every publisher must be gone before the graph counts as ended.
const GRAPH_GONE: Duration = Duration::from_secs(1);

/// Records `namespace` to `path` until `options.duration` passes or `stop` is set.
pub fn record(
    namespace: &str,
    path: &Path,
    options: &RecordOptions,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    let rt = Runtime::builder(&format!("parta-recorder-{}", std::process::id()))
        .namespace(namespace)
        .create()
        .map_err(|e| RecordError::Ipc(format!("recorder node: {e}")))?;
    let ctx = Context::new();
    let writer = McapWriter::with_options(
        McapWriteOptions::default().compression(Some(McapCompression::Lz4)),
    )
    .context(&ctx)
    .create_new_buffered_file(path)
    .map_err(|e| RecordError::Mcap(format!("{}: {e}", path.display())))?;
    let views = Views::new(&ctx, options.depth_image, unix_offset_ns())
        .map_err(|e| RecordError::Mcap(e.to_string()))?;
    let topics: Vec<&str> = options.topics.iter().map(String::as_str).collect();
    let tracks = tracks(&rt, &topics)?;
    let events = EventLoop::new().map_err(|e| RecordError::Ipc(e.to_string()))?;
    let wakes = tracks
        .iter()
        .map(|t| t.attach(&events))
        .collect::<Result<Vec<_>, _>>()?;
    let tick = events
        .every(Duration::from_millis(50))
        .map_err(|e| RecordError::Ipc(e.to_string()))?;
    // Receiving and writing run on two threads: compressing a depth frame takes longer than
    // the high-rate topics' queues (4 messages) last.
    let (to_writer, from_receiver) = crossbeam::channel::bounded::<Captured>(IN_FLIGHT);
    let mut sink = Sink {
        ctx: ctx.clone(),
        raw: BTreeMap::new(),
        views,
    };
    let writer_thread = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || -> Result<(PerTopic, PerTopic), RecordError> {
            let mut messages: BTreeMap<String, u64> = BTreeMap::new();
            let mut bytes: BTreeMap<String, u64> = BTreeMap::new();
            for captured in from_receiver {
                sink.write(&captured)?;
                *messages.entry(captured.topic.to_string()).or_default() += 1;
                *bytes.entry(captured.topic.to_string()).or_default() +=
                    captured.bytes.len() as u64;
            }
            drop(sink);
            writer
                .close()
                .map_err(|e| RecordError::Mcap(e.to_string()))?;
            Ok((messages, bytes))
        })
        .map_err(|e| RecordError::Io(format!("writer thread: {e}")))?;
    let mut summary = RecordSummary::default();
    let mut monitor = DeadlineMonitor::new(None);
    let since = parta_runtime::now_ns();
    let started = Instant::now();
    let (mut seen_publishers, mut publishers_gone_since) = (false, None::<Instant>);
    let run = events.run(Some(stop), |woken| {
        for (t, wake) in tracks.iter().zip(&wakes) {
            if woken.by(wake) {
                let refused = t.drain(&mut monitor, since, &to_writer);
                if refused > 0 {
                    *summary
                        .writer_behind
                        .entry(t.topic().to_string())
                        .or_default() += refused;
                }
            }
        }
        if woken.by(&tick) && options.until_graph_ends {
            if tracks.iter().any(|t| t.live_publishers() > 0) {
                seen_publishers = true;
                publishers_gone_since = None;
            } else if seen_publishers {
                let since = *publishers_gone_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= GRAPH_GONE {
                    return CallbackProgression::Stop;
                }
            }
        }
        if options.duration.is_some_and(|d| started.elapsed() >= d) || stop.load(Ordering::Relaxed)
        {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    summary.seconds = started.elapsed().as_secs_f64();
    for t in &tracks {
        summary.lost.insert(t.topic().to_string(), t.lost());
    }
    drop(to_writer);
    let (messages, raw_bytes) = writer_thread
        .join()
        .map_err(|_| RecordError::Io("the writer thread panicked".into()))?
        .map_err(|e| RecordError::Mcap(format!("{}: {e}", path.display())))?;
    run.map_err(|e| RecordError::Ipc(e.to_string()))?;
    summary.messages = messages;
    summary.raw_bytes = raw_bytes;
    summary.file_bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(summary)
}

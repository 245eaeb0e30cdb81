//! The receiving side shared by the recorder and the live view: subscribe to a graph's topics,
//! copy each message out of shared memory as its exact wire bytes, and hand it to a consumer
//! on its own thread, so a slow consumer (compressing a depth frame, a slow viewer) never makes
//! the subscribers' queues (4 messages) overflow.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use parta_runtime::{CallbackProgression, DeadlineMonitor, EventLoop, Runtime, Subscriber, Wake};
use parta_schemas::topics::*;
use parta_schemas::{Stamped, Topic};

use crate::RecordError;
use crate::raw;

/// Every topic that can be recorded or viewed: the graph's ([`GRAPH_TOPICS`]).
pub const RECORDABLE_TOPICS: [&str; GRAPH_TOPICS.len()] = GRAPH_TOPICS;

/// Topics taken by default: the whole graph but the sim's label images (privileged truth, as
/// large as the depth frames).
pub fn default_topics() -> Vec<&'static str> {
    GRAPH_TOPICS
        .into_iter()
        .filter(|&t| t != LabelTopic::NAME)
        .collect()
}

/// One message taken off a subscriber, on its way to the consumer.
pub(crate) struct Captured {
    pub topic: &'static str,
    pub publish_ns: u64,
    /// The message as [`raw::encode`] lays it out.
    pub bytes: Vec<u8>,
}

/// What to take from the graph, and for how long.
#[derive(Debug, Clone)]
pub struct CaptureOptions {
    /// Topics (names from [`RECORDABLE_TOPICS`]).
    pub topics: Vec<String>,
    /// Stop after this long; `None` runs until `stop` is set (Ctrl-C) or the graph ends.
    pub duration: Option<Duration>,
    /// Stop once no taken topic has had a live publisher for a second, after one had (the
    /// graph ended).
    pub until_graph_ends: bool,
    /// Take at most this many messages per second of each topic (the first after each
    /// interval; the rest are skipped before they are copied); `None` takes every message.
    pub max_rate_hz: Option<f64>,
}

/// What the receiving side saw.
#[derive(Debug, Clone, Default)]
pub(crate) struct CaptureStats {
    /// Messages the subscribers missed (queue overflow), by topic.
    pub lost: BTreeMap<String, u64>,
    /// Messages received but dropped because the consumer was `in_flight` messages behind.
    pub consumer_behind: BTreeMap<String, u64>,
    /// Messages skipped to keep within [`CaptureOptions::max_rate_hz`], by topic.
    pub throttled: BTreeMap<String, u64>,
    /// Wall time taken, s.
    pub seconds: f64,
}

trait Track {
    fn topic(&self) -> &'static str;
    fn attach<'w, 'a>(&'a self, events: &'w EventLoop) -> Result<Wake<'w, 'a>, RecordError>;
    /// Copies the queued messages out of shared memory (at most one per `min_interval_ns` of
    /// publish time) and hands them to the consumer.
    fn drain(
        &self,
        monitor: &mut DeadlineMonitor,
        since_ns: u64,
        min_interval_ns: u64,
        to_consumer: &crossbeam::channel::Sender<Captured>,
    ) -> Drained;
    fn lost(&self) -> u64;
    fn live_publishers(&self) -> usize;
}

/// What one [`Track::drain`] did besides handing messages over.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Drained {
    /// The consumer's queue was full.
    refused: u64,
    /// Within the minimum interval of the last one taken.
    throttled: u64,
}

struct Typed<T: Topic> {
    subscriber: Subscriber<T>,
    /// Publish stamp of the last message taken.
    last_taken_ns: std::cell::Cell<Option<u64>>,
}

/// Whether a message published at `publish_ns` is taken, `last_taken_ns` the last one taken:
/// the first one, and then the first at least `min_interval_ns` after it.
fn due(last_taken_ns: Option<u64>, publish_ns: u64, min_interval_ns: u64) -> bool {
    last_taken_ns.is_none_or(|last| publish_ns.saturating_sub(last) >= min_interval_ns)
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
        min_interval_ns: u64,
        to_consumer: &crossbeam::channel::Sender<Captured>,
    ) -> Drained {
        let mut drained = Drained::default();
        while let Some(m) = self.subscriber.next_valid(monitor) {
            let stamps = *m.header().message();
            // A latched topic hands over its newest message, older than the capture.
            if stamps.publish_stamp_ns < since_ns {
                continue;
            }
            if !due(
                self.last_taken_ns.get(),
                stamps.publish_stamp_ns,
                min_interval_ns,
            ) {
                drained.throttled += 1;
                continue;
            }
            self.last_taken_ns.set(Some(stamps.publish_stamp_ns));
            let mut bytes = Vec::with_capacity(size_of::<T::Header>() + size_of_val(m.payload()));
            raw::encode::<T>(m.header(), m.payload(), &mut bytes);
            let captured = Captured {
                topic: T::NAME,
                publish_ns: stamps.publish_stamp_ns,
                bytes,
            };
            if to_consumer.try_send(captured).is_err() {
                drained.refused += 1;
            }
        }
        drained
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
    Ok(Box::new(Typed::<T> {
        subscriber,
        last_taken_ns: std::cell::Cell::new(None),
    }))
}

/// Checks topic names before anything is opened or created.
pub(crate) fn check_topics(topics: &[String]) -> Result<(), RecordError> {
    match topics
        .iter()
        .find(|t| !RECORDABLE_TOPICS.contains(&t.as_str()))
    {
        Some(other) => Err(RecordError::UnknownTopic(format!(
            "{other:?}; known: {}",
            RECORDABLE_TOPICS.join(", ")
        ))),
        None => Ok(()),
    }
}

fn tracks(rt: &Runtime, topics: &[String]) -> Result<Vec<Box<dyn Track>>, RecordError> {
    check_topics(topics)?;
    topics
        .iter()
        .map(|topic| match topic.as_str() {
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
            other => unreachable!("{other} passed check_topics"),
        })
        .collect()
}

/// How long every publisher must be gone before the graph counts as ended.
const GRAPH_GONE: Duration = Duration::from_secs(1);

/// Takes `options.topics` of `namespace` as iceoryx2 node `node_name` and runs `consume` on
/// its own thread over the messages, at most `in_flight` of them queued (more are dropped and
/// counted), until `options` or `stop` end the capture; returns what the receiving side saw
/// and what `consume` returned once it has drained the queue.
pub(crate) fn capture<R: Send + 'static>(
    node_name: &str,
    namespace: &str,
    options: &CaptureOptions,
    stop: &AtomicBool,
    in_flight: usize,
    consume: impl FnOnce(crossbeam::channel::Receiver<Captured>) -> Result<R, RecordError>
    + Send
    + 'static,
) -> Result<(CaptureStats, R), RecordError> {
    check_topics(&options.topics)?;
    let min_interval_ns = match options.max_rate_hz {
        None => 0,
        Some(hz) if hz.is_finite() && hz > 0.0 => (1e9 / hz) as u64,
        Some(hz) => {
            return Err(RecordError::Io(format!(
                "max rate {hz} Hz: must be finite and > 0"
            )));
        }
    };
    let rt = Runtime::builder(node_name)
        .namespace(namespace)
        .create()
        .map_err(|e| RecordError::Ipc(format!("{node_name}: {e}")))?;
    let tracks = tracks(&rt, &options.topics)?;
    let events = EventLoop::new().map_err(|e| RecordError::Ipc(e.to_string()))?;
    let wakes = tracks
        .iter()
        .map(|t| t.attach(&events))
        .collect::<Result<Vec<_>, _>>()?;
    let tick = events
        .every(Duration::from_millis(50))
        .map_err(|e| RecordError::Ipc(e.to_string()))?;
    let (to_consumer, from_receiver) = crossbeam::channel::bounded::<Captured>(in_flight);
    let consumer = std::thread::Builder::new()
        .name(format!("{node_name}-out"))
        .spawn(move || consume(from_receiver))
        .map_err(|e| RecordError::Io(format!("consumer thread: {e}")))?;
    let mut stats = CaptureStats::default();
    let mut monitor = DeadlineMonitor::new(None);
    let since = parta_runtime::now_ns();
    let started = Instant::now();
    let (mut seen_publishers, mut publishers_gone_since) = (false, None::<Instant>);
    let run = events.run(Some(stop), |woken| {
        for (t, wake) in tracks.iter().zip(&wakes) {
            if woken.by(wake) {
                let drained = t.drain(&mut monitor, since, min_interval_ns, &to_consumer);
                for (count, by_topic) in [
                    (drained.refused, &mut stats.consumer_behind),
                    (drained.throttled, &mut stats.throttled),
                ] {
                    if count > 0 {
                        *by_topic.entry(t.topic().to_string()).or_default() += count;
                    }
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
    stats.seconds = started.elapsed().as_secs_f64();
    for t in &tracks {
        stats.lost.insert(t.topic().to_string(), t.lost());
    }
    drop(to_consumer);
    let consumed = consumer
        .join()
        .map_err(|_| RecordError::Io(format!("{node_name}: the consumer thread panicked")))??;
    run.map_err(|e| RecordError::Ipc(e.to_string()))?;
    Ok((stats, consumed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_topics_are_refused_by_name_with_the_known_ones() {
        let err = check_topics(&["perception/cloud".into(), "camera/rgb".into()])
            .expect_err("camera/rgb is no topic");
        let text = err.to_string();
        assert!(text.contains("\"camera/rgb\""), "{text}");
        assert!(text.contains("perception/cloud"), "{text}");
        check_topics(
            &RECORDABLE_TOPICS
                .iter()
                .map(|t| t.to_string())
                .collect::<Vec<_>>(),
        )
        .expect("every graph topic can be taken");
    }

    #[test]
    fn a_message_is_due_first_and_then_once_per_interval() {
        assert!(due(None, 5, 1_000), "the first message is always taken");
        assert!(!due(Some(1_000), 1_999, 1_000));
        assert!(due(Some(1_000), 2_000, 1_000), "exactly one interval later");
        assert!(due(Some(1_000), 1_000, 0), "no interval: every message");
        assert!(
            !due(Some(2_000), 1_000, 1),
            "an older stamp never counts as due"
        );
    }

    #[test]
    fn the_default_leaves_out_only_the_label_images() {
        let topics = default_topics();
        assert_eq!(topics.len(), RECORDABLE_TOPICS.len() - 1);
        assert!(!topics.contains(&LabelTopic::NAME));
        assert!(topics.contains(&DepthTopic::NAME));
    }
}

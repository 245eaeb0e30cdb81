//! The graph's topics as the tools see them: names, and a typed probe per topic that records
//! what each received message says about timing without copying its payload.

use parta_runtime::{DeadlineMonitor, EventLoop, Runtime, Subscriber, Wake, now_ns};
use parta_schemas::topics::*;
use parta_schemas::{MotionState, Stamped, Topic};

use crate::IntrospectError;

/// Every topic a parta graph may carry: the graph's in chain order, then `stats` and
/// `bench/ipc`.
pub const KNOWN_TOPICS: [&str; GRAPH_TOPICS.len() + 2] = {
    let mut all = [""; GRAPH_TOPICS.len() + 2];
    let mut i = 0;
    while i < GRAPH_TOPICS.len() {
        all[i] = GRAPH_TOPICS[i];
        i += 1;
    }
    all[i] = StatsTopic::NAME;
    all[i + 1] = BenchTopic::NAME;
    all
};

/// Index of `name` in [`KNOWN_TOPICS`].
pub fn topic_index(name: &str) -> Option<usize> {
    KNOWN_TOPICS.iter().position(|&t| t == name)
}

/// What one received message says, for rates and latency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// Index in [`KNOWN_TOPICS`].
    pub topic: u8,
    /// The publisher's sequence number.
    pub sequence: u64,
    /// The camera frame (or sensor sample) behind the message (ns, `CLOCK_MONOTONIC`).
    pub origin_ns: u64,
    /// When it was published.
    pub publish_ns: u64,
    /// When the tool received it.
    pub receive_ns: u64,
    /// Header plus payload bytes.
    pub bytes: u32,
    /// The goal a `motion/goal` carries, or the goal a `motion/status` reports as running
    /// ([`NO_KEY`] for other statuses and topics).
    pub key: u64,
}

/// [`Record::key`] of messages that name no goal.
pub const NO_KEY: u64 = u64::MAX;

/// A typed subscriber that turns messages into [`Record`]s.
pub(crate) trait Probe {
    /// Index in [`KNOWN_TOPICS`].
    fn topic(&self) -> usize;
    /// Attaches the subscriber's listener to `events`.
    fn attach<'w, 'a>(&'a self, events: &'w EventLoop) -> Result<Wake<'w, 'a>, IntrospectError>;
    /// Receives every queued message, appending one record each (`on_message` sees the
    /// typed message too, for topics whose content the tool reads).
    fn drain(&self, records: &mut Vec<Record>, monitor: &mut DeadlineMonitor, since_ns: u64);
    /// Messages this subscriber missed (queue overflow), invalid messages dropped.
    fn lost_and_invalid(&self) -> (u64, u64);
    /// Registered publishers and subscribers of the topic.
    fn ports(&self) -> (usize, usize);
}

struct TypedProbe<T: Topic> {
    index: usize,
    subscriber: Subscriber<T>,
    key: fn(&T::Header, &[T::Item]) -> u64,
}

fn no_key<H, I>(_: &H, _: &[I]) -> u64 {
    NO_KEY
}

impl<T: Topic> Probe for TypedProbe<T> {
    fn topic(&self) -> usize {
        self.index
    }

    fn attach<'w, 'a>(&'a self, events: &'w EventLoop) -> Result<Wake<'w, 'a>, IntrospectError> {
        events
            .on_message(&self.subscriber)
            .map_err(|e| IntrospectError::Ipc(format!("{}: {e}", T::NAME)))
    }

    fn drain(&self, records: &mut Vec<Record>, monitor: &mut DeadlineMonitor, since_ns: u64) {
        let receive_ns = now_ns();
        while let Some(message) = self.subscriber.next_valid(monitor) {
            let header = *message.header().message();
            // A latched topic hands over its newest message, which may be older than the
            // window: rates and latencies count what was published inside it only.
            if header.publish_stamp_ns < since_ns {
                continue;
            }
            let payload = message.payload();
            records.push(Record {
                topic: self.index as u8,
                sequence: header.sequence,
                origin_ns: header.origin_stamp_ns,
                publish_ns: header.publish_stamp_ns,
                receive_ns,
                bytes: (size_of::<T::Header>() + size_of_val(payload)) as u32,
                key: (self.key)(message.header(), payload),
            });
        }
    }

    fn lost_and_invalid(&self) -> (u64, u64) {
        let stats = self.subscriber.stats();
        (stats.lost, stats.invalid)
    }

    fn ports(&self) -> (usize, usize) {
        self.subscriber.registered_ports()
    }
}

fn probe<T: Topic>(
    rt: &Runtime,
    key: fn(&T::Header, &[T::Item]) -> u64,
) -> Result<Box<dyn Probe>, IntrospectError> {
    let index = topic_index(T::NAME).expect("every probed topic is in KNOWN_TOPICS");
    let subscriber = rt
        .subscriber::<T>()
        .create()
        .map_err(|e| IntrospectError::Ipc(format!("{}: {e}", T::NAME)))?;
    Ok(Box::new(TypedProbe {
        index,
        subscriber,
        key,
    }))
}

fn goal_key(header: &parta_schemas::MotionGoalHeader, _: &[parta_schemas::Waypoint]) -> u64 {
    header.goal_id
}

fn running_goal_key(_: &parta_schemas::PlainHeader, items: &[parta_schemas::MotionStatus]) -> u64 {
    match items.first() {
        Some(s) if s.state == MotionState::Running as u8 => s.goal_id,
        _ => NO_KEY,
    }
}

/// Probes for the topics in `wanted` (names from [`KNOWN_TOPICS`]); `health` and `stats`
/// are read by the watcher itself and `bench/ipc` is no graph topic, so they are skipped.
pub(crate) fn probes(
    rt: &Runtime,
    wanted: &[&str],
) -> Result<Vec<Box<dyn Probe>>, IntrospectError> {
    let mut out = Vec::new();
    for &name in wanted {
        let p = match name {
            DepthTopic::NAME => probe::<DepthTopic>(rt, no_key)?,
            LabelTopic::NAME => probe::<LabelTopic>(rt, no_key)?,
            CloudTopic::NAME => probe::<CloudTopic>(rt, no_key)?,
            PartsTopic::NAME => probe::<PartsTopic>(rt, no_key)?,
            AffordanceTopic::NAME => probe::<AffordanceTopic>(rt, no_key)?,
            MotionGoalTopic::NAME => probe::<MotionGoalTopic>(rt, goal_key)?,
            MotionStatusTopic::NAME => probe::<MotionStatusTopic>(rt, running_goal_key)?,
            RobotSetpointTopic::NAME => probe::<RobotSetpointTopic>(rt, no_key)?,
            RobotStateTopic::NAME => probe::<RobotStateTopic>(rt, no_key)?,
            ObjectStateTopic::NAME => probe::<ObjectStateTopic>(rt, no_key)?,
            _ => continue,
        };
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_topics_are_unique_and_indexed() {
        for (i, name) in KNOWN_TOPICS.iter().enumerate() {
            assert_eq!(topic_index(name), Some(i));
        }
        assert_eq!(topic_index("camera/none"), None);
    }

    #[test]
    fn status_names_a_goal_only_while_running() {
        let status = |state: MotionState| parta_schemas::MotionStatus {
            goal_id: 7,
            state: state as u8,
            ..Default::default()
        };
        let header = parta_schemas::PlainHeader::default();
        assert_eq!(
            running_goal_key(&header, &[status(MotionState::Running)]),
            7
        );
        assert_eq!(
            running_goal_key(&header, &[status(MotionState::Done)]),
            NO_KEY
        );
        assert_eq!(running_goal_key(&header, &[]), NO_KEY);
    }
}

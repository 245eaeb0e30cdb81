//! Watching a running graph for a window: every message's stamps, every node's `stats` and
//! `health`, received in place through a tool's own subscribers.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use parta_runtime::stats::{DecodedStage, decode};
use parta_runtime::{CallbackProgression, DeadlineMonitor, EventLoop, Runtime, Subscriber, now_ns};
use parta_schemas::topics::{HealthTopic, StatsTopic};
use parta_schemas::{HealthKind, Topic, name_from_wire};

use crate::IntrospectError;
use crate::topics::{KNOWN_TOPICS, Record, probes};

/// One node's `stats` message.
#[derive(Debug, Clone)]
pub struct NodeStats {
    /// Node name.
    pub node: String,
    /// Its process.
    pub pid: u32,
    /// The interval the histograms cover (ns, `CLOCK_MONOTONIC`).
    pub interval_start_ns: u64,
    /// End of that interval.
    pub interval_end_ns: u64,
    /// Its stages.
    pub stages: Vec<DecodedStage>,
}

/// One node's `health` message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeHealth {
    /// Process id.
    pub pid: u32,
    /// When it was published.
    pub publish_ns: u64,
    /// Deadline misses since the node started.
    pub deadline_misses: u64,
    /// Invalid messages dropped since the node started.
    pub invalid_messages: u64,
    /// Live heap bytes (0: not counted).
    pub heap_live_bytes: u64,
    /// Whether it reported a deadline miss (else a heartbeat or an invalid message).
    pub deadline_miss: bool,
}

/// Per topic: what the tool's subscriber saw of the service.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicPorts {
    /// Registered publishers at the end of the window.
    pub publishers: usize,
    /// Registered subscribers at the end of the window (the tool's own included).
    pub subscribers: usize,
    /// Messages the tool's subscriber missed (its queue overflowed).
    pub lost: u64,
    /// Invalid messages the tool dropped.
    pub invalid: u64,
}

/// Everything one watch saw.
#[derive(Debug, Clone, Default)]
pub struct Observed {
    /// The namespace watched.
    pub namespace: String,
    /// Start of the window (ns, `CLOCK_MONOTONIC`).
    pub start_ns: u64,
    /// End of the window.
    pub end_ns: u64,
    /// One per message published inside the window, in receive order.
    pub records: Vec<Record>,
    /// `stats` messages published inside the window.
    pub stats: Vec<NodeStats>,
    /// `health` messages, by node name, in order.
    pub health: std::collections::BTreeMap<String, Vec<NodeHealth>>,
    /// By topic name.
    pub ports: std::collections::BTreeMap<String, TopicPorts>,
    /// `stats` messages that could not be decoded (each named).
    pub stats_errors: Vec<String>,
}

/// Subscribes to `topics` of `namespace` (names from [`KNOWN_TOPICS`]; `health` and
/// `stats` always) and records for `window`, or until `stop` is set. The subscribers are
/// event-driven, so the tool sleeps while the graph is quiet; every wake costs the
/// publishers nothing more than the notification they already send.
pub fn watch(
    namespace: &str,
    topics: &[&str],
    window: Duration,
    stop: &AtomicBool,
) -> Result<Observed, IntrospectError> {
    let rt = Runtime::builder(&format!("parta-observer-{}", std::process::id()))
        .namespace(namespace)
        .create()
        .map_err(|e| IntrospectError::Ipc(format!("observer node: {e}")))?;
    let probes = probes(&rt, topics)?;
    let health: Subscriber<HealthTopic> = rt
        .subscriber::<HealthTopic>()
        .create()
        .map_err(|e| IntrospectError::Ipc(format!("health: {e}")))?;
    let stats: Subscriber<StatsTopic> = rt
        .subscriber::<StatsTopic>()
        .create()
        .map_err(|e| IntrospectError::Ipc(format!("stats: {e}")))?;
    let events = EventLoop::new().map_err(|e| IntrospectError::Ipc(e.to_string()))?;
    let wakes = probes
        .iter()
        .map(|p| p.attach(&events))
        .collect::<Result<Vec<_>, _>>()?;
    let on_health = events
        .on_message(&health)
        .map_err(|e| IntrospectError::Ipc(format!("health: {e}")))?;
    let on_stats = events
        .on_message(&stats)
        .map_err(|e| IntrospectError::Ipc(format!("stats: {e}")))?;
    let tick = events
        .every(Duration::from_millis(50))
        .map_err(|e| IntrospectError::Ipc(e.to_string()))?;

    let mut out = Observed {
        namespace: namespace.to_string(),
        start_ns: now_ns(),
        ..Default::default()
    };
    let since = out.start_ns;
    let mut monitor = DeadlineMonitor::new(None);
    let started = Instant::now();
    events
        .run(Some(stop), |woken| {
            for (probe, wake) in probes.iter().zip(&wakes) {
                if woken.by(wake) {
                    probe.drain(&mut out.records, &mut monitor, since);
                }
            }
            if woken.by(&on_health) {
                while let Some(m) = health.next_valid(&mut monitor) {
                    out.records.push(plain_record(
                        HealthTopic::NAME,
                        m.header().message,
                        size_of::<parta_schemas::HealthReport>(),
                    ));
                    let r = m.payload()[0];
                    let node = name_from_wire(&r.node).unwrap_or("?").to_string();
                    out.health.entry(node).or_default().push(NodeHealth {
                        pid: r.pid,
                        publish_ns: m.header().message.publish_stamp_ns,
                        deadline_misses: r.deadline_misses,
                        invalid_messages: r.invalid_messages,
                        heap_live_bytes: r.heap_live_bytes,
                        deadline_miss: r.kind == HealthKind::DeadlineMiss as u8,
                    });
                }
            }
            if woken.by(&on_stats) {
                while let Some(m) = stats.next_valid(&mut monitor) {
                    let h = m.header();
                    if h.message.publish_stamp_ns < since {
                        continue;
                    }
                    out.records
                        .push(plain_record(StatsTopic::NAME, h.message, m.payload().len()));
                    let node = name_from_wire(&h.node).unwrap_or("?").to_string();
                    match decode(h, m.payload()) {
                        Ok(stages) => out.stats.push(NodeStats {
                            node,
                            pid: h.pid,
                            interval_start_ns: h.interval_start_ns,
                            interval_end_ns: h.interval_end_ns,
                            stages,
                        }),
                        Err(e) => out.stats_errors.push(format!("{node}: {e}")),
                    }
                }
            }
            let _ = woken.by(&tick);
            if started.elapsed() >= window || stop.load(Ordering::Relaxed) {
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        })
        .map_err(|e| IntrospectError::Ipc(e.to_string()))?;
    out.end_ns = now_ns();
    for (topic, (publishers, subscribers), stats) in [
        (HealthTopic::NAME, health.registered_ports(), health.stats()),
        (StatsTopic::NAME, stats.registered_ports(), stats.stats()),
    ] {
        out.ports.insert(
            topic.to_string(),
            TopicPorts {
                publishers,
                subscribers,
                lost: stats.lost,
                invalid: stats.invalid,
            },
        );
    }
    for probe in &probes {
        let (publishers, subscribers) = probe.ports();
        let (lost, invalid) = probe.lost_and_invalid();
        out.ports.insert(
            KNOWN_TOPICS[probe.topic()].to_string(),
            TopicPorts {
                publishers,
                subscribers,
                lost,
                invalid,
            },
        );
    }
    Ok(out)
}

fn plain_record(topic: &str, header: parta_schemas::MessageHeader, payload_bytes: usize) -> Record {
    Record {
        topic: crate::topics::topic_index(topic).expect("known topic") as u8,
        sequence: header.sequence,
        origin_ns: header.origin_stamp_ns,
        publish_ns: header.publish_stamp_ns,
        receive_ns: now_ns(),
        bytes: payload_bytes as u32,
        key: crate::topics::NO_KEY,
    }
}

//! Deadline accounting and the `health` service.

use std::time::Duration;

use parta_schemas::topics::HealthTopic;
use parta_schemas::{HealthKind, HealthReport, PlainHeader, wire_name};
use tracing::warn;

use crate::stats::{Stage, StatsReporter};
use crate::{Publisher, Runtime, RuntimeError, now_ns};

/// Publishes this node's [`HealthReport`]s (heartbeats and deadline misses) and its `stats`
/// (latency histograms per report interval).
pub struct HealthReporter {
    publisher: Publisher<HealthTopic>,
    stats: StatsReporter,
    node: [u8; parta_schemas::WIRE_NAME_LEN],
    clock: parta_schemas::GraphClock,
}

impl HealthReporter {
    /// Opens the `health` and `stats` publishers for this node.
    pub fn new(rt: &Runtime) -> Result<Self, RuntimeError> {
        Ok(Self {
            publisher: rt.publisher::<HealthTopic>().create()?,
            stats: StatsReporter::new(rt)?,
            node: wire_name(rt.name()),
            clock: rt.clock(),
        })
    }

    fn publish(&mut self, kind: HealthKind, subject: &str, misses: u64, invalid: u64) {
        // Atomic loads only: heartbeats also come from the trajectory's real-time cycle.
        let heap = crate::heap::usage();
        let report = HealthReport {
            node: self.node,
            subject: wire_name(subject),
            kind: kind as u8,
            clock: self.clock as u8,
            deadline_misses: misses,
            invalid_messages: invalid,
            pid: std::process::id(),
            heap_live_bytes: heap.map_or(0, |h| h.live_bytes as u64),
            heap_peak_bytes: heap.map_or(0, |h| h.peak_bytes as u64),
            ..Default::default()
        };
        let now = now_ns();
        if let Err(e) = self
            .publisher
            .publish_copy(PlainHeader::default(), &[report], now)
        {
            warn!("health report not published: {e}");
        }
    }
}

/// Counts missed deadlines and invalid messages, logs each and reports it on `health`.
pub struct DeadlineMonitor {
    health: Option<HealthReporter>,
    misses: u64,
    invalid: u64,
    last_heartbeat: Option<std::time::Instant>,
}

impl DeadlineMonitor {
    /// A monitor that reports through `health` (or only logs, when `None`). With a reporter
    /// it announces the node at once (a heartbeat: the node's name, pid and clock), so an
    /// observer learns of every node that started, also of one that never beats again.
    pub fn new(health: Option<HealthReporter>) -> Self {
        let mut monitor = Self {
            health,
            misses: 0,
            invalid: 0,
            last_heartbeat: None,
        };
        monitor.heartbeat();
        monitor
    }

    /// Records that `subject` (a topic or stage) missed `deadline`.
    pub fn missed(&mut self, subject: &str, deadline: Duration) {
        self.misses += 1;
        warn!(
            subject,
            deadline_ms = deadline.as_secs_f64() * 1e3,
            total = self.misses,
            "deadline missed"
        );
        let (misses, invalid) = (self.misses, self.invalid);
        if let Some(health) = &mut self.health {
            health.publish(HealthKind::DeadlineMiss, subject, misses, invalid);
        }
    }

    /// Records that a message on `subject` was dropped as invalid.
    pub fn invalid_message(&mut self, subject: &str, reason: &dyn core::fmt::Display) {
        self.invalid += 1;
        warn!(subject, total = self.invalid, "dropped message: {reason}");
        let (misses, invalid) = (self.misses, self.invalid);
        if let Some(health) = &mut self.health {
            health.publish(HealthKind::InvalidMessage, subject, misses, invalid);
        }
    }

    /// Publishes a heartbeat with the running counters.
    pub fn heartbeat(&mut self) {
        let (misses, invalid) = (self.misses, self.invalid);
        self.last_heartbeat = Some(std::time::Instant::now());
        if let Some(health) = &mut self.health {
            health.publish(HealthKind::Heartbeat, "", misses, invalid);
        }
    }

    /// Publishes a heartbeat if the last one is `period` old: for loops that wake often and
    /// keep no report timer of their own.
    pub fn heartbeat_every(&mut self, period: Duration) {
        if self.last_heartbeat.is_none_or(|t| t.elapsed() >= period) {
            self.heartbeat();
        }
    }

    /// Publishes the report interval's latency histograms on `stats` (nothing without a
    /// reporter). Encodes into a buffer reserved at start: for report intervals, not for a
    /// real-time cycle.
    pub fn publish_stats(&mut self, stages: &[Stage<'_>]) {
        if let Some(health) = &mut self.health {
            health.stats.publish(stages);
        }
    }

    /// Deadline misses so far.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Invalid messages so far.
    pub fn invalid(&self) -> u64 {
        self.invalid
    }
}

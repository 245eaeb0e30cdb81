//! Latency histograms: per hop (publish → receive) and end to end (origin → receive).

use hdrhistogram::Histogram;

/// Highest latency the histograms track: 60 s (larger values are clamped).
const MAX_TRACKABLE_NS: u64 = 60_000_000_000;

/// Records hop and end-to-end latency in nanoseconds, 3 significant digits.
pub struct LatencyRecorder {
    hop: Histogram<u64>,
    end_to_end: Histogram<u64>,
    /// Hop latency since the last [`take_hop_interval`](Self::take_hop_interval): what a
    /// node's periodic summary reports, so a long run shows whether a hop got slower.
    hop_interval: Histogram<u64>,
}

impl Default for LatencyRecorder {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyRecorder {
    /// An empty recorder. Allocates its buckets once; recording never allocates.
    pub fn new() -> Self {
        let histogram = || {
            Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3)
                .expect("constant histogram bounds are valid")
        };
        Self {
            hop: histogram(),
            end_to_end: histogram(),
            hop_interval: histogram(),
        }
    }

    /// Records one message's hop and end-to-end latency (ns).
    pub fn record(&mut self, hop_ns: u64, end_to_end_ns: u64) {
        self.hop.saturating_record(hop_ns.max(1));
        self.hop_interval.saturating_record(hop_ns.max(1));
        self.end_to_end.saturating_record(end_to_end_ns.max(1));
    }

    /// Hop latency since the last [`take_hop_interval`](Self::take_hop_interval) (or the
    /// start).
    pub fn hop_interval(&self) -> &Histogram<u64> {
        &self.hop_interval
    }

    /// Hop latency since the previous call (or the start), and starts the next interval.
    pub fn take_hop_interval(&mut self) -> LatencySummary {
        let summary = LatencySummary::of(&self.hop_interval);
        self.hop_interval.reset();
        summary
    }

    /// Hop latency so far.
    pub fn hop(&self) -> LatencySummary {
        LatencySummary::of(&self.hop)
    }

    /// End-to-end latency so far.
    pub fn end_to_end(&self) -> LatencySummary {
        LatencySummary::of(&self.end_to_end)
    }

    /// Forgets everything recorded.
    pub fn reset(&mut self) {
        self.hop.reset();
        self.end_to_end.reset();
        self.hop_interval.reset();
    }
}

/// Percentiles of a latency histogram, nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatencySummary {
    /// Number of samples.
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest, ns.
    pub max_ns: u64,
}

impl LatencySummary {
    /// Summarises a histogram of nanosecond values.
    pub fn of(histogram: &Histogram<u64>) -> Self {
        if histogram.is_empty() {
            return Self::default();
        }
        Self {
            count: histogram.len(),
            p50_ns: histogram.value_at_quantile(0.50),
            p99_ns: histogram.value_at_quantile(0.99),
            p999_ns: histogram.value_at_quantile(0.999),
            max_ns: histogram.max(),
        }
    }
}

impl core::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let us = |ns: u64| ns as f64 / 1e3;
        write!(
            f,
            "n={} p50={:.1}µs p99={:.1}µs p99.9={:.1}µs max={:.1}µs",
            self.count,
            us(self.p50_ns),
            us(self.p99_ns),
            us(self.p999_ns),
            us(self.max_ns)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_follow_recorded_values() {
        let mut recorder = LatencyRecorder::new();
        for i in 1..=1000u64 {
            recorder.record(i * 1_000, i * 2_000);
        }
        let hop = recorder.hop();
        assert_eq!(hop.count, 1000);
        assert!((499_000..=501_000).contains(&hop.p50_ns), "{hop:?}");
        assert!((989_000..=991_000).contains(&hop.p99_ns), "{hop:?}");
        let e2e = recorder.end_to_end();
        assert!((998_000..=1_002_000).contains(&e2e.p50_ns), "{e2e:?}");
        recorder.reset();
        assert_eq!(recorder.hop().count, 0);
    }

    #[test]
    fn the_hop_interval_holds_what_came_since_it_was_last_taken() {
        let mut recorder = LatencyRecorder::new();
        for _ in 0..10 {
            recorder.record(1_000, 1_000);
        }
        let first = recorder.take_hop_interval();
        assert_eq!(first.count, 10);
        assert!((990..=1_010).contains(&first.p50_ns), "{first:?}");
        for _ in 0..5 {
            recorder.record(1_000_000, 1_000_000);
        }
        let second = recorder.take_hop_interval();
        assert_eq!(second.count, 5);
        assert!((999_000..=1_001_000).contains(&second.p50_ns), "{second:?}");
        assert_eq!(recorder.take_hop_interval().count, 0);
        // The whole run is kept apart.
        assert_eq!(recorder.hop().count, 15);
    }

    #[test]
    fn huge_values_are_clamped_not_lost() {
        let mut recorder = LatencyRecorder::new();
        recorder.record(u64::MAX, 0);
        assert_eq!(recorder.hop().count, 1);
    }
}

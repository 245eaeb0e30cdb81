//! The node kit: the pieces every parta process's loop is made of, written once.
//!
//! A node is settings + ports + a loop. The loop of nearly every node has the same shape:
//!
//! 1. an [`EventLoop`] that wakes on subscribers' notifications and on intervals (report,
//!    late-subscriber service), and stops on SIGINT/SIGTERM or the caller's stop flag;
//! 2. on a wake, [`Subscriber::take_newest`](crate::Subscriber::take_newest) or
//!    [`Subscriber::drain`](crate::Subscriber::drain), which count invalid messages on `health`
//!    through the [`DeadlineMonitor`] and log transport failures;
//! 3. the node's own compute, timed by a [`FrameTimer`] that reports a missed deadline;
//! 4. a publish whose failure is logged once per failure streak by a [`SendLatch`];
//! 5. on the report interval, an info summary from [`FrameTimer::interval`] and a heartbeat.
//!
//! `examples/minimal_node.rs` in this crate is a complete node in this shape (subscribe,
//! compute, publish, deadline), run by a test.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};
use parta_schemas::Topic;
use tracing::error;

use crate::{DeadlineMonitor, Ipc, LatencySummary, RuntimeError, Subscriber, SubscriberStats};

/// iceoryx2's WaitSet over parta's service flavour; [`EventLoop`] is the way nodes use it.
type WaitSet = iceoryx2::waitset::WaitSet<Ipc>;

/// Highest duration the kit's histograms track: 10 minutes (larger values are clamped). Long
/// enough for a policy's whole motion, fine enough (3 significant digits) for a 1 kHz cycle.
pub const MAX_TRACKED_NS: u64 = 600_000_000_000;

/// A histogram of nanosecond durations, 1 ns to [`MAX_TRACKED_NS`], 3 significant digits.
/// Allocates its buckets once; `saturating_record` never allocates.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_TRACKED_NS, 3).expect("constant histogram bounds are valid")
}

/// The `q` quantile of a nanosecond histogram, in milliseconds (0 when empty).
pub fn quantile_ms(h: &Histogram<u64>, q: f64) -> f64 {
    if h.is_empty() {
        0.0
    } else {
        h.value_at_quantile(q) as f64 * 1e-6
    }
}

/// Why an [`EventLoop`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// SIGINT or SIGTERM.
    TerminationRequest,
    /// The caller's stop flag was set.
    StopFlag,
    /// The wake handler returned [`CallbackProgression::Stop`].
    ByHandler,
}

impl Stopped {
    /// A word for logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Stopped::TerminationRequest => "termination request",
            Stopped::StopFlag => "stop flag",
            Stopped::ByHandler => "handler",
        }
    }
}

/// What one pass of [`EventLoop::wait_once`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited {
    /// An attachment fired, the timeout passed or a signal cut the wait short: look at the
    /// queues.
    Woke,
    /// SIGINT or SIGTERM: stop.
    TerminationRequest,
}

/// A node's WaitSet: wakes on subscribers and intervals, never busy-polls, and stops on
/// SIGINT/SIGTERM. A wait that another signal interrupted (SIGCONT after a SIGSTOP, a
/// profiler) is resumed, never taken for a stop. Errors are [`RuntimeError::WaitSet`], naming
/// what was attached or waited on.
pub struct EventLoop {
    waitset: WaitSet,
}

/// One attachment of an [`EventLoop`]; keep it alive as long as the loop should wake on it.
pub struct Wake<'w, 'a> {
    guard: WaitSetGuard<'w, 'a, Ipc>,
}

/// The attachment that woke the loop, handed to the wake handler.
pub struct Woken {
    id: WaitSetAttachmentId<Ipc>,
}

impl Woken {
    /// Whether `wake` fired: its subscriber has news, or its interval came round.
    pub fn by(&self, wake: &Wake<'_, '_>) -> bool {
        self.id.has_event_from(&wake.guard)
    }

    /// Whether `wake` (an [`EventLoop::on_message_within`]) saw no news within its deadline.
    pub fn missed(&self, wake: &Wake<'_, '_>) -> bool {
        self.id.has_missed_deadline(&wake.guard)
    }
}

fn waitset_error(
    what: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> RuntimeError {
    RuntimeError::WaitSet {
        what,
        source: Box::new(e),
    }
}

impl EventLoop {
    /// A WaitSet that reports termination requests instead of letting them kill the process.
    pub fn new() -> Result<Self, RuntimeError> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| waitset_error("creating the waitset", e))?;
        Ok(Self { waitset })
    }

    /// Wakes the loop whenever `subscriber`'s topic has news.
    ///
    /// # Panics
    /// For a polling subscriber (it has no listener), as [`Subscriber::listener`] does.
    pub fn on_message<'a, T: Topic>(
        &self,
        subscriber: &'a Subscriber<T>,
    ) -> Result<Wake<'_, 'a>, RuntimeError> {
        let guard = self
            .waitset
            .attach_notification(subscriber.listener())
            .map_err(|e| waitset_error(T::NAME, e))?;
        Ok(Wake { guard })
    }

    /// Wakes the loop whenever `subscriber`'s topic has news, and also once `deadline` passed
    /// without any ([`Woken::missed`]).
    pub fn on_message_within<'a, T: Topic>(
        &self,
        subscriber: &'a Subscriber<T>,
        deadline: Duration,
    ) -> Result<Wake<'_, 'a>, RuntimeError> {
        let guard = self
            .waitset
            .attach_deadline(subscriber.listener(), deadline)
            .map_err(|e| waitset_error(T::NAME, e))?;
        Ok(Wake { guard })
    }

    /// Wakes the loop on each of `ticker`'s due times (sub-millisecond periods, which
    /// [`every`](Self::every) cannot keep).
    pub fn on_ticker<'a>(&self, ticker: &'a crate::Ticker) -> Result<Wake<'_, 'a>, RuntimeError> {
        let guard = self
            .waitset
            .attach_notification(ticker)
            .map_err(|e| waitset_error("a ticker", e))?;
        Ok(Wake { guard })
    }

    /// Wakes the loop every `period`.
    pub fn every(&self, period: Duration) -> Result<Wake<'_, 'static>, RuntimeError> {
        let guard = self
            .waitset
            .attach_interval(period)
            .map_err(|e| waitset_error("an interval", e))?;
        Ok(Wake { guard })
    }

    /// Runs until SIGINT/SIGTERM, until `stop` is set (looked at after every wake), or until
    /// `on_wake` returns [`CallbackProgression::Stop`]; `on_wake` runs once per attachment
    /// that fired.
    pub fn run(
        &self,
        stop: Option<&AtomicBool>,
        mut on_wake: impl FnMut(&Woken) -> CallbackProgression,
    ) -> Result<Stopped, RuntimeError> {
        let stopped = std::cell::Cell::new(None);
        let mut handler = |id: WaitSetAttachmentId<Ipc>| {
            if on_wake(&Woken { id }) == CallbackProgression::Stop {
                stopped.set(Some(Stopped::ByHandler));
                return CallbackProgression::Stop;
            }
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                stopped.set(Some(Stopped::StopFlag));
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        };
        loop {
            match self
                .waitset
                .wait_and_process(&mut handler)
                .map_err(|e| waitset_error("waiting", e))?
            {
                WaitSetRunResult::TerminationRequest => return Ok(Stopped::TerminationRequest),
                WaitSetRunResult::Interrupt => continue,
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {
                    if let Some(stopped) = stopped.get() {
                        return Ok(stopped);
                    }
                }
            }
        }
    }

    /// Waits once, at most `timeout`, for any attachment; for loops that drain their queues
    /// themselves after every wake (the handler-per-attachment shape of [`run`](Self::run)
    /// does not fit them).
    pub fn wait_once(&self, timeout: Duration) -> Result<Waited, RuntimeError> {
        let result = self
            .waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| waitset_error("waiting", e))?;
        Ok(match result {
            WaitSetRunResult::TerminationRequest => Waited::TerminationRequest,
            _ => Waited::Woke,
        })
    }
}

/// Times a node's frames (take the input → publish the result) against a deadline: every
/// frame goes into the run's histogram and the current report interval's; a frame over the
/// deadline counts a miss and is reported on `health`. Recording never allocates.
pub struct FrameTimer {
    deadline: Duration,
    subject: &'static str,
    run: Histogram<u64>,
    interval: Histogram<u64>,
    misses: u64,
}

impl FrameTimer {
    /// A timer for frames whose result goes out on `subject` (a topic name), due within
    /// `deadline`.
    pub fn new(subject: &'static str, deadline: Duration) -> Self {
        Self {
            deadline,
            subject,
            run: histogram(),
            interval: histogram(),
            misses: 0,
        }
    }

    /// A timer that only records: no deadline to miss (a stage whose time is reported, not
    /// bounded).
    pub fn without_deadline(subject: &'static str) -> Self {
        Self::new(subject, Duration::MAX)
    }

    /// Ends the frame `started` at: records it and reports a missed deadline on `monitor`.
    /// Returns the frame's duration.
    pub fn finish(&mut self, started: Instant, monitor: &mut DeadlineMonitor) -> Duration {
        self.record(started.elapsed(), monitor)
    }

    /// Records a frame that took `elapsed`, as [`finish`](Self::finish) does.
    pub fn record(&mut self, elapsed: Duration, monitor: &mut DeadlineMonitor) -> Duration {
        let ns = (elapsed.as_nanos() as u64).max(1);
        self.run.saturating_record(ns);
        self.interval.saturating_record(ns);
        if elapsed > self.deadline {
            self.misses += 1;
            monitor.missed(self.subject, self.deadline);
        }
        elapsed
    }

    /// Frames over the deadline so far.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The topic the timed frames' results go out on.
    pub fn subject(&self) -> &'static str {
        self.subject
    }

    /// The deadline.
    pub fn deadline(&self) -> Duration {
        self.deadline
    }

    /// Frames of the current report interval; [`next_interval`](Self::next_interval) starts
    /// the next one.
    pub fn interval(&self) -> &Histogram<u64> {
        &self.interval
    }

    /// Starts a new report interval.
    pub fn next_interval(&mut self) {
        self.interval.reset();
    }

    /// Every frame of the run.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary::of(&self.run)
    }
}

/// What every frame-processing node (sensor, segmenter, affordance) reports about its inputs
/// and outputs, beside its own counts: embed it in the node's report (`#[serde(flatten)]`
/// keeps the report's JSON flat) and [`update`](Self::update) it from the node's subscribers,
/// [`FrameTimer`] and [`SendLatch`].
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct FrameCounts {
    /// Input messages that failed schema validation (all inputs).
    pub invalid: u64,
    /// Frames skipped because a newer one was queued (the input that paces the frames).
    pub skipped: u64,
    /// Input messages lost to queue overflow before the node saw them (all inputs).
    pub lost: u64,
    /// Frames over the deadline.
    pub deadline_misses: u64,
    /// Results that could not be published.
    pub send_failures: u64,
    /// Per-frame time, ns.
    pub compute: LatencySummary,
}

impl FrameCounts {
    /// Takes the counts as they stand: `pacing` is the input whose messages make the frames,
    /// `others` the rest.
    pub fn update(
        &mut self,
        pacing: &SubscriberStats,
        others: &[SubscriberStats],
        frames: &FrameTimer,
        sends: &SendLatch,
    ) {
        let all = || std::iter::once(pacing).chain(others);
        self.invalid = all().map(|s| s.invalid).sum();
        self.skipped = pacing.skipped;
        self.lost = all().map(|s| s.lost).sum();
        self.deadline_misses = frames.misses();
        self.send_failures = sends.failures();
        self.compute = frames.summary();
    }

    /// Ends a report interval: publishes the interval's compute histogram and the pacing
    /// input's hop latency histogram on `stats` (what `parta profile` reads); logs `label`,
    /// the node's own counts (`own`, `key=value` words) and these counts with the interval's
    /// compute quantiles (`compute_p50_ms` … `compute_max_ms`), the pacing input's hop latency
    /// (`hop_p50_ms`, `hop_p99_ms`, `hop_max_ms`) and the process's memory (`heap_live_mib`,
    /// `heap_peak_mib` where the binary counts its heap, see [`crate::heap`]; `rss_anon_mib`)
    /// at info; starts the next interval and beats on `health`.
    pub fn end_interval<T: Topic>(
        &self,
        label: &str,
        own: &dyn std::fmt::Display,
        pacing: &Subscriber<T>,
        frames: &mut FrameTimer,
        monitor: &mut DeadlineMonitor,
    ) {
        let ((), pacing_hop) = pacing.end_hop_interval(|hop| {
            monitor.publish_stats(&[
                crate::stats::Stage {
                    kind: parta_schemas::StageKind::Compute,
                    topic: frames.subject(),
                    histogram: frames.interval(),
                },
                crate::stats::Stage {
                    kind: parta_schemas::StageKind::Receive,
                    topic: T::NAME,
                    histogram: hop,
                },
            ]);
        });
        let h = frames.interval();
        let heap = crate::heap::usage();
        let ms = |ns: u64| ns as f64 / 1e6;
        tracing::info!(
            hop_p50_ms = ms(pacing_hop.p50_ns),
            hop_p99_ms = ms(pacing_hop.p99_ns),
            hop_max_ms = ms(pacing_hop.max_ns),
            heap_live_mib = heap.map(|u| u.live_mib()),
            heap_peak_mib = heap.map(|u| u.peak_mib()),
            rss_anon_mib = crate::heap::Resident::current().map(|r| r.anonymous_mib()),
            invalid = self.invalid,
            skipped = self.skipped,
            lost = self.lost,
            deadline_misses = self.deadline_misses,
            send_failures = self.send_failures,
            compute_p50_ms = quantile_ms(h, 0.5),
            compute_p90_ms = quantile_ms(h, 0.9),
            compute_p99_ms = quantile_ms(h, 0.99),
            compute_max_ms = quantile_ms(h, 1.0),
            "{label} {own}"
        );
        frames.next_interval();
        monitor.heartbeat();
    }
}

impl std::fmt::Display for FrameCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "invalid={} skipped={} lost={} deadline_misses={} send_failures={} | compute {}",
            self.invalid,
            self.skipped,
            self.lost,
            self.deadline_misses,
            self.send_failures,
            self.compute
        )
    }
}

/// Counts failed sends and logs the first of each streak: a publisher that cannot send (no
/// shared memory to loan, say) fails on every frame until it recovers, and one line per frame
/// would bury the cause. The next success re-arms the log.
#[derive(Debug, Default)]
pub struct SendLatch {
    failures: u64,
    logged: bool,
}

impl SendLatch {
    /// A send went out: the next failure is logged again.
    pub fn sent(&mut self) {
        self.logged = false;
    }

    /// A send of `what` (a topic) failed with `error`: counted, logged if first of its streak.
    pub fn failed(&mut self, what: &str, sequence: u64, error: &dyn std::fmt::Display) {
        self.failures += 1;
        if !self.logged {
            self.logged = true;
            error!(topic = what, sequence, "not published: {error}");
        }
    }

    /// Failed sends so far.
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_timer_counts_misses_and_keeps_intervals_apart() {
        let mut monitor = DeadlineMonitor::new(None);
        let mut timer = FrameTimer::new("t", Duration::from_millis(5));
        let now = Instant::now();
        timer.finish(now, &mut monitor);
        assert_eq!((timer.misses(), monitor.misses()), (0, 0));
        let long_ago = now - Duration::from_millis(50);
        let took = timer.finish(long_ago, &mut monitor);
        assert!(took >= Duration::from_millis(50), "{took:?}");
        assert_eq!((timer.misses(), monitor.misses()), (1, 1));
        assert_eq!(timer.interval().len(), 2);
        assert!(quantile_ms(timer.interval(), 1.0) >= 50.0);
        timer.next_interval();
        assert_eq!(timer.interval().len(), 0);
        assert_eq!(quantile_ms(timer.interval(), 0.5), 0.0);
        assert_eq!(timer.summary().count, 2, "the run keeps every frame");
    }

    #[test]
    fn send_latch_counts_every_failure_and_rearms_on_success() {
        let mut latch = SendLatch::default();
        latch.failed("t", 1, &"full");
        assert!(latch.logged);
        latch.failed("t", 2, &"full");
        assert_eq!(latch.failures(), 2);
        latch.sent();
        assert!(!latch.logged);
        latch.failed("t", 3, &"full");
        assert!(latch.logged);
        assert_eq!(latch.failures(), 3);
    }

    #[test]
    fn frame_counts_sum_every_input_but_skip_only_the_pacing_one() {
        let stats = |invalid, skipped, lost| SubscriberStats {
            invalid,
            skipped,
            lost,
            ..SubscriberStats::default()
        };
        let mut monitor = DeadlineMonitor::new(None);
        let mut frames = FrameTimer::new("t", Duration::from_millis(5));
        frames.finish(Instant::now() - Duration::from_millis(20), &mut monitor);
        let mut sends = SendLatch::default();
        sends.failed("t", 1, &"full");
        let mut counts = FrameCounts::default();
        counts.update(&stats(1, 2, 3), &[stats(10, 20, 30)], &frames, &sends);
        assert_eq!(
            (counts.invalid, counts.skipped, counts.lost),
            (11, 2, 33),
            "{counts}"
        );
        assert_eq!((counts.deadline_misses, counts.send_failures), (1, 1));
        assert_eq!(counts.compute.count, 1);
        let text = counts.to_string();
        assert!(
            text.starts_with("invalid=11 skipped=2 lost=33 deadline_misses=1"),
            "{text}"
        );
    }

    #[test]
    fn histogram_tracks_ten_minutes_and_clamps_beyond() {
        let mut h = histogram();
        h.saturating_record(MAX_TRACKED_NS * 2);
        assert_eq!(h.len(), 1);
        assert!(quantile_ms(&h, 1.0) >= 599_000.0);
    }
}

//! Wall-clock deadlines of the episode's stages and the reaction to a miss.

use std::cell::Cell;
use std::time::Duration;

use crate::settings::DeadlineReaction;

/// A source of `CLOCK_MONOTONIC`-like nanoseconds; tests inject a manual one.
pub trait Clock {
    /// Now, ns.
    fn now_ns(&self) -> u64;
}

/// The host's `CLOCK_MONOTONIC` (the clock message stamps use).
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        parta_runtime::now_ns()
    }
}

/// A clock that moves only when told to.
#[derive(Debug, Default)]
pub struct ManualClock(Cell<u64>);

impl ManualClock {
    /// A clock at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self(Cell::new(start_ns))
    }

    /// Moves the clock forward.
    pub fn advance(&self, by: Duration) {
        self.0.set(self.0.get() + by.as_nanos() as u64);
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.0.get()
    }
}

/// A stage whose duration is watched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Waiting for a usable `perception/affordance` result.
    Perception,
    /// One goal, from sending it to its terminal status.
    Motion,
    /// The whole episode.
    Episode,
}

impl Stage {
    /// The subject the miss is reported under on `health` (≤ 32 bytes).
    pub fn subject(self) -> &'static str {
        match self {
            Stage::Perception => "policy/perception",
            Stage::Motion => "policy/motion",
            Stage::Episode => "policy/episode",
        }
    }
}

/// One running deadline: a stage, when it started, how long it may take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deadline {
    /// The stage watched.
    pub stage: Stage,
    /// Start, ns.
    pub started_ns: u64,
    /// Allowed duration.
    pub limit: Duration,
}

impl Deadline {
    /// A deadline starting now.
    pub fn start(stage: Stage, limit: Duration, clock: &dyn Clock) -> Self {
        Self {
            stage,
            started_ns: clock.now_ns(),
            limit,
        }
    }

    /// When it expires, ns.
    pub fn expires_ns(&self) -> u64 {
        self.started_ns.saturating_add(self.limit.as_nanos() as u64)
    }

    /// Whether it has passed.
    pub fn missed(&self, clock: &dyn Clock) -> bool {
        clock.now_ns() >= self.expires_ns()
    }

    /// Time left (zero once missed).
    pub fn remaining(&self, clock: &dyn Clock) -> Duration {
        Duration::from_nanos(self.expires_ns().saturating_sub(clock.now_ns()))
    }
}

/// What to do about a miss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Wait again / redo the step; the value counts the retries in a row so far.
    Retry(u32),
    /// End the episode.
    Abort,
}

/// The reaction state machine: a stage configured to `retry` is retried at most
/// `max_retries` times in a row (a stage completed in time resets the count), the next miss
/// aborts; a stage configured to `abort` aborts at once. The episode deadline always aborts.
#[derive(Debug, Clone, PartialEq)]
pub struct Reactor {
    max_retries: u32,
    perception: DeadlineReaction,
    motion: DeadlineReaction,
    in_a_row: u32,
}

impl Reactor {
    /// A reactor with no misses yet.
    pub fn new(perception: DeadlineReaction, motion: DeadlineReaction, max_retries: u32) -> Self {
        Self {
            max_retries,
            perception,
            motion,
            in_a_row: 0,
        }
    }

    /// Decides about a miss of `stage`.
    pub fn missed(&mut self, stage: Stage) -> Decision {
        let reaction = match stage {
            Stage::Perception => self.perception,
            Stage::Motion => self.motion,
            Stage::Episode => DeadlineReaction::Abort,
        };
        match reaction {
            DeadlineReaction::Retry if self.in_a_row < self.max_retries => {
                self.in_a_row += 1;
                Decision::Retry(self.in_a_row)
            }
            _ => Decision::Abort,
        }
    }

    /// A stage finished in time: the retries in a row start again from zero.
    pub fn completed(&mut self) {
        self.in_a_row = 0;
    }

    /// Retries in a row so far.
    pub fn retries_in_a_row(&self) -> u32 {
        self.in_a_row
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retries_up_to_the_limit_then_aborts() {
        let clock = ManualClock::new(1_000);
        let limit = Duration::from_millis(300);
        let mut reactor = Reactor::new(DeadlineReaction::Retry, DeadlineReaction::Abort, 2);
        let mut decisions = Vec::new();
        let mut deadline = Deadline::start(Stage::Perception, limit, &clock);
        while decisions.len() < 3 {
            clock.advance(Duration::from_millis(100));
            if deadline.missed(&clock) {
                let d = reactor.missed(Stage::Perception);
                decisions.push((clock.now_ns(), d));
                deadline = Deadline::start(Stage::Perception, limit, &clock);
            }
        }
        assert_eq!(
            decisions,
            [
                (1_000 + 300_000_000, Decision::Retry(1)),
                (1_000 + 600_000_000, Decision::Retry(2)),
                (1_000 + 900_000_000, Decision::Abort),
            ]
        );
    }

    #[test]
    fn a_stage_in_time_resets_the_count_and_abort_aborts_at_once() {
        let mut reactor = Reactor::new(DeadlineReaction::Retry, DeadlineReaction::Abort, 1);
        assert_eq!(reactor.missed(Stage::Perception), Decision::Retry(1));
        reactor.completed();
        assert_eq!(reactor.missed(Stage::Perception), Decision::Retry(1));
        assert_eq!(reactor.missed(Stage::Perception), Decision::Abort);
        let mut reactor = Reactor::new(DeadlineReaction::Retry, DeadlineReaction::Abort, 5);
        assert_eq!(reactor.missed(Stage::Motion), Decision::Abort);
        assert_eq!(reactor.missed(Stage::Episode), Decision::Abort);
        let mut zero = Reactor::new(DeadlineReaction::Retry, DeadlineReaction::Retry, 0);
        assert_eq!(zero.missed(Stage::Motion), Decision::Abort);
    }

    #[test]
    fn remaining_time_counts_down_to_zero() {
        let clock = ManualClock::new(0);
        let d = Deadline::start(Stage::Motion, Duration::from_secs(2), &clock);
        clock.advance(Duration::from_millis(500));
        assert_eq!(d.remaining(&clock), Duration::from_millis(1500));
        assert!(!d.missed(&clock));
        clock.advance(Duration::from_secs(2));
        assert_eq!(d.remaining(&clock), Duration::ZERO);
        assert!(d.missed(&clock));
    }
}

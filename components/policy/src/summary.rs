//! The episode summary: what the policy did, how it ended, how long each stage took.

use std::fmt;

use parta_runtime::LatencySummary;
use parta_schemas::{PartClass, Primitive};
use serde::{Deserialize, Serialize};

use crate::progress::Articulation;

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Perceived progress reached the target.
    Success,
    /// The step budget was spent first.
    Failed,
    /// A deadline reaction, the episode deadline or a termination request ended it.
    Aborted,
}

impl Outcome {
    /// The name in summaries and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Failed => "failed",
            Outcome::Aborted => "aborted",
        }
    }

    /// The process exit code: 0 for success, 3 otherwise.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Success => 0,
            Outcome::Failed | Outcome::Aborted => 3,
        }
    }
}

/// One step (one action, or one observation found not actionable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// 1-based.
    pub index: u32,
    /// Acted part instance (in the observation acted on); `None` when nothing was actionable.
    pub instance: Option<u16>,
    /// Its class.
    pub class: Option<PartClass>,
    /// The primitive.
    pub primitive: Option<Primitive>,
    /// Payload index of the acted point.
    pub point_index: Option<u32>,
    /// The point (m, world).
    pub point: Option<[f64; 3]>,
    /// The direction acted along (unit, world).
    pub direction: Option<[f64; 3]>,
    /// The part score.
    pub score: Option<f32>,
    /// `done`, or why the step failed.
    pub result: String,
    /// Progress perceived in the next usable observation.
    pub progress_after: Option<f64>,
    /// Driver time of the observation acted on (ns).
    pub observation_driver_time_ns: u64,
    /// Receive time − origin stamp of that observation (ms).
    pub perception_age_ms: f64,
    /// Time spent waiting for it (ms).
    pub perception_wait_ms: f64,
    /// Wall time of the step's goals, send to terminal status (ms).
    pub motion_ms: f64,
    /// Goal ids sent.
    pub goals: Vec<u64>,
}

/// Deadline misses by stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DeadlineMisses {
    /// Waiting for perception.
    pub perception: u32,
    /// Goals not finished in time.
    pub motion: u32,
    /// The episode.
    pub episode: u32,
}

impl DeadlineMisses {
    /// All misses.
    pub fn total(&self) -> u32 {
        self.perception + self.motion + self.episode
    }
}

/// What happened to the perception messages.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PerceptionCounts {
    /// Observations used (acted on or measured).
    pub used: u64,
    /// Skipped because their driver time was before the end of the last motion + settle.
    pub stale_skipped: u64,
    /// Fresh, but superseded by a newer one before being used.
    pub superseded: u64,
    /// Dropped by schema validation.
    pub invalid: u64,
    /// Observations with nothing actionable.
    pub nothing_actionable: u64,
}

/// Goals sent and how they ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalCounts {
    /// Sent.
    pub sent: u64,
    /// Ended `Done`.
    pub done: u64,
    /// Pull approaches stopped by contact (expected).
    pub contact_stops: u64,
    /// Ended `Aborted` otherwise.
    pub aborted: u64,
    /// Ended `Rejected`.
    pub rejected: u64,
    /// Ended `Preempted`.
    pub preempted: u64,
}

/// Latency by stage (ns percentiles).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Latencies {
    /// Receive time − origin stamp of the observations used.
    pub perception_age: LatencySummary,
    /// Waits for a usable observation.
    pub perception_wait: LatencySummary,
    /// Goals, send to terminal status.
    pub motion: LatencySummary,
    /// `perception/affordance` publish → receive, as the subscriber recorded it.
    pub affordance_hop: LatencySummary,
    /// `perception/affordance` origin (camera frame) → receive.
    pub affordance_end_to_end: LatencySummary,
    /// `motion/status` publish → receive.
    pub status_hop: LatencySummary,
    /// `motion/status` origin (the goal's perception frame) → receive.
    pub status_end_to_end: LatencySummary,
    /// `robot/state` publish → receive.
    pub robot_state_hop: LatencySummary,
}

impl Latencies {
    /// Every stage with its name (as in the JSON summary).
    pub fn stages(&self) -> [(&'static str, LatencySummary); 8] {
        [
            ("perception_age", self.perception_age),
            ("perception_wait", self.perception_wait),
            ("motion", self.motion),
            ("affordance_hop", self.affordance_hop),
            ("affordance_end_to_end", self.affordance_end_to_end),
            ("status_hop", self.status_hop),
            ("status_end_to_end", self.status_end_to_end),
            ("robot_state_hop", self.robot_state_hop),
        ]
    }
}

/// The tracked part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackedPart {
    /// Its class.
    pub class: PartClass,
    /// How it moves.
    pub articulation: Articulation,
}

/// Everything the episode reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// How it ended.
    pub outcome: Outcome,
    /// `outcome == success`.
    pub success: bool,
    /// `outcome == aborted`.
    pub aborted: bool,
    /// Why it ended.
    pub reason: String,
    /// Last perceived progress (fraction of the nominal range).
    pub progress: Option<f64>,
    /// The target progress.
    pub target_open_fraction: f64,
    /// The part progress was measured on.
    pub tracked: Option<TrackedPart>,
    /// Steps spent.
    pub steps: u32,
    /// Of those, failed.
    pub failed_steps: u32,
    /// Per step.
    pub step_records: Vec<StepRecord>,
    /// Episode wall time (s).
    pub wall_time_s: f64,
    /// Driver time the episode spanned (s): to the last `robot/state`, from driver time 0 in
    /// lockstep (where the episode starts), from the first state seen in realtime.
    pub driver_time_s: f64,
    /// Deadline misses.
    pub deadline_misses: DeadlineMisses,
    /// Deadline retries taken.
    pub retries: u32,
    /// Perception bookkeeping.
    pub perception: PerceptionCounts,
    /// Goal bookkeeping.
    pub goals: GoalCounts,
    /// Latency per stage.
    pub latency: Latencies,
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

fn lat(f: &mut fmt::Formatter<'_>, name: &str, l: &LatencySummary) -> fmt::Result {
    writeln!(
        f,
        "  {name:<24} n={:<4} p50={:>9.3} ms  p99={:>9.3} ms  max={:>9.3} ms",
        l.count,
        ms(l.p50_ns),
        ms(l.p99_ns),
        ms(l.max_ns)
    )
}

impl fmt::Display for EpisodeSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let outcome = match self.outcome {
            Outcome::Success => "SUCCESS",
            Outcome::Failed => "FAILED",
            Outcome::Aborted => "ABORTED",
        };
        writeln!(f, "policy episode: {outcome} ({})", self.reason)?;
        let progress = self
            .progress
            .map_or("unknown".to_owned(), |p| format!("{p:.3}"));
        let tracked = self.tracked.map_or("none".to_owned(), |t| {
            format!("{} ({:?})", t.class.gapartnet_name(), t.articulation)
        });
        writeln!(
            f,
            "  progress {progress} of target {:.3}, tracked part: {tracked}",
            self.target_open_fraction
        )?;
        writeln!(
            f,
            "  steps {} (failed {}), wall {:.3} s, driver {:.3} s",
            self.steps, self.failed_steps, self.wall_time_s, self.driver_time_s
        )?;
        for s in &self.step_records {
            let class = s.class.map_or("-", |c| c.gapartnet_name());
            let primitive = s.primitive.map_or("-", |p| p.name());
            let point = s.point.map_or("-".to_owned(), |p| {
                format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2])
            });
            let after = s
                .progress_after
                .map_or("-".to_owned(), |p| format!("{p:.3}"));
            let opt = |v: Option<String>| v.unwrap_or_else(|| "-".to_owned());
            writeln!(
                f,
                "  step {}: part {} {class} {primitive} point #{} {point} score {} -> {} \
                 | progress after {after} | age {:.1} ms wait {:.1} ms motion {:.1} ms",
                s.index,
                opt(s.instance.map(|i| i.to_string())),
                opt(s.point_index.map(|i| i.to_string())),
                opt(s.score.map(|v| format!("{v:.3}"))),
                s.result,
                s.perception_age_ms,
                s.perception_wait_ms,
                s.motion_ms
            )?;
        }
        let d = &self.deadline_misses;
        writeln!(
            f,
            "  deadline misses: perception {} motion {} episode {} (retries {})",
            d.perception, d.motion, d.episode, self.retries
        )?;
        let p = &self.perception;
        writeln!(
            f,
            "  perception: used {} stale skipped {} superseded {} invalid {} nothing actionable {}",
            p.used, p.stale_skipped, p.superseded, p.invalid, p.nothing_actionable
        )?;
        let g = &self.goals;
        writeln!(
            f,
            "  goals: sent {} done {} contact stops {} aborted {} rejected {} preempted {}",
            g.sent, g.done, g.contact_stops, g.aborted, g.rejected, g.preempted
        )?;
        let l = &self.latency;
        lat(f, "perception age", &l.perception_age)?;
        lat(f, "perception wait", &l.perception_wait)?;
        lat(f, "motion (per goal)", &l.motion)?;
        lat(f, "affordance hop", &l.affordance_hop)?;
        lat(f, "affordance end-to-end", &l.affordance_end_to_end)?;
        lat(f, "status hop", &l.status_hop)?;
        lat(f, "status end-to-end", &l.status_end_to_end)?;
        lat(f, "robot/state hop", &l.robot_state_hop)
    }
}

impl EpisodeSummary {
    /// Writes the summary as JSON (to a temporary name, then renamed: a reader never sees
    /// half a file).
    pub fn write_json(&self, path: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        let partial = path.with_extension("partial");
        std::fs::write(&partial, text)?;
        std::fs::rename(&partial, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the policy writes, the evaluation reads back as the same summary (it no longer
    /// picks fields out of untyped JSON by name).
    #[test]
    fn a_written_summary_reads_back_as_the_same_summary() {
        let step = StepRecord {
            index: 1,
            instance: Some(3),
            class: Some(PartClass::HingeDoor),
            primitive: Some(Primitive::Pull),
            point_index: Some(17),
            point: Some([0.1, 0.2, 0.3]),
            direction: Some([0.0, 1.0, 0.0]),
            score: Some(0.75),
            result: "done".into(),
            progress_after: Some(0.4),
            observation_driver_time_ns: 300_000_000,
            perception_age_ms: 12.5,
            perception_wait_ms: 3.0,
            motion_ms: 900.0,
            goals: vec![7, 8],
        };
        let summary = EpisodeSummary {
            outcome: Outcome::Failed,
            success: false,
            aborted: false,
            reason: "step budget spent".into(),
            progress: Some(0.4),
            target_open_fraction: 0.5,
            tracked: Some(TrackedPart {
                class: PartClass::HingeDoor,
                articulation: Articulation::Revolute,
            }),
            steps: 1,
            failed_steps: 0,
            step_records: vec![step],
            wall_time_s: 4.5,
            driver_time_s: 2.25,
            deadline_misses: DeadlineMisses::default(),
            retries: 0,
            perception: PerceptionCounts {
                used: 2,
                ..PerceptionCounts::default()
            },
            goals: GoalCounts::default(),
            latency: Latencies {
                motion: LatencySummary {
                    count: 2,
                    p50_ns: 900_000_000,
                    ..LatencySummary::default()
                },
                ..Latencies::default()
            },
        };
        let path = std::env::temp_dir().join(format!("parta-summary-{}.json", std::process::id()));
        summary.write_json(&path).expect("written");
        let text = std::fs::read_to_string(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        let back: EpisodeSummary = serde_json::from_str(&text).expect("a summary");
        assert_eq!(back, summary);
        assert_eq!(back.outcome.as_str(), "failed");
        let motion = back.latency.stages()[2];
        assert_eq!((motion.0, motion.1.count), ("motion", 2));
    }
}

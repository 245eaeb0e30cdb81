//! The report: per-episode rows, totals and the markdown table.

use super::*;

/// One episode's result.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRow {
    /// 0-based.
    pub index: u32,
    /// Object category.
    pub category: &'static str,
    /// Object split.
    pub split: &'static str,
    /// Object (and camera) seed.
    pub seed: u64,
    /// Some movable part reached the target fraction of its range (sim truth).
    pub true_success: bool,
    /// Some movable part is open by the target fraction at the end of the episode (sim
    /// truth; a part opened and pushed back shut is not).
    pub open_at_end: bool,
    /// The part that opened furthest.
    pub best_part: Option<PartTruth>,
    /// Every articulated part.
    pub truth: Truth,
    /// The policy's verdict (None: no summary was written).
    pub perceived_success: Option<bool>,
    /// The policy's outcome (`success`, `failed`, `aborted`).
    pub outcome: Option<String>,
    /// Why it ended.
    pub reason: Option<String>,
    /// Steps spent.
    pub steps: Option<u64>,
    /// Last perceived progress.
    pub perceived_progress: Option<f64>,
    /// Per step: the furthest true opening fraction when the step's observation was captured,
    /// then the step's perceived progress after it (`[true before, perceived after]`), so a
    /// step's perceived progress compares with the next step's true value.
    pub step_truth: Vec<[Option<f64>; 2]>,
    /// The launcher's exit code (None: killed).
    pub launcher_exit: Option<i32>,
    /// The episode ran into `--timeout-s`.
    pub timed_out: bool,
    /// Launcher start to exit (s).
    pub wall_time_s: f64,
    /// The launcher's and nodes' output.
    pub log: PathBuf,
    /// The policy's summary as written.
    pub summary: Option<EpisodeSummary>,
}

/// Rates and medians over all episodes.
#[derive(Debug, Clone, Serialize)]
pub struct Totals {
    /// Episodes run.
    pub episodes: u32,
    /// True successes.
    pub true_successes: u32,
    /// Fraction.
    pub true_success_rate: f64,
    /// Episodes with a part open by the target at their end.
    pub open_at_end: u32,
    /// Perceived successes.
    pub perceived_successes: u32,
    /// Fraction (of all episodes; a missing summary counts as not perceived).
    pub perceived_success_rate: f64,
    /// Perceived success == true success.
    pub agreements: u32,
    /// Fraction.
    pub agreement_rate: f64,
    /// Perceived success, not open in truth.
    pub false_positives: u32,
    /// Open in truth, not perceived.
    pub false_negatives: u32,
    /// Episodes without a summary file.
    pub missing_summaries: u32,
    /// Episodes stopped by the timeout.
    pub timeouts: u32,
    /// Mean steps (over episodes with a summary).
    pub mean_steps: f64,
    /// Median over episodes of each stage's per-episode p50 (ms), from the summaries.
    pub latency_p50_ms: BTreeMap<String, f64>,
    /// Wall time of the whole evaluation (s).
    pub wall_time_s: f64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The launch file.
    pub launch: PathBuf,
    /// Target fraction used for true success (the policy's `target_open_fraction`).
    pub target_open_fraction: f64,
    /// Oracle segmentation.
    pub oracle: bool,
    /// Clock override.
    pub clock: Option<&'static str>,
    /// Per episode.
    pub episodes: Vec<EpisodeRow>,
    /// Totals.
    pub totals: Totals,
}

pub(super) fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

pub(super) fn totals(rows: &[EpisodeRow], wall_time_s: f64) -> Totals {
    let n = rows.len() as u32;
    let rate = |k: u32| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    let count = |f: &dyn Fn(&EpisodeRow) -> bool| rows.iter().filter(|r| f(r)).count() as u32;
    let perceived = |r: &EpisodeRow| r.perceived_success == Some(true);
    let true_successes = count(&|r| r.true_success);
    let perceived_successes = count(&perceived);
    let agreements = count(&|r| perceived(r) == r.true_success);
    let steps: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.steps)
        .map(|s| s as f64)
        .collect();
    let mut latency: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for summary in rows.iter().filter_map(|r| r.summary.as_ref()) {
        for (stage, l) in summary.latency.stages() {
            if l.count > 0 {
                latency
                    .entry(stage.to_owned())
                    .or_default()
                    .push(l.p50_ns as f64 * 1e-6);
            }
        }
    }
    Totals {
        episodes: n,
        true_successes,
        true_success_rate: rate(true_successes),
        open_at_end: count(&|r| r.open_at_end),
        perceived_successes,
        perceived_success_rate: rate(perceived_successes),
        agreements,
        agreement_rate: rate(agreements),
        false_positives: count(&|r| perceived(r) && !r.true_success),
        false_negatives: count(&|r| !perceived(r) && r.true_success),
        missing_summaries: count(&|r| r.summary.is_none()),
        timeouts: count(&|r| r.timed_out),
        mean_steps: if steps.is_empty() {
            0.0
        } else {
            steps.iter().sum::<f64>() / steps.len() as f64
        },
        latency_p50_ms: latency
            .into_iter()
            .filter_map(|(k, v)| median(v).map(|m| (k, m)))
            .collect(),
        wall_time_s,
    }
}

pub(super) fn markdown(report: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| # | category | seed | true open | max opening (part) | perceived | outcome | steps | wall s |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for r in &report.episodes {
        let best = r.best_part.as_ref().map_or("-".to_owned(), |p| {
            format!(
                "{:.2} (part {} {} {}, from {:.2})",
                p.max_fraction, p.part_id, p.class, p.joint, p.initial_fraction
            )
        });
        let perceived = match r.perceived_success {
            Some(true) => "yes",
            Some(false) => "no",
            None => "no summary",
        };
        let outcome = match (&r.outcome, &r.reason) {
            (Some(o), Some(why)) => format!("{o}: {why}"),
            (Some(o), None) => o.clone(),
            _ if r.timed_out => "timeout".to_owned(),
            _ => format!("launcher exit {:?}", r.launcher_exit),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {best} | {perceived} | {} | {} | {:.1} |",
            r.index,
            r.category,
            r.seed,
            if r.true_success { "yes" } else { "no" },
            outcome.replace('|', "/"),
            r.steps.map_or("-".to_owned(), |v| v.to_string()),
            r.wall_time_s
        );
    }
    let t = &report.totals;
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "true success {}/{} ({:.0} %; open at the end {}), perceived success {}/{} ({:.0} %), \
         agreement {}/{} ({:.0} %): false positives {}, false negatives {}; missing summaries \
         {}, timeouts {}; mean steps {:.2}; wall {:.1} s",
        t.true_successes,
        t.episodes,
        100.0 * t.true_success_rate,
        t.open_at_end,
        t.perceived_successes,
        t.episodes,
        100.0 * t.perceived_success_rate,
        t.agreements,
        t.episodes,
        100.0 * t.agreement_rate,
        t.false_positives,
        t.false_negatives,
        t.missing_summaries,
        t.timeouts,
        t.mean_steps,
        t.wall_time_s
    );
    let stages: Vec<String> = t
        .latency_p50_ms
        .iter()
        .map(|(k, v)| format!("{k} {v:.2}"))
        .collect();
    let _ = writeln!(
        s,
        "per-stage latency, median of per-episode p50 (ms): {}",
        stages.join(", ")
    );
    s
}

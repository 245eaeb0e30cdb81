//! The learned methods of `parta eval --method` (and the random baseline), run in process
//! ([`crate::inprocess`]) on the objects and with the success definition the scripted expert
//! is judged by: objects with a task ([`parta_collect::expert::episode_tasks`], read when the
//! scene first settled), success when a task's door or drawer is open by at least half its range
//! at the end of the episode (sim truth, never seen by the policy).

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use parta_collect::expert::{ExpertConfig, Task};
use parta_policy::Outcome;
use parta_policy::summary::StepRecord;
use parta_sim::ObjectSettings;
use parta_world::{Category, PartClass, Split};
use serde::Serialize;

use crate::inprocess::{GraphSettings, InProcess, Models, PartTruth};

/// One episode of a learned method.
#[derive(Debug, Clone, Serialize)]
pub struct MethodEpisode {
    /// Object category.
    pub category: Category,
    /// Split.
    pub split: Split,
    /// Object and camera seed.
    pub seed: u64,
    /// The object's tasks when the scene first settled.
    pub tasks: Vec<Task>,
    /// A task's part open by the success fraction at the end.
    pub success: bool,
    /// Any door or drawer open by the success fraction at the end (task or not).
    pub open_at_end: bool,
    /// The policy's own verdict.
    pub perceived_success: bool,
    /// How the policy ended.
    pub outcome: Outcome,
    /// Why.
    pub reason: String,
    /// Steps taken.
    pub steps: u32,
    /// Perceived progress at the end.
    pub progress: Option<f64>,
    /// The steps, as the policy records them.
    pub records: Vec<StepRecord>,
    /// Every door and drawer: open fraction at the start, highest, at the end.
    pub parts: Vec<PartTruth>,
    /// True open fraction of the most open door or drawer at each observation.
    pub observed_truth: Vec<(u64, f32)>,
    /// Simulated time (s).
    pub sim_time_s: f64,
    /// Wall time of the episode on its worker (s).
    pub wall_time_s: f64,
}

impl MethodEpisode {
    /// The object has a task (the episode counts in the rate).
    pub fn counts(&self) -> bool {
        !self.tasks.is_empty()
    }

    /// The class of the first task's part (doors and drawers are reported apart).
    pub fn task_class(&self) -> Option<PartClass> {
        self.tasks.first().map(|t| t.class)
    }
}

/// The settings of one episode: `base` with this object and camera seed; the random order
/// draws from the seed too.
pub fn episode_settings(
    base: &GraphSettings,
    category: Category,
    split: Split,
    seed: u64,
) -> GraphSettings {
    let mut s = base.clone();
    s.sim.seed = seed;
    s.sim.object = ObjectSettings {
        category,
        split,
        seed,
        ..ObjectSettings::default()
    };
    s.policy.seed = seed;
    s.policy.summary_file.clear();
    s
}

/// Runs one episode in process.
pub fn run_episode(
    settings: &GraphSettings,
    models: &Models,
    category: Category,
    split: Split,
    seed: u64,
    pictures: Option<&Path>,
) -> Result<MethodEpisode> {
    let started = Instant::now();
    let mut graph = InProcess::new(settings, models)?;
    if pictures.is_some() {
        graph.keep_frames();
    }
    let result = parta_policy::episode::run(&mut graph, &settings.policy);
    if let Some(dir) = pictures {
        let tag = format!(
            "{}-{}-{seed}",
            crate::evaluate::category_name(category),
            crate::evaluate::split_name(split)
        );
        crate::pictures::write_episode(
            &dir.join(tag),
            graph.camera(),
            &graph.frames,
            &result.records,
        )?;
    }
    let expert = ExpertConfig::default();
    let fraction = expert.success_fraction;
    let tasks = graph.first_tasks().to_vec();
    let parts = graph.truth().to_vec();
    let success = tasks
        .iter()
        .any(|t| parts.iter().any(|p| p.part == t.part && p.last >= fraction));
    Ok(MethodEpisode {
        category,
        split,
        seed,
        success,
        open_at_end: parts.iter().any(|p| p.last >= fraction),
        perceived_success: result.outcome == Outcome::Success,
        outcome: result.outcome,
        reason: result.reason,
        steps: result.records.len() as u32,
        progress: result.progress,
        records: result.records,
        tasks,
        parts,
        observed_truth: graph.observed_truth.clone(),
        sim_time_s: graph.driver_time_ns() as f64 * 1e-9,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

/// What one job of a batch is.
#[derive(Debug, Clone, Copy)]
pub struct Job {
    /// Object category.
    pub category: Category,
    /// Split.
    pub split: Split,
    /// Object and camera seed.
    pub seed: u64,
}

/// Runs `jobs` on `threads` workers (each with its own models and a one-thread pool for the
/// renderer, so a worker's results cannot depend on what the others do); results in job
/// order. `done` sees each episode as it ends.
pub fn run_batch(
    base: &GraphSettings,
    jobs: &[Job],
    threads: usize,
    pictures: Option<&Path>,
    done: impl Fn(&MethodEpisode) + Sync,
) -> Result<Vec<MethodEpisode>> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<MethodEpisode>>> = Mutex::new(vec![None; jobs.len()]);
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| {
                let work = || -> Result<()> {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .context("a worker's thread pool")?;
                    let models = Models::load(base)?;
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= jobs.len() || failure.lock().is_ok_and(|f| f.is_some()) {
                            return Ok(());
                        }
                        let j = jobs[i];
                        let settings = episode_settings(base, j.category, j.split, j.seed);
                        let episode = pool
                            .install(|| {
                                run_episode(
                                    &settings, &models, j.category, j.split, j.seed, pictures,
                                )
                            })
                            .with_context(|| {
                                format!("episode {:?} {:?} seed {}", j.category, j.split, j.seed)
                            })?;
                        done(&episode);
                        if let Ok(mut r) = results.lock() {
                            r[i] = Some(episode);
                        }
                    }
                };
                if let Err(e) = work()
                    && let Ok(mut f) = failure.lock()
                {
                    f.get_or_insert(e);
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    Ok(results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a worker panicked"))?
        .into_iter()
        .flatten()
        .collect())
}

/// The settings a method changes in the launch file, as `--set` assignments (applied the
/// same way in process and through the graph).
pub fn method_overrides(method: crate::evaluate::Method) -> Vec<String> {
    use crate::evaluate::Method;
    let set: &[&str] = match method {
        Method::Ours | Method::ScriptedExpert => &[],
        Method::OursNoPartScore => &["policy.candidate_order=\"point-score\""],
        // Random primitive and direction as drawn: informed actions would choose them.
        Method::Random => &[
            "policy.candidate_order=\"random\"",
            "policy.informed_actions=false",
        ],
        Method::OracleParts => &["segmenter.oracle=true", "sim.publish_labels=true"],
    };
    set.iter().map(|s| s.to_string()).collect()
}

/// One row of a method's table.
#[derive(Debug, Clone, Serialize)]
pub struct MethodRow {
    /// Split name.
    pub split: String,
    /// Category name, a part class (`door`, `drawer`: the first task's), or `all`.
    pub group: String,
    /// Objects run.
    pub objects: usize,
    /// Objects with a task.
    pub episodes: usize,
    /// True successes.
    pub successes: usize,
    /// `successes / episodes`.
    pub rate: f64,
    /// Wilson 95 % interval.
    pub interval: [f64; 2],
    /// Perceived successes.
    pub perceived: usize,
    /// Episodes whose perceived and true success agree.
    pub agree: usize,
    /// Mean steps.
    pub mean_steps: f64,
    /// Mean wall time per episode (s, one worker).
    pub mean_wall_s: f64,
}

fn method_row(split: &str, group: String, of: &[&MethodEpisode]) -> MethodRow {
    let counted: Vec<_> = of.iter().filter(|e| e.counts()).collect();
    let n = counted.len();
    let successes = counted.iter().filter(|e| e.success).count();
    let mean = |f: &dyn Fn(&MethodEpisode) -> f64| {
        if n == 0 {
            0.0
        } else {
            counted.iter().map(|e| f(e)).sum::<f64>() / n as f64
        }
    };
    MethodRow {
        split: split.to_owned(),
        group,
        objects: of.len(),
        episodes: n,
        successes,
        rate: if n > 0 {
            successes as f64 / n as f64
        } else {
            0.0
        },
        interval: crate::evaluate::wilson(successes, n),
        perceived: counted.iter().filter(|e| e.perceived_success).count(),
        agree: counted
            .iter()
            .filter(|e| e.perceived_success == e.success)
            .count(),
        mean_steps: mean(&|e| e.steps as f64),
        mean_wall_s: mean(&|e| e.wall_time_s),
    }
}

/// Per split: one row per category, one per task class (door, drawer), one for all.
pub fn method_table(
    episodes: &[MethodEpisode],
    splits: &[Split],
    categories: &[Category],
) -> Vec<MethodRow> {
    let mut rows = Vec::new();
    for &split in splits {
        let name = crate::evaluate::split_name(split);
        let of_split: Vec<&MethodEpisode> = episodes.iter().filter(|e| e.split == split).collect();
        for &category in categories {
            let of: Vec<_> = of_split
                .iter()
                .copied()
                .filter(|e| e.category == category)
                .collect();
            rows.push(method_row(
                name,
                crate::evaluate::category_name(category),
                &of,
            ));
        }
        for (class, label) in [
            (PartClass::HingeDoor, "door"),
            (PartClass::SliderDrawer, "drawer"),
        ] {
            let of: Vec<_> = of_split
                .iter()
                .copied()
                .filter(|e| e.task_class() == Some(class))
                .collect();
            rows.push(method_row(name, format!("task: {label}"), &of));
        }
        rows.push(method_row(name, "all".into(), &of_split));
    }
    rows
}

/// The table as Markdown.
pub fn method_markdown(rows: &[MethodRow], method: &str, command: &str) -> String {
    let mut out = format!(
        "`{command}`\n\nMethod `{method}`. Success: a task's door or drawer open by ≥ 0.5 of its \
         range at the end of the episode (sim truth); objects without a task count in `objects` \
         only. `agree`: perceived success equals true success.\n\n\
         | split | group | objects | episodes | success | rate | 95 % interval | perceived | agree | mean steps | mean s |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} % | {:.1}–{:.1} % | {} | {} | {:.1} | {:.1} |\n",
            r.split,
            r.group,
            r.objects,
            r.episodes,
            r.successes,
            100.0 * r.rate,
            100.0 * r.interval[0],
            100.0 * r.interval[1],
            r.perceived,
            r.agree,
            r.mean_steps,
            r.mean_wall_s
        ));
    }
    out
}

/// A launch file as a document with `set` applied (each `NODE.KEY=VALUE`), and each node's
/// settings read from it.
pub fn launch_document(launch: &Path, set: &[String]) -> Result<(toml::Table, GraphSettings)> {
    let text =
        std::fs::read_to_string(launch).with_context(|| format!("reading {}", launch.display()))?;
    parta_runtime::launch::LaunchFile::parse(&text, launch)?;
    let mut doc: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", launch.display()))?;
    for assignment in set {
        crate::episodes::apply_setting(&mut doc, assignment)?;
    }
    let settings = GraphSettings::from_document(&doc, launch)?;
    Ok((doc, settings))
}

//! The learned methods of `parta eval --method` (and the random baseline), run in process
//! ([`crate::inprocess`]) on the objects the scripted expert is judged on: objects with a task
//! ([`parta_collect::expert::episode_tasks`], read when the scene first settled: a part the
//! expert can open, by a handle or a hook). Success is issue 14's: a door or drawer of the
//! object open by at least half its range at the end of the episode (sim truth, never seen by
//! the policy), a task's part or not; the learned methods also open parts the expert does not
//! try (a closed handle-less flap a push drops), and `task_open_at_end` keeps the narrower
//! count.

use std::path::{Path, PathBuf};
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

/// What an episode runs on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "object", rename_all = "snake_case")]
pub enum EvalObject {
    /// A generated object of a category and split (its seed is the episode's).
    Generated {
        /// Category.
        category: Category,
        /// Split.
        split: Split,
    },
    /// A URDF, with the launch file's object settings (package path, axes, scale); the
    /// episode's seed draws the viewpoint only.
    Urdf {
        /// The file (absolute).
        file: PathBuf,
    },
}

impl EvalObject {
    /// A name for file names and logs: `CATEGORY-SPLIT` or the URDF's directory and stem.
    pub fn tag(&self) -> String {
        match self {
            EvalObject::Generated { category, split } => format!(
                "{}-{}",
                crate::evaluate::category_name(*category),
                crate::evaluate::split_name(*split)
            ),
            EvalObject::Urdf { file } => urdf_name(file)
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect(),
        }
    }
}

/// How a URDF is named in tables: its parent directory and file stem (`mesh-cabinet/mobility`),
/// since PartNet-Mobility names every file `mobility.urdf`.
pub fn urdf_name(file: &Path) -> String {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match file.parent().and_then(Path::file_name) {
        Some(dir) => format!("{}/{stem}", dir.to_string_lossy()),
        None => stem,
    }
}

/// One episode of a learned method.
#[derive(Debug, Clone, Serialize)]
pub struct MethodEpisode {
    /// The object.
    #[serde(flatten)]
    pub object: EvalObject,
    /// Object and camera seed.
    pub seed: u64,
    /// The object's tasks when the scene first settled.
    pub tasks: Vec<Task>,
    /// A door or drawer of the object (a task's part or not) open by the success fraction at
    /// the end.
    pub success: bool,
    /// A task's part open by the success fraction at the end.
    pub task_open_at_end: bool,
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

    /// The generated object's category and split (None for a URDF).
    pub fn generated(&self) -> Option<(Category, Split)> {
        match self.object {
            EvalObject::Generated { category, split } => Some((category, split)),
            EvalObject::Urdf { .. } => None,
        }
    }
}

/// What the sim's truth at the end of an episode says of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// A door or drawer of the object open by the success fraction.
    pub success: bool,
    /// A task's part open by the success fraction.
    pub task_open_at_end: bool,
}

impl Verdict {
    /// The verdict on an episode whose object had `tasks` and whose doors and drawers ended as
    /// `parts` say; `fraction` is the success fraction of their range.
    pub fn of(tasks: &[Task], parts: &[PartTruth], fraction: f32) -> Self {
        let open = |p: &&PartTruth| p.last >= fraction;
        Self {
            success: parts.iter().any(|p| open(&p)),
            task_open_at_end: parts
                .iter()
                .filter(open)
                .any(|p| tasks.iter().any(|t| t.part == p.part)),
        }
    }
}

/// The settings of one episode: `base` with this object and camera seed; the random order
/// draws from the seed too. A URDF keeps the base's object settings but for the file; a
/// generated object keeps only the base's yaw (`--set sim.object.yaw=…`: the same objects
/// turned).
pub fn episode_settings(base: &GraphSettings, object: &EvalObject, seed: u64) -> GraphSettings {
    let mut s = base.clone();
    s.sim.seed = seed;
    s.sim.object = match object {
        EvalObject::Generated { category, split } => ObjectSettings {
            category: *category,
            split: *split,
            seed,
            yaw: base.sim.object.yaw,
            ..ObjectSettings::default()
        },
        EvalObject::Urdf { file } => ObjectSettings {
            spec_file: None,
            urdf_file: Some(file.clone()),
            ..base.sim.object.clone()
        },
    };
    s.policy.seed = seed;
    s.policy.summary_file.clear();
    s
}

/// Runs one episode in process.
pub fn run_episode(
    settings: &GraphSettings,
    models: &Models,
    object: &EvalObject,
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
        let tag = format!("{}-{seed}", object.tag());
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
    let verdict = Verdict::of(&tasks, &parts, fraction);
    Ok(MethodEpisode {
        object: object.clone(),
        seed,
        success: verdict.success,
        task_open_at_end: verdict.task_open_at_end,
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
#[derive(Debug, Clone)]
pub struct Job {
    /// The object.
    pub object: EvalObject,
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
                        let j = &jobs[i];
                        let settings = episode_settings(base, &j.object, j.seed);
                        let episode = pool
                            .install(|| {
                                run_episode(&settings, &models, &j.object, j.seed, pictures)
                            })
                            .with_context(|| {
                                format!("episode {} seed {}", j.object.tag(), j.seed)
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
        // The sim's part masks (the paper gives the baseline the target part's), the
        // point-level network's scores over them: the best point wins, whatever its part.
        Method::MWhere2act => &[
            "segmenter.oracle=true",
            "sim.publish_labels=true",
            "affordance.weights=\"weights/m-where2act.safetensors\"",
            "policy.candidate_order=\"point-score\"",
        ],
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
    /// Episodes that ended with a task's part open (the narrower count, within `successes`).
    pub task_part_open: usize,
    /// Objects without a task (not in `episodes`) that ended with a door or drawer open
    /// anyway: parts the expert does not try (closed, or ajar by less than a hook needs) that
    /// the method opened.
    pub opened_without_task: usize,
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
        task_part_open: counted.iter().filter(|e| e.task_open_at_end).count(),
        opened_without_task: of.iter().filter(|e| !e.counts() && e.success).count(),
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
        let of_split: Vec<&MethodEpisode> = episodes
            .iter()
            .filter(|e| e.generated().is_some_and(|(_, s)| s == split))
            .collect();
        for &category in categories {
            let of: Vec<_> = of_split
                .iter()
                .copied()
                .filter(|e| e.generated().is_some_and(|(c, _)| c == category))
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

/// One door or drawer of a URDF over a method's episodes on it, or (part `any part`) the
/// file's success as the main table counts it.
#[derive(Debug, Clone, Serialize)]
pub struct PartRow {
    /// The URDF ([`urdf_name`]).
    pub file: String,
    /// The part's link name, or `any part`.
    pub part: String,
    /// Its class (`gapartnet_name`), empty for `any part`.
    pub class: String,
    /// Episodes in which the part was a task (closed by more than the success fraction at the
    /// start, and graspable or ajar); for `any part`, episodes with a task.
    pub episodes: usize,
    /// Of those, episodes that ended with the part (for `any part`, any door or drawer) open
    /// by the success fraction.
    pub opened: usize,
    /// `opened / episodes`.
    pub rate: f64,
    /// Wilson 95 % interval.
    pub interval: [f64; 2],
    /// What happened, counted: the policy's outcomes (learned methods) or the expert's
    /// attempt statuses.
    pub outcomes: String,
}

/// A row of `opened`, one entry per episode in which the part was a task.
pub(crate) fn part_row(
    file: String,
    part: String,
    class: String,
    opened: &[bool],
    outcomes: String,
) -> PartRow {
    let n = opened.len();
    let k = opened.iter().filter(|o| **o).count();
    PartRow {
        file,
        part,
        class,
        episodes: n,
        opened: k,
        rate: if n > 0 { k as f64 / n as f64 } else { 0.0 },
        interval: crate::evaluate::wilson(k, n),
        outcomes,
    }
}

/// `name count, ...` of `items` in first-seen order.
pub(crate) fn counted(items: impl IntoIterator<Item = String>) -> String {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for item in items {
        match counts.iter_mut().find(|(s, _)| *s == item) {
            Some((_, n)) => *n += 1,
            None => counts.push((item, 1)),
        }
    }
    counts
        .iter()
        .map(|(s, n)| format!("{s} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Per URDF: one row per door and drawer (opened at the end of the episodes in which it was a
/// task), then the file's `any part` row.
pub fn urdf_part_table(episodes: &[MethodEpisode], fraction: f32) -> Vec<PartRow> {
    let mut files: Vec<&Path> = Vec::new();
    for e in episodes {
        if let EvalObject::Urdf { file } = &e.object
            && !files.contains(&file.as_path())
        {
            files.push(file);
        }
    }
    let mut rows = Vec::new();
    for file in files {
        let of: Vec<&MethodEpisode> = episodes
            .iter()
            .filter(|e| matches!(&e.object, EvalObject::Urdf { file: f } if f == file))
            .collect();
        let name = urdf_name(file);
        let mut parts: Vec<(u16, String, PartClass)> = Vec::new();
        for p in of.iter().flat_map(|e| &e.parts) {
            if !parts.iter().any(|(id, ..)| *id == p.part) {
                parts.push((p.part, p.link.clone(), p.class));
            }
        }
        for (id, link, class) in parts {
            let tasked: Vec<&&MethodEpisode> = of
                .iter()
                .filter(|e| e.tasks.iter().any(|t| t.part == id))
                .collect();
            let opened: Vec<bool> = tasked
                .iter()
                .map(|e| e.parts.iter().any(|p| p.part == id && p.last >= fraction))
                .collect();
            let outcomes = counted(tasked.iter().map(|e| e.outcome.as_str().to_owned()));
            rows.push(part_row(
                name.clone(),
                link,
                class.gapartnet_name().to_owned(),
                &opened,
                outcomes,
            ));
        }
        let counted_episodes: Vec<&&MethodEpisode> = of.iter().filter(|e| e.counts()).collect();
        let opened: Vec<bool> = counted_episodes.iter().map(|e| e.success).collect();
        let outcomes = counted(
            counted_episodes
                .iter()
                .map(|e| e.outcome.as_str().to_owned()),
        );
        rows.push(part_row(
            name,
            "any part".into(),
            String::new(),
            &opened,
            outcomes,
        ));
    }
    rows
}

/// The per-part table as Markdown.
pub fn part_markdown(rows: &[PartRow]) -> String {
    let mut out = String::from(
        "Per part: a door or drawer counts in the episodes in which it was a task; `opened`: \
         open by ≥ 0.5 of its range at the end of the episode (sim truth).\n\n\
         | URDF | part | class | episodes | opened | rate | 95 % interval | outcomes |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.1} % | {:.1}–{:.1} % | {} |\n",
            r.file,
            r.part,
            r.class,
            r.episodes,
            r.opened,
            100.0 * r.rate,
            100.0 * r.interval[0],
            100.0 * r.interval[1],
            r.outcomes
        ));
    }
    out
}

/// The table as Markdown.
pub fn method_markdown(rows: &[MethodRow], method: &str, command: &str) -> String {
    let mut out = format!(
        "`{command}`\n\nMethod `{method}`. Success: a door or drawer of the object open by ≥ 0.5 \
         of its range at the end of the episode (sim truth); `task part`: of those, the \
         episodes in which it was a task's part. Objects without a task count in `objects` \
         only; `no task, opened`: those of them that ended with a door or drawer open anyway. \
         `agree`: perceived success equals true success.\n\n\
         | split | group | objects | episodes | success | task part | rate | 95 % interval | perceived | agree | mean steps | mean s | no task, opened |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} % | {:.1}–{:.1} % | {} | {} | {:.1} | {:.1} | {} |\n",
            r.split,
            r.group,
            r.objects,
            r.episodes,
            r.successes,
            r.task_part_open,
            100.0 * r.rate,
            100.0 * r.interval[0],
            100.0 * r.interval[1],
            r.perceived,
            r.agree,
            r.mean_steps,
            r.mean_wall_s,
            r.opened_without_task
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

#[cfg(test)]
mod tests {
    use super::*;
    use parta_collect::expert::TaskKind;

    fn episode(file: &str, seed: u64, tasks: &[u16], last: &[(u16, f32)]) -> MethodEpisode {
        let class = |id: u16| {
            if id == 2 {
                PartClass::HingeDoor
            } else {
                PartClass::SliderDrawer
            }
        };
        let tasks: Vec<Task> = tasks
            .iter()
            .map(|&part| Task {
                part,
                class: class(part),
                kind: TaskKind::Handle { handle: 9 },
                initial_fraction: 0.0,
            })
            .collect();
        let parts: Vec<PartTruth> = last
            .iter()
            .map(|&(part, f)| PartTruth {
                part,
                link: format!("link_{part}"),
                class: class(part),
                initial: 0.0,
                max: f,
                last: f,
            })
            .collect();
        let verdict = Verdict::of(&tasks, &parts, 0.5);
        MethodEpisode {
            object: EvalObject::Urdf { file: file.into() },
            seed,
            tasks,
            success: verdict.success,
            task_open_at_end: verdict.task_open_at_end,
            perceived_success: false,
            outcome: if seed == 0 {
                Outcome::Success
            } else {
                Outcome::Failed
            },
            reason: String::new(),
            steps: 1,
            progress: None,
            records: Vec::new(),
            parts,
            observed_truth: Vec::new(),
            sim_time_s: 0.0,
            wall_time_s: 0.0,
        }
    }

    #[test]
    fn any_open_door_or_drawer_is_a_success_and_the_task_count_stays_apart() {
        let episodes = [
            // The task's door opened.
            episode("/a/x.urdf", 0, &[2], &[(2, 0.6), (3, 0.0)]),
            // The task's door stayed shut; the drawer, no task, ended open by exactly half.
            episode("/a/x.urdf", 1, &[2], &[(2, 0.1), (3, 0.5)]),
            // Opened for a while, closed again by the end: the highest opening does not count.
            episode("/a/x.urdf", 2, &[2, 3], &[(2, 0.49), (3, 0.2)]),
            // No task: the opened door counts in `objects` and `opened_without_task` only.
            episode("/a/x.urdf", 3, &[], &[(2, 0.9)]),
            episode("/a/x.urdf", 4, &[], &[(2, 0.2)]),
        ];
        let (e1, e2) = (&episodes[1], &episodes[2]);
        assert!(e1.success && !e1.task_open_at_end);
        assert!(!e2.success && !e2.task_open_at_end);
        let e0 = &episodes[0];
        assert!(e0.success && e0.task_open_at_end);
        let of: Vec<&MethodEpisode> = episodes.iter().collect();
        let row = method_row("test", "all".into(), &of);
        assert_eq!(
            (
                row.objects,
                row.episodes,
                row.successes,
                row.task_part_open,
                row.opened_without_task
            ),
            (5, 3, 2, 1, 1)
        );
        assert!((row.rate - 2.0 / 3.0).abs() < 1e-12);
        // The helper's policy never perceives success: only the episode that did not open agrees.
        assert_eq!((row.perceived, row.agree), (0, 1));
        let text = method_markdown(&[row], "ours", "parta eval");
        assert!(
            text.contains("| test | all | 5 | 3 | 2 | 1 | 66.7 % |"),
            "{text}"
        );
        assert!(text.trim_end().ends_with("| 1 |"), "{text}");
        // No episode with a task: a zero rate and the whole interval, not NaN.
        let none = method_row("test", "all".into(), &of[3..]);
        assert_eq!((none.episodes, none.opened_without_task), (0, 1));
        assert_eq!((none.rate, none.interval), (0.0, [0.0, 1.0]));
    }

    #[test]
    fn the_urdf_table_counts_each_part_in_the_episodes_it_was_a_task() {
        let episodes = [
            // Door (2) opened; the drawer (3) a task too, not opened.
            episode("/a/cab/mobility.urdf", 0, &[2, 3], &[(2, 0.7), (3, 0.1)]),
            // The door already open at the start: no task; the drawer opened exactly to 0.5.
            episode("/a/cab/mobility.urdf", 1, &[3], &[(2, 0.9), (3, 0.5)]),
            // No task at all: counted nowhere.
            episode("/a/cab/mobility.urdf", 2, &[], &[(2, 0.9), (3, 0.9)]),
            episode("/b/other.urdf", 0, &[3], &[(3, 0.2)]),
        ];
        let rows = urdf_part_table(&episodes, 0.5);
        let row = |file: &str, part: &str| {
            rows.iter()
                .find(|r| r.file == file && r.part == part)
                .unwrap_or_else(|| panic!("{file} {part}: {rows:?}"))
        };
        let door = row("cab/mobility", "link_2");
        assert_eq!(
            (door.episodes, door.opened, door.class.as_str()),
            (1, 1, "hinge_door")
        );
        assert_eq!(door.outcomes, "success 1");
        let drawer = row("cab/mobility", "link_3");
        assert_eq!((drawer.episodes, drawer.opened), (2, 1));
        assert!((drawer.rate - 0.5).abs() < 1e-12);
        assert_eq!(drawer.interval, crate::evaluate::wilson(1, 2));
        assert_eq!(drawer.outcomes, "success 1, failed 1");
        let any = row("cab/mobility", "any part");
        assert_eq!((any.episodes, any.opened, any.class.as_str()), (2, 2, ""));
        let other = row("b/other", "link_3");
        assert_eq!((other.episodes, other.opened), (1, 0));
        assert_eq!(
            rows.len(),
            5,
            "two parts and a total, one part and a total: {rows:?}"
        );
        // Files in first-seen order, each file's parts then its total.
        let order: Vec<_> = rows
            .iter()
            .map(|r| (r.file.as_str(), r.part.as_str()))
            .collect();
        assert_eq!(
            order,
            [
                ("cab/mobility", "link_2"),
                ("cab/mobility", "link_3"),
                ("cab/mobility", "any part"),
                ("b/other", "link_3"),
                ("b/other", "any part"),
            ]
        );
        let text = part_markdown(&rows);
        assert!(
            text.contains("| cab/mobility | link_3 | slider_drawer | 2 | 1 | 50.0 % |"),
            "{text}"
        );
    }

    #[test]
    fn a_part_never_a_task_has_a_zero_rate_not_nan() {
        // The door stands open in both episodes: only the drawer is a task.
        let episodes = [
            episode("/a/cab.urdf", 0, &[3], &[(2, 0.9), (3, 0.1)]),
            episode("/a/cab.urdf", 1, &[3], &[(2, 0.9), (3, 0.1)]),
        ];
        let rows = urdf_part_table(&episodes, 0.5);
        let door = rows
            .iter()
            .find(|r| r.part == "link_2")
            .expect("the door's row");
        assert_eq!((door.episodes, door.opened, door.rate), (0, 0, 0.0));
        assert_eq!(door.interval, [0.0, 1.0]);
    }

    #[test]
    fn an_episode_runs_on_its_object_with_the_base_settings() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (_, mut base) = launch_document(&root.join("launch/mesh-cabinet.toml"), &[]).unwrap();
        base.sim.object.scale = 0.5;
        base.sim.object.yaw = 0.7;
        // A base that names an object spec file: a URDF episode must not load it instead.
        base.sim.object.spec_file = Some("/x/spec.json".into());
        let generated = EvalObject::Generated {
            category: Category::Oven,
            split: Split::Test,
        };
        let s = episode_settings(&base, &generated, 17);
        let o = &s.sim.object;
        assert_eq!(
            (o.category, o.split, o.seed),
            (Category::Oven, Split::Test, 17)
        );
        assert_eq!(
            (o.urdf_file.as_ref(), o.scale, o.yaw),
            (None, 1.0, 0.7),
            "a generated object: no URDF, the base's turn"
        );
        assert_eq!((s.sim.seed, s.policy.seed), (17, 17));
        assert!(s.policy.summary_file.is_empty());
        let urdf = EvalObject::Urdf {
            file: "/x/y.urdf".into(),
        };
        let s = episode_settings(&base, &urdf, 3);
        let o = &s.sim.object;
        assert_eq!(o.urdf_file.as_deref(), Some(Path::new("/x/y.urdf")));
        assert_eq!(
            (o.spec_file.as_ref(), o.scale),
            (None, 0.5),
            "the base's asset options"
        );
        assert_eq!(o.package_path, base.sim.object.package_path);
        assert_eq!((s.sim.seed, s.policy.seed), (3, 3));
    }

    #[test]
    fn urdf_names_and_tags_survive_file_systems_and_namespaces() {
        assert_eq!(
            urdf_name(Path::new("/x/7128/mobility.urdf")),
            "7128/mobility"
        );
        assert_eq!(urdf_name(Path::new("cabinet.urdf")), "cabinet");
        let tag = EvalObject::Urdf {
            file: "/x/my cab.v2/mobility.urdf".into(),
        }
        .tag();
        assert_eq!(tag, "my_cab_v2_mobility");
        let generated = EvalObject::Generated {
            category: Category::Safe,
            split: Split::Test,
        };
        assert_eq!(generated.tag(), "safe-test");
        assert_eq!(counted(["a".into(), "b".into(), "a".into()]), "a 2, b 1");
        assert_eq!(counted(Vec::<String>::new()), "");
    }
}

//! `parta eval --method METHOD`: in-process evaluation of a method on generated objects, on
//! the objects with a task (a door or drawer the expert can open). The learned methods succeed
//! when a door or drawer of the object is open by at least half its range at the end of the
//! episode (sim truth, [`crate::methods`]); the scripted expert, the first method and the upper
//! bound of the gripper, the motion and the physics (`parta_collect::expert`), only ever acts
//! on a task's part, and succeeds when that part is.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use parta_collect::expert::{
    ExpertConfig, ExpertJob, ExpertResult, ExpertStatus, TaskKind, run_expert_batch,
};
use parta_world::{Category, Split};
use serde::Serialize;

/// Methods `parta eval --method` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Grasps the true handle (or hooks the free edge of an ajar part) and moves it along the
    /// true joint: the upper bound of the gripper, the motion and the physics.
    ScriptedExpert,
    /// The paper's policy: part score → best point → primitive and direction (the launch
    /// file's policy settings).
    Ours,
    /// The ablation without part score: the best point over the whole cloud.
    OursNoPartScore,
    /// A random point of a perceived actionable part, random primitive and direction.
    Random,
    /// `ours` with the sim's segmentation (instances from the label image): an upper bound
    /// for the learned part segmentation.
    OracleParts,
    /// The paper's modified Where2Act baseline: a point-level network trained on the same
    /// trials without parts or canonical frames (`parta train --preset m-where2act`), its
    /// best point among the sim's part masks.
    #[value(name = "m-where2act")]
    #[serde(rename = "m-where2act")]
    MWhere2act,
}

impl Method {
    /// The name on the command line and in reports.
    pub fn name(self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default()
    }
}

/// Splits evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitChoice {
    /// Training shapes and handles.
    Train,
    /// Held-out shapes and handle style.
    Test,
    /// Both, reported apart.
    Both,
}

/// `parta eval --method ...`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// The method to evaluate (without a subcommand, `parta eval` runs this).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Objects per category and split (with `--urdf`: episodes per file, each seen from the
    /// viewpoint its seed draws).
    #[arg(long, default_value_t = 40)]
    pub objects: u64,
    /// Evaluate on these URDFs instead of generated objects (OBJ/STL meshes, `package://`
    /// URIs; the launch file's `sim.object` settings give axes, scale and package path), and
    /// report each door and drawer apart. The scripted expert tries each part alone, once.
    #[arg(long, value_name = "FILE", num_args = 1..)]
    pub urdf: Vec<PathBuf>,
    /// Directories `package://NAME/...` URIs of `--urdf` files resolve against (before the
    /// launch file's `sim.object.package_path` and `ROS_PACKAGE_PATH`).
    #[arg(long, value_name = "DIR")]
    pub package_path: Vec<PathBuf>,
    /// Object seed of the first object; object i uses seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Split(s) of the generated objects.
    #[arg(long, value_enum, default_value_t = SplitChoice::Both)]
    pub split: SplitChoice,
    /// Only this category (default: all seven).
    #[arg(long, value_enum)]
    pub category: Option<crate::episodes::CategoryArg>,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write every episode and the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the table as Markdown here.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Learned methods: the launch file whose node settings the in-process graph runs with
    /// (run from the repository root: its weights paths are relative).
    #[arg(long, default_value = "launch/sim.toml")]
    pub launch: PathBuf,
    /// Learned methods: override a node's setting, `NODE.KEY=VALUE` (repeatable; as
    /// `parta eval episodes --set`).
    #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
    pub set: Vec<String>,
    /// Learned methods: also run this many of the episodes (spread over the jobs) through
    /// the launched graph, and compare their decisions and outcomes with the in-process ones;
    /// any difference makes the command fail.
    #[arg(long, default_value_t = 0)]
    pub through_graph: usize,
    /// Learned methods: write a picture of every step (what the policy saw and did) to
    /// `DIR/CATEGORY-SPLIT-SEED/step-K.png`.
    #[arg(long)]
    pub pictures: Option<PathBuf>,
    /// Where the through-graph episodes' launch files, logs and summaries go (default: a new
    /// directory in the system's temporary directory).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
}

/// Successes, tasks and the Wilson 95 % interval of one table row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Category name, or "all".
    pub category: String,
    /// Split name.
    pub split: String,
    /// Objects generated.
    pub objects: usize,
    /// Objects with at least one task (door or drawer with a handle, or ajar handle-less).
    pub episodes: usize,
    /// Of those, episodes whose first task has a handle.
    pub handle_episodes: usize,
    /// Episodes that ended with a task's part open by half its range.
    pub successes: usize,
    /// `successes / episodes`.
    pub rate: f64,
    /// Wilson 95 % interval of the rate.
    pub interval: [f64; 2],
    /// Attempts per status, over all attempts.
    pub statuses: Vec<(ExpertStatus, usize)>,
}

/// The Wilson score interval (95 %) of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_963_984_540_054);
    let p = k / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * ((p * (1.0 - p) + z * z / (4.0 * n)) / n).sqrt() / (1.0 + z * z / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

fn row(category: String, split: String, results: &[&ExpertResult]) -> Row {
    let with_task: Vec<_> = results
        .iter()
        .filter(|r| !r.episode.tasks.is_empty())
        .collect();
    let successes = with_task.iter().filter(|r| r.episode.success).count();
    let handle_episodes = with_task
        .iter()
        .filter(|r| matches!(r.episode.tasks[0].kind, TaskKind::Handle { .. }))
        .count();
    let mut statuses: Vec<(ExpertStatus, usize)> = Vec::new();
    for a in results.iter().flat_map(|r| &r.episode.attempts) {
        match statuses.iter_mut().find(|(s, _)| *s == a.status) {
            Some((_, n)) => *n += 1,
            None => statuses.push((a.status, 1)),
        }
    }
    statuses.sort_by_key(|(s, _)| *s as u8);
    let n = with_task.len();
    Row {
        category,
        split,
        objects: results.len(),
        episodes: n,
        handle_episodes,
        successes,
        rate: if n > 0 {
            successes as f64 / n as f64
        } else {
            0.0
        },
        interval: wilson(successes, n),
        statuses,
    }
}

pub(crate) fn split_name(s: Split) -> &'static str {
    match s {
        Split::Train => "train",
        Split::Test => "test",
    }
}

pub(crate) fn category_name(c: Category) -> String {
    serde_json::to_value(c)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| format!("{c:?}"))
}

/// The per-category and per-split table of `results`, then one "all" row per split.
pub fn table(results: &[ExpertResult], splits: &[Split], categories: &[Category]) -> Vec<Row> {
    let mut rows = Vec::new();
    for &split in splits {
        for &category in categories {
            let of: Vec<&ExpertResult> = results
                .iter()
                .filter(|r| r.job.split == split && r.job.category == category)
                .collect();
            rows.push(row(category_name(category), split_name(split).into(), &of));
        }
        let all: Vec<&ExpertResult> = results.iter().filter(|r| r.job.split == split).collect();
        rows.push(row("all".into(), split_name(split).into(), &all));
    }
    rows
}

/// The table as Markdown.
pub fn markdown(rows: &[Row], method: Method, command: &str) -> String {
    let mut out = format!(
        "`{command}`\n\nMethod `{}`. Success: the task's door or drawer open by ≥ 0.5 of its \
         range at the end of the episode (sim truth). Episodes: objects with a task (a door or \
         drawer with a handle, or a handle-less one ajar by ≥ 5 cm at its free edge, where the \
         closed fingers reach behind it from above); closed handle-less parts are no task, and \
         objects without a task are counted in `objects` only.\n\n",
        serde_json::to_value(method)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default()
    );
    out.push_str(
        "| split | category | objects | episodes (handle) | success | rate | 95 % interval | attempts by status |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let statuses = r
            .statuses
            .iter()
            .map(|(s, n)| format!("{s:?} {n}"))
            .collect::<Vec<_>>()
            .join(", ");
        out.push_str(&format!(
            "| {} | {} | {} | {} ({}) | {} | {:.1} % | {:.1}–{:.1} % | {} |\n",
            r.split,
            r.category,
            r.objects,
            r.episodes,
            r.handle_episodes,
            r.successes,
            100.0 * r.rate,
            100.0 * r.interval[0],
            100.0 * r.interval[1],
            statuses
        ));
    }
    out
}

/// Runs `parta eval --method ...`.
pub fn run(args: EvalArgs) -> Result<ExitCode> {
    // The policy's warnings (a failed step, a part not re-identified) are an episode's
    // ordinary events here and its record keeps them; `RUST_LOG=warn` (or `debug`: the task
    // truth, the opening estimates, each goal's contacts) shows them.
    let _telemetry = parta_runtime::telemetry::init_with_default("eval", "error");
    let Some(method) = args.method else {
        anyhow::bail!(
            "parta eval needs --method METHOD or a subcommand (metrics, invariance, episodes); \
             see parta eval --help"
        );
    };
    if method != Method::ScriptedExpert {
        return run_method(&args, method);
    }
    if !args.urdf.is_empty() {
        return run_expert_urdf(&args);
    }
    let (splits, categories) = splits_and_categories(&args);
    let jobs: Vec<ExpertJob> = splits
        .iter()
        .flat_map(|&split| {
            categories.iter().flat_map(move |&category| {
                (args.seed..args.seed + args.objects).map(move |seed| ExpertJob {
                    category,
                    split,
                    seed,
                })
            })
        })
        .collect();
    let cfg = ExpertConfig::default();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta}) {msg}",
        )
        .context("progress bar template")?,
    );
    let done_ok = AtomicUsize::new(0);
    let started = Instant::now();
    let results = run_expert_batch(&jobs, &cfg, args.threads, |r| {
        let ok = done_ok.fetch_add(usize::from(r.episode.success), Ordering::Relaxed)
            + usize::from(r.episode.success);
        bar.set_message(format!("{ok} opened"));
        bar.inc(1);
    })?;
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    let rows = table(&results, &splits, &categories);
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let text = markdown(&rows, method, &command);
    println!("{text}");
    println!(
        "{} episodes in {wall:.1} s wall ({:.2} s each on {} threads)",
        results.len(),
        wall / results.len().max(1) as f64,
        args.threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
    );
    write_outputs(
        &args,
        &text,
        serde_json::json!({
            "command": command,
            "method": method,
            "wall_s": wall,
            "rows": rows,
            "episodes": results,
        }),
    )?;
    Ok(ExitCode::SUCCESS)
}

/// Writes the table (`--markdown`) and the whole result (`--json`) where asked.
fn write_outputs(args: &EvalArgs, markdown: &str, doc: serde_json::Value) -> Result<()> {
    if let Some(path) = &args.markdown {
        std::fs::write(path, markdown).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The launch file's object settings for `--urdf` files: its asset options, with
/// `--package-path` first; every file checked to load, so a bad one fails before any episode.
fn urdf_objects(
    args: &EvalArgs,
    base: &parta_sim::ObjectSettings,
) -> Result<(parta_sim::ObjectSettings, Vec<PathBuf>)> {
    let mut object = base.clone();
    object
        .package_path
        .splice(0..0, args.package_path.iter().cloned());
    let mut files = Vec::new();
    for file in &args.urdf {
        let file =
            std::path::absolute(file).with_context(|| format!("--urdf {}", file.display()))?;
        let world = parta_world::World::from_urdf_with(
            &file,
            parta_world::WorldConfig::default(),
            &object.assets(),
        )
        .with_context(|| format!("--urdf {}", file.display()))?;
        let parts = world
            .annotations()
            .iter()
            .filter(|a| {
                a.joint.is_some()
                    && matches!(
                        a.class,
                        parta_world::PartClass::HingeDoor | parta_world::PartClass::SliderDrawer
                    )
            })
            .count();
        if parts == 0 {
            anyhow::bail!(
                "--urdf {}: no door or drawer on a movable joint (classes come from the \
                 layout's annotations, link and joint names, or a classes.json beside the file; \
                 see docs/objects.md)",
                file.display()
            );
        }
        files.push(file);
    }
    Ok((object, files))
}

/// The scripted expert on `--urdf` files: each door and drawer tried alone in a fresh world.
fn run_expert_urdf(args: &EvalArgs) -> Result<ExitCode> {
    use crate::methods::{counted, part_markdown, part_row, urdf_name};
    let (_, settings) = crate::methods::launch_document(&args.launch, &args.set)?;
    let (object, files) = urdf_objects(args, &settings.sim.object)?;
    let assets = object.assets();
    let cfg = ExpertConfig::default();
    let started = Instant::now();
    let mut rows = Vec::new();
    let mut results = Vec::new();
    for file in &files {
        let build = || {
            parta_world::World::from_urdf_with(file, parta_world::WorldConfig::default(), &assets)
                .map_err(|source| parta_collect::CollectError::World { scene: 0, source })
        };
        let names = build()?;
        let attempts = parta_collect::expert::run_expert_per_task(build, &cfg)
            .with_context(|| format!("the expert on {}", file.display()))?;
        let name = urdf_name(file);
        for a in &attempts {
            let link = names
                .annotation(a.task.part)
                .and_then(|p| names.link_name(p.link))
                .unwrap_or_default()
                .to_owned();
            rows.push(part_row(
                name.clone(),
                link,
                a.task.class.gapartnet_name().to_owned(),
                &[a.status == ExpertStatus::Opened],
                format!(
                    "{} (max {:.2}, end {:.2})",
                    counted([format!("{:?}", a.status)]),
                    a.max_fraction,
                    a.final_fraction
                ),
            ));
        }
        let opened: Vec<bool> = attempts
            .iter()
            .map(|a| a.status == ExpertStatus::Opened)
            .collect();
        rows.push(part_row(
            name.clone(),
            "every task".into(),
            String::new(),
            &opened,
            counted(attempts.iter().map(|a| format!("{:?}", a.status))),
        ));
        results.push(serde_json::json!({"file": file, "attempts": attempts}));
        if parta_runtime::termination_requested() {
            break;
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let text = format!(
        "`{command}`\n\nMethod `scripted-expert`, each task alone in a fresh world (one \
         attempt per part: the expert is deterministic).\n\n{}",
        part_markdown(&rows)
    );
    println!("{text}");
    println!("{} URDFs in {wall:.1} s wall", results.len());
    write_outputs(
        args,
        &text,
        serde_json::json!({
            "command": command,
            "method": Method::ScriptedExpert,
            "wall_s": wall,
            "parts": rows,
            "urdfs": results,
        }),
    )?;
    Ok(ExitCode::SUCCESS)
}

fn splits_and_categories(args: &EvalArgs) -> (Vec<Split>, Vec<Category>) {
    let splits = match args.split {
        SplitChoice::Train => vec![Split::Train],
        SplitChoice::Test => vec![Split::Test],
        SplitChoice::Both => vec![Split::Train, Split::Test],
    };
    let categories = match args.category {
        Some(c) => vec![c.category()],
        None => Category::ALL.to_vec(),
    };
    (splits, categories)
}

/// A learned method (or the random baseline) in process.
fn run_method(args: &EvalArgs, method: Method) -> Result<ExitCode> {
    use crate::methods;
    let mut set = methods::method_overrides(method);
    set.extend(args.set.iter().cloned());
    let (mut doc, mut base) = methods::launch_document(&args.launch, &set)?;
    base.check_lockstep()
        .with_context(|| args.launch.display().to_string())?;
    let (splits, categories) = splits_and_categories(args);
    let seeds = args.seed..args.seed + args.objects;
    let objects: Vec<methods::EvalObject> = if args.urdf.is_empty() {
        splits
            .iter()
            .flat_map(|&split| {
                categories
                    .iter()
                    .map(move |&category| methods::EvalObject::Generated { category, split })
            })
            .collect()
    } else {
        let (object, files) = urdf_objects(args, &base.sim.object)?;
        crate::episodes::set_sim_package_path(&mut doc, &object.package_path)?;
        base.sim.object = object;
        files
            .into_iter()
            .map(|file| methods::EvalObject::Urdf { file })
            .collect()
    };
    let jobs: Vec<methods::Job> = objects
        .iter()
        .flat_map(|object| {
            seeds.clone().map(move |seed| methods::Job {
                object: object.clone(),
                seed,
            })
        })
        .collect();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta}) {msg}",
        )
        .context("progress bar template")?,
    );
    let opened = AtomicUsize::new(0);
    let started = Instant::now();
    let episodes = methods::run_batch(&base, &jobs, threads, args.pictures.as_deref(), |e| {
        let ok =
            opened.fetch_add(usize::from(e.success), Ordering::Relaxed) + usize::from(e.success);
        bar.set_message(format!("{ok} opened"));
        bar.inc(1);
    })?;
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let (rows, parts) = if args.urdf.is_empty() {
        (
            methods::method_table(&episodes, &splits, &categories),
            Vec::new(),
        )
    } else {
        let fraction = ExpertConfig::default().success_fraction;
        (Vec::new(), methods::urdf_part_table(&episodes, fraction))
    };
    let text = if args.urdf.is_empty() {
        methods::method_markdown(&rows, &method.name(), &command)
    } else {
        format!(
            "`{command}`\n\nMethod `{}`.\n\n{}",
            method.name(),
            methods::part_markdown(&parts)
        )
    };
    println!("{text}");
    println!(
        "{} episodes in {wall:.1} s wall ({:.2} s each on {threads} workers)",
        episodes.len(),
        wall / episodes.len().max(1) as f64,
    );
    let comparisons = if args.through_graph > 0 {
        through_graph(args, &doc, &episodes)?
    } else {
        Vec::new()
    };
    let agreeing = comparisons.iter().filter(|c| c.same).count();
    if !comparisons.is_empty() {
        println!(
            "through the graph: {agreeing} of {} episodes made the same decisions and outcome",
            comparisons.len()
        );
    }
    write_outputs(
        args,
        &text,
        serde_json::json!({
            "command": command,
            "method": method,
            "wall_s": wall,
            "workers": threads,
            "rows": rows,
            "parts": parts,
            "through_graph": comparisons,
            "episodes": episodes,
        }),
    )?;
    Ok(if agreeing == comparisons.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One episode run both ways.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The object ([`crate::methods::EvalObject::tag`]).
    pub object: String,
    /// Seed.
    pub seed: u64,
    /// Same steps (part, class, primitive, point, result), outcome and true success.
    pub same: bool,
    /// The first difference, if any.
    pub difference: Option<String>,
    /// Wall time of the graph episode (s).
    pub graph_wall_s: f64,
    /// Wall time of the in-process episode (s).
    pub in_process_wall_s: f64,
}

/// What two runs of an episode are compared on: per step the part, class, primitive, point
/// and result (from the step records as the summary writes them).
fn decisions(records: &serde_json::Value) -> Vec<String> {
    records
        .as_array()
        .into_iter()
        .flatten()
        .map(|r| {
            format!(
                "step {}: part {} {} {} point {} -> {}",
                r["index"],
                r["instance"],
                r["class"],
                r["primitive"],
                r["point_index"],
                r["result"]
            )
        })
        .collect()
}

/// The first difference between an in-process episode (its step records and outcome, as
/// JSON) and the graph's summary: a step's decision or result, or the outcome.
pub(crate) fn compare(
    records: &serde_json::Value,
    outcome: &serde_json::Value,
    summary: Option<&serde_json::Value>,
) -> Option<String> {
    let Some(summary) = summary else {
        return Some("the graph's policy wrote no summary".into());
    };
    let ours = decisions(records);
    let theirs = decisions(&summary["step_records"]);
    for k in 0..ours.len().max(theirs.len()) {
        let (a, b) = (ours.get(k), theirs.get(k));
        if a != b {
            return Some(format!("in process {a:?}, graph {b:?}"));
        }
    }
    if &summary["outcome"] != outcome {
        return Some(format!(
            "outcome: in process {outcome}, graph {}",
            summary["outcome"]
        ));
    }
    None
}

/// Runs a sample of `episodes` through the launched graph of `doc` and compares.
fn through_graph(
    args: &EvalArgs,
    doc: &toml::Table,
    episodes: &[crate::methods::MethodEpisode],
) -> Result<Vec<Comparison>> {
    let n = args.through_graph.min(episodes.len());
    let work_dir = match &args.work_dir {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("parta-eval-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work_dir)
        .with_context(|| format!("creating {}", work_dir.display()))?;
    let work_dir = std::path::absolute(&work_dir)?;
    let base_dir = std::path::absolute(&args.launch)?
        .parent()
        .map(std::path::Path::to_owned)
        .unwrap_or_default();
    eprintln!(
        "{n} episodes through the graph, logs in {}",
        work_dir.display()
    );
    let mut out = Vec::new();
    for k in 0..n {
        // Spread over the jobs, so every category is in the sample.
        let e = &episodes[k * episodes.len() / n];
        let (summary, graph_wall_s) =
            crate::episodes::through_graph(doc, &base_dir, &e.object, e.seed, &work_dir)?;
        let summary = summary.as_ref().map(serde_json::to_value).transpose()?;
        let difference = compare(
            &serde_json::to_value(&e.records)?,
            &serde_json::to_value(e.outcome)?,
            summary.as_ref(),
        );
        let c = Comparison {
            object: e.object.tag(),
            seed: e.seed,
            same: difference.is_none(),
            difference,
            graph_wall_s,
            in_process_wall_s: e.wall_time_s,
        };
        eprintln!(
            "{} seed {}: {} ({:.1} s graph, {:.1} s in process)",
            c.object,
            c.seed,
            c.difference.as_deref().unwrap_or("same"),
            c.graph_wall_s,
            c.in_process_wall_s
        );
        out.push(c);
        if parta_runtime::termination_requested() {
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 8 of 10: the textbook Wilson interval is 0.490–0.943.
        let [lo, hi] = wilson(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-3, "{hi}");
        assert_eq!(wilson(0, 0), [0.0, 1.0]);
        let [lo, hi] = wilson(40, 40);
        assert!((lo - 0.9124).abs() < 1e-3 && hi == 1.0, "{lo}");
    }

    #[test]
    fn comparison_names_the_first_differing_step_or_the_outcome() {
        let step = |i: u32, point: u32, result: &str| {
            serde_json::json!({"index": i, "instance": 1, "class": "hinge_door",
                "primitive": "pull", "point_index": point, "result": result, "motion_ms": i})
        };
        let ours = serde_json::json!([step(1, 10, "done"), step(2, 20, "done")]);
        let success = serde_json::json!("success");
        let summary = |steps: serde_json::Value, outcome: &str| serde_json::json!({"step_records": steps, "outcome": outcome});
        // Timings are not decisions.
        let mut timed = ours.clone();
        timed[0]["motion_ms"] = 99.into();
        assert_eq!(
            compare(&ours, &success, Some(&summary(timed, "success"))),
            None
        );
        let other_point = serde_json::json!([step(1, 10, "done"), step(2, 21, "done")]);
        let d = compare(&ours, &success, Some(&summary(other_point, "success"))).unwrap();
        assert!(d.contains("step 2") && d.contains("21"), "{d}");
        let shorter = serde_json::json!([step(1, 10, "done")]);
        assert!(compare(&ours, &success, Some(&summary(shorter, "success"))).is_some());
        let failed = compare(&ours, &success, Some(&summary(ours.clone(), "failed"))).unwrap();
        assert!(failed.contains("outcome"), "{failed}");
        assert!(compare(&ours, &success, None).is_some());
        let other_result = serde_json::json!([step(1, 10, "done"), step(2, 20, "push Aborted")]);
        assert!(compare(&ours, &success, Some(&summary(other_result, "success"))).is_some());
    }
}

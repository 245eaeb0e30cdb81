//! `parta eval episodes`: runs the sim graph once per object and scores every episode against
//! the sim's joint positions on `sim/object_state`, the ground truth the policy never sees.
//!
//! Each episode is a separate `parta launch` of a rewritten copy of the launch file (its own
//! namespace, object, camera seed and summary file), so the launcher's and the nodes' output
//! go to a per-episode log instead of interleaving with the report, and a crashed graph cannot
//! take the evaluation down with it.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use parta_policy::summary::EpisodeSummary;
use parta_runtime::Runtime;
use parta_runtime::launch::CLOCK_KEY;
use parta_schemas::topics::{HealthTopic, ObjectStateTopic};
use parta_schemas::{GraphClock, JointKind, PartClass};
use serde::Serialize;

mod plan;
mod report;
mod truth;

pub(crate) use plan::apply_setting;
use plan::*;
use report::*;
use truth::*;

/// Dataset split of the generated objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// Training shapes and handles.
    Train,
    /// Held-out shapes and handle style.
    Test,
}

impl SplitArg {
    fn name(self) -> &'static str {
        match self {
            SplitArg::Train => "train",
            SplitArg::Test => "test",
        }
    }
}

/// Object category (the sim's `object.category` names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
pub enum CategoryArg {
    /// Cabinets with doors and drawers.
    StorageFurniture,
    /// Tables with drawers.
    Table,
    /// Bottom-hinged door.
    Dishwasher,
    /// Side-hinged door.
    Microwave,
    /// Bottom-hinged door, sometimes a drawer.
    Oven,
    /// Tall doors.
    Refrigerator,
    /// Thick side-hinged door.
    Safe,
}

impl CategoryArg {
    /// The generator's order (`parta_world::Category::ALL`).
    const ALL: [CategoryArg; 7] = [
        CategoryArg::StorageFurniture,
        CategoryArg::Table,
        CategoryArg::Dishwasher,
        CategoryArg::Microwave,
        CategoryArg::Oven,
        CategoryArg::Refrigerator,
        CategoryArg::Safe,
    ];

    /// The generator's category.
    pub(crate) fn category(self) -> parta_world::Category {
        let index = Self::ALL.iter().position(|&c| c == self).unwrap_or(0);
        parta_world::Category::ALL[index]
    }

    fn name(self) -> &'static str {
        match self {
            CategoryArg::StorageFurniture => "storage_furniture",
            CategoryArg::Table => "table",
            CategoryArg::Dishwasher => "dishwasher",
            CategoryArg::Microwave => "microwave",
            CategoryArg::Oven => "oven",
            CategoryArg::Refrigerator => "refrigerator",
            CategoryArg::Safe => "safe",
        }
    }
}

/// Clock of the sim and the trajectory node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// The sim steps per setpoint: deterministic.
    Lockstep,
    /// Wall-clock pacing; the trajectory runs at 1 kHz.
    Realtime,
}

/// `parta eval episodes`.
#[derive(Debug, clap::Args)]
pub struct EpisodesArgs {
    /// The launch file whose graph runs each episode (relative paths in its settings, such as
    /// `weights`, are taken against the current directory, as `parta launch` does).
    #[arg(long, default_value = "launch/sim.toml")]
    pub launch: PathBuf,
    /// Number of episodes, one object each.
    #[arg(long, default_value_t = 20)]
    pub episodes: u32,
    /// Split of the generated objects.
    #[arg(long, value_enum, default_value = "test")]
    pub split: SplitArg,
    /// Object seed of the first episode; episode i uses seed + i (object and camera).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only this category (default: cycle through all seven).
    #[arg(long, value_enum)]
    pub category: Option<CategoryArg>,
    /// Segment with the sim's labels (the segmenter's `oracle = true`).
    #[arg(long)]
    pub oracle: bool,
    /// The graph's clock for this evaluation (`[graph] clock`, handed to every node; the
    /// trajectory's rate follows from it). Default: the launch file's.
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    /// Write the episodes and totals as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Longest wall time of one episode before its graph is stopped (s).
    #[arg(long, default_value_t = 300.0)]
    pub timeout_s: f64,
    /// Where the per-episode launch files, logs and summaries go (default: a new directory
    /// in the system's temporary directory).
    #[arg(long)]
    pub work_dir: Option<PathBuf>,
    /// Set one node setting for every episode, `NODE.KEY=VALUE` with the node's name in the
    /// launch file and a TOML value (repeatable), e.g. `--set policy.informed_actions=true`
    /// or `--set segmenter.weights='"w.safetensors"'`.
    #[arg(long = "set", value_name = "NODE.KEY=VALUE")]
    pub set: Vec<String>,
}

/// Runs one episode through the launched graph of `base` (a launch document, overrides
/// applied, its relative executables taken against `base_dir`) on this object, with the
/// launch file, log and summary in `work_dir`; returns the policy's summary (JSON), `None`
/// when it wrote none, and the wall time.
pub(crate) fn through_graph(
    base: &toml::Table,
    base_dir: &Path,
    object: &crate::methods::EvalObject,
    seed: u64,
    work_dir: &Path,
) -> Result<(Option<EpisodeSummary>, f64)> {
    use crate::methods::EvalObject;
    let (category, split, urdf) = match object {
        EvalObject::Generated { category, split } => (*category, *split, None),
        EvalObject::Urdf { file } => (
            parta_world::Category::StorageFurniture,
            parta_world::Split::Train,
            Some(file.clone()),
        ),
    };
    let category_arg = CategoryArg::ALL
        .into_iter()
        .find(|c| c.category() == category)
        .unwrap_or(CategoryArg::StorageFurniture);
    let tag = format!("{}-{seed}", object.tag());
    let plan = Plan {
        category: category_arg,
        urdf,
        seed,
        namespace: format!("parta-eval/{tag}-{}", std::process::id()),
        launch_file: work_dir.join(format!("{tag}.toml")),
        summary_file: work_dir.join(format!("{tag}.summary.json")),
        log_file: work_dir.join(format!("{tag}.log")),
    };
    let changes = LaunchChanges {
        split: crate::evaluate::split_name(split),
        clock: None,
        oracle: false,
    };
    let _ = std::fs::remove_file(&plan.summary_file);
    std::fs::write(
        &plan.launch_file,
        episode_launch(base, base_dir, &changes, &plan)?,
    )
    .with_context(|| format!("writing {}", plan.launch_file.display()))?;
    let (_, _, wall) = run_graph(&plan, Duration::from_secs(600))?;
    Ok((read_summary(&plan.summary_file), wall))
}

/// Sets the sim's `object.package_path` in a launch document (through-graph episodes of
/// `--urdf` files find their `package://` meshes where the in-process ones did).
pub(crate) fn set_sim_package_path(doc: &mut toml::Table, dirs: &[PathBuf]) -> Result<()> {
    let sim = settings_of(doc, "parta-sim")?;
    let object = table_in(sim, "object")?;
    let dirs = dirs
        .iter()
        .map(|d| Ok(std::path::absolute(d)?.display().to_string().into()))
        .collect::<Result<Vec<toml::Value>>>()?;
    object.insert("package_path".into(), toml::Value::Array(dirs));
    Ok(())
}

/// The policy's summary file, typed; `None` when it wrote none. A file that is not a summary
/// (an older format, a truncated write) is named in a warning and counts as none.
fn read_summary(path: &Path) -> Option<EpisodeSummary> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text)
        .inspect_err(|e| eprintln!("warning: {}: not a policy summary: {e}", path.display()))
        .ok()
}

/// Runs the launcher on `plan.launch_file`; returns (exit code, timed out, wall time).
fn run_graph(plan: &Plan, timeout: Duration) -> Result<(Option<i32>, bool, f64)> {
    let log = File::create(&plan.log_file)
        .with_context(|| format!("creating {}", plan.log_file.display()))?;
    let exe = std::env::current_exe().context("locating the parta binary")?;
    let started = Instant::now();
    let mut child = Command::new(exe)
        .arg("launch")
        .arg(&plan.launch_file)
        .args(["--namespace", &plan.namespace])
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("starting parta launch")?;
    let pid = child.id() as i32;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait());
    });
    let signal = |sig| {
        // SAFETY: plain syscall on our own child, which is not reaped before the waiter
        // thread's wait returns (after which no signal is sent).
        unsafe { libc::kill(pid, sig) };
    };
    let mut timed_out = false;
    let until = started + timeout;
    let status = loop {
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(status) => break status?,
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("lost the launcher's waiter"),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if Instant::now() > until && !timed_out {
            timed_out = true;
            signal(libc::SIGINT);
            match rx.recv_timeout(Duration::from_secs(15)) {
                Ok(status) => break status?,
                Err(_) => {
                    signal(libc::SIGKILL);
                    break rx
                        .recv_timeout(Duration::from_secs(5))
                        .map_err(|_| anyhow!("parta launch (pid {pid}) could not be killed"))??;
                }
            }
        }
    };
    Ok((status.code(), timed_out, started.elapsed().as_secs_f64()))
}

/// Relative `weights` settings are resolved against the current directory by the nodes; a
/// missing file would fail every episode the same way, so it is an error of the invocation.
fn check_weights(doc: &toml::Table) -> Result<()> {
    let Some(nodes) = doc.get("node").and_then(toml::Value::as_array) else {
        return Ok(());
    };
    for node in nodes.iter().filter_map(toml::Value::as_table) {
        let weights = node
            .get("settings")
            .and_then(|s| s.get("weights"))
            .and_then(toml::Value::as_str);
        if let Some(w) = weights
            && !Path::new(w).exists()
        {
            let name = node
                .get("name")
                .and_then(toml::Value::as_str)
                .unwrap_or("?");
            bail!(
                "node {name}: weights {w:?} not found (relative to {})",
                std::env::current_dir().unwrap_or_default().display()
            );
        }
    }
    Ok(())
}

/// `parta eval episodes`.
pub fn run(args: EpisodesArgs) -> Result<ExitCode> {
    let text = std::fs::read_to_string(&args.launch)
        .with_context(|| format!("reading {}", args.launch.display()))?;
    // Validate as `parta launch` would before rewriting anything.
    parta_runtime::launch::LaunchFile::parse(&text, &args.launch)?;
    let mut base: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", args.launch.display()))?;
    for assignment in &args.set {
        apply_setting(&mut base, assignment)?;
    }
    check_weights(&base)?;
    let base_dir = std::path::absolute(&args.launch)?
        .parent()
        .map(Path::to_owned)
        .unwrap_or_default();
    let target_open_fraction = {
        let mut doc = base.clone();
        let policy = settings_of(&mut doc, "parta-policy")?;
        policy
            .get("target_open_fraction")
            .and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
            .unwrap_or(0.5)
    };
    let work_dir = match &args.work_dir {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("parta-episodes-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work_dir)
        .with_context(|| format!("creating {}", work_dir.display()))?;
    let work_dir = std::path::absolute(&work_dir)?;
    eprintln!(
        "{} episodes of {} ({} split), logs in {}",
        args.episodes,
        args.launch.display(),
        args.split.name(),
        work_dir.display()
    );

    let changes = LaunchChanges {
        split: args.split.name(),
        clock: args.clock,
        oracle: args.oracle,
    };
    let started = Instant::now();
    let mut rows = Vec::new();
    for index in 0..args.episodes {
        let category = args
            .category
            .unwrap_or(CategoryArg::ALL[index as usize % CategoryArg::ALL.len()]);
        let plan = Plan {
            category,
            urdf: None,
            seed: args.seed + index as u64,
            namespace: format!("parta-eval/ep{index}-{}", std::process::id()),
            launch_file: work_dir.join(format!("episode-{index}.toml")),
            summary_file: work_dir.join(format!("episode-{index}.summary.json")),
            log_file: work_dir.join(format!("episode-{index}.log")),
        };
        let _ = std::fs::remove_file(&plan.summary_file);
        std::fs::write(
            &plan.launch_file,
            episode_launch(&base, &base_dir, &changes, &plan)?,
        )
        .with_context(|| format!("writing {}", plan.launch_file.display()))?;

        let recorder = TruthRecorder::start(&plan.namespace)?;
        let (launcher_exit, timed_out, wall_time_s) =
            run_graph(&plan, Duration::from_secs_f64(args.timeout_s))?;
        let truth = recorder.finish()?;

        let summary = read_summary(&plan.summary_file);
        let best_part = truth.best().cloned();
        let step_truth: Vec<[Option<f64>; 2]> = summary
            .iter()
            .flat_map(|s| &s.step_records)
            .map(|r| [truth.at(r.observation_driver_time_ns), r.progress_after])
            .collect();
        let row = EpisodeRow {
            index,
            category: category.name(),
            split: args.split.name(),
            seed: plan.seed,
            true_success: best_part
                .as_ref()
                .is_some_and(|p| p.max_fraction >= target_open_fraction),
            open_at_end: truth
                .parts
                .iter()
                .any(|p| p.final_fraction >= target_open_fraction),
            best_part,
            truth,
            perceived_success: summary.as_ref().map(|s| s.success),
            outcome: summary.as_ref().map(|s| s.outcome.as_str().to_owned()),
            reason: summary.as_ref().map(|s| s.reason.clone()),
            steps: summary.as_ref().map(|s| u64::from(s.steps)),
            perceived_progress: summary.as_ref().and_then(|s| s.progress),
            step_truth,
            launcher_exit,
            timed_out,
            wall_time_s,
            log: plan.log_file.clone(),
            summary,
        };
        eprintln!(
            "episode {}/{}: {} seed {}: true {} (max {:.2}), perceived {:?}, {:.1} s",
            index + 1,
            args.episodes,
            row.category,
            row.seed,
            row.true_success,
            row.best_part.as_ref().map_or(0.0, |p| p.max_fraction),
            row.perceived_success,
            row.wall_time_s
        );
        rows.push(row);
        if parta_runtime::termination_requested() {
            eprintln!("interrupted: reporting the episodes run so far");
            break;
        }
    }

    let report = Report {
        launch: args.launch.clone(),
        target_open_fraction,
        oracle: args.oracle,
        clock: args.clock.map(|c| match c {
            ClockArg::Lockstep => "lockstep",
            ClockArg::Realtime => "realtime",
        }),
        totals: totals(&rows, started.elapsed().as_secs_f64()),
        episodes: rows,
    };
    print!("{}", markdown(&report));
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
[graph]
name = "t"
clock = "realtime"

[[node]]
name = "sim"
executable = "parta-sim"
[node.settings]
camera_hz = 5
physics_hz = 480
steps_per_setpoint = 2

[[node]]
name = "seg"
executable = "./bin/parta-segmenter"

[[node]]
name = "trajectory"
executable = "parta-trajectory"

[[node]]
name = "policy"
executable = "parta-policy"
"#;

    #[test]
    fn truth_at_a_time_is_the_last_change_before_it() {
        let truth = Truth {
            series: vec![(100, 0.1), (200, 0.4), (300, 0.35)],
            ..Truth::default()
        };
        assert_eq!(truth.at(99), None);
        assert_eq!(truth.at(100), Some(0.1));
        assert_eq!(truth.at(250), Some(0.4));
        assert_eq!(truth.at(300), Some(0.35));
        assert_eq!(truth.at(u64::MAX), Some(0.35));
        assert_eq!(Truth::default().at(5), None);
    }

    #[test]
    fn set_overrides_one_setting_of_a_named_node_and_names_what_is_wrong() {
        let mut doc: toml::Table = toml::from_str(BASE).unwrap();
        apply_setting(&mut doc, "sim.physics_hz = 960").unwrap();
        apply_setting(&mut doc, "sim.object.category=\"safe\"").unwrap();
        apply_setting(&mut doc, r#"sim.note="a b""#).unwrap();
        let sim = settings_of(&mut doc, "parta-sim").unwrap();
        assert_eq!(sim["physics_hz"].as_integer(), Some(960));
        assert_eq!(sim["note"].as_str(), Some("a b"));
        assert_eq!(sim["camera_hz"].as_integer(), Some(5), "the rest stays");
        assert_eq!(sim["object"]["category"].as_str(), Some("safe"));
        for (bad, says) in [
            ("sim.physics_hz", "NODE.KEY=VALUE"),
            ("physics_hz=1", "NODE.KEY before"),
            ("nosuch.key=1", "no node named \"nosuch\""),
            ("sim.camera_hz=5 Hz", "not a TOML value"),
            ("sim.camera_hz.x=1", "not a table"),
        ] {
            let e = apply_setting(&mut doc, bad).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("--set"), "{bad}: {e}");
        }
    }

    #[test]
    fn episode_launch_sets_object_seed_summary_and_overrides() {
        let base: toml::Table = toml::from_str(BASE).unwrap();
        let plan = Plan {
            category: CategoryArg::Microwave,
            urdf: None,
            seed: 17,
            namespace: "ns".into(),
            launch_file: "/w/e.toml".into(),
            summary_file: "/w/s.json".into(),
            log_file: "/w/l".into(),
        };
        let text = episode_launch(
            &base,
            Path::new("/repo/launch"),
            &LaunchChanges {
                split: "test",
                clock: Some(ClockArg::Lockstep),
                oracle: true,
            },
            &plan,
        )
        .unwrap();
        let mut doc: toml::Table = toml::from_str(&text).unwrap();
        let sim = settings_of(&mut doc, "parta-sim").unwrap().clone();
        assert_eq!(sim["seed"].as_integer(), Some(17));
        assert_eq!(sim["object"]["category"].as_str(), Some("microwave"));
        assert_eq!(sim["object"]["split"].as_str(), Some("test"));
        assert_eq!(sim["object"]["seed"].as_integer(), Some(17));
        assert_eq!(
            doc["graph"]["clock"].as_str(),
            Some("lockstep"),
            "the graph's clock"
        );
        let traj = settings_of(&mut doc, "parta-trajectory").unwrap().clone();
        assert!(
            !traj.contains_key("control_rate_hz"),
            "the launcher derives the lockstep rate"
        );
        assert_eq!(
            settings_of(&mut doc, "parta-segmenter").unwrap()["oracle"].as_bool(),
            Some(true)
        );
        assert_eq!(
            settings_of(&mut doc, "parta-policy").unwrap()["summary_file"].as_str(),
            Some("/w/s.json")
        );
        assert_eq!(
            settings_of(&mut doc, "parta-policy").unwrap()["seed"].as_integer(),
            Some(17)
        );
        let seg = find_node(&mut doc, "parta-segmenter").unwrap();
        assert_eq!(
            seg["executable"].as_str(),
            Some("/repo/launch/./bin/parta-segmenter")
        );
    }

    #[test]
    fn agreement_counts_false_positives_and_negatives() {
        let row = |truth: bool, perceived: Option<bool>| EpisodeRow {
            index: 0,
            category: "safe",
            split: "test",
            seed: 0,
            true_success: truth,
            open_at_end: truth,
            best_part: None,
            truth: Truth::default(),
            perceived_success: perceived,
            outcome: None,
            reason: None,
            steps: perceived.map(|_| 2),
            perceived_progress: None,
            step_truth: Vec::new(),
            launcher_exit: Some(0),
            timed_out: false,
            wall_time_s: 1.0,
            log: PathBuf::new(),
            summary: None,
        };
        let mut rows = [
            row(true, Some(true)),
            row(false, Some(true)),
            row(true, Some(false)),
            row(true, None),
            row(false, Some(false)),
        ];
        // Opened, then pushed back shut.
        rows[2].open_at_end = false;
        let t = totals(&rows, 1.0);
        assert_eq!(t.true_successes, 3);
        assert_eq!(t.open_at_end, 2);
        assert_eq!(t.perceived_successes, 2);
        assert_eq!(t.agreements, 2);
        assert_eq!(t.false_positives, 1);
        assert_eq!(t.false_negatives, 2);
        assert_eq!(t.missing_summaries, 5);
        assert!((t.mean_steps - 2.0).abs() < 1e-12);
    }
}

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
use parta_runtime::launch::CLOCK_KEY;
use parta_runtime::{ReceiveError, Runtime};
use parta_schemas::topics::{HealthTopic, ObjectStateTopic};
use parta_schemas::{GraphClock, JointKind, PartClass};
use serde::Serialize;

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

/// Applies one `--set NODE.KEY=VALUE` to the launch document; the error names what is wrong.
pub(crate) fn apply_setting(doc: &mut toml::Table, assignment: &str) -> Result<()> {
    let (path, value) = assignment
        .split_once('=')
        .ok_or_else(|| anyhow!("--set {assignment:?}: expected NODE.KEY=VALUE"))?;
    let (node_name, key) = path
        .trim()
        .split_once('.')
        .filter(|(n, k)| !n.is_empty() && !k.is_empty())
        .ok_or_else(|| anyhow!("--set {assignment:?}: expected NODE.KEY before '='"))?;
    let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {}", value.trim()))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .ok_or_else(|| {
            anyhow!(
                "--set {assignment:?}: {:?} is not a TOML value",
                value.trim()
            )
        })?;
    let node = doc
        .get_mut("node")
        .and_then(toml::Value::as_array_mut)
        .into_iter()
        .flatten()
        .filter_map(toml::Value::as_table_mut)
        .find(|n| n.get("name").and_then(toml::Value::as_str) == Some(node_name))
        .ok_or_else(|| anyhow!("--set {assignment:?}: no node named {node_name:?}"))?;
    // Dotted keys reach into nested tables (`sim.object.category=...`).
    let mut table = node;
    let mut walked = format!("{node_name}.settings");
    let mut parts: Vec<&str> = std::iter::once("settings").chain(key.split('.')).collect();
    let last = parts.pop().expect("at least the key");
    for part in parts {
        table = table
            .entry(part)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("--set {assignment:?}: {walked} is not a table"))?;
        walked = format!("{walked}.{part}");
    }
    table.insert(last.trim().to_owned(), value);
    Ok(())
}

/// One articulated part as the sim reported it during an episode.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PartTruth {
    /// Part id (as in label images).
    pub part_id: u16,
    /// `revolute` or `prismatic`.
    pub joint: &'static str,
    /// GAPartNet class name.
    pub class: String,
    /// Joint limits (rad or m).
    pub lower: f64,
    /// Fully open.
    pub upper: f64,
    /// Opening fraction in the first message seen.
    pub initial_fraction: f64,
    /// Largest opening fraction seen.
    pub max_fraction: f64,
    /// Opening fraction in the last message seen.
    pub final_fraction: f64,
    /// Joint position in the last message seen.
    pub final_position: f64,
}

/// What the ground-truth subscriber saw.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Truth {
    /// Parts in the order the sim lists them.
    pub parts: Vec<PartTruth>,
    /// `sim/object_state` messages received.
    pub messages: u64,
    /// Messages lost to queue overflow (the maximum may then be slightly under the truth).
    pub lost: u64,
    /// The furthest opening fraction over all parts through the episode, as
    /// `(sim time ns, fraction)`: the first message and every change of at least
    /// [`SERIES_STEP`] (not written out; [`Truth::at`] reads it).
    #[serde(skip)]
    pub series: Vec<(u64, f64)>,
    /// The clock each node reported on `health` (node name → `lockstep` / `realtime`), so a
    /// report shows what paced every process, not what its launch file asked for.
    pub node_clocks: BTreeMap<String, String>,
}

/// Resolution of [`Truth::series`] (fraction of the range).
pub const SERIES_STEP: f64 = 0.01;

impl Truth {
    /// The furthest opening fraction over all parts at sim time `t_ns` (the last recorded
    /// change at or before it), within [`SERIES_STEP`].
    pub fn at(&self, t_ns: u64) -> Option<f64> {
        let i = self.series.partition_point(|&(t, _)| t <= t_ns);
        (i > 0).then(|| self.series[i - 1].1)
    }

    /// The part that opened furthest.
    pub fn best(&self) -> Option<&PartTruth> {
        self.parts
            .iter()
            .max_by(|a, b| a.max_fraction.total_cmp(&b.max_fraction))
    }
}

/// Subscribes to `sim/object_state` in `namespace` until `stop` is set (and the queue is
/// drained once more), recording per part the opening fractions.
pub struct TruthRecorder {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<Truth>>,
}

impl TruthRecorder {
    /// Starts the subscriber; returns once it exists, so a graph started afterwards cannot
    /// publish before it listens.
    pub fn start(namespace: &str) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let namespace = namespace.to_owned();
        let stop_flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("object-state".into())
            .spawn(move || record(&namespace, &stop_flag, ready_tx))
            .context("spawning the object_state recorder")?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => Ok(Self { stop, thread }),
            Ok(Err(e)) => Err(anyhow!("object_state subscriber: {e}")),
            Err(_) => match thread.join() {
                Ok(Err(e)) => Err(e),
                _ => bail!("the object_state recorder did not start"),
            },
        }
    }

    /// Stops recording and returns what was seen.
    pub fn finish(self) -> Result<Truth> {
        self.stop.store(true, Ordering::Release);
        self.thread
            .join()
            .map_err(|_| anyhow!("the object_state recorder panicked"))?
    }
}

fn record(
    namespace: &str,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), String>>,
) -> Result<Truth> {
    let setup = (|| -> Result<_> {
        let rt = Runtime::builder("eval-object-state")
            .namespace(namespace)
            .create()?;
        // Polling: the sim publishes every physics step; wake-ups would cost it a syscall each.
        let sub = rt.subscriber::<ObjectStateTopic>().polling().create()?;
        let health = rt.subscriber::<HealthTopic>().polling().create()?;
        Ok((rt, sub, health))
    })();
    let (_rt, sub, health) = match setup {
        Ok(v) => {
            let _ = ready.send(Ok(()));
            v
        }
        Err(e) => {
            let _ = ready.send(Err(format!("{e:#}")));
            return Err(e);
        }
    };
    let mut by_id: BTreeMap<u16, PartTruth> = BTreeMap::new();
    let mut order: Vec<u16> = Vec::new();
    let mut messages = 0u64;
    let mut series = Vec::new();
    let mut node_clocks = BTreeMap::new();
    loop {
        let stopping = stop.load(Ordering::Acquire);
        loop {
            match sub.receive() {
                Ok(Some(sample)) => {
                    messages += 1;
                    let sim_time_ns = sample.header().sim_time_ns;
                    for s in sample.payload() {
                        let range = s.upper - s.lower;
                        let fraction = if range > 0.0 {
                            (s.position - s.lower) / range
                        } else {
                            0.0
                        };
                        let entry = by_id.entry(s.part_id).or_insert_with(|| {
                            order.push(s.part_id);
                            PartTruth {
                                part_id: s.part_id,
                                joint: match JointKind::try_from(s.joint) {
                                    Ok(JointKind::Revolute) => "revolute",
                                    Ok(JointKind::Prismatic) => "prismatic",
                                    Err(_) => "unknown",
                                },
                                class: PartClass::try_from(s.class).map_or_else(
                                    |v| format!("class {v}"),
                                    |c| c.gapartnet_name().to_owned(),
                                ),
                                lower: s.lower,
                                upper: s.upper,
                                initial_fraction: fraction,
                                max_fraction: fraction,
                                final_fraction: fraction,
                                final_position: s.position,
                            }
                        });
                        entry.max_fraction = entry.max_fraction.max(fraction);
                        entry.final_fraction = fraction;
                        entry.final_position = s.position;
                    }
                    let furthest = by_id
                        .values()
                        .map(|p| p.final_fraction)
                        .fold(f64::NEG_INFINITY, f64::max);
                    if series
                        .last()
                        .is_none_or(|&(_, f): &(u64, f64)| (furthest - f).abs() >= SERIES_STEP)
                    {
                        series.push((sim_time_ns, furthest));
                    }
                }
                Ok(None) => break,
                Err(ReceiveError::Invalid(_)) => continue,
                Err(e) => return Err(e.into()),
            }
        }
        while let Ok(Some(report)) = health.receive() {
            let report = report.payload()[0];
            let clock = GraphClock::try_from(report.clock)
                .map_or_else(|v| format!("clock {v}"), |c| c.as_str().to_owned());
            if let Ok(node) = parta_schemas::name_from_wire(&report.node) {
                node_clocks.insert(node.to_owned(), clock);
            }
        }
        if stopping {
            break;
        }
        // A 4-deep queue against one message per physics step: polled often enough that the
        // maximum is seen (losses are counted and reported).
        std::thread::sleep(Duration::from_micros(500));
    }
    Ok(Truth {
        parts: order.iter().map(|id| by_id[id].clone()).collect(),
        messages,
        lost: sub.stats().lost,
        series,
        node_clocks,
    })
}

/// The nodes of a launch file found by executable, so renamed nodes still match.
fn find_node<'a>(doc: &'a mut toml::Table, executable: &str) -> Option<&'a mut toml::Table> {
    doc.get_mut("node")?
        .as_array_mut()?
        .iter_mut()
        .filter_map(toml::Value::as_table_mut)
        .find(|n| {
            n.get("executable")
                .and_then(toml::Value::as_str)
                .and_then(|e| Path::new(e).file_name())
                .is_some_and(|f| f == executable)
        })
}

fn settings_of<'a>(doc: &'a mut toml::Table, executable: &str) -> Result<&'a mut toml::Table> {
    let node = find_node(doc, executable)
        .ok_or_else(|| anyhow!("the launch file has no node running {executable}"))?;
    node.entry("settings")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| anyhow!("{executable}: settings is not a table"))
}

fn table_in<'a>(table: &'a mut toml::Table, key: &str) -> Result<&'a mut toml::Table> {
    table
        .entry(key)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or_else(|| anyhow!("{key} is not a table"))
}

/// One episode's inputs.
/// What an episode's launch file changes besides the object.
struct LaunchChanges {
    split: &'static str,
    clock: Option<ClockArg>,
    oracle: bool,
}

struct Plan {
    category: CategoryArg,
    seed: u64,
    namespace: String,
    launch_file: PathBuf,
    summary_file: PathBuf,
    log_file: PathBuf,
}

/// The launch file of one episode: the base with this episode's object, camera seed, summary
/// file and overrides.
fn episode_launch(
    base: &toml::Table,
    base_dir: &Path,
    launch: &LaunchChanges,
    plan: &Plan,
) -> Result<String> {
    let mut doc = base.clone();
    // The copy lives elsewhere: executables given as paths stay relative to the original.
    if let Some(nodes) = doc.get_mut("node").and_then(toml::Value::as_array_mut) {
        for node in nodes.iter_mut().filter_map(toml::Value::as_table_mut) {
            if let Some(exe) = node.get("executable").and_then(toml::Value::as_str)
                && exe.contains('/')
            {
                let absolute = base_dir.join(exe).display().to_string();
                node.insert("executable".into(), absolute.into());
            }
        }
    }
    {
        let sim = settings_of(&mut doc, "parta-sim")?;
        sim.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
        let object = table_in(sim, "object")?;
        object.remove("spec_file");
        object.remove("urdf_file");
        object.insert("category".into(), plan.category.name().into());
        object.insert("split".into(), launch.split.into());
        object.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
    }
    if let Some(clock) = launch.clock {
        // One clock for the graph; every node gets it from the launcher. The trajectory's rate
        // follows from it (`graph_rules`): derived in lockstep, 1 kHz in realtime.
        let clock = match clock {
            ClockArg::Lockstep => GraphClock::Lockstep,
            ClockArg::Realtime => GraphClock::Realtime,
        };
        table_in(&mut doc, "graph")?.insert(CLOCK_KEY.into(), clock.as_str().into());
        settings_of(&mut doc, "parta-trajectory")?.remove("control_rate_hz");
    }
    if launch.oracle {
        settings_of(&mut doc, "parta-segmenter")?.insert("oracle".into(), true.into());
    }
    let policy = settings_of(&mut doc, "parta-policy")?;
    policy.insert(
        "summary_file".into(),
        plan.summary_file.display().to_string().into(),
    );
    // The random candidate order draws from it; as `parta eval --method` seeds it.
    policy.insert("seed".into(), toml::Value::Integer(plan.seed as i64));
    Ok(toml::to_string(&doc)?)
}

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

fn median(mut v: Vec<f64>) -> Option<f64> {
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

fn totals(rows: &[EpisodeRow], wall_time_s: f64) -> Totals {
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

fn markdown(report: &Report) -> String {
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

/// Runs one episode through the launched graph of `base` (a launch document, overrides
/// applied, its relative executables taken against `base_dir`) on this object, with the
/// launch file, log and summary in `work_dir`; returns the policy's summary (JSON), `None`
/// when it wrote none, and the wall time.
pub(crate) fn through_graph(
    base: &toml::Table,
    base_dir: &Path,
    category: parta_world::Category,
    split: parta_world::Split,
    seed: u64,
    work_dir: &Path,
) -> Result<(Option<EpisodeSummary>, f64)> {
    let category_arg = CategoryArg::ALL
        .into_iter()
        .find(|c| c.category() == category)
        .unwrap_or(CategoryArg::StorageFurniture);
    let tag = format!(
        "{}-{}-{seed}",
        category_arg.name(),
        crate::evaluate::split_name(split)
    );
    let plan = Plan {
        category: category_arg,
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

//! `parta topics`, `parta nodes`, `parta profile`: a running graph seen from outside.

use std::path::PathBuf;
use std::process::{Child, Command, ExitCode};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::Context;
use parta_introspect::discover::{choose_namespace, services};
use parta_introspect::report::{format_topics, profile, topic_rows};
use parta_introspect::topics::KNOWN_TOPICS;
use parta_introspect::watch::{Observed, watch};

/// Which graph to look at, and for how long.
#[derive(clap::Args, Debug)]
pub struct WatchArgs {
    /// The graph's namespace (`parta launch` prints it); all running graphs when omitted.
    #[arg(long)]
    namespace: Option<String>,
    /// How long to watch, s.
    #[arg(long, default_value_t = 3.0)]
    window_s: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// `parta profile`.
#[derive(clap::Args, Debug)]
pub struct ProfileArgs {
    /// Attach to the graph running in this namespace.
    #[arg(long, conflicts_with = "launch")]
    namespace: Option<String>,
    /// Launch this graph (in a namespace of its own), profile it, and stop it.
    #[arg(long)]
    launch: Option<PathBuf>,
    /// How long to watch, s (with --launch: at most; the profile ends with the graph).
    #[arg(long, default_value_t = 10.0)]
    window_s: f64,
    /// Also write the profile as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write a Chrome / Perfetto trace of the window (one process per node, flow arrows
    /// that follow each camera frame through every process) to this file.
    #[arg(long)]
    trace: Option<PathBuf>,
}

pub(crate) fn window(seconds: f64) -> anyhow::Result<Duration> {
    anyhow::ensure!(
        seconds.is_finite() && seconds > 0.0,
        "--window-s {seconds}: must be finite and > 0"
    );
    Ok(Duration::from_secs_f64(seconds))
}

fn namespaces(wanted: Option<&str>) -> anyhow::Result<Vec<String>> {
    let running = services()?;
    Ok(match wanted {
        Some(_) => vec![choose_namespace(&running, wanted)?],
        None if running.is_empty() => vec![choose_namespace(&running, None)?],
        None => running.keys().cloned().collect(),
    })
}

/// `parta topics`.
pub fn run_topics(args: WatchArgs) -> anyhow::Result<ExitCode> {
    let window = window(args.window_s)?;
    let stop = AtomicBool::new(false);
    let mut all = Vec::new();
    for namespace in namespaces(args.namespace.as_deref())? {
        let observed = watch(&namespace, &KNOWN_TOPICS, window, &stop)?;
        let rows = topic_rows(&observed);
        let window_s = (observed.end_ns - observed.start_ns) as f64 * 1e-9;
        if args.json {
            all.push(
                serde_json::json!({"namespace": namespace, "window_s": window_s, "topics": rows}),
            );
        } else {
            print!("{}", format_topics(&namespace, window_s, &rows));
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(serde::Serialize)]
struct NodeLine {
    node: String,
    pid: u32,
    alive: bool,
    reports: usize,
    last_report_age_s: f64,
    deadline_misses: u64,
    invalid_messages: u64,
    heap_live_mib: Option<f64>,
}

fn node_lines(observed: &Observed) -> Vec<NodeLine> {
    observed
        .health
        .iter()
        .filter_map(|(node, reports)| {
            let last = reports.last()?;
            // SAFETY: signal 0 performs only the existence and permission check.
            let alive = unsafe { libc::kill(last.pid as i32, 0) } == 0;
            Some(NodeLine {
                node: node.clone(),
                pid: last.pid,
                alive,
                reports: reports.len(),
                last_report_age_s: observed.end_ns.saturating_sub(last.publish_ns) as f64 * 1e-9,
                deadline_misses: last.deadline_misses,
                invalid_messages: last.invalid_messages,
                heap_live_mib: (last.heap_live_bytes > 0)
                    .then(|| last.heap_live_bytes as f64 / (1u64 << 20) as f64),
            })
        })
        .collect()
}

/// `parta nodes`: every node that reported on `health` within the window.
pub fn run_nodes(args: WatchArgs) -> anyhow::Result<ExitCode> {
    let window = window(args.window_s)?;
    let stop = AtomicBool::new(false);
    let mut all = Vec::new();
    for namespace in namespaces(args.namespace.as_deref())? {
        // Health and stats only: nodes beat every report interval (1–5 s).
        let observed = watch(&namespace, &[], window, &stop)?;
        let lines = node_lines(&observed);
        if args.json {
            all.push(serde_json::json!({"namespace": namespace, "nodes": lines}));
            continue;
        }
        println!(
            "nodes of {namespace} (health over {:.1} s):",
            window.as_secs_f64()
        );
        println!(
            "  {:<14} {:>8} {:>6} {:>8} {:>10} {:>9} {:>8} {:>9}",
            "node", "pid", "alive", "reports", "last ago s", "deadline", "invalid", "heap MiB"
        );
        for l in &lines {
            println!(
                "  {:<14} {:>8} {:>6} {:>8} {:>10.1} {:>9} {:>8} {:>9}",
                l.node,
                l.pid,
                if l.alive { "yes" } else { "NO" },
                l.reports,
                l.last_report_age_s,
                l.deadline_misses,
                l.invalid_messages,
                l.heap_live_mib.map_or("–".into(), |m| format!("{m:.1}"))
            );
        }
        if lines.is_empty() {
            println!("  (no node reported; a longer --window-s catches nodes that beat every 5 s)");
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    }
    Ok(ExitCode::SUCCESS)
}

/// A launched graph, stopped (SIGTERM, as at a Ctrl-C) when dropped.
/// A graph launched for a benchmark, stopped when dropped.
pub(crate) struct Launched {
    child: Child,
    file: PathBuf,
    started: Instant,
}

impl Launched {
    /// Launches `file` in `namespace`, waits for its services and for the nodes' first report
    /// interval.
    pub(crate) fn for_bench(file: &std::path::Path, namespace: &str) -> anyhow::Result<Self> {
        let child = Command::new(std::env::current_exe()?)
            .args(["launch"])
            .arg(file)
            .args(["--namespace", namespace])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .with_context(|| format!("launching {}", file.display()))?;
        let launched = Launched {
            child,
            file: file.to_path_buf(),
            started: Instant::now(),
        };
        while !services()?.contains_key(namespace) {
            anyhow::ensure!(
                launched.started.elapsed() < Duration::from_secs(60),
                "the graph did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // Let the nodes finish their first report interval before measuring.
        std::thread::sleep(Duration::from_secs(6));
        Ok(launched)
    }

    /// Refuses a round the graph did not run through, or in which no node reported.
    pub(crate) fn check_round(
        &mut self,
        round: usize,
        observed: &Observed,
        window: Duration,
    ) -> anyhow::Result<()> {
        if let Some(status) = self.child.try_wait()? {
            anyhow::bail!(
                "{} ended ({status}) {:.0} s after it started, inside round {round}: measure a \
                 graph that runs longer, or with shorter windows",
                self.file.display(),
                self.started.elapsed().as_secs_f64()
            );
        }
        anyhow::ensure!(
            !observed.stats.is_empty(),
            "round {round}: no node published stats in a {:.1} s window (nodes report every 5 s: \
             use a window of at least that)",
            window.as_secs_f64()
        );
        Ok(())
    }
}

impl Drop for Launched {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        }
        let _ = self.child.wait();
    }
}

/// `parta profile`.
pub fn run_profile(args: ProfileArgs) -> anyhow::Result<ExitCode> {
    let window = window(args.window_s)?;
    let stop = AtomicBool::new(false);
    let (namespace, launched) = match &args.launch {
        Some(file) => {
            let namespace = format!("parta/profile-{}", std::process::id());
            let child = Command::new(std::env::current_exe()?)
                .arg("launch")
                .arg(file)
                .arg("--namespace")
                .arg(&namespace)
                .spawn()
                .with_context(|| format!("launching {}", file.display()))?;
            let mut launched = Launched {
                child,
                file: file.clone(),
                started: Instant::now(),
            };
            // The chain starts with the camera: wait until its service is there.
            let started = launched.started;
            loop {
                let running = services()?;
                if running
                    .get(&namespace)
                    .is_some_and(|s| s.iter().any(|e| e.topic == "camera/depth"))
                {
                    break;
                }
                if let Some(status) = launched.child.try_wait()? {
                    anyhow::bail!(
                        "{} ended ({status}) before its camera started",
                        file.display()
                    );
                }
                anyhow::ensure!(
                    started.elapsed() < Duration::from_secs(60),
                    "{}: no camera/depth service after 60 s",
                    file.display()
                );
                std::thread::sleep(Duration::from_millis(50));
            }
            (namespace, Some(launched))
        }
        None => (
            choose_namespace(&services()?, args.namespace.as_deref())?,
            None,
        ),
    };
    let observed = match launched {
        Some(mut launched) => {
            // Watch on this thread, end it when the graph ends on its own.
            let observed = std::thread::scope(|scope| {
                let watcher = scope.spawn(|| watch(&namespace, &KNOWN_TOPICS, window, &stop));
                while !watcher.is_finished() {
                    if matches!(launched.child.try_wait(), Ok(Some(_))) {
                        stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                watcher.join().expect("watcher thread")
            })?;
            drop(launched);
            observed
        }
        None => watch(&namespace, &KNOWN_TOPICS, window, &stop)?,
    };
    let profile = profile(&observed);
    print!("{profile}");
    for e in &observed.stats_errors {
        eprintln!("warning: {e}");
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&profile)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.trace {
        let trace = parta_introspect::report::chrome_trace(&observed);
        std::fs::write(path, serde_json::to_string(&trace)?)
            .with_context(|| format!("writing {}", path.display()))?;
        println!(
            "trace: {} ({} frames; open in ui.perfetto.dev or chrome://tracing)",
            path.display(),
            trace["otherData"]["frames"]
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `parta bench profile`.
#[derive(clap::Args, Debug)]
pub struct ProfileBenchArgs {
    /// The graph to launch (in a namespace of its own); it is stopped at the end.
    #[arg(long, default_value = "launch/sim.toml")]
    launch: PathBuf,
    /// Rounds of (nodes' stats only, full profiler) windows.
    #[arg(long, default_value_t = 2)]
    rounds: usize,
    /// Length of each window, s.
    #[arg(long, default_value_t = 6.0)]
    window_s: f64,
}

pub(crate) fn cpu_time_s() -> f64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// The nodes' own compute and receive medians (sum over nodes, ms) of a window.
pub(crate) fn node_medians_ms(observed: &Observed) -> (f64, f64) {
    let p = profile(observed);
    let sum = |f: fn(&parta_introspect::report::NodeRow) -> f64| p.nodes.iter().map(f).sum::<f64>();
    (
        sum(|n| {
            n.compute
                .values()
                .map(|q| q.summary.p50_ns as f64 * 1e-6)
                .sum()
        }),
        sum(|n| {
            n.receive
                .values()
                .map(|q| q.summary.p50_ns as f64 * 1e-6)
                .sum()
        }),
    )
}

/// `parta bench profile`: what attaching the profiler costs, in one run of one graph:
/// alternating windows where only the nodes' own `stats` are read (a few messages a second)
/// and windows where the profiler subscribes to every topic, comparing the nodes' own
/// compute and receive medians, and the profiler's CPU time per second of window.
pub fn run_profile_bench(args: ProfileBenchArgs) -> anyhow::Result<ExitCode> {
    let window = window(args.window_s)?;
    let stop = AtomicBool::new(false);
    let namespace = format!("parta/profile-bench-{}", std::process::id());
    let mut launched = Launched::for_bench(&args.launch, &namespace)?;
    println!(
        "{:<6} {:<12} {:>16} {:>16} {:>18}",
        "round", "watching", "compute p50 ms", "receive p50 ms", "tool CPU % of core"
    );
    let mut totals = [(0.0, 0.0, 0.0); 2];
    for round in 1..=args.rounds {
        for (arm, topics) in [(0, &[][..]), (1, &KNOWN_TOPICS[..])] {
            let cpu = cpu_time_s();
            let observed = watch(&namespace, topics, window, &stop)?;
            let cpu_share = (cpu_time_s() - cpu) / window.as_secs_f64() * 100.0;
            launched.check_round(round, &observed, window)?;
            let (compute, receive) = node_medians_ms(&observed);
            totals[arm].0 += compute;
            totals[arm].1 += receive;
            totals[arm].2 += cpu_share;
            println!(
                "{round:<6} {:<12} {compute:>16.3} {receive:>16.3} {cpu_share:>18.2}",
                if arm == 0 {
                    "stats only"
                } else {
                    "every topic"
                }
            );
        }
    }
    let ratio = |a: f64, b: f64| if a > 0.0 { b / a } else { f64::NAN };
    println!(
        "every topic / stats only: compute {:.3}×, receive {:.3}×; the profiler's own CPU {:.2} % of a core (stats only: {:.2} %)",
        ratio(totals[0].0, totals[1].0),
        ratio(totals[0].1, totals[1].1),
        totals[1].2 / args.rounds as f64,
        totals[0].2 / args.rounds as f64
    );
    Ok(ExitCode::SUCCESS)
}

/// `parta record`.
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long)]
    out: PathBuf,
    /// The graph's namespace (the only running graph when omitted).
    #[arg(long)]
    namespace: Option<String>,
    /// Topics to record, comma-separated (default: all but camera/labels).
    #[arg(long, value_delimiter = ',')]
    topics: Option<Vec<String>>,
    /// Stop after this many seconds (default: until Ctrl-C or the graph ends).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Leave out the Foxglove depth image (the raw depth frame stays; halves the file).
    #[arg(long)]
    no_depth_image: bool,
}

/// `parta record`: a running graph to MCAP.
pub fn run_record(args: RecordArgs) -> anyhow::Result<ExitCode> {
    use parta_record::writer::{RecordOptions, default_topics, record};
    let namespace = choose_namespace(&services()?, args.namespace.as_deref())?;
    let duration = args.duration_s.map(window).transpose()?;
    let options = RecordOptions {
        topics: args
            .topics
            .unwrap_or_else(|| default_topics().iter().map(|t| t.to_string()).collect()),
        depth_image: !args.no_depth_image,
        duration,
        until_graph_ends: true,
    };
    // The recorder's event loop returns on SIGINT/SIGTERM (the runtime's signal handling) and
    // when the graph's publishers are gone.
    let stop = AtomicBool::new(false);
    eprintln!(
        "recording {namespace} to {} (Ctrl-C stops)",
        args.out.display()
    );
    let summary = record(&namespace, &args.out, &options, &stop)?;
    let total: u64 = summary.messages.values().sum();
    let raw: u64 = summary.raw_bytes.values().sum();
    println!(
        "{}: {total} messages in {:.1} s, {:.1} MB raw, file {:.1} MB ({:.2} MB/s to disk)",
        args.out.display(),
        summary.seconds,
        raw as f64 / 1e6,
        summary.file_bytes as f64 / 1e6,
        summary.file_bytes as f64 / 1e6 / summary.seconds.max(1e-9)
    );
    for (topic, n) in &summary.messages {
        println!(
            "  {topic:<24} {n:>8} messages {:>10.1} MB raw {:>6} lost",
            summary.raw_bytes.get(topic).copied().unwrap_or(0) as f64 / 1e6,
            summary.lost.get(topic).copied().unwrap_or(0)
        );
    }
    Ok(ExitCode::SUCCESS)
}

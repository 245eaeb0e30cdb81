//! The `parta` command: launch a graph, render, collect data, train and evaluate, benchmark.

#![warn(missing_docs)]

pub mod bench_ipc;
mod bench_mesh;
mod bench_model;
mod bench_trajectory;
mod bench_view;
mod chart;
mod driver_check_cmd;
mod episodes;
mod evaluate;
pub mod graph_rules;
pub mod inprocess;
mod inspect;
mod launch_cmd;
mod methods;
mod model_cmd;
mod pictures;
pub mod probe;
mod render;
mod view_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// parta: part-aware door and drawer opening, as a graph of zero-copy processes.
#[derive(Parser)]
#[command(name = "parta", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a graph from a launch file (or only validate it with --check).
    Launch {
        /// The launch file (TOML, see docs/launch.md).
        file: PathBuf,
        /// Validate the file and exit: nothing is started.
        #[arg(long)]
        check: bool,
        /// Use this namespace instead of the file's (runs side by side with other graphs).
        #[arg(long)]
        namespace: Option<String>,
        /// Serve the graph live to Foxglove while it runs, on HOST:PORT (default
        /// 127.0.0.1:8765; see `parta view`).
        #[arg(long, value_name = "HOST:PORT", num_args = 0..=1,
              default_missing_value = view_cmd::DEFAULT_LISTEN)]
        view: Option<String>,
    },
    /// Topics of running graphs: publishers, subscribers, rate, message size, loss.
    Topics(inspect::WatchArgs),
    /// Nodes of running graphs: pid, liveness, deadline misses, heap (from `health`).
    Nodes(inspect::WatchArgs),
    /// Latency of a graph per hop and end to end, camera frame to setpoint, with each node's
    /// compute and IPC (attach with --namespace, or --launch a file).
    Profile(inspect::ProfileArgs),
    /// Record a running graph to an MCAP file (Foxglove schemas beside the exact wire bytes).
    Record(inspect::RecordArgs),
    /// Serve a running graph live to Foxglove (its WebSocket protocol): point clouds with the
    /// affordance as colour, part and gripper transforms, joint states, goals, health.
    View(view_cmd::ViewArgs),
    /// Check the driver of a launch file against the driver contract: services, schema,
    /// payloads, rates, stamps, following setpoints, holding when they stop.
    DriverCheck(driver_check_cmd::DriverCheckArgs),
    /// Remove the shared memory and files that dead parta processes left (a SIGKILLed
    /// launcher's graph, a crashed node); live graphs are not touched.
    Clean,
    /// Nodes of the runtime test graph (launch/runtime-test.toml).
    Probe {
        #[command(subcommand)]
        node: probe::ProbeNode,
    },
    /// Collect trial-and-error interaction data in simulation (safetensors shards).
    Collect(parta_collect::cli::CollectArgs),
    /// Inspect a collected dataset.
    Dataset(parta_collect::cli::DatasetArgs),
    /// Train the perception model on a collected dataset (safetensors weights + JSON sidecar).
    Train(model_cmd::TrainArgs),
    /// Evaluate a method on generated objects (`--method`), or trained weights (subcommands).
    #[command(args_conflicts_with_subcommands = true)]
    Eval {
        #[command(subcommand)]
        which: Option<model_cmd::EvalCommand>,
        #[command(flatten)]
        run: evaluate::EvalArgs,
    },
    /// Render a scene: depth and label images as PNG (and the cloud as PLY).
    Render(render::RenderArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCommand,
    },
}

#[derive(Subcommand)]
enum BenchCommand {
    /// One-way latency and throughput: parta vs raw iceoryx2 vs a Unix socket.
    Ipc(bench_ipc::IpcBenchArgs),
    /// Interaction trials per second, and how their cost grows with scene size and directions.
    Collect(parta_collect::cli::BenchCollectArgs),
    /// Segmentation + affordance time per cloud with trained weights, stock candle vs the
    /// custom ops, per stage.
    Perception(bench_model::PerceptionBenchArgs),
    /// Time of one training step (8 clouds × 2048 points), stock candle vs the custom ops.
    Train(bench_model::TrainBenchArgs),
    /// Per-cycle compute and jitter of the parta-trajectory process at its control rate.
    Trajectory(bench_trajectory::TrajectoryBenchArgs),
    /// What attaching `parta profile` costs a launched graph (nodes' own medians, CPU).
    Profile(inspect::ProfileBenchArgs),
    /// What a live view with a client on every channel costs a launched graph, and what it
    /// sends.
    View(bench_view::ViewBenchArgs),
    /// A mesh asset against its primitive twin: loading (cold and warm decomposition cache),
    /// an 800×800 render, a physics step.
    Mesh(bench_mesh::MeshBenchArgs),
    /// Receiving side of `bench ipc` (started by it; not for direct use).
    #[command(hide = true)]
    IpcPeer(bench_ipc::PeerArgs),
}

/// Parses the command line and runs it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let workload = match &cli.command {
        Command::Train(_)
        | Command::Eval {
            which: Some(model_cmd::EvalCommand::Invariance(_) | model_cmd::EvalCommand::Metrics(_)),
            ..
        }
        | Command::Bench {
            which: BenchCommand::Perception(_) | BenchCommand::Train(_),
        } => parta_model::tuning::Workload::Networks,
        // In-process episodes run the networks as the perception processes do (one candle
        // thread, so their outputs are those of the launched graph); each worker renders on a
        // pool of its own.
        Command::Eval {
            which: None,
            run: evaluate::EvalArgs {
                method: Some(m), ..
            },
        } if *m != evaluate::Method::ScriptedExpert => parta_model::tuning::Workload::Networks,
        _ => parta_model::tuning::Workload::General,
    };
    // Not for `eval episodes` and `launch`: their child processes inherit the environment, and
    // the sim renders on rayon's pool. SAFETY: argument parsing started no thread, and no
    // command has run yet.
    unsafe { parta_model::tuning::apply(workload) };
    let result = match cli.command {
        Command::Launch {
            file,
            check,
            namespace,
            view,
        } => launch_cmd::run(&file, check, namespace, view),
        Command::Clean => launch_cmd::clean(),
        Command::Topics(args) => inspect::run_topics(args),
        Command::Nodes(args) => inspect::run_nodes(args),
        Command::Profile(args) => inspect::run_profile(args),
        Command::Record(args) => inspect::run_record(args),
        Command::View(args) => view_cmd::run(args),
        Command::DriverCheck(args) => driver_check_cmd::run(args),
        Command::Probe { node } => probe::run(node),
        Command::Render(args) => render::run(args),
        Command::Collect(args) => parta_collect::cli::run_collect(&args),
        Command::Dataset(args) => parta_collect::cli::run_dataset(&args),
        Command::Train(args) => model_cmd::run_train(args),
        Command::Eval {
            which: Some(which), ..
        } => model_cmd::run_eval(which),
        Command::Eval { which: None, run } => evaluate::run(run),
        Command::Bench { which } => match which {
            BenchCommand::Ipc(args) => bench_ipc::run(args),
            BenchCommand::IpcPeer(args) => bench_ipc::run_peer(args),
            BenchCommand::Trajectory(args) => bench_trajectory::run(args),
            BenchCommand::Profile(args) => inspect::run_profile_bench(args),
            BenchCommand::View(args) => bench_view::run(args),
            BenchCommand::Mesh(args) => bench_mesh::run(args),
            BenchCommand::Collect(args) => parta_collect::cli::run_bench_collect(&args),
            BenchCommand::Perception(args) => bench_model::run_perception(args),
            BenchCommand::Train(args) => bench_model::run_train(args),
        },
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes joined by `: `, leaving out a cause whose text the message already
/// holds (library errors often show their source in their own text too).
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod error_chain_tests {
    #[test]
    fn causes_already_in_the_message_are_not_repeated() {
        let inner = std::io::Error::other("disk full");
        let e = anyhow::Error::new(inner).context("writing /tmp/x: disk full");
        assert_eq!(super::error_chain(&e), "writing /tmp/x: disk full");
        let e = anyhow::anyhow!("disk full").context("writing /tmp/x");
        assert_eq!(super::error_chain(&e), "writing /tmp/x: disk full");
        let e = e.context("saving");
        assert_eq!(super::error_chain(&e), "saving: writing /tmp/x: disk full");
    }
}

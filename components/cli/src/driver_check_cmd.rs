//! `parta driver-check --launch FILE`: the driver node of a launch file, started alone in a
//! namespace of its own and checked against the driver contract.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use parta_introspect::driver_check::{CheckOptions, check};
use parta_runtime::launch::LaunchFile;
use parta_runtime::supervisor::{Supervisor, SupervisorOptions};

/// `parta driver-check`.
#[derive(clap::Args, Debug)]
pub struct DriverCheckArgs {
    /// The launch file whose driver is checked (only the driver node is started).
    #[arg(long)]
    launch: PathBuf,
    /// The driver's node (default: the first node that starts after no other).
    #[arg(long)]
    node: Option<String>,
    /// The passive window, s (rates are measured over it).
    #[arg(long, default_value_t = 2.0)]
    observe_s: f64,
    /// The check's move of the gripper, m, world frame: X,Y,Z.
    #[arg(long, value_delimiter = ',', num_args = 3, default_values_t = [0.0, 0.0, 0.03])]
    move_m: Vec<f64>,
    /// How far the gripper may end from the setpoint, m.
    #[arg(long, default_value_t = 0.01)]
    tolerance_m: f64,
    /// Realtime: the slowest acceptable camera, Hz.
    #[arg(long, default_value_t = 2.0)]
    min_camera_hz: f64,
    /// Realtime: the slowest acceptable robot/state, Hz.
    #[arg(long, default_value_t = 50.0)]
    min_state_hz: f64,
    /// How long to wait for the driver's publishers, s.
    #[arg(long, default_value_t = 30.0)]
    service_timeout_s: f64,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// `parta driver-check`: exit 0 when the driver keeps every rule, 1 when it breaks one, 2 when
/// the launch file cannot be used.
pub fn run(args: DriverCheckArgs) -> anyhow::Result<ExitCode> {
    let file = args.launch.display().to_string();
    let mut graph = match LaunchFile::load(&args.launch) {
        Ok(graph) => graph,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if let Err(reason) = crate::graph_rules::apply(&mut graph) {
        eprintln!("error: {file}: {reason}");
        return Ok(ExitCode::from(2));
    }
    let driver = match &args.node {
        Some(name) => graph.nodes.iter().find(|n| &n.name == name),
        // A driver starts first: the graph's other nodes start after it.
        None => graph.nodes.iter().find(|n| n.after.is_empty()),
    };
    let Some(driver) = driver.map(|n| n.name.clone()) else {
        eprintln!(
            "error: {file}: no node {} (nodes: {})",
            args.node
                .as_deref()
                .map_or("starts first".to_owned(), |n| format!("named {n:?}")),
            graph
                .nodes
                .iter()
                .map(|n| n.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(ExitCode::from(2));
    };
    anyhow::ensure!(
        args.observe_s.is_finite() && args.observe_s > 0.0,
        "--observe-s {}: must be finite and > 0",
        args.observe_s
    );
    anyhow::ensure!(
        args.service_timeout_s.is_finite() && args.service_timeout_s > 0.0,
        "--service-timeout-s {}: must be finite and > 0",
        args.service_timeout_s
    );
    anyhow::ensure!(
        args.move_m.iter().all(|v| v.is_finite()) && args.tolerance_m > 0.0,
        "--move-m and --tolerance-m: finite, and a tolerance > 0"
    );
    graph.nodes.retain(|n| n.name == driver);
    graph.nodes[0].after.clear();
    let options = CheckOptions {
        driver_node: driver.clone(),
        clock: graph.clock,
        observe: Duration::from_secs_f64(args.observe_s),
        service_timeout: Duration::from_secs_f64(args.service_timeout_s),
        displacement_m: [args.move_m[0], args.move_m[1], args.move_m[2]],
        tolerance_m: args.tolerance_m,
        min_camera_hz: args.min_camera_hz,
        min_state_hz: args.min_state_hz,
        ..CheckOptions::default()
    };
    let namespace = format!("parta/driver-check-{}", std::process::id());
    println!(
        "checking node {driver:?} of {file} ({} clock) in {namespace}",
        graph.clock.as_str()
    );
    let supervisor = Supervisor::new(
        graph,
        SupervisorOptions {
            namespace: Some(namespace.clone()),
            handle_signals: false,
        },
    );
    let stop_graph = supervisor.stop_handle();
    let graph_thread = std::thread::spawn(move || supervisor.run());
    let stop = AtomicBool::new(false);
    let report = std::thread::scope(|scope| {
        let checker = scope.spawn(|| check(&namespace, &options, &stop));
        while !checker.is_finished() {
            if graph_thread.is_finished() {
                // The driver ended: what was seen is judged as it is.
                stop.store(true, Ordering::Relaxed);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        checker.join().expect("checker thread")
    });
    let driver_ended_early = stop.load(Ordering::Relaxed);
    stop_graph.stop();
    let outcome = graph_thread.join().expect("supervisor thread");
    let report = report.context("driver-check")?;
    print!("{report}");
    if driver_ended_early {
        match &outcome {
            Ok(o) => println!("the driver ended during the check: {}", o.reason),
            Err(e) => println!("the driver's graph failed during the check: {e}"),
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(if report.passed() && !driver_ended_early {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

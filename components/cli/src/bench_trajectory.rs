//! `parta bench trajectory`: the real `parta-trajectory` process at its control rate against a
//! fake driver in this process; compute and jitter as the node measured them.

use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use parta_trajectory::node::TrajectorySettings;

/// Arguments of `parta bench trajectory`.
#[derive(Debug, Args)]
pub struct TrajectoryBenchArgs {
    /// Seconds to measure (after the first setpoint).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// SCHED_FIFO priority for the node (0 = normal scheduler; needs privileges).
    #[arg(long, default_value_t = 0)]
    realtime_priority: u8,
}

pub fn run(args: TrajectoryBenchArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.seconds > 0.0, "--seconds must be > 0");
    let exe = parta_runtime::launch::resolve_executable("parta-trajectory", ".".as_ref()).context(
        "parta-trajectory not found beside the parta binary or on PATH (build the workspace)",
    )?;
    let settings = TrajectorySettings {
        control_rate_hz: Some(args.rate_hz),
        realtime_priority: args.realtime_priority,
        ..TrajectorySettings::default()
    };
    let bench = parta_trajectory::bench::run_process_bench(&exe, args.seconds, &settings)?;
    print!("{bench}");
    Ok(ExitCode::SUCCESS)
}

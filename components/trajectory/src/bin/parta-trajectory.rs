//! `parta-trajectory`: goals in, jerk-limited setpoints at the control rate out. See
//! [`parta_trajectory::node`]; settings are [`parta_trajectory::node::TrajectorySettings`].

fn main() -> std::process::ExitCode {
    parta_runtime::node_main(
        "trajectory",
        |rt, settings: parta_trajectory::node::TrajectorySettings| -> anyhow::Result<_> {
            let report = parta_trajectory::node::run(rt, &settings, None)?;
            parta_runtime::telemetry::write_report(&report)?;
            Ok(std::process::ExitCode::SUCCESS)
        },
    )
}

//! `parta-trajectory`: goals in, jerk-limited setpoints at the control rate out. See
//! [`parta_trajectory::node`]; settings are [`parta_trajectory::node::TrajectorySettings`].

fn main() -> anyhow::Result<()> {
    let _telemetry = parta_runtime::telemetry::init("trajectory");
    let rt = parta_runtime::Runtime::builder("trajectory").create()?;
    let settings: parta_trajectory::node::TrajectorySettings = rt.settings()?;
    let report = parta_trajectory::node::run(&rt, &settings, None)?;
    parta_runtime::telemetry::write_report(&report)?;
    Ok(())
}

//! `parta-policy`: one episode of the step loop (see [`parta_policy::node`]); settings are
//! [`parta_policy::PolicySettings`]. Exit status 0: success; 3: the episode failed or was
//! aborted; 1: it could not run (settings, setup).

use std::process::ExitCode;

fn main() -> anyhow::Result<ExitCode> {
    let _telemetry = parta_runtime::telemetry::init("policy");
    let rt = parta_runtime::Runtime::builder("policy").create()?;
    let settings: parta_policy::PolicySettings = rt.settings()?;
    let summary = parta_policy::node::run(&rt, &settings)?;
    Ok(ExitCode::from(summary.outcome.exit_code()))
}

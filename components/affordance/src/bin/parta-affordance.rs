//! `parta-affordance`: `perception/cloud` + `perception/parts` in, `perception/affordance` out.
//! See [`parta_affordance::node`]; settings are [`parta_affordance::node::AffordanceSettings`].

fn main() -> anyhow::Result<()> {
    let _telemetry = parta_runtime::telemetry::init("affordance");
    let rt = parta_runtime::Runtime::builder("affordance").create()?;
    let settings: parta_affordance::node::AffordanceSettings = rt.settings()?;
    let report = parta_affordance::node::run(&rt, &settings, None)?;
    parta_runtime::telemetry::write_report(&report)?;
    Ok(())
}

//! `parta-affordance`: `perception/cloud` + `perception/parts` in, `perception/affordance` out.
//! See [`parta_affordance::node`]; settings are [`parta_affordance::node::AffordanceSettings`].

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of main, no other thread yet.
    unsafe { parta_model::tuning::apply(parta_model::tuning::Workload::Networks) };
    let _telemetry = parta_runtime::telemetry::init("affordance");
    tracing::info!("{}", parta_model::tuning::describe());
    let rt = parta_runtime::Runtime::builder("affordance").create()?;
    let settings: parta_affordance::node::AffordanceSettings = rt.settings()?;
    let report = parta_affordance::node::run(&rt, &settings, None)?;
    parta_runtime::telemetry::write_report(&report)?;
    Ok(())
}

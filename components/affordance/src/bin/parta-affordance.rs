//! `parta-affordance`: `perception/cloud` + `perception/parts` in, `perception/affordance` out.
//! See [`parta_affordance::node`]; settings are [`parta_affordance::node::AffordanceSettings`].

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    // SAFETY: first statement of main, no other thread yet.
    unsafe { parta_model::tuning::apply(parta_model::tuning::Workload::Networks) };
    parta_runtime::node_main(
        "affordance",
        |rt, settings: parta_affordance::node::AffordanceSettings| -> anyhow::Result<_> {
            tracing::info!("{}", parta_model::tuning::describe());
            let report = parta_affordance::node::run(rt, &settings, None)?;
            parta_runtime::telemetry::write_report(&report)?;
            Ok(std::process::ExitCode::SUCCESS)
        },
    )
}

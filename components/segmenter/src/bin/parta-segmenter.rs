//! `parta-segmenter`: `perception/cloud` in, `perception/parts` out. See
//! [`parta_segmenter::node`]; settings are [`parta_segmenter::node::SegmenterSettings`].

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of main, no other thread yet.
    unsafe { parta_model::tuning::apply(parta_model::tuning::Workload::Networks) };
    let _telemetry = parta_runtime::telemetry::init("segmenter");
    tracing::info!("{}", parta_model::tuning::describe());
    let rt = parta_runtime::Runtime::builder("segmenter").create()?;
    let settings: parta_segmenter::node::SegmenterSettings = rt.settings()?;
    let report = parta_segmenter::node::run(&rt, &settings, None)?;
    parta_runtime::telemetry::write_report(&report)?;
    Ok(())
}

//! `parta-segmenter`: `perception/cloud` in, `perception/parts` out. See
//! [`parta_segmenter::node`]; settings are [`parta_segmenter::node::SegmenterSettings`].

// Counted, so the summary lines say what the node holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<mimalloc::MiMalloc> =
    parta_runtime::heap::Counting::new(mimalloc::MiMalloc);

fn main() -> std::process::ExitCode {
    // SAFETY: first statement of main, no other thread yet.
    unsafe { parta_model::tuning::apply(parta_model::tuning::Workload::Networks) };
    parta_runtime::node_main(
        "segmenter",
        |rt, settings: parta_segmenter::node::SegmenterSettings| -> anyhow::Result<_> {
            tracing::info!("{}", parta_model::tuning::describe());
            let report = parta_segmenter::node::run(rt, &settings, None)?;
            parta_runtime::telemetry::write_report(&report)?;
            Ok(std::process::ExitCode::SUCCESS)
        },
    )
}

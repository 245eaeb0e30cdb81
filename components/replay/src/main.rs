//! `parta-replay`: plays a recording on the driver's services. See [`parta_replay::run`];
//! settings are [`parta_replay::ReplaySettings`].

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

fn main() -> std::process::ExitCode {
    parta_runtime::node_main("replay", |rt, settings| {
        parta_replay::run(rt, &settings, None).map(|summary| {
            tracing::info!(
                published = summary.published,
                skipped_topics = summary.skipped,
                seconds = summary.seconds,
                "replay done"
            );
            std::process::ExitCode::SUCCESS
        })
    })
}

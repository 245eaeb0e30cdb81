//! `parta-replay`: plays a recording on the driver's services. See [`parta_replay::run`];
//! settings are [`parta_replay::ReplaySettings`].

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

fn main() -> std::process::ExitCode {
    parta_runtime::node_main("replay", |rt, settings| {
        parta_replay::run(rt, &settings).map(|summary| {
            tracing::info!(
                frames = summary.frames,
                states = summary.states,
                states_passed_over = summary.states_passed_over,
                frames_without_labels = summary.frames_without_labels,
                skipped_messages = summary.skipped,
                "replay done"
            );
            std::process::ExitCode::SUCCESS
        })
    })
}

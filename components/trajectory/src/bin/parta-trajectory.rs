//! `parta-trajectory`: goals in, jerk-limited setpoints at the control rate out. See
//! [`parta_trajectory::node`]; settings are [`parta_trajectory::node::TrajectorySettings`].

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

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

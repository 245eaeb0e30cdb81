//! `parta-policy`: one episode of the step loop (see [`parta_policy::node`]); settings are
//! [`parta_policy::PolicySettings`]. Exit status 0: success; 3: the episode failed or was
//! aborted; 78: the settings are wrong; 1: it could not run (setup).

use std::process::ExitCode;

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

fn main() -> ExitCode {
    parta_runtime::node_main("policy", |rt, settings: parta_policy::PolicySettings| {
        parta_policy::node::run(rt, &settings)
            .map(|summary| ExitCode::from(summary.outcome.exit_code()))
    })
}

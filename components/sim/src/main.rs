//! `parta-sim`: the simulated robot and scene. See [`parta_sim::run_node`]; settings are
//! [`parta_sim::SimSettings`].

// Counted, so the node can say what it holds live (`parta_runtime::heap`).
#[global_allocator]
static ALLOCATOR: parta_runtime::heap::Counting<std::alloc::System> =
    parta_runtime::heap::Counting::new(std::alloc::System);

fn main() -> std::process::ExitCode {
    parta_runtime::node_main("sim", |rt, settings| {
        parta_sim::run_node(rt, &settings).map(|()| std::process::ExitCode::SUCCESS)
    })
}

//! `parta-sim`: the simulated robot and scene. See [`parta_sim::run_node`]; settings are
//! [`parta_sim::SimSettings`].

fn main() -> std::process::ExitCode {
    parta_runtime::node_main("sim", |rt, settings| {
        parta_sim::run_node(rt, &settings).map(|()| std::process::ExitCode::SUCCESS)
    })
}

//! `parta-policy`: one episode of the step loop (see [`parta_policy::node`]); settings are
//! [`parta_policy::PolicySettings`]. Exit status 0: success; 3: the episode failed or was
//! aborted; 78: the settings are wrong; 1: it could not run (setup).

use std::process::ExitCode;

fn main() -> ExitCode {
    parta_runtime::node_main("policy", |rt, settings: parta_policy::PolicySettings| {
        parta_policy::node::run(rt, &settings)
            .map(|summary| ExitCode::from(summary.outcome.exit_code()))
    })
}

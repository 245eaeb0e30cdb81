use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use parta_runtime::launch::LaunchFile;
use parta_runtime::supervisor::{Supervisor, SupervisorOptions};

pub fn run(file: &Path, check: bool, namespace: Option<String>) -> anyhow::Result<ExitCode> {
    let graph = match LaunchFile::load(file) {
        Ok(graph) => graph,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if check {
        println!(
            "{}: ok, graph {:?}, {} nodes in start order: {}",
            file.display(),
            graph.name,
            graph.nodes.len(),
            graph
                .nodes
                .iter()
                .map(|n| n.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(ns) = &namespace {
        parta_schemas::names::check_namespace(ns)
            .map_err(anyhow::Error::msg)
            .context("--namespace")?;
    }
    let _telemetry = parta_runtime::telemetry::init("launch");
    let supervisor = Supervisor::new(
        graph,
        SupervisorOptions {
            namespace,
            handle_signals: true,
        },
    );
    let outcome = supervisor.run()?;
    Ok(if outcome.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

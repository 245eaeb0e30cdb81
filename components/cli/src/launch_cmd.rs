use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use parta_runtime::launch::LaunchFile;
use parta_runtime::supervisor::{Supervisor, SupervisorOptions};

pub fn run(
    file: &Path,
    check: bool,
    namespace: Option<String>,
    view: Option<String>,
) -> anyhow::Result<ExitCode> {
    let mut graph = match LaunchFile::load(file) {
        Ok(graph) => graph,
        Err(e) => {
            eprintln!("error: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    if let Err(reason) = crate::graph_rules::apply(&mut graph) {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        let name = reason.split('"').nth(1).unwrap_or_default();
        let line = node_line(&text, name, &reason);
        eprintln!("error: {}:{line}: {reason}", file.display());
        return Ok(ExitCode::from(2));
    }
    if check {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        let problems = check_node_settings(&graph, &text);
        for problem in &problems {
            eprintln!("error: {problem}");
        }
        if !problems.is_empty() {
            return Ok(ExitCode::from(2));
        }
        println!(
            "{}: ok, graph {:?}, clock {}, {} nodes in start order: {}",
            file.display(),
            graph.name,
            graph.clock.as_str(),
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
    let live_view = match view {
        Some(listen) => match crate::view_cmd::BesideLaunch::start(supervisor.namespace(), &listen)
        {
            Ok(view) => Some(view),
            Err(e) => {
                eprintln!("error: {e:#}");
                return Ok(ExitCode::from(2));
            }
        },
        None => None,
    };
    let outcome = supervisor.run();
    if let Some(view) = live_view {
        // The graph's outcome matters more than the view's: report, do not fail, on its error.
        if let Err(e) = view.finish() {
            eprintln!("warning: live view: {e:#}");
        }
    }
    let outcome = outcome?;
    Ok(if outcome.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `parta clean`: removes what dead nodes left in shared memory and says how much.
pub fn clean() -> anyhow::Result<ExitCode> {
    let cleaned = parta_runtime::supervisor::clean_dead_nodes().map_err(anyhow::Error::msg)?;
    println!(
        "iceoryx2 files on this host: {} before, {} after{}",
        cleaned.files_before,
        cleaned.files_after,
        if cleaned.failed > 0 {
            format!(" ({} dead nodes could not be cleaned)", cleaned.failed)
        } else {
            String::new()
        }
    );
    Ok(if cleaned.failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// Runs each node binary of parta's own (`parta-*`) as `BINARY --check-settings` with the
/// settings the supervisor would hand it, and returns one line per node whose settings it
/// refuses: `FILE:LINE: node "NAME": REASON`, the line the key the reason names (else the
/// node's `name`). Other executables (a user's driver) may not know the flag and are left
/// unchecked, with a note.
fn check_node_settings(graph: &LaunchFile, text: &str) -> Vec<String> {
    let mut problems = Vec::new();
    for node in &graph.nodes {
        let program = node
            .executable
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !program.starts_with("parta-") {
            println!(
                "node {:?}: settings not checked ({program} is not one of parta's node binaries)",
                node.name
            );
            continue;
        }
        let out = std::process::Command::new(&node.executable)
            .arg(parta_runtime::CHECK_SETTINGS_ARG)
            .env(
                parta_schemas::names::SETTINGS_ENV,
                toml::to_string(&node.settings).unwrap_or_default(),
            )
            .env(parta_schemas::names::NODE_NAME_ENV, &node.name)
            .env(parta_schemas::names::CLOCK_ENV, graph.clock.as_str())
            .stdin(std::process::Stdio::null())
            .output();
        let reason = match out {
            Ok(out) if out.status.success() => continue,
            Ok(out) => {
                let stderr = String::from_utf8_lossy(&out.stderr);
                let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
                let prefix = format!("error: node {:?}: ", node.name);
                last.map(|l| l.strip_prefix(&prefix).unwrap_or(l).to_owned())
                    .unwrap_or_else(|| format!("settings check exited with {}", out.status))
            }
            Err(e) => format!("could not run {}: {e}", node.executable.display()),
        };
        let line = node_line(text, &node.name, &reason);
        problems.push(format!(
            "{}:{line}: node {:?}: {reason}",
            graph.path.display(),
            node.name
        ));
    }
    problems
}

/// The 1-based line of node `name`'s settings key that `reason` names (a `key = value` line
/// in that node's block whose key appears in `reason` as a word), else of its `name = ` line
/// (1 if neither is found).
fn node_line(text: &str, name: &str, reason: &str) -> usize {
    let lines: Vec<&str> = text.lines().collect();
    let is_name = |l: &str| {
        l.split_once('=')
            .is_some_and(|(k, v)| k.trim() == "name" && v.trim().trim_matches('"') == name)
    };
    // Only a `name` inside a `[[node]]` block: the graph may share a node's name.
    let mut in_node = false;
    let Some(start) = lines.iter().position(|l| {
        let t = l.trim();
        if t.starts_with('[') {
            in_node = t == "[[node]]";
        }
        in_node && is_name(l)
    }) else {
        return 1;
    };
    let end = lines[start + 1..]
        .iter()
        .position(|l| l.trim() == "[[node]]")
        .map_or(lines.len(), |i| start + 1 + i);
    let named = |key: &str| {
        reason
            .split(|c: char| !(c.is_alphanumeric() || c == '_'))
            .any(|word| word == key)
    };
    (start..end)
        .find(|&i| {
            lines[i]
                .split_once('=')
                .is_some_and(|(k, _)| !k.trim().is_empty() && k.trim() != "name" && named(k.trim()))
        })
        .unwrap_or(start)
        + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_is_the_named_key_in_the_nodes_block_else_its_name() {
        let text = "[graph]\nname = \"sim\"\n[[node]]\nname = \"sim\"\n[node.settings]\nclock = \"lockstop\"\n\
                    [[node]]\nname = \"sensor\"\n[node.settings]\nclock = 1\npoints = -5\n";
        assert_eq!(
            node_line(text, "sim", "clock: unknown variant `lockstop`"),
            6
        );
        assert_eq!(node_line(text, "sensor", "points: invalid value"), 11);
        assert_eq!(
            node_line(text, "sensor", "clock: wrong"),
            10,
            "the sensor's own clock line"
        );
        assert_eq!(node_line(text, "sensor", "something else"), 8);
        assert_eq!(node_line(text, "policy", "x"), 1);
    }
}

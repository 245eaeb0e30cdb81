//! Launch files: the TOML description of a graph of processes (see `docs/launch.md`).
//!
//! [`LaunchFile::load`] parses and validates a whole file before anything starts: unknown keys,
//! duplicate node names, executables that cannot be found, unknown restart policies, negative
//! durations, dependencies on nodes that do not exist or that form a cycle. Each error names
//! the file, the line and the field.
//!
//! ```
//! let text = r#"
//! [graph]
//! name = "demo"
//!
//! [[node]]
//! name = "a"
//! executable = "/bin/true"
//! "#;
//! let graph = parta_runtime::launch::LaunchFile::parse(text, "demo.toml".as_ref()).unwrap();
//! assert_eq!(graph.nodes[0].name, "a");
//! assert_eq!(graph.namespace, "parta/demo");
//! ```

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;

use parta_schemas::GraphClock;
use serde::Deserialize;
use toml::Spanned;

/// A launch-file problem, located in the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}:{column}: {field}: {message}", file.display())]
pub struct LaunchError {
    /// The launch file.
    pub file: PathBuf,
    /// 1-based line (0 when the whole file is at fault).
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// The field at fault, as a dotted path (`node[2].restart`).
    pub field: String,
    /// What is wrong.
    pub message: String,
}

/// When a node that exits is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart.
    Never,
    /// Restart when it exits with a non-zero status or is killed by a signal.
    OnFailure,
    /// Restart whenever it exits.
    Always,
}

/// What the graph does when a node ends for good (it exited and will not be restarted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnExit {
    /// Stop the whole graph; the launcher's exit code reports this node's status.
    StopGraph,
    /// Keep the rest of the graph running (a failure still makes the launcher exit non-zero).
    Continue,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    graph: Spanned<RawGraph>,
    #[serde(default)]
    node: Vec<Spanned<RawNode>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGraph {
    name: Spanned<String>,
    namespace: Option<Spanned<String>>,
    shutdown_timeout_ms: Option<Spanned<i64>>,
    clock: Option<Spanned<String>>,
    #[serde(default)]
    env: BTreeMap<String, String>,
    #[serde(default)]
    settings: toml::Table,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    name: Spanned<String>,
    executable: Spanned<String>,
    #[serde(default)]
    args: Vec<String>,
    #[serde(default)]
    env: BTreeMap<String, String>,
    restart: Option<RestartPolicy>,
    max_restarts: Option<Spanned<i64>>,
    backoff_ms: Option<Spanned<i64>>,
    restart_window_ms: Option<Spanned<i64>>,
    stop_timeout_ms: Option<Spanned<i64>>,
    on_exit: Option<OnExit>,
    #[serde(default)]
    after: Vec<Spanned<String>>,
    #[serde(default)]
    settings: toml::Table,
}

/// One process of a graph, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    /// Unique node name; also its iceoryx2 node name and its output prefix.
    pub name: String,
    /// Resolved path of the executable.
    pub executable: PathBuf,
    /// Arguments.
    pub args: Vec<String>,
    /// Extra environment (on top of the graph's).
    pub env: BTreeMap<String, String>,
    /// Restart policy (default `never`).
    pub restart: RestartPolicy,
    /// Most restarts within [`restart_window`](Self::restart_window) before the node is given
    /// up (default 5).
    pub max_restarts: u32,
    /// Wait before a restart; doubles per failure within the restart window, at most 8×
    /// (default 100 ms).
    pub backoff: Duration,
    /// How far back restarts and failures count (default 60 s): a node that failed long ago
    /// is restarted at once and with its whole budget, as a long-running robot needs, while
    /// one that keeps failing is still given up.
    pub restart_window: Duration,
    /// How long a stop waits after SIGTERM before SIGKILL (default 2 s).
    pub stop_timeout: Duration,
    /// What the graph does when this node ends for good (default `stop-graph`).
    pub on_exit: OnExit,
    /// Nodes that start before this one.
    pub after: Vec<String>,
    /// Node settings, handed to the process as TOML in `PARTA_SETTINGS`.
    pub settings: toml::Table,
}

/// A validated launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// Graph name.
    pub name: String,
    /// Namespace of every service (default `parta/{name}`); `{pid}` is replaced by the
    /// launcher's process id so concurrent launches of one file do not meet.
    pub namespace: String,
    /// Total time a shutdown may take before what is left is killed (default 5 s).
    pub shutdown_timeout: Duration,
    /// What paces the graph (`clock = "lockstep" | "realtime"`, default realtime), handed to
    /// every node in `PARTA_CLOCK`.
    pub clock: GraphClock,
    /// Environment for every node.
    pub env: BTreeMap<String, String>,
    /// Graph-wide settings, handed to every process in `PARTA_GRAPH_SETTINGS`.
    pub settings: toml::Table,
    /// Nodes in start order (dependencies first, then file order).
    pub nodes: Vec<NodeSpec>,
}

/// The node-settings key no node may use: the graph's clock is set once, in `[graph]`.
pub const CLOCK_KEY: &str = "clock";

/// Environment variable carrying graph-wide settings (TOML) to every node.
pub const GRAPH_SETTINGS_ENV: &str = "PARTA_GRAPH_SETTINGS";

struct Locator<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Locator<'_> {
    fn error(
        &self,
        span: Option<core::ops::Range<usize>>,
        field: &str,
        message: impl Into<String>,
    ) -> LaunchError {
        let (line, column) = match span {
            Some(span) => {
                let before = &self.text[..span.start.min(self.text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                (line, column)
            }
            None => (0, 0),
        };
        LaunchError {
            file: self.file.to_owned(),
            line,
            column,
            field: field.to_owned(),
            message: message.into(),
        }
    }

    fn non_negative_ms(
        &self,
        value: &Option<Spanned<i64>>,
        field: &str,
        default: Duration,
    ) -> Result<Duration, LaunchError> {
        match value {
            None => Ok(default),
            Some(v) if *v.get_ref() < 0 => Err(self.error(
                Some(v.span()),
                field,
                format!(
                    "must be a non-negative number of milliseconds, got {}",
                    v.get_ref()
                ),
            )),
            Some(v) => Ok(Duration::from_millis(*v.get_ref() as u64)),
        }
    }
}

impl LaunchFile {
    /// Reads and validates a launch file.
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let text = std::fs::read_to_string(path).map_err(|e| LaunchError {
            file: path.to_owned(),
            line: 0,
            column: 0,
            field: "file".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Validates launch-file text; `path` locates errors and relative executables.
    pub fn parse(text: &str, path: &Path) -> Result<Self, LaunchError> {
        let at = Locator { file: path, text };
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let field = field_of_parse_error(e.message(), text, e.span());
            at.error(e.span(), &field, e.message().trim().to_owned())
        })?;

        let graph = raw.graph.get_ref();
        let name = graph.name.get_ref().clone();
        if name.is_empty() {
            return Err(at.error(Some(graph.name.span()), "graph.name", "must not be empty"));
        }
        let namespace = match &graph.namespace {
            Some(ns) => {
                parta_schemas::names::check_namespace(&ns.get_ref().replace("{pid}", "0"))
                    .map_err(|m| at.error(Some(ns.span()), "graph.namespace", m))?;
                ns.get_ref().clone()
            }
            None => {
                let ns = format!("parta/{name}");
                parta_schemas::names::check_namespace(&ns)
                    .map_err(|m| at.error(Some(graph.name.span()), "graph.name", m))?;
                ns
            }
        };
        let shutdown_timeout = at.non_negative_ms(
            &graph.shutdown_timeout_ms,
            "graph.shutdown_timeout_ms",
            Duration::from_secs(5),
        )?;

        let clock = match &graph.clock {
            None => GraphClock::Realtime,
            Some(text) => text
                .get_ref()
                .parse()
                .map_err(|m| at.error(Some(text.span()), "graph.clock", m))?,
        };

        if raw.node.is_empty() {
            return Err(at.error(Some(raw.graph.span()), "node", "the graph has no [[node]]"));
        }
        let base_dir = path.parent().unwrap_or(Path::new("."));
        let mut nodes = Vec::with_capacity(raw.node.len());
        let mut seen: HashMap<String, usize> = HashMap::new();
        for (index, spanned) in raw.node.iter().enumerate() {
            let node = spanned.get_ref();
            let field = |f: &str| format!("node[{index}].{f}");
            let node_name = node.name.get_ref().clone();
            if node_name.is_empty()
                || !node_name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-'))
            {
                return Err(at.error(
                    Some(node.name.span()),
                    &field("name"),
                    format!(
                        "{node_name:?} must be non-empty and use only letters, digits, _ and -"
                    ),
                ));
            }
            if let Some(first) = seen.insert(node_name.clone(), index) {
                return Err(at.error(
                    Some(node.name.span()),
                    &field("name"),
                    format!("duplicate node name {node_name:?} (first used by node[{first}])"),
                ));
            }
            let executable = resolve_executable(node.executable.get_ref(), base_dir).ok_or_else(|| {
                at.error(
                    Some(node.executable.span()),
                    &field("executable"),
                    format!(
                        "{:?} not found (looked relative to the launch file for paths, else beside the parta binary and on PATH)",
                        node.executable.get_ref()
                    ),
                )
            })?;
            if node.settings.contains_key(CLOCK_KEY) {
                return Err(at.error(
                    Some(spanned.span()),
                    &field("settings.clock"),
                    "the clock is the graph's, one for every node: set `clock` in [graph]",
                ));
            }
            let max_restarts = match &node.max_restarts {
                None => 5,
                Some(v) if *v.get_ref() < 0 || *v.get_ref() > u32::MAX as i64 => {
                    return Err(at.error(
                        Some(v.span()),
                        &field("max_restarts"),
                        format!("must be between 0 and {}, got {}", u32::MAX, v.get_ref()),
                    ));
                }
                Some(v) => *v.get_ref() as u32,
            };
            nodes.push(NodeSpec {
                name: node_name,
                executable,
                args: node.args.clone(),
                env: node.env.clone(),
                restart: node.restart.unwrap_or(RestartPolicy::Never),
                max_restarts,
                backoff: at.non_negative_ms(
                    &node.backoff_ms,
                    &field("backoff_ms"),
                    Duration::from_millis(100),
                )?,
                restart_window: match &node.restart_window_ms {
                    Some(v) if *v.get_ref() == 0 => {
                        return Err(at.error(
                            Some(v.span()),
                            &field("restart_window_ms"),
                            "must be at least 1 ms: restarts are counted within this window",
                        ));
                    }
                    value => at.non_negative_ms(
                        value,
                        &field("restart_window_ms"),
                        Duration::from_secs(60),
                    )?,
                },
                stop_timeout: at.non_negative_ms(
                    &node.stop_timeout_ms,
                    &field("stop_timeout_ms"),
                    Duration::from_secs(2),
                )?,
                on_exit: node.on_exit.unwrap_or(OnExit::StopGraph),
                after: node.after.iter().map(|a| a.get_ref().clone()).collect(),
                settings: node.settings.clone(),
            });
        }
        for (index, spanned) in raw.node.iter().enumerate() {
            for dep in &spanned.get_ref().after {
                if !seen.contains_key(dep.get_ref()) {
                    return Err(at.error(
                        Some(dep.span()),
                        &format!("node[{index}].after"),
                        format!("no node is named {:?}", dep.get_ref()),
                    ));
                }
            }
        }
        let order = start_order(&nodes).map_err(|cycle_at| {
            let raw_node = raw.node[cycle_at].get_ref();
            at.error(
                Some(raw_node.name.span()),
                &format!("node[{cycle_at}].after"),
                "dependencies form a cycle",
            )
        })?;
        let nodes = order.into_iter().map(|i| nodes[i].clone()).collect();

        Ok(LaunchFile {
            path: path.to_owned(),
            name,
            namespace,
            shutdown_timeout,
            clock,
            env: graph.env.clone(),
            settings: graph.settings.clone(),
            nodes,
        })
    }
}

/// toml names unknown and missing fields in its message; for bad values the key is the one
/// written on the offending line.
fn field_of_parse_error(
    message: &str,
    text: &str,
    span: Option<core::ops::Range<usize>>,
) -> String {
    if !message.contains("unknown field")
        && !message.contains("missing field")
        && let Some(span) = span
    {
        {
            let start = text[..span.start.min(text.len())]
                .rfind('\n')
                .map_or(0, |i| i + 1);
            let line = text[start..].lines().next().unwrap_or("");
            if let Some((key, _)) = line.split_once('=') {
                let key = key.trim();
                if !key.is_empty() && !key.starts_with('[') {
                    return key.to_owned();
                }
            }
        }
    }
    for marker in ["unknown field `", "missing field `"] {
        if let Some(start) = message.find(marker) {
            let rest = &message[start + marker.len()..];
            if let Some(end) = rest.find('`') {
                return rest[..end].to_owned();
            }
        }
    }
    "syntax".to_owned()
}

/// Indices of `nodes` so that each node comes after those in its `after` list, ties in file
/// order. On a cycle, returns the index of a node on it.
fn start_order(nodes: &[NodeSpec]) -> Result<Vec<usize>, usize> {
    let index: HashMap<&str, usize> = nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.name.as_str(), i))
        .collect();
    let mut placed = vec![false; nodes.len()];
    let mut order = Vec::with_capacity(nodes.len());
    while order.len() < nodes.len() {
        let next = (0..nodes.len())
            .find(|&i| !placed[i] && nodes[i].after.iter().all(|d| placed[index[d.as_str()]]));
        match next {
            Some(i) => {
                placed[i] = true;
                order.push(i);
            }
            None => return Err((0..nodes.len()).find(|&i| !placed[i]).unwrap_or(0)),
        }
    }
    Ok(order)
}

fn is_executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    path.metadata()
        .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        .unwrap_or(false)
}

/// Finds an executable: a path with `/` is taken relative to `base_dir`; a bare name is looked
/// up beside the running binary (so a build's `target/release` works as is), then on `PATH`.
pub fn resolve_executable(name: &str, base_dir: &Path) -> Option<PathBuf> {
    if name.is_empty() {
        return None;
    }
    if name.contains('/') {
        let path = base_dir.join(name);
        return is_executable(&path).then_some(path);
    }
    let beside_self = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join(name)));
    // Test binaries live in target/*/deps; the binaries they launch live one level up.
    let beside_parent = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent()?.parent().map(|dir| dir.join(name)));
    let on_path = std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|dir| dir.join(name));
    beside_self
        .into_iter()
        .chain(beside_parent)
        .chain(on_path)
        .find(|p| is_executable(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LaunchFile, LaunchError> {
        LaunchFile::parse(text, Path::new("/launch/test.toml"))
    }

    const GOOD: &str = r#"
[graph]
name = "t"
shutdown_timeout_ms = 1000
env = { RUST_LOG = "debug" }

[[node]]
name = "sink"
executable = "/bin/sh"
args = ["-c", "sleep 1"]
after = ["source"]

[[node]]
name = "source"
executable = "sh"
restart = "on-failure"
max_restarts = 3
backoff_ms = 50
[node.settings]
rate_hz = 30
"#;

    #[test]
    fn good_file_parses_with_dependencies_first() {
        let graph = parse(GOOD).expect("valid");
        assert_eq!(graph.namespace, "parta/t");
        assert_eq!(graph.shutdown_timeout, Duration::from_millis(1000));
        let names: Vec<_> = graph.nodes.iter().map(|n| n.name.as_str()).collect();
        assert_eq!(names, ["source", "sink"]);
        let source = &graph.nodes[0];
        assert_eq!(source.restart, RestartPolicy::OnFailure);
        assert_eq!(source.max_restarts, 3);
        assert_eq!(source.backoff, Duration::from_millis(50));
        assert_eq!(source.settings["rate_hz"].as_integer(), Some(30));
        assert_eq!(graph.clock, GraphClock::Realtime, "the default clock");
        assert!(source.executable.ends_with("sh"));
        assert_eq!(graph.nodes[1].restart, RestartPolicy::Never);
    }

    fn error_of(text: &str) -> LaunchError {
        parse(text).expect_err("must be rejected")
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let e = error_of(&GOOD.replace("max_restarts = 3", "max_restart = 3"));
        assert_eq!(e.field, "max_restart", "{e}");
        assert_eq!(e.line, 17, "{e}");
        assert!(e.to_string().starts_with("/launch/test.toml:17:"), "{e}");
    }

    #[test]
    fn duplicate_node_name_is_rejected() {
        let e = error_of(&GOOD.replace("name = \"source\"", "name = \"sink\""));
        assert_eq!(e.field, "node[1].name", "{e}");
        assert!(e.message.contains("duplicate node name \"sink\""), "{e}");
        assert_eq!(e.line, 14, "{e}");
    }

    #[test]
    fn missing_executable_is_rejected() {
        let e =
            error_of(&GOOD.replace("executable = \"sh\"", "executable = \"no-such-binary-xyz\""));
        assert_eq!(e.field, "node[1].executable", "{e}");
        assert!(e.message.contains("no-such-binary-xyz"), "{e}");
        let e = error_of(&GOOD.replace("/bin/sh", "./missing/tool"));
        assert_eq!(e.field, "node[0].executable", "{e}");
    }

    #[test]
    fn misspelled_restart_policy_is_rejected() {
        let e = error_of(&GOOD.replace("on-failure", "on-falure"));
        assert_eq!(e.field, "restart", "{e}");
        assert!(e.message.contains("on-falure"), "{e}");
        assert!(e.message.contains("expected one of"), "{e}");
        assert_eq!(e.line, 16, "{e}");
    }

    #[test]
    fn negative_backoff_is_rejected() {
        let e = error_of(&GOOD.replace("backoff_ms = 50", "backoff_ms = -5"));
        assert_eq!(e.field, "node[1].backoff_ms", "{e}");
        assert!(e.message.contains("non-negative"), "{e}");
        assert_eq!(e.line, 18, "{e}");
    }

    #[test]
    fn the_restart_window_defaults_to_a_minute_and_is_at_least_a_millisecond() {
        // Dependency order: the source (file order node[1]) starts first.
        let file = parse(GOOD).expect("valid");
        assert_eq!(file.nodes[0].restart_window, Duration::from_secs(60));
        let set = GOOD.replace(
            "backoff_ms = 50",
            "backoff_ms = 50\nrestart_window_ms = 250",
        );
        let file = parse(&set).expect("valid");
        assert_eq!(file.nodes[0].restart_window, Duration::from_millis(250));
        for bad in ["restart_window_ms = 0", "restart_window_ms = -3"] {
            let e = error_of(&GOOD.replace("backoff_ms = 50", &format!("backoff_ms = 50\n{bad}")));
            assert_eq!(e.field, "node[1].restart_window_ms", "{e}");
            assert_eq!(e.line, 19, "{e}");
        }
    }

    #[test]
    fn dependency_errors_are_rejected() {
        let e = error_of(&GOOD.replace("after = [\"source\"]", "after = [\"nobody\"]"));
        assert_eq!(e.field, "node[0].after", "{e}");
        let cyclic = GOOD.replace("backoff_ms = 50", "backoff_ms = 50\nafter = [\"sink\"]");
        let e = error_of(&cyclic);
        assert!(e.message.contains("cycle"), "{e}");
    }

    #[test]
    fn other_bad_values_are_rejected() {
        assert_eq!(
            error_of(&GOOD.replace("max_restarts = 3", "max_restarts = -1")).field,
            "node[1].max_restarts"
        );
        assert_eq!(
            error_of(&GOOD.replace("shutdown_timeout_ms = 1000", "shutdown_timeout_ms = -1")).field,
            "graph.shutdown_timeout_ms"
        );
        assert_eq!(
            error_of(&GOOD.replace("name = \"t\"", "name = \"t\"\nnamespace = \"/bad\"")).field,
            "graph.namespace"
        );
        assert_eq!(error_of("[graph]\nname = \"t\"\n").field, "node");
        let lockstep = GOOD.replace("name = \"t\"", "name = \"t\"\nclock = \"lockstep\"");
        assert_eq!(parse(&lockstep).expect("valid").clock, GraphClock::Lockstep);
        let typo = error_of(&GOOD.replace("name = \"t\"", "name = \"t\"\nclock = \"lockstop\""));
        assert_eq!((typo.field.as_str(), typo.line), ("graph.clock", 4));
        assert!(typo.message.contains("\"lockstop\""), "{typo}");
        let per_node =
            error_of(&GOOD.replace("rate_hz = 30", "rate_hz = 30\nclock = \"lockstep\""));
        assert_eq!(per_node.field, "node[1].settings.clock");
        assert!(per_node.message.contains("[graph]"), "{per_node}");
        assert_eq!(error_of("[graph]\n").field, "name");
        assert_eq!(error_of("[graph\nname=1").field, "syntax");
        assert_eq!(
            error_of(&GOOD.replace("name = \"sink\"", "name = \"has space\"")).field,
            "node[0].name"
        );
    }
}

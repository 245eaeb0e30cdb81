//! Helpers for end-to-end tests: find the built binaries, run `parta launch` as a child with
//! its output collected line by line, snapshot iceoryx2's files.

#![warn(missing_docs)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace root")
        .to_owned()
}

/// A binary of the workspace, from the same profile as this test (`target/<profile>/<name>`).
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    // target/<profile>/deps/<test-binary>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary lives in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} is not built: run the whole workspace's tests (cargo test --release --workspace), \
         which builds every binary first",
        path.display()
    );
    path
}

/// A running `parta launch`, with its stdout and stderr lines collected.
pub struct Launch {
    child: Child,
    lines: Receiver<String>,
    /// Every line seen so far (stdout and stderr interleaved as they arrived).
    pub seen: Vec<String>,
}

impl Launch {
    /// Starts `parta launch FILE --namespace NS` (relative files are taken from the workspace root).
    pub fn start(file: &Path, namespace: &str) -> Self {
        Self::start_with(file, namespace, &[])
    }

    /// [`Launch::start`] with more arguments to `parta launch`.
    pub fn start_with(file: &Path, namespace: &str, args: &[&str]) -> Self {
        let mut child = Command::new(binary("parta"))
            .arg("launch")
            .arg(workspace_root().join(file))
            .args(["--namespace", namespace])
            .args(args)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("starting parta launch");
        let (tx, rx) = channel();
        for stream in [
            Box::new(child.stdout.take().expect("piped")) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().expect("piped")),
        ] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Launch {
            child,
            lines: rx,
            seen: Vec::new(),
        }
    }

    /// Waits up to `timeout` for a line satisfying `pred`; returns it.
    pub fn wait_for(&mut self, timeout: Duration, pred: impl Fn(&str) -> bool) -> Option<String> {
        let until = Instant::now() + timeout;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if pred(&line) {
                        return Some(line);
                    }
                }
                Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                    return None;
                }
            }
        }
    }

    /// The pid the launcher logged for `node` (its latest start), waiting for the log line if
    /// it has not arrived yet: the launcher's log and the nodes' output travel on different
    /// pipes, so their order is not guaranteed.
    pub fn pid_of(&mut self, node: &str, timeout: Duration) -> Option<i32> {
        if let Some(pid) = self.seen.iter().rev().find_map(|l| started_pid(l, node)) {
            return Some(pid);
        }
        self.wait_for(timeout, |l| started_pid(l, node).is_some())
            .and_then(|l| started_pid(&l, node))
    }

    /// Sends a signal to the launcher.
    pub fn signal(&self, signal: i32) {
        // SAFETY: plain syscall on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, signal) };
    }

    /// Waits for the launcher to exit (killing it after `timeout`); collects the remaining
    /// output and returns the exit code.
    pub fn finish(&mut self, timeout: Duration) -> Option<i32> {
        let until = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                break status;
            }
            if Instant::now() > until {
                let _ = self.child.kill();
                break self.child.wait().expect("wait after kill");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.seen.push(line);
        }
        status.code()
    }

    /// The whole output so far, for assertion messages.
    pub fn transcript(&self) -> String {
        self.seen.join("\n")
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.signal(libc::SIGTERM);
            let _ = self.finish(Duration::from_secs(5));
        }
    }
}

/// The pid the launcher logged for `node` in its latest "started" line.
pub fn started_pid(line: &str, node: &str) -> Option<i32> {
    if !line.contains("started") || !line.contains(&format!("node={node} ")) {
        return None;
    }
    line.split_whitespace()
        .find_map(|word| word.strip_prefix("pid="))
        .and_then(|pid| pid.parse().ok())
}

/// True when a process with this pid exists (and is not a zombie).
pub fn process_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// Every file iceoryx2 keeps on this host: shared memory in /dev/shm and its directory tree.
pub fn iceoryx2_files() -> Vec<String> {
    let mut files = Vec::new();
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with("iox2") {
                files.push(format!("/dev/shm/{name}"));
            }
        }
    }
    fn walk(dir: &Path, out: &mut Vec<String>) {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let path = entry.path();
                out.push(path.display().to_string());
                if path.is_dir() {
                    walk(&path, out);
                }
            }
        }
    }
    walk(Path::new("/tmp/iceoryx2"), &mut files);
    files.sort();
    files
}

/// A namespace no other test or process uses.
pub fn unique_namespace(test: &str) -> String {
    format!("parta-test/{test}-{}", std::process::id())
}

/// Writes `text` as `NAME.toml` in a temporary directory of this test process (`tag` keeps
/// test binaries apart) and returns its path.
pub fn write_launch(tag: &str, name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parta-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("writing launch file");
    path
}

/// Creates iceoryx2's host-wide management segment (it lives as long as the host), so a
/// snapshot taken after this compares only a graph's own files.
pub fn warm_up_iceoryx2(test: &str) {
    drop(
        parta_runtime::Runtime::builder("snapshot-warmup")
            .namespace(&unique_namespace(&format!("warmup-{test}")))
            .create()
            .expect("runtime"),
    );
}

/// Launches `launch/runtime-test.toml` in its own namespace, waits until the sink has counted
/// frames, and returns the launch with the pids of its two nodes (sink, source).
pub fn runtime_test_graph_flowing(test: &str) -> (Launch, Vec<i32>) {
    let mut launch = Launch::start("launch/runtime-test.toml".as_ref(), &unique_namespace(test));
    let flowing = launch.wait_for(Duration::from_secs(20), |l| {
        l.starts_with("[sink] camera/depth: frames=") && !l.contains("frames=0 ")
    });
    assert!(
        flowing.is_some(),
        "no frames reported:\n{}",
        launch.transcript()
    );
    let pids = ["sink", "source"]
        .iter()
        .map(|node| {
            launch
                .pid_of(node, Duration::from_secs(5))
                .unwrap_or_else(|| panic!("no pid logged for {node}:\n{}", launch.transcript()))
        })
        .collect();
    (launch, pids)
}

/// The main graph's launch file, which end-to-end tests edit as TOML.
pub const SIM_LAUNCH_FILE: &str = "launch/sim.toml";

/// The first shipped weights, `parta-small` (absolute path), for tests that need a valid
/// weights file of any kind; panics with how to make them when they are missing. Graphs run
/// the weights their launch file names ([`absolute_weights`]).
pub fn shipped_weights() -> PathBuf {
    let path = workspace_root().join("weights/parta-small.safetensors");
    assert!(
        path.exists(),
        "{} does not exist: these tests run the graph with the shipped weights (train them with \
         `parta train --preset small --out weights/parta-small.safetensors`)",
        path.display()
    );
    path
}

/// `launch/sim.toml` as TOML, with its weights made absolute (a test's working directory is
/// not the repository root) and the policy's summary written to `summary`.
pub fn sim_launch(summary: &Path) -> toml::Table {
    let text =
        std::fs::read_to_string(workspace_root().join(SIM_LAUNCH_FILE)).expect(SIM_LAUNCH_FILE);
    let mut doc: toml::Table = toml::from_str(&text).expect("launch file TOML");
    absolute_weights(&mut doc);
    node_settings(&mut doc, "policy")
        .insert("summary_file".into(), summary.display().to_string().into());
    doc
}

/// Makes the segmenter's and the affordance process's `weights` of a launch document
/// absolute (against the repository root, as `parta launch` run from there reads them), so a
/// test runs the weights its launch file names; panics naming a file that does not exist.
pub fn absolute_weights(doc: &mut toml::Table) {
    for node in ["segmenter", "affordance"] {
        let settings = node_settings(doc, node);
        let named = settings
            .get("weights")
            .and_then(toml::Value::as_str)
            .unwrap_or_else(|| panic!("the launch document's {node} names no weights"));
        let path = workspace_root().join(named);
        assert!(
            path.exists(),
            "{} (the {node}'s weights) does not exist: `parta train` makes it (docs/results.md)",
            path.display()
        );
        settings.insert("weights".into(), path.display().to_string().into());
    }
}

/// Makes the policy of a launch document act for `steps` steps whatever it perceives: for tests
/// that watch a running graph (topics, profiles, live viewers) for longer than the main job's
/// episode, which ends after a step or two once the door is seen open, or that must reach a
/// given step.
pub fn keep_acting(mut doc: toml::Table, steps: u32) -> toml::Table {
    let policy = node_settings(&mut doc, "policy");
    policy.insert("step_budget".into(), i64::from(steps).into());
    // A fraction no part reaches: perceived success never ends the episode early.
    policy.insert("target_open_fraction".into(), 10.0.into());
    doc
}

/// Turns a launch document's policy into the paper's policy as written (the settings'
/// defaults) by removing the keys that make `launch/sim.toml`'s the informed policy; panics if
/// the document did not set one of them (so a renamed key cannot slip through).
pub fn policy_as_written(doc: &mut toml::Table) {
    let policy = node_settings(doc, "policy");
    for key in [
        "informed_actions",
        "pull_stops_on_contact",
        "park_between_steps",
        "hook_handleless_parts",
        "gripper_box_min_m",
        "gripper_box_max_m",
    ] {
        assert!(
            policy.remove(key).is_some(),
            "the launch document's policy sets no {key}"
        );
    }
}

/// The `[[node]]` table named `name` of a launch document.
pub fn launch_node<'a>(doc: &'a mut toml::Table, name: &str) -> &'a mut toml::Table {
    doc["node"]
        .as_array_mut()
        .expect("[[node]]")
        .iter_mut()
        .filter_map(toml::Value::as_table_mut)
        .find(|n| n.get("name").and_then(toml::Value::as_str) == Some(name))
        .unwrap_or_else(|| panic!("the launch document has no node {name:?}"))
}

/// The `[node.settings]` table of node `name` (created when missing).
pub fn node_settings<'a>(doc: &'a mut toml::Table, name: &str) -> &'a mut toml::Table {
    launch_node(doc, name)
        .entry("settings")
        .or_insert_with(|| toml::Table::new().into())
        .as_table_mut()
        .expect("settings table")
}

/// A scratch file `name` in a directory of this test process (`tag` keeps test binaries
/// apart); an old file of that name is removed.
pub fn scratch_file(tag: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parta-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

/// Writes a launch document as `NAME.toml` in this test process's scratch directory `tag`.
pub fn write_launch_doc(tag: &str, doc: &toml::Table, name: &str) -> PathBuf {
    let path = scratch_file(tag, &format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(doc).expect("TOML")).expect("writing the launch copy");
    path
}

/// Turns a copy of `launch/sim.toml` into its realtime form (`[graph] clock = "realtime"`): the
/// sim paced by the wall clock, the trajectory cycling at its default 1 kHz on it, the policy
/// judging freshness by driver time.
pub fn make_realtime(doc: &mut toml::Table) {
    doc.get_mut("graph")
        .and_then(toml::Value::as_table_mut)
        .expect("a [graph] table")
        .insert("clock".into(), "realtime".into());
    let t = node_settings(doc, "trajectory");
    // 2 cores shared by six processes: brake after 25 late cycles, not the default 3.
    t.insert("max_late_cycles".into(), 25.into());
    t.insert("robot_state_timeout_ms".into(), 500.0.into());
    let p = node_settings(doc, "policy");
    // Motions take seconds; a gripper that never comes to rest against a handle (seen in
    // realtime) fails its step after this instead of holding the episode for the default 120 s.
    p.insert("motion_deadline_s".into(), 10.0.into());
}

/// A count from the environment variable `name` (how long or how many times a bounded test
/// runs), `default` when unset. A value that is not a number stops the test naming the
/// variable, rather than silently running the default.
pub fn env_count(name: &str, default: u64) -> u64 {
    match std::env::var(name) {
        Err(_) => default,
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|e| panic!("{name}={v:?} is not a whole number: {e}")),
    }
}

/// Runs `parta eval ARGS --json JSON` from the repository root: its exit status, the JSON it
/// wrote (`Null` if none) and its stdout and stderr.
pub fn parta_eval(
    args: &[&str],
    json: &Path,
) -> (std::process::ExitStatus, serde_json::Value, String) {
    let out = std::process::Command::new(binary("parta"))
        .current_dir(workspace_root())
        .arg("eval")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .expect("running parta eval");
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let doc = std::fs::read_to_string(json)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null);
    (out.status, doc, text)
}

//! Runs a [`LaunchFile`]'s graph: starts the processes in order, prefixes their output with
//! their node name, restarts them per policy, and stops them in reverse order on request.
//! A node that exits with [`crate::CONFIG_ERROR_EXIT`] (its settings are wrong) is never
//! restarted, whatever its policy.
//!
//! Each child gets its own process group (so a terminal's Ctrl-C reaches the supervisor only,
//! which then stops the children in order) and dies with the supervisor (`PR_SET_PDEATHSIG`),
//! so no process outlives a crashed launcher.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crossbeam::channel::{self as crossbeam_channel, Receiver, Sender};
use tracing::{error, info, warn};

use crate::launch::{GRAPH_SETTINGS_ENV, LaunchFile, NodeSpec, OnExit, RestartPolicy};
use parta_schemas::names;

/// How a graph run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GraphOutcome {
    /// True when no node failed for good (each exited 0 or was stopped by the shutdown).
    pub success: bool,
    /// Why the graph stopped.
    pub reason: String,
    /// Per node: restarts performed.
    pub restarts: Vec<(String, u32)>,
}

/// Asks a running supervisor to stop the graph (as SIGINT/SIGTERM would).
#[derive(Clone)]
pub struct StopHandle(Sender<Event>);

impl StopHandle {
    /// Requests an orderly shutdown.
    pub fn stop(&self) {
        let _ = self.0.send(Event::Stop("stop requested".into()));
    }
}

/// Why `run` could not run the graph at all.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// A node could not be spawned.
    #[error("node {node:?}: cannot start {executable}: {source}")]
    Spawn {
        /// Node name.
        node: String,
        /// Executable path.
        executable: String,
        /// OS error.
        source: std::io::Error,
    },
}

enum Event {
    Exited {
        node: usize,
        generation: u32,
        status: ExitStatus,
    },
    Stop(String),
}

struct Running {
    pid: i32,
    generation: u32,
}

struct NodeState {
    spec: NodeSpec,
    running: Option<Running>,
    generation: u32,
    restarts: u32,
    /// The exits that led to a restart within the restart window, oldest first: when, and
    /// whether the exit was a failure (failures double the backoff, clean exits do not).
    recent_restarts: std::collections::VecDeque<(Instant, bool)>,
    restart_at: Option<Instant>,
    finished: bool,
}

/// Options of one supervisor run.
pub struct SupervisorOptions {
    /// Namespace override (else the launch file's, with `{pid}` replaced).
    pub namespace: Option<String>,
    /// Install SIGINT/SIGTERM handling (the `parta launch` binary does; tests in a shared
    /// process use [`StopHandle`] instead). [`Supervisor::new`] installs it, before the caller
    /// can start threads of its own (a live view's server): a thread started earlier would not
    /// block the signals, and one of them would take a SIGINT meant for the graph.
    pub handle_signals: bool,
}

/// A graph ready to run.
pub struct Supervisor {
    graph: LaunchFile,
    namespace: String,
    events: (Sender<Event>, Receiver<Event>),
}

impl Supervisor {
    /// Prepares `graph` for running.
    pub fn new(graph: LaunchFile, options: SupervisorOptions) -> Self {
        let namespace = options.namespace.unwrap_or_else(|| {
            graph
                .namespace
                .replace("{pid}", &std::process::id().to_string())
        });
        let events = crossbeam_channel::unbounded();
        if options.handle_signals {
            install_signal_thread(events.0.clone());
        }
        Self {
            graph,
            namespace,
            events,
        }
    }

    /// The namespace the graph's services use.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// A handle that stops the graph from another thread.
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.events.0.clone())
    }

    /// Runs the graph until a node ends it, a stop is requested, or a signal arrives.
    pub fn run(self) -> Result<GraphOutcome, SupervisorError> {
        // What graphs killed before us left behind (a SIGKILLed launcher cannot clean up).
        cleanup_dead_node_resources();
        let mut nodes: Vec<NodeState> = self
            .graph
            .nodes
            .iter()
            .map(|spec| NodeState {
                spec: spec.clone(),
                running: None,
                generation: 0,
                restarts: 0,
                recent_restarts: std::collections::VecDeque::new(),
                restart_at: None,
                finished: false,
            })
            .collect();
        let graph_settings = toml::to_string(&self.graph.settings).unwrap_or_default();
        info!(graph = %self.graph.name, namespace = %self.namespace, nodes = nodes.len(), "launching");

        for index in 0..nodes.len() {
            if let Err(e) = self.spawn(&mut nodes, index, &graph_settings) {
                error!("{e}");
                self.stop_all(&mut nodes);
                return Err(e);
            }
        }

        let mut failed = false;
        let reason;
        loop {
            let next_restart = nodes.iter().filter_map(|n| n.restart_at).min();
            let event = match next_restart {
                Some(at) => match self
                    .events
                    .1
                    .recv_timeout(at.saturating_duration_since(Instant::now()))
                {
                    Ok(event) => Some(event),
                    Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
                    Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                        unreachable!("own sender held")
                    }
                },
                None => self.events.1.recv().ok(),
            };
            match event {
                None => {
                    let now = Instant::now();
                    for index in 0..nodes.len() {
                        if nodes[index].restart_at.is_some_and(|at| at <= now) {
                            nodes[index].restart_at = None;
                            nodes[index].restarts += 1;
                            info!(node = %nodes[index].spec.name, restart = nodes[index].restarts, "restarting");
                            if let Err(e) = self.spawn(&mut nodes, index, &graph_settings) {
                                error!("{e}");
                                nodes[index].finished = true;
                                failed = true;
                            }
                        }
                    }
                }
                Some(Event::Stop(why)) => {
                    info!("{why}: stopping the graph");
                    reason = why;
                    break;
                }
                Some(Event::Exited {
                    node,
                    generation,
                    status,
                }) => {
                    let state = &mut nodes[node];
                    if state.running.as_ref().map(|r| r.generation) != Some(generation) {
                        continue;
                    }
                    state.running = None;
                    let ok = status.success();
                    let name = state.spec.name.clone();
                    if ok {
                        info!(node = %name, "exited: {}", describe(status));
                    } else {
                        warn!(node = %name, "exited: {}", describe(status));
                    }
                    // Wrong settings fail the same way every time: never restarted.
                    let config_error =
                        status.code() == Some(i32::from(crate::settings::CONFIG_ERROR_EXIT));
                    let wants_restart = !config_error
                        && match state.spec.restart {
                            RestartPolicy::Never => false,
                            RestartPolicy::OnFailure => !ok,
                            RestartPolicy::Always => true,
                        };
                    if config_error {
                        error!(node = %name, "configuration error: not restarted (fix its settings)");
                    }
                    let now = Instant::now();
                    while state
                        .recent_restarts
                        .front()
                        .is_some_and(|&(at, _)| now.duration_since(at) > state.spec.restart_window)
                    {
                        state.recent_restarts.pop_front();
                    }
                    if wants_restart
                        && state.recent_restarts.len() < state.spec.max_restarts as usize
                    {
                        let failures =
                            state.recent_restarts.iter().filter(|r| r.1).count() + usize::from(!ok);
                        let factor = 1u32 << failures.saturating_sub(1).min(3);
                        let delay = state.spec.backoff * factor;
                        state.recent_restarts.push_back((now, !ok));
                        info!(
                            node = %name,
                            delay_ms = delay.as_millis() as u64,
                            recent = state.recent_restarts.len(),
                            "restart scheduled"
                        );
                        state.restart_at = Some(now + delay);
                        continue;
                    }
                    if wants_restart {
                        error!(
                            node = %name,
                            restarts = state.restarts,
                            window_s = state.spec.restart_window.as_secs_f64(),
                            "gave up: restart limit reached"
                        );
                    }
                    state.finished = true;
                    failed |= !ok;
                    if state.spec.on_exit == OnExit::StopGraph {
                        reason = format!("node {name:?} {}", describe(status));
                        break;
                    }
                    if nodes.iter().all(|n| n.finished) {
                        reason = "every node has exited".into();
                        break;
                    }
                }
            }
        }

        failed |= self.stop_all(&mut nodes);
        cleanup_dead_node_resources();
        let outcome = GraphOutcome {
            success: !failed,
            reason,
            restarts: nodes
                .iter()
                .map(|n| (n.spec.name.clone(), n.restarts))
                .collect(),
        };
        info!(success = outcome.success, reason = %outcome.reason, "graph stopped");
        Ok(outcome)
    }

    fn spawn(
        &self,
        nodes: &mut [NodeState],
        index: usize,
        graph_settings: &str,
    ) -> Result<(), SupervisorError> {
        let state = &mut nodes[index];
        let spec = &state.spec;
        let mut command = Command::new(&spec.executable);
        command
            .args(&spec.args)
            .envs(&self.graph.env)
            .envs(&spec.env)
            .env(names::NAMESPACE_ENV, &self.namespace)
            .env(names::NODE_NAME_ENV, &spec.name)
            .env(names::CLOCK_ENV, self.graph.clock.as_str())
            .env(
                names::SETTINGS_ENV,
                toml::to_string(&spec.settings).unwrap_or_default(),
            )
            .env(GRAPH_SETTINGS_ENV, graph_settings)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        // SAFETY: between fork and exec only async-signal-safe calls are made (prctl,
        // sigprocmask), touching no memory the parent's other threads may hold.
        unsafe {
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                let mut set: libc::sigset_t = core::mem::zeroed();
                libc::sigemptyset(&mut set);
                libc::sigprocmask(libc::SIG_SETMASK, &set, core::ptr::null_mut());
                Ok(())
            });
        }
        let mut child = command.spawn().map_err(|source| SupervisorError::Spawn {
            node: spec.name.clone(),
            executable: spec.executable.display().to_string(),
            source,
        })?;
        state.generation += 1;
        let generation = state.generation;
        let pid = child.id() as i32;
        info!(node = %spec.name, pid, "started");
        forward_output(&spec.name, &mut child);
        let events = self.events.0.clone();
        std::thread::Builder::new()
            .name(format!("wait-{}", spec.name))
            .spawn(move || {
                if let Ok(status) = child.wait() {
                    let _ = events.send(Event::Exited {
                        node: index,
                        generation,
                        status,
                    });
                }
            })
            .expect("spawning a waiter thread");
        state.running = Some(Running { pid, generation });
        Ok(())
    }

    /// Stops running nodes in reverse start order: SIGTERM, wait up to the node's stop timeout
    /// (bounded by what is left of the graph's shutdown timeout), then SIGKILL. Returns true if
    /// any node had to be killed or exited with a failure while stopping.
    fn stop_all(&self, nodes: &mut [NodeState]) -> bool {
        let deadline = Instant::now() + self.graph.shutdown_timeout;
        let mut failed = false;
        let mut early_exits = Vec::new();
        for index in (0..nodes.len()).rev() {
            nodes[index].restart_at = None;
            let Some(running) = nodes[index].running.take() else {
                continue;
            };
            let name = nodes[index].spec.name.clone();
            // SAFETY: plain syscall on a pid this supervisor spawned and has not reaped.
            unsafe { libc::kill(running.pid, libc::SIGTERM) };
            let wait_until = deadline.min(Instant::now() + nodes[index].spec.stop_timeout);
            let mut status =
                self.wait_exit(index, running.generation, wait_until, &mut early_exits);
            if status.is_none() {
                warn!(node = %name, "did not stop in time: killing");
                // SAFETY: as above.
                unsafe { libc::kill(running.pid, libc::SIGKILL) };
                status = self.wait_exit(
                    index,
                    running.generation,
                    Instant::now() + Duration::from_secs(5),
                    &mut early_exits,
                );
                failed = true;
            }
            match status {
                // Dying of the SIGTERM it was sent is obeying it.
                Some(status) if status.success() || status.signal() == Some(libc::SIGTERM) => {
                    info!(node = %name, "stopped")
                }
                Some(status) => {
                    warn!(node = %name, "stopped: {}", describe(status));
                    failed = true;
                }
                None => error!(node = %name, pid = running.pid, "could not be reaped"),
            }
        }
        failed
    }

    /// Waits for one node's exit; exits of other nodes seen meanwhile are kept in `early`.
    fn wait_exit(
        &self,
        node: usize,
        generation: u32,
        until: Instant,
        early: &mut Vec<(usize, u32, ExitStatus)>,
    ) -> Option<ExitStatus> {
        if let Some(pos) = early
            .iter()
            .position(|&(n, g, _)| n == node && g == generation)
        {
            return Some(early.swap_remove(pos).2);
        }
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.events.1.recv_timeout(left) {
                Ok(Event::Exited {
                    node: n,
                    generation: g,
                    status,
                }) if n == node && g == generation => return Some(status),
                Ok(Event::Exited {
                    node: n,
                    generation: g,
                    status,
                }) => early.push((n, g, status)),
                // A second stop request while stopping changes nothing.
                Ok(Event::Stop(_)) => continue,
                Err(_) => return None,
            }
        }
    }
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        _ => "unknown status".into(),
    }
}

fn forward_output(name: &str, child: &mut Child) {
    fn pump<R: std::io::Read + Send + 'static>(prefix: String, reader: R, to_stderr: bool) {
        std::thread::spawn(move || {
            let reader = BufReader::new(reader);
            for line in reader.split(b'\n') {
                let Ok(line) = line else { break };
                let text = String::from_utf8_lossy(&line);
                if to_stderr {
                    let _ = writeln!(std::io::stderr().lock(), "{prefix}{text}");
                } else {
                    let _ = writeln!(std::io::stdout().lock(), "{prefix}{text}");
                }
            }
        });
    }
    let prefix = format!("[{name}] ");
    if let Some(out) = child.stdout.take() {
        pump(prefix.clone(), out, false);
    }
    if let Some(err) = child.stderr.take() {
        pump(prefix, err, true);
    }
}

/// Blocks SIGINT/SIGTERM in this and future threads and turns them into stop events.
fn install_signal_thread(events: Sender<Event>) {
    // SAFETY: sigset manipulation on a local set; pthread_sigmask affects the calling thread,
    // and threads spawned afterwards inherit the mask, so only `sigwait` below sees the signals.
    unsafe {
        let mut set: libc::sigset_t = core::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, core::ptr::null_mut());
        std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                loop {
                    let mut signal = 0;
                    if libc::sigwait(&set, &mut signal) == 0 {
                        let name = if signal == libc::SIGINT {
                            "SIGINT"
                        } else {
                            "SIGTERM"
                        };
                        if events
                            .send(Event::Stop(format!("{name} received")))
                            .is_err()
                        {
                            break;
                        }
                    }
                }
            })
            .expect("spawning the signal thread");
    }
}

/// Removes shared-memory resources left by nodes that were killed (SIGKILL leaves them behind;
/// the next node to start would clean them too, but a stopped graph should leave none).
fn cleanup_dead_node_resources() {
    match clean_dead_nodes() {
        Ok(cleaned) if cleaned.files_before > cleaned.files_after => {
            info!(
                files = cleaned.files_before - cleaned.files_after,
                "removed resources of killed nodes"
            );
        }
        Ok(_) => {}
        Err(e) => warn!("could not check for dead nodes' resources: {e}"),
    }
}

/// What [`clean_dead_nodes`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cleaned {
    /// iceoryx2 files on this host (shared memory in `/dev/shm`, `/tmp/iceoryx2`) before.
    pub files_before: usize,
    /// The same after: live graphs keep theirs.
    pub files_after: usize,
    /// Dead nodes whose resources could not be removed (another user's, say).
    pub failed: usize,
}

/// How many files iceoryx2 keeps on this host.
fn iceoryx2_file_count() -> usize {
    fn walk(dir: &std::path::Path) -> usize {
        std::fs::read_dir(dir).map_or(0, |entries| {
            entries
                .flatten()
                .map(|e| {
                    1 + if e.path().is_dir() {
                        walk(&e.path())
                    } else {
                        0
                    }
                })
                .sum()
        })
    }
    let shm = std::fs::read_dir("/dev/shm").map_or(0, |entries| {
        entries
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("iox2"))
            .count()
    });
    shm + walk(std::path::Path::new("/tmp/iceoryx2"))
}

/// Removes the shared memory and files of every iceoryx2 node on this host whose process is
/// gone (a SIGKILLed launcher's children, a crashed node): what `parta clean` runs, and the
/// launcher before it starts a graph and after it stops one. Live nodes are not touched.
pub fn clean_dead_nodes() -> Result<Cleaned, String> {
    use iceoryx2::prelude::*;
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Warn);
    let files_before = iceoryx2_file_count();
    // Creating a node already removes dead nodes' resources; the explicit pass reports what
    // it could not remove.
    let node = NodeBuilder::new()
        .config(&Config::default())
        .create::<crate::Ipc>()
        .map_err(|e| format!("{e:?}"))?;
    let state = node.try_cleanup_dead_nodes();
    drop(node);
    Ok(Cleaned {
        files_before,
        files_after: iceoryx2_file_count(),
        failed: state.failed_cleanups as usize,
    })
}

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use parta_schemas::{Topic, names};
use tracing::{debug, info};

use crate::{Ipc, PublisherBuilder, RuntimeError, SubscriberBuilder};

/// iceoryx2's WaitSet over parta's service flavour: attach subscribers' listeners
/// (notifications, deadlines) and intervals, then wait. It returns
/// `WaitSetRunResult::TerminationRequest` once SIGINT/SIGTERM arrived, which is how processes
/// shut down, and `WaitSetRunResult::Interrupt` when any signal cut a wait short (SIGCONT after
/// a SIGSTOP, a debugger, a profiler), which is no reason to stop: wait again
/// ([`run_waitset`] does), and a termination signal shows as `TerminationRequest` then.
pub type WaitSet = iceoryx2::waitset::WaitSet<Ipc>;

/// Runs `waitset`'s event loop until a termination request or the callback's
/// `CallbackProgression::Stop`; a wait a signal merely interrupted is resumed. A node that was
/// stopped (SIGSTOP) and continued goes on where it was.
pub fn run_waitset(
    waitset: &WaitSet,
    mut on_event: impl FnMut(iceoryx2::waitset::WaitSetAttachmentId<Ipc>) -> CallbackProgression,
) -> Result<WaitSetRunResult, iceoryx2::waitset::WaitSetRunError> {
    loop {
        match waitset.wait_and_process(&mut on_event)? {
            WaitSetRunResult::Interrupt => continue,
            done => return Ok(done),
        }
    }
}

/// Creates a WaitSet that reports termination requests instead of letting them kill the process.
pub fn waitset() -> Result<WaitSet, RuntimeError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Ipc>()
        .map_err(|e| RuntimeError::ipc("waitset", "", e))
}

/// One parta process's connection to the graph: an iceoryx2 node plus the graph namespace.
pub struct Runtime {
    node: Node<Ipc>,
    namespace: String,
    name: String,
    settings: toml::Table,
}

/// Configures a [`Runtime`]. Defaults come from the environment the launcher sets
/// (`PARTA_NAMESPACE`, `PARTA_NODE_NAME`, `PARTA_SETTINGS`), so a process started by
/// `parta launch` and one started by hand with the same variables behave alike.
pub struct RuntimeBuilder {
    name: String,
    namespace: Option<String>,
    settings: Option<String>,
}

impl RuntimeBuilder {
    /// Overrides the namespace (default: `$PARTA_NAMESPACE`, else `parta`).
    pub fn namespace(mut self, namespace: &str) -> Self {
        self.namespace = Some(namespace.to_owned());
        self
    }

    /// Overrides the settings (TOML text; default: `$PARTA_SETTINGS`, else empty).
    pub fn settings(mut self, toml_text: &str) -> Self {
        self.settings = Some(toml_text.to_owned());
        self
    }

    /// Creates the node and removes the stale resources of nodes whose processes died.
    pub fn create(self) -> Result<Runtime, RuntimeError> {
        let name = std::env::var(names::NODE_NAME_ENV).unwrap_or(self.name);
        let namespace = self
            .namespace
            .or_else(|| std::env::var(names::NAMESPACE_ENV).ok())
            .unwrap_or_else(|| names::DEFAULT_NAMESPACE.to_owned());
        names::check_namespace(&namespace).map_err(|reason| RuntimeError::InvalidName {
            name: namespace.clone(),
            reason,
        })?;
        let settings_text = self
            .settings
            .or_else(|| std::env::var(names::SETTINGS_ENV).ok())
            .unwrap_or_default();
        let settings: toml::Table =
            toml::from_str(&settings_text).map_err(|e| RuntimeError::Settings {
                node: name.clone(),
                env: names::SETTINGS_ENV,
                detail: e.to_string(),
            })?;

        iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Warn);
        let node_name = NodeName::new(&name).map_err(|e| RuntimeError::InvalidName {
            name: name.clone(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            // Explicit defaults: parta needs no iceoryx2 config file, and loading none warns.
            .config(&Config::default())
            // parta's WaitSets report termination requests; the node must not swallow them.
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| RuntimeError::ipc("node", &name, e))?;
        let cleaned = node.try_cleanup_dead_nodes();
        if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
            info!(
                cleaned = cleaned.cleanups,
                failed = cleaned.failed_cleanups,
                "removed resources of dead nodes"
            );
        }
        debug!(%name, %namespace, "runtime up");
        Ok(Runtime {
            node,
            namespace,
            name,
            settings,
        })
    }
}

impl Runtime {
    /// Starts configuring a runtime for the node `name` (overridden by `$PARTA_NODE_NAME`).
    pub fn builder(name: &str) -> RuntimeBuilder {
        RuntimeBuilder {
            name: name.to_owned(),
            namespace: None,
            settings: None,
        }
    }

    /// The node's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The graph namespace every service name starts with.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// The underlying iceoryx2 node.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The node's settings from the launch file, parsed into the component's config type.
    /// Use `#[serde(deny_unknown_fields)]` on it so a misspelled key is an error, not a default.
    pub fn settings<T: serde::de::DeserializeOwned>(&self) -> Result<T, RuntimeError> {
        self.settings
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| RuntimeError::Settings {
                node: self.name.clone(),
                env: names::SETTINGS_ENV,
                detail: e.to_string(),
            })
    }

    /// Starts configuring a publisher on `T`'s service in this graph.
    pub fn publisher<T: Topic>(&self) -> PublisherBuilder<'_, T> {
        PublisherBuilder::new(self)
    }

    /// Starts configuring a subscriber on `T`'s service in this graph.
    pub fn subscriber<T: Topic>(&self) -> SubscriberBuilder<'_, T> {
        SubscriberBuilder::new(self)
    }

    /// The full service name of `topic` in this graph.
    pub fn service_name(&self, topic: &str) -> String {
        names::service_name(&self.namespace, topic)
    }

    pub(crate) fn event_service_name(&self, topic: &str) -> String {
        names::event_service_name(&self.namespace, topic)
    }
}

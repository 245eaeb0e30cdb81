use iceoryx2::prelude::*;
use parta_schemas::{GraphClock, Topic, names};
use tracing::{debug, info};

use crate::{Ipc, PublisherBuilder, RuntimeError, SubscriberBuilder};

/// The graph clock `$PARTA_CLOCK` names; realtime when it is unset (a node started by hand
/// next to hardware).
pub fn clock_from_env() -> Result<GraphClock, String> {
    match std::env::var(names::CLOCK_ENV) {
        Ok(text) => text.parse(),
        Err(std::env::VarError::NotPresent) => Ok(GraphClock::Realtime),
        Err(e) => Err(e.to_string()),
    }
}

/// One parta process's connection to the graph: an iceoryx2 node plus the graph namespace.
pub struct Runtime {
    node: Node<Ipc>,
    namespace: String,
    name: String,
    settings: toml::Table,
    clock: GraphClock,
}

/// Configures a [`Runtime`]. Defaults come from the environment the launcher sets
/// (`PARTA_NAMESPACE`, `PARTA_NODE_NAME`, `PARTA_SETTINGS`, `PARTA_CLOCK`), so a process
/// started by `parta launch` and one started by hand with the same variables behave alike.
pub struct RuntimeBuilder {
    name: String,
    namespace: Option<String>,
    settings: Option<String>,
    clock: Option<GraphClock>,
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

    /// Overrides the graph clock (default: `$PARTA_CLOCK`, else realtime).
    pub fn clock(mut self, clock: GraphClock) -> Self {
        self.clock = Some(clock);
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

        let clock = match self.clock {
            Some(clock) => clock,
            None => clock_from_env().map_err(|detail| RuntimeError::Settings {
                node: name.clone(),
                env: names::CLOCK_ENV,
                detail,
            })?,
        };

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
        debug!(%name, %namespace, clock = clock.as_str(), "runtime up");
        Ok(Runtime {
            node,
            namespace,
            name,
            settings,
            clock,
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
            clock: None,
        }
    }

    /// The graph's clock: what paces this node (see [`GraphClock`]).
    pub fn clock(&self) -> GraphClock {
        self.clock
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

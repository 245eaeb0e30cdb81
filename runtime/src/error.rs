/// Failures setting up the runtime: creating the node, services or ports.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// A name (node, namespace, service) is not acceptable.
    #[error("invalid name {name:?}: {reason}")]
    InvalidName {
        /// The name.
        name: String,
        /// Why it was rejected.
        reason: String,
    },
    /// iceoryx2 refused to create or open something.
    #[error("{what} for {name:?}: {detail}")]
    Ipc {
        /// What was being created ("node", "publish-subscribe service", "publisher", ...).
        what: &'static str,
        /// The node or service name.
        name: String,
        /// iceoryx2's error, formatted.
        detail: String,
    },
    /// A WaitSet could not be created, attach something, or wait.
    #[error("waitset: {what}: {source}")]
    WaitSet {
        /// What was attached or done ("waiting", a topic name, "an interval").
        what: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The settings handed over by the launcher could not be parsed.
    #[error("settings of node {node:?} (env {env}): {detail}")]
    Settings {
        /// Node name.
        node: String,
        /// The environment variable.
        env: &'static str,
        /// Parser message.
        detail: String,
    },
}

impl RuntimeError {
    pub(crate) fn ipc(what: &'static str, name: &str, detail: impl core::fmt::Debug) -> Self {
        RuntimeError::Ipc {
            what,
            name: name.to_owned(),
            detail: format!("{detail:?}"),
        }
    }
}

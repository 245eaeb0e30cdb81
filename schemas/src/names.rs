//! Service names. Every name is relative to the graph namespace (a launch setting), so several
//! graphs run side by side on one host without crosstalk; [`service_name`] joins them.

/// The environment variable through which the launcher hands a process its graph namespace.
pub const NAMESPACE_ENV: &str = "PARTA_NAMESPACE";
/// The environment variable through which the launcher hands a process its node name.
pub const NODE_NAME_ENV: &str = "PARTA_NODE_NAME";
/// The environment variable through which the launcher hands a process its settings (TOML).
pub const SETTINGS_ENV: &str = "PARTA_SETTINGS";
/// The environment variable through which the launcher hands every process the graph's
/// clock (`lockstep` or `realtime`, the launch file's `[graph] clock`).
pub const CLOCK_ENV: &str = "PARTA_CLOCK";
/// Namespace used when none is given.
pub const DEFAULT_NAMESPACE: &str = "parta";

/// Suffix of the event service that accompanies each publish-subscribe service: publishers
/// notify it after sending so subscribers can sleep until data arrives.
pub const EVENT_SUFFIX: &str = "~event";

/// Joins a namespace and a topic name into a full iceoryx2 service name.
pub fn service_name(namespace: &str, topic: &str) -> String {
    format!("{namespace}/{topic}")
}

/// The event service name paired with a topic's publish-subscribe service.
pub fn event_service_name(namespace: &str, topic: &str) -> String {
    format!("{namespace}/{topic}/{EVENT_SUFFIX}")
}

/// Checks that a namespace is usable: non-empty, no leading/trailing `/`, no whitespace, only
/// `[A-Za-z0-9_./-]`.
pub fn check_namespace(namespace: &str) -> Result<(), String> {
    if namespace.is_empty() {
        return Err("namespace is empty".into());
    }
    if namespace.starts_with('/') || namespace.ends_with('/') || namespace.contains("//") {
        return Err(format!(
            "namespace {namespace:?} must not start or end with '/' or contain '//'"
        ));
    }
    if let Some(bad) = namespace
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | '/')))
    {
        return Err(format!(
            "namespace {namespace:?} contains {bad:?}; allowed are letters, digits and _ - . /"
        ));
    }
    if namespace.len() > 128 {
        return Err(format!("namespace {namespace:?} is longer than 128 bytes"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joins_namespace_and_topic() {
        assert_eq!(
            service_name("parta/a", "camera/depth"),
            "parta/a/camera/depth"
        );
        assert_eq!(
            event_service_name("parta", "robot/state"),
            "parta/robot/state/~event"
        );
    }

    #[test]
    fn rejects_bad_namespaces() {
        assert!(check_namespace("parta/test-1.x_y").is_ok());
        for bad in ["", "/a", "a/", "a//b", "a b", "a\u{e9}"] {
            assert!(check_namespace(bad).is_err(), "{bad:?} accepted");
        }
    }
}

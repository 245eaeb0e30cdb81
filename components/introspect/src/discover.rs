//! Which parta graphs run on this host, and the services of each: read from iceoryx2's
//! service registry, no graph process involved.

use std::collections::BTreeMap;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use parta_schemas::names::EVENT_SUFFIX;

use crate::IntrospectError;
use crate::topics::KNOWN_TOPICS;

/// One publish-subscribe service of a graph.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ServiceEntry {
    /// The graph namespace.
    pub namespace: String,
    /// The topic, relative to the namespace (`camera/depth`).
    pub topic: String,
    /// Processes registered at the service (publishers, subscribers and tools alike).
    pub nodes: usize,
}

/// The namespace and topic of a full service name, when the name ends in a parta topic.
pub fn split_service_name(name: &str) -> Option<(&str, &'static str)> {
    KNOWN_TOPICS.iter().find_map(|&topic| {
        let namespace = name.strip_suffix(topic)?.strip_suffix('/')?;
        (!namespace.is_empty()).then_some((namespace, topic))
    })
}

/// Every parta publish-subscribe service on this host, by namespace (event services, which
/// pair each topic, and services of other iceoryx2 users are left out).
pub fn services() -> Result<BTreeMap<String, Vec<ServiceEntry>>, IntrospectError> {
    let mut found: BTreeMap<String, Vec<ServiceEntry>> = BTreeMap::new();
    ipc::Service::list(&Config::default(), |details| {
        let name = details.static_details.name().as_str();
        let pubsub = matches!(
            details.static_details.messaging_pattern(),
            MessagingPattern::PublishSubscribe(_)
        );
        if pubsub
            && !name.ends_with(EVENT_SUFFIX)
            && let Some((namespace, topic)) = split_service_name(name)
        {
            found
                .entry(namespace.to_string())
                .or_default()
                .push(ServiceEntry {
                    namespace: namespace.to_string(),
                    topic: topic.to_string(),
                    nodes: details
                        .dynamic_details
                        .as_ref()
                        .map_or(0, |d| d.nodes.len()),
                });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IntrospectError::Ipc(format!("listing services: {e}")))?;
    for entries in found.values_mut() {
        entries.sort_by(|a, b| a.topic.cmp(&b.topic));
    }
    Ok(found)
}

/// The namespace to look at: `wanted` if it runs, else the only graph running; an error names
/// what runs when the choice is not clear.
pub fn choose_namespace(
    running: &BTreeMap<String, Vec<ServiceEntry>>,
    wanted: Option<&str>,
) -> Result<String, IntrospectError> {
    let names = || running.keys().cloned().collect::<Vec<_>>().join(", ");
    match wanted {
        Some(ns) if running.contains_key(ns) => Ok(ns.to_string()),
        Some(ns) => Err(IntrospectError::NoGraph(format!(
            "no graph runs in namespace {ns:?}; running: {}",
            if running.is_empty() {
                "none".into()
            } else {
                names()
            }
        ))),
        None => match running.len() {
            0 => Err(IntrospectError::NoGraph(
                "no parta graph runs on this host (start one with `parta launch`)".into(),
            )),
            1 => Ok(running.keys().next().cloned().unwrap_or_default()),
            _ => Err(IntrospectError::NoGraph(format!(
                "several graphs run; pick one with --namespace: {}",
                names()
            ))),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_split_into_namespace_and_topic() {
        assert_eq!(
            split_service_name("parta/sim-12/camera/depth"),
            Some(("parta/sim-12", "camera/depth"))
        );
        assert_eq!(split_service_name("x/health"), Some(("x", "health")));
        assert_eq!(split_service_name("camera/depth"), None);
        assert_eq!(split_service_name("x/camera/depthx"), None);
        assert_eq!(split_service_name("xcamera/depth"), None);
        assert_eq!(split_service_name("ns/other/thing"), None);
    }

    #[test]
    fn namespace_choice_names_what_runs() {
        let entry = |ns: &str| ServiceEntry {
            namespace: ns.into(),
            topic: "health".into(),
            nodes: 1,
        };
        let mut running = BTreeMap::new();
        let err = choose_namespace(&running, None).unwrap_err().to_string();
        assert!(err.contains("no parta graph runs"), "{err}");
        running.insert("a".to_string(), vec![entry("a")]);
        assert_eq!(choose_namespace(&running, None).unwrap(), "a");
        assert_eq!(choose_namespace(&running, Some("a")).unwrap(), "a");
        let err = choose_namespace(&running, Some("b"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("\"b\"") && err.contains("running: a"), "{err}");
        running.insert("b".to_string(), vec![entry("b")]);
        let err = choose_namespace(&running, None).unwrap_err().to_string();
        assert!(err.contains("--namespace: a, b"), "{err}");
        assert_eq!(choose_namespace(&running, Some("b")).unwrap(), "b");
    }
}

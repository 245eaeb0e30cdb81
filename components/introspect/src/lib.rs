//! # parta-introspect
//!
//! Looking into a running graph from outside, as `parta nodes`, `parta topics` and
//! `parta profile` do: [`discover`] finds the graphs on the host in iceoryx2's service
//! registry; [`watch`] subscribes to a graph's topics for a window (its own subscribers,
//! event-driven, reading in place) and keeps each message's stamps and every node's `stats`
//! and `health`; [`report`] turns that into per-topic rates and the latency profile of the
//! chain camera frame → cloud → parts → affordance → goal → first setpoint, per hop and end
//! to end, beside each node's own compute and receive histograms; [`driver_check`] checks a
//! running driver against the driver contract.

#![warn(missing_docs)]

pub mod discover;
pub mod driver_check;
pub mod report;
pub mod topics;
pub mod watch;

/// Why looking into a graph failed.
#[derive(Debug, thiserror::Error)]
pub enum IntrospectError {
    /// No graph, or not the one asked for.
    #[error("{0}")]
    NoGraph(String),
    /// iceoryx2 refused a port or a listing.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

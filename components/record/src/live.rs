//! The live view: the recorder's Foxglove views ([`crate::views`]: point clouds with the
//! affordance as a colour field, the depth image, transforms, joint states, goals, health)
//! served over the Foxglove WebSocket protocol (subprotocol `foxglove.sdk.v1`) while the graph runs,
//! so Foxglove (or any client of that protocol) watches it. A view message is encoded only while
//! a client subscribes to its channel; a slow client loses its oldest messages in the server's
//! backlog, and the graph never waits for either.

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;

use foxglove::{Context, WebSocketServer};

use crate::RecordError;
use crate::capture::{CaptureOptions, Captured, capture};
use crate::views::Views;
use crate::writer::{Counts, Sink, unix_offset_ns};

/// Options of a live view.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// What to take from the graph.
    pub capture: CaptureOptions,
    /// Address to listen on (`127.0.0.1`: this machine only; `0.0.0.0`: the network).
    pub host: String,
    /// Port to listen on (0: any free one, reported to `on_listening`).
    pub port: u16,
    /// Serve the depth frames as Foxglove images too.
    pub depth_image: bool,
}

/// Foxglove's default port for a WebSocket data source.
pub const DEFAULT_PORT: u16 = 8765;

/// Messages per second and topic a live view takes by default: a screen's rate, while the
/// sim's state streams run at 500 Hz and more.
pub const DEFAULT_MAX_RATE_HZ: f64 = 30.0;

/// Topics a live view serves by default: those Foxglove can draw (not the setpoints nor the
/// sim's label images, which have no view).
pub fn default_topics() -> Vec<&'static str> {
    use parta_schemas::Topic;
    use parta_schemas::topics::{LabelTopic, RobotSetpointTopic};
    crate::capture::RECORDABLE_TOPICS
        .into_iter()
        .filter(|&t| t != LabelTopic::NAME && t != RobotSetpointTopic::NAME)
        .collect()
}

/// Messages queued between the receiving thread and the views: a view is a picture of now, so
/// falling behind drops messages instead of buffering seconds of depth frames.
const IN_FLIGHT: usize = 32;

/// What a live view served.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LiveSummary {
    /// Messages taken from the graph and handed to the views, by topic.
    pub messages: BTreeMap<String, u64>,
    /// Messages the view's subscribers missed (queue overflow), by topic.
    pub lost: BTreeMap<String, u64>,
    /// Messages dropped because the views were behind, by topic.
    pub views_behind: BTreeMap<String, u64>,
    /// Messages skipped to keep within the capture's rate limit, by topic.
    pub throttled: BTreeMap<String, u64>,
    /// Most clients connected at once.
    pub peak_clients: usize,
    /// Wall time served, s.
    pub seconds: f64,
}

/// Serves `namespace` live on `options.host:options.port` until the capture ends (duration,
/// the graph's end, or `stop`); calls `on_listening` with the bound port once clients can
/// connect.
pub fn serve(
    namespace: &str,
    options: &LiveOptions,
    stop: &AtomicBool,
    on_listening: impl FnOnce(u16),
) -> Result<LiveSummary, RecordError> {
    crate::capture::check_topics(&options.capture.topics)?;
    let ctx = Context::new();
    let views = Views::new(&ctx, options.depth_image, unix_offset_ns())
        .map_err(|e| RecordError::Mcap(e.to_string()))?;
    let server = WebSocketServer::new()
        .name(format!("parta {namespace}"))
        .bind(options.host.clone(), options.port)
        .context(&ctx)
        .start_blocking()
        .map_err(|e| RecordError::Io(format!("{}:{}: {e}", options.host, options.port)))?;
    on_listening(server.port());
    let mut sink = Sink::new(ctx, views, false);
    let server = std::sync::Arc::new(server);
    let clients = server.clone();
    let show = move |from_receiver: crossbeam::channel::Receiver<Captured>| {
        let (mut counts, mut peak_clients) = (Counts::default(), 0);
        for captured in from_receiver {
            sink.write(&captured)?;
            counts.add(&captured);
            peak_clients = peak_clients.max(clients.client_count());
        }
        Ok((counts, peak_clients))
    };
    let captured = capture(
        &format!("parta-viewer-{}", std::process::id()),
        namespace,
        &options.capture,
        stop,
        IN_FLIGHT,
        show,
    );
    // Stopped however the capture ended: a dropped handle would leave the server running.
    if let Ok(server) = std::sync::Arc::try_unwrap(server) {
        close(server);
    }
    let (stats, (counts, peak_clients)) = captured?;
    Ok(LiveSummary {
        messages: counts.messages,
        lost: stats.lost,
        views_behind: stats.consumer_behind,
        throttled: stats.throttled,
        peak_clients,
        seconds: stats.seconds,
    })
}

/// How long clients get to close their connections when the view stops.
const CLOSE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(1);

/// Stops the server, waiting at most [`CLOSE_TIMEOUT`] for its clients to close: a client that
/// no longer reads must not keep the view (and `parta launch`) from ending.
fn close(server: foxglove::WebSocketServerHandle) {
    let shutdown = server.stop();
    let (closed_tx, closed) = std::sync::mpsc::channel();
    let waiter = std::thread::Builder::new()
        .name("live-view-close".into())
        .spawn(move || {
            shutdown.wait_blocking();
            let _ = closed_tx.send(());
        });
    if waiter.is_err() || closed.recv_timeout(CLOSE_TIMEOUT).is_err() {
        tracing::warn!(
            "live view: a client did not close its connection within {CLOSE_TIMEOUT:?}; left behind"
        );
    }
}

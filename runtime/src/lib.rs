//! # parta-runtime
//!
//! The process runtime every parta component stands on:
//!
//! - [`Runtime`]: one iceoryx2 node per process, named and namespaced by the launcher, that
//!   cleans up the resources of dead nodes when it starts;
//! - [`Publisher`] / [`Subscriber`]: typed, zero-copy publish-subscribe over a
//!   [`Topic`](parta_schemas::Topic), stamping headers on send, validating and recording per-hop
//!   and end-to-end latency on receive, and waking subscribers through iceoryx2 events;
//! - [`EventLoop`]: event-driven waiting on subscribers, deadlines and intervals (never busy
//!   polling), which also returns on SIGINT/SIGTERM so every process shuts down gracefully;
//!   [`Ticker`] for control loops that need sub-millisecond periods;
//! - [`kit`], the node kit: [`EventLoop`] (the WaitSet every node waits on),
//!   [`FrameTimer`], [`SendLatch`], and [`Subscriber::next_valid`] /
//!   [`Subscriber::newest_valid`], which count invalid messages on `health`;
//! - [`DeadlineMonitor`] and [`HealthReporter`]: count missed deadlines, log them and publish
//!   them on the `health` service;
//! - [`stats`]: every node's latency histograms per report interval on the `stats`
//!   service, what `parta profile` merges into a graph's profile;
//! - [`heap`]: the [`heap::Counting`] global allocator every node binary installs, so a
//!   node reports what it holds live next to its resident memory;
//! - [`telemetry`]: tracing setup (env filter, optional Chrome/Perfetto trace file);
//! - [`launch`] and [`supervisor`]: the launch-file model and the process supervisor behind
//!   `parta launch`; [`settings`]: a node's settings checked before it starts, and
//!   [`node_main`], the `main` of every node binary.
//!
//! ## A publisher and a subscriber in one process
//! ```
//! use parta_runtime::Runtime;
//! use parta_schemas::topics::RobotStateTopic;
//! use parta_schemas::RobotState;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let namespace = format!("parta-doc-{}", std::process::id());
//! let rt = Runtime::builder("doc-example").namespace(&namespace).create()?;
//! let mut publisher = rt.publisher::<RobotStateTopic>().create()?;
//! let subscriber = rt.subscriber::<RobotStateTopic>().create()?;
//!
//! publisher.publish_copy(Default::default(), &[RobotState::default()], parta_runtime::now_ns())?;
//!
//! let events = parta_runtime::EventLoop::new()?;
//! let on_state = events.on_message(&subscriber)?;
//! let mut monitor = parta_runtime::DeadlineMonitor::new(None);
//! let mut received = 0;
//! events.run(None, |woken| {
//!     if woken.by(&on_state) {
//!         while let Some(sample) = subscriber.next_valid(&mut monitor) {
//!             assert_eq!(sample.payload().len(), 1);
//!             received += 1;
//!         }
//!     }
//!     parta_runtime::CallbackProgression::Stop
//! })?;
//! assert_eq!(received, 1);
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

mod clock;
mod deadline;
mod error;
pub mod heap;
pub mod kit;
pub mod latency;
pub mod launch;
mod node;
mod pubsub;
pub mod settings;
pub mod stats;
pub mod supervisor;
pub mod telemetry;
mod ticker;

pub use clock::now_ns;
pub use deadline::{DeadlineMonitor, HealthReporter};
pub use error::RuntimeError;
pub use iceoryx2::prelude::CallbackProgression;
pub use iceoryx2::waitset::WaitSetRunResult;
pub use kit::{EventLoop, FrameCounts, FrameTimer, SendLatch, Stopped, Waited, Wake, Woken};
pub use latency::{LatencyRecorder, LatencySummary};
pub use node::{Runtime, RuntimeBuilder, clock_from_env};
pub use pubsub::{
    LATE_SUBSCRIBER_CHECK, Publisher, PublisherBuilder, ReceiveError, Received, SendError,
    Subscriber, SubscriberBuilder, SubscriberStats, qos,
};
pub use settings::{CHECK_SETTINGS_ARG, CONFIG_ERROR_EXIT, NodeSettings, node_main};
pub use ticker::Ticker;

/// True once SIGINT or SIGTERM arrived (and clears the flag): for loops that sleep on a
/// [`Ticker`] rather than a WaitSet. The handler is iceoryx2's, installed with the first node.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// The iceoryx2 service flavour parta uses: inter-process, shared memory.
pub type Ipc = iceoryx2::service::ipc::Service;

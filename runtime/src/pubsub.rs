//! Typed, zero-copy publish-subscribe over a [`Topic`].
//!
//! A topic is two iceoryx2 services: publish-subscribe `{ns}/{topic}` carrying
//! `[T::Item]` with `T::Header` as user header, and event `{ns}/{topic}/~event`, which the
//! publisher notifies after each send so subscribers sleep in a [`EventLoop`](crate::EventLoop)
//! instead of polling. The subscriber reads the publisher's shared memory in place: nothing on
//! the way copies or serializes the payload.

use core::cell::{Cell, RefCell};
use core::mem::MaybeUninit;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use parta_schemas::{Stamped, Topic, ValidationError};
use tracing::{debug, error, warn};

use iceoryx2::identifiers::UniquePublisherId;

use crate::{DeadlineMonitor, Ipc, LatencyRecorder, LatencySummary, Runtime, RuntimeError, now_ns};

/// Service settings every parta topic is created with (one place, so raw iceoryx2 peers such
/// as `parta bench ipc` can match them).
pub mod qos {
    /// Most publishers of a topic's service: [`parta_schemas::Topic::MAX_PUBLISHERS`] (4 for
    /// most topics; a restarted process briefly overlaps its dead self).
    pub const MAX_PUBLISHERS: usize = 4;
    /// Most subscribers one service accepts (graph consumers plus recorders and profilers).
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Samples a subscriber queues before the oldest is overwritten.
    pub const QUEUE_DEPTH: usize = 4;
    /// Samples a subscriber may hold at once.
    pub const MAX_BORROWED: usize = 4;
}
use qos::{MAX_BORROWED, MAX_SUBSCRIBERS, QUEUE_DEPTH as DEFAULT_QUEUE_DEPTH};

/// A payload slice loaned from shared memory, not yet initialised.
pub type LoanUninit<T> =
    SampleMutUninit<Ipc, [MaybeUninit<<T as Topic>::Item>], <T as Topic>::Header>;
/// A payload slice loaned from shared memory, ready to send.
pub type Loan<T> = SampleMut<Ipc, [<T as Topic>::Item], <T as Topic>::Header>;

/// Why a message could not be published.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// The payload is longer than the publisher was configured for.
    #[error("{topic}: message of {len} items exceeds this publisher's maximum of {max}")]
    TooLarge {
        /// Topic name.
        topic: &'static str,
        /// Requested items.
        len: usize,
        /// Configured maximum.
        max: usize,
    },
    /// iceoryx2 could not loan or deliver the sample.
    #[error("{topic}: {what} failed: {detail}")]
    Ipc {
        /// Topic name.
        topic: &'static str,
        /// "loan" or "send".
        what: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

/// Why a receive produced no usable message.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// The message failed validation and was dropped.
    #[error("dropped invalid message: {0}")]
    Invalid(#[from] ValidationError),
    /// iceoryx2 failed to receive.
    #[error("{topic}: receive failed: {detail}")]
    Ipc {
        /// Topic name.
        topic: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

type DataService<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    Ipc,
    [<T as Topic>::Item],
    <T as Topic>::Header,
>;
type EventService = iceoryx2::service::port_factory::event::PortFactory<Ipc>;
type TopicSample<T> = Sample<Ipc, [<T as Topic>::Item], <T as Topic>::Header>;

fn open_services<T: Topic>(rt: &Runtime) -> Result<(DataService<T>, EventService), RuntimeError> {
    let data_name = rt.service_name(T::NAME);
    let service_name = ServiceName::new(&data_name)
        .map_err(|e| RuntimeError::ipc("service name", &data_name, e))?;
    let data = rt
        .node()
        .service_builder(&service_name)
        .publish_subscribe::<[T::Item]>()
        .user_header::<T::Header>()
        .max_publishers(T::MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .subscriber_max_buffer_size(DEFAULT_QUEUE_DEPTH)
        .subscriber_max_borrowed_samples(MAX_BORROWED)
        .history_size(usize::from(T::LATCHED))
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| RuntimeError::ipc("publish-subscribe service", &data_name, e))?;
    let event_name = rt.event_service_name(T::NAME);
    let event_service_name = ServiceName::new(&event_name)
        .map_err(|e| RuntimeError::ipc("service name", &event_name, e))?;
    let event = rt
        .node()
        .service_builder(&event_service_name)
        .event()
        .open_or_create()
        .map_err(|e| RuntimeError::ipc("event service", &event_name, e))?;
    Ok((data, event))
}

/// How often a node whose publishers may go quiet calls
/// [`Publisher::serve_late_subscribers`]: a restarted downstream node waits at most this long
/// for the message it needs.
pub const LATE_SUBSCRIBER_CHECK: std::time::Duration = std::time::Duration::from_millis(100);

/// Configures a [`Publisher`].
pub struct PublisherBuilder<'rt, T: Topic> {
    rt: &'rt Runtime,
    max_len: usize,
    _topic: core::marker::PhantomData<T>,
}

impl<'rt, T: Topic> PublisherBuilder<'rt, T> {
    pub(crate) fn new(rt: &'rt Runtime) -> Self {
        Self {
            rt,
            max_len: T::DEFAULT_MAX_LEN,
            _topic: core::marker::PhantomData,
        }
    }

    /// The longest payload this publisher will send, in items (default `T::DEFAULT_MAX_LEN`).
    /// Shared memory for it is reserved up front; longer messages fail with
    /// [`SendError::TooLarge`].
    pub fn max_len(mut self, items: usize) -> Self {
        self.max_len = items.max(1);
        self
    }

    /// Creates the publisher (and the services, if this is the first port on them).
    pub fn create(self) -> Result<Publisher<T>, RuntimeError> {
        let (data, event) = open_services::<T>(self.rt)?;
        let name = self.rt.service_name(T::NAME);
        let inner = data
            .publisher_builder()
            .initial_max_slice_len(self.max_len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| RuntimeError::ipc("publisher", &name, e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| RuntimeError::ipc("notifier", &name, e))?;
        Ok(Publisher {
            inner,
            notifier,
            data,
            subscribers_served: 0,
            late_error_logged: false,
            sequence: 0,
            max_len: self.max_len,
        })
    }
}

/// Publishes `T` messages: loan shared memory, write into it, send. Sending stamps the header
/// (schema version, sequence, origin and publish stamps) and wakes the subscribers.
pub struct Publisher<T: Topic> {
    inner: iceoryx2::port::publisher::Publisher<Ipc, [T::Item], T::Header>,
    notifier: Notifier<Ipc>,
    data: DataService<T>,
    /// Fingerprint of the subscriber set [`serve_late_subscribers`](Publisher::serve_late_subscribers)
    /// last served.
    subscribers_served: u128,
    late_error_logged: bool,
    sequence: u64,
    max_len: usize,
}

impl<T: Topic> Publisher<T> {
    /// The longest payload this publisher sends, in items.
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// Subscribers registered at the topic's service right now (a killed process's stay
    /// until someone cleans up dead nodes).
    pub fn subscriber_count(&self) -> usize {
        self.data.dynamic_config().number_of_subscribers()
    }

    /// Sequence number the next message will carry.
    pub fn next_sequence(&self) -> u64 {
        self.sequence
    }

    /// Hands the newest message sent to subscribers that connected since ([`Topic::LATCHED`]
    /// topics; others have no history to hand). iceoryx2 does this on every send; a publisher
    /// that may go quiet while a peer restarts (lockstep's frozen scene: one frame, then
    /// nothing) calls this on a timer ([`LATE_SUBSCRIBER_CHECK`]). Cheap when nothing changed:
    /// one pass over the subscriber list in shared memory, no syscall, no allocation. Returns
    /// true when the subscriber set changed and the history went out (and its subscribers were
    /// woken). A failure is logged once per publisher (it would repeat on every timer tick)
    /// and retried on the next call.
    pub fn serve_late_subscribers(&mut self) -> bool {
        if !T::LATCHED {
            return false;
        }
        // Ids are unique per port, so a restart that replaced one subscriber by another between
        // two calls still changes the fingerprint even though the count stays the same.
        let mut fingerprint = 0u128;
        self.data.dynamic_config().list_subscribers(|details| {
            fingerprint =
                fingerprint.wrapping_add(details.subscriber_id.value().rotate_left(7) ^ 0x9e37);
            CallbackProgression::Continue
        });
        if fingerprint == self.subscribers_served {
            return false;
        }
        if let Err(e) = self.inner.update_connections() {
            if !self.late_error_logged {
                self.late_error_logged = true;
                warn!(topic = T::NAME, "cannot serve a late subscriber: {e:?}");
            }
            return false;
        }
        self.late_error_logged = false;
        self.subscribers_served = fingerprint;
        if let Err(e) = self.notifier.notify() {
            debug!(topic = T::NAME, "notify failed: {e:?}");
        }
        true
    }

    /// Loans `len` uninitialised items of shared memory. Write them (`write_from_fn`,
    /// `write_from_slice`, or `payload_mut` + `assume_init`), then [`send`](Self::send).
    pub fn loan_uninit(&mut self, len: usize) -> Result<LoanUninit<T>, SendError> {
        if len > self.max_len {
            return Err(SendError::TooLarge {
                topic: T::NAME,
                len,
                max: self.max_len,
            });
        }
        self.inner
            .loan_slice_uninit(len)
            .map_err(|e| SendError::Ipc {
                topic: T::NAME,
                what: "loan",
                detail: e.to_string(),
            })
    }

    /// Loans `len` items of shared memory set to their default value.
    pub fn loan(&mut self, len: usize) -> Result<Loan<T>, SendError> {
        Ok(self.loan_uninit(len)?.write_from_fn(|_| T::Item::default()))
    }

    /// Stamps and sends a loaned sample; returns how many subscribers it reached.
    /// `origin_stamp_ns` is when the camera frame (or sensor sample) behind it was taken.
    pub fn send(&mut self, mut sample: Loan<T>, origin_stamp_ns: u64) -> Result<usize, SendError> {
        let header = sample.user_header_mut().message_mut();
        header.schema_version = parta_schemas::SCHEMA_VERSION;
        header.sequence = self.sequence;
        header.origin_stamp_ns = origin_stamp_ns;
        // Stamped last so the hop latency measures transport, not the writer's work.
        header.publish_stamp_ns = now_ns();
        let reached = sample.send().map_err(|e| SendError::Ipc {
            topic: T::NAME,
            what: "send",
            detail: e.to_string(),
        })?;
        self.sequence += 1;
        if let Err(e) = self.notifier.notify() {
            // Data is delivered even when nobody can be woken; subscribers also poll on wake.
            debug!(topic = T::NAME, "notify failed: {e:?}");
        }
        Ok(reached)
    }

    /// Copies `header` and `items` into shared memory and sends them. For small messages; large
    /// producers write into [`loan_uninit`](Self::loan_uninit) directly.
    pub fn publish_copy(
        &mut self,
        header: T::Header,
        items: &[T::Item],
        origin_stamp_ns: u64,
    ) -> Result<usize, SendError> {
        let mut sample = self.loan_uninit(items.len())?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(items);
        self.send(sample, origin_stamp_ns)
    }
}

/// Configures a [`Subscriber`].
pub struct SubscriberBuilder<'rt, T: Topic> {
    rt: &'rt Runtime,
    queue_depth: usize,
    polling: bool,
    newest_only: bool,
    _topic: core::marker::PhantomData<T>,
}

impl<'rt, T: Topic> SubscriberBuilder<'rt, T> {
    pub(crate) fn new(rt: &'rt Runtime) -> Self {
        Self {
            rt,
            queue_depth: DEFAULT_QUEUE_DEPTH,
            polling: false,
            newest_only: false,
            _topic: core::marker::PhantomData,
        }
    }

    /// For a consumer that only ever works on the newest message ([`Subscriber::receive_latest`]
    /// by design: perception that must not fall behind the camera). Messages the queue
    /// overwrote before it looked are ones it would have skipped anyway, so they count as
    /// `skipped`, not `lost`; `lost` stays the signal of a consumer that wanted every message.
    pub fn newest_only(mut self) -> Self {
        self.newest_only = true;
        self
    }

    /// For a consumer that polls [`Subscriber::receive`] on its own schedule (a control loop,
    /// a busy-poll) instead of sleeping in a WaitSet: the subscriber registers no listener, so
    /// publishers send it no wake-up (a syscall per message each) and receiving never consumes
    /// any (a syscall per empty poll). Such a subscriber cannot be attached to a WaitSet.
    pub fn polling(mut self) -> Self {
        self.polling = true;
        self
    }

    /// How many messages queue before the oldest is overwritten (1..=4, default 4).
    pub fn queue_depth(mut self, depth: usize) -> Self {
        self.queue_depth = depth.clamp(1, DEFAULT_QUEUE_DEPTH);
        self
    }

    /// Creates the subscriber (and the services, if this is the first port on them).
    pub fn create(self) -> Result<Subscriber<T>, RuntimeError> {
        let (data, event) = open_services::<T>(self.rt)?;
        let name = self.rt.service_name(T::NAME);
        // The listener first: a publisher that sees this subscriber may send at once, and its
        // notification must find a listener, or the sample sits unnoticed until the next one.
        let listener = if self.polling {
            None
        } else {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| RuntimeError::ipc("listener", &name, e))?,
            )
        };
        let inner = data
            .subscriber_builder()
            .buffer_size(self.queue_depth)
            .create()
            .map_err(|e| RuntimeError::ipc("subscriber", &name, e))?;
        Ok(Subscriber {
            inner,
            data,
            publishers: Cell::new(PublisherPids::default()),
            listener,
            newest_only: self.newest_only,
            latency: RefCell::new(LatencyRecorder::new()),
            counters: Cell::new(Counters::default()),
        })
    }
}

/// Publishers whose processes [`Subscriber::live_publishers`] checks.
const TRACKED_PUBLISHERS: usize = 8;

/// The processes of a topic's registered publishers, as last read.
#[derive(Clone, Copy)]
struct PublisherPids {
    /// The registered count when the pids were read (`usize::MAX`: never read).
    registered: usize,
    pids: [i32; TRACKED_PUBLISHERS],
    tracked: usize,
}

impl Default for PublisherPids {
    fn default() -> Self {
        Self {
            registered: usize::MAX,
            pids: [0; TRACKED_PUBLISHERS],
            tracked: 0,
        }
    }
}

fn process_alive(pid: i32) -> bool {
    if pid <= 0 {
        return false;
    }
    // SAFETY: signal 0 performs only the existence and permission check.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// A received, validated message. Holding it keeps the publisher's memory borrowed; drop it
/// promptly (a subscriber may hold at most 4).
pub struct Received<T: Topic> {
    sample: TopicSample<T>,
    hop_ns: u64,
}

impl<T: Topic> Received<T> {
    /// The topic header.
    pub fn header(&self) -> &T::Header {
        self.sample.user_header()
    }

    /// The payload, read in place from the publisher's shared memory.
    pub fn payload(&self) -> &[T::Item] {
        self.sample.payload()
    }

    /// Publish-to-receive latency of this hop, ns.
    pub fn hop_ns(&self) -> u64 {
        self.hop_ns
    }
}

/// Counters and latency of one subscriber since it started (or since the last
/// [`Subscriber::reset_latency`] for the latency part).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SubscriberStats {
    /// Valid messages received.
    pub received: u64,
    /// Messages a publisher sent that this subscriber never saw (queue overflow).
    pub lost: u64,
    /// Messages superseded by newer ones in [`Subscriber::receive_latest`] (and, for a
    /// [`SubscriberBuilder::newest_only`] subscriber, those its queue overwrote).
    pub skipped: u64,
    /// Messages dropped because they failed validation.
    pub invalid: u64,
    /// Publish-to-receive latency.
    pub hop: LatencySummary,
    /// Origin-to-receive latency.
    pub end_to_end: LatencySummary,
}

#[derive(Default)]
struct Counters {
    last: Option<(UniquePublisherId, u64)>,
    received: u64,
    lost: u64,
    skipped: u64,
    invalid: u64,
}

/// Receives `T` messages: validated, latency-recorded, with lost and invalid messages counted.
///
/// Receiving takes `&self` so a subscriber can be received from inside a WaitSet callback while
/// its listener stays attached; the counters live in cells (single-threaded, never a lock).
pub struct Subscriber<T: Topic> {
    inner: iceoryx2::port::subscriber::Subscriber<Ipc, [T::Item], T::Header>,
    /// The service, for its publisher list ([`Subscriber::live_publishers`]).
    data: DataService<T>,
    publishers: Cell<PublisherPids>,
    /// None for polling subscribers (see [`SubscriberBuilder::polling`]).
    listener: Option<Listener<Ipc>>,
    /// See [`SubscriberBuilder::newest_only`].
    newest_only: bool,
    latency: RefCell<LatencyRecorder>,
    counters: Cell<Counters>,
}

impl<T: Topic> Subscriber<T> {
    /// The listener to attach to a [`EventLoop`](crate::EventLoop) (as notification or deadline).
    ///
    /// # Panics
    /// For a subscriber built with [`SubscriberBuilder::polling`], which has none: attaching
    /// it to a WaitSet is a programming error.
    pub fn listener(&self) -> &Listener<Ipc> {
        self.listener.as_ref().unwrap_or_else(|| {
            panic!(
                "{}: a polling subscriber has no listener to attach to a WaitSet",
                T::NAME
            )
        })
    }

    fn take_sample(&self) -> Result<Option<TopicSample<T>>, ReceiveError> {
        self.inner.receive().map_err(|e| ReceiveError::Ipc {
            topic: T::NAME,
            detail: e.to_string(),
        })
    }

    /// Takes the next queued message. Invalid messages are dropped, counted and returned as
    /// [`ReceiveError::Invalid`]; call again to get the next one.
    pub fn receive(&self) -> Result<Option<Received<T>>, ReceiveError> {
        let sample = match self.take_sample()? {
            Some(sample) => sample,
            None => {
                let Some(listener) = &self.listener else {
                    return Ok(None);
                };
                // Consume wake-ups only once the queue looks empty, then look once more: a
                // message that lands after this second look brings its own notification, so
                // none is missed, and a full queue costs no syscall before the data.
                let _ = listener.try_wait(|_| {});
                match self.take_sample()? {
                    Some(sample) => sample,
                    None => return Ok(None),
                }
            }
        };
        let now = now_ns();
        let mut counters = self.counters.take();
        let message = *sample.user_header().message();
        let origin = sample.origin();
        if let Some((last_origin, last_sequence)) = counters.last
            && last_origin == origin
            && message.sequence > last_sequence + 1
        {
            let gap = message.sequence - last_sequence - 1;
            if self.newest_only {
                counters.skipped += gap;
            } else {
                counters.lost += gap;
            }
        }
        // An invalid message arrived, so it is not lost: it advances the sequence too.
        counters.last = Some((origin, message.sequence));
        if let Err(e) = T::validate(sample.user_header(), sample.payload()) {
            counters.invalid += 1;
            self.counters.set(counters);
            return Err(ReceiveError::Invalid(e));
        }
        counters.received += 1;
        self.counters.set(counters);
        let hop_ns = now.saturating_sub(message.publish_stamp_ns);
        self.latency
            .borrow_mut()
            .record(hop_ns, now.saturating_sub(message.origin_stamp_ns));
        Ok(Some(Received { sample, hop_ns }))
    }

    /// Takes the newest queued message and drops older ones (counted as skipped, not lost):
    /// for consumers that must never work on stale frames.
    pub fn receive_latest(&self) -> Result<Option<Received<T>>, ReceiveError> {
        let mut newest = None;
        let mut first_error = None;
        loop {
            match self.receive() {
                Ok(Some(sample)) => {
                    if newest.replace(sample).is_some() {
                        let mut counters = self.counters.take();
                        counters.skipped += 1;
                        self.counters.set(counters);
                    }
                }
                Ok(None) => break,
                Err(e @ ReceiveError::Invalid(_)) => {
                    first_error.get_or_insert(e);
                }
                Err(e) => return Err(e),
            }
        }
        match (newest, first_error) {
            (Some(sample), _) => Ok(Some(sample)),
            (None, Some(e)) => Err(e),
            (None, None) => Ok(None),
        }
    }

    /// The next queued valid message: invalid ones are dropped, counted on `monitor` (and so
    /// on `health`) and skipped. Only a transport failure is returned.
    pub fn try_next_valid(
        &self,
        monitor: &mut DeadlineMonitor,
    ) -> Result<Option<Received<T>>, ReceiveError> {
        loop {
            match self.receive() {
                Err(ReceiveError::Invalid(e)) => monitor.invalid_message(T::NAME, &e),
                other => return other,
            }
        }
    }

    /// [`try_next_valid`](Self::try_next_valid) for loops that drain a queue
    /// (`while let Some(m) = sub.next_valid(&mut monitor)`): a transport failure is logged and
    /// ends the drain; the next wake tries again.
    pub fn next_valid(&self, monitor: &mut DeadlineMonitor) -> Option<Received<T>> {
        self.try_next_valid(monitor).unwrap_or_else(|e| {
            error!(topic = T::NAME, "{e}");
            None
        })
    }

    /// The newest queued valid message, older ones skipped (as [`receive_latest`]) and invalid
    /// ones counted on `monitor`; a transport failure is logged.
    ///
    /// [`receive_latest`]: Self::receive_latest
    pub fn newest_valid(&self, monitor: &mut DeadlineMonitor) -> Option<Received<T>> {
        self.try_newest_valid(monitor).unwrap_or_else(|e| {
            error!(topic = T::NAME, "{e}");
            None
        })
    }

    /// [`newest_valid`](Self::newest_valid) that returns a transport failure instead of
    /// logging it.
    pub fn try_newest_valid(
        &self,
        monitor: &mut DeadlineMonitor,
    ) -> Result<Option<Received<T>>, ReceiveError> {
        loop {
            match self.receive_latest() {
                // The invalid one is gone from the queue; a valid one may be behind it.
                Err(ReceiveError::Invalid(e)) => monitor.invalid_message(T::NAME, &e),
                other => return other,
            }
        }
    }

    /// Publishers and subscribers registered at the topic's service right now (this
    /// subscriber included; a killed process's ports stay until someone cleans up dead nodes,
    /// see [`live_publishers`](Self::live_publishers)).
    pub fn registered_ports(&self) -> (usize, usize) {
        let config = self.data.dynamic_config();
        (
            config.number_of_publishers(),
            config.number_of_subscribers(),
        )
    }

    /// How many processes that publish on this topic are alive. A publisher whose process
    /// was killed stays registered until someone cleans up dead nodes (the supervisor at
    /// graph stop, or a node that starts), so the registered count alone overstates it; each
    /// registered publisher's process (its pid is in iceoryx2's node id) is checked with
    /// `kill(pid, 0)`, one syscall without allocation. The pids are re-read (iceoryx2's
    /// snapshot allocates) only when the registered count changed since the last call, or
    /// when none of the known ones is alive.
    ///
    /// Limits: a killed process not yet reaped by its parent (a zombie) counts as alive; pids
    /// are this host's, as iceoryx2 is host-local; at most 8 are tracked.
    pub fn live_publishers(&self) -> usize {
        let count = self.data.dynamic_config().number_of_publishers();
        let live = self.live_tracked_publishers(count, false);
        if live == 0 && count > 0 {
            // A publisher may have been replaced between two looks (a restart: the dead one
            // cleaned up, a new one registered, the count unchanged): read the pids again.
            return self.live_tracked_publishers(count, true);
        }
        live
    }

    fn live_tracked_publishers(&self, count: usize, reread: bool) -> usize {
        let mut watch = self.publishers.get();
        if reread || count != watch.registered {
            watch.registered = count;
            watch.tracked = 0;
            self.data.dynamic_config().list_publishers(|details| {
                if let Ok(pid) = details.node_id.pid::<Ipc>()
                    && watch.tracked < watch.pids.len()
                {
                    watch.pids[watch.tracked] = pid.value();
                    watch.tracked += 1;
                }
                CallbackProgression::Continue
            });
            self.publishers.set(watch);
        }
        watch.pids[..watch.tracked]
            .iter()
            .filter(|&&pid| process_alive(pid))
            .count()
    }

    /// Counters and latency so far.
    pub fn stats(&self) -> SubscriberStats {
        let counters = self.counters.take();
        let latency = self.latency.borrow();
        let stats = SubscriberStats {
            received: counters.received,
            lost: counters.lost,
            skipped: counters.skipped,
            invalid: counters.invalid,
            hop: latency.hop(),
            end_to_end: latency.end_to_end(),
        };
        self.counters.set(counters);
        stats
    }

    /// Hop latency of the messages received since the previous call (or since the start),
    /// and starts the next interval; [`stats`](Self::stats) keeps the whole run's.
    pub fn take_hop_interval(&self) -> LatencySummary {
        self.latency.borrow_mut().take_hop_interval()
    }

    /// Hands the hop latency histogram of the messages received since the previous
    /// [`take_hop_interval`](Self::take_hop_interval) to `f` (to publish it on `stats`), then
    /// starts the next interval and returns `f`'s result with the interval's summary.
    pub fn end_hop_interval<R>(
        &self,
        f: impl FnOnce(&hdrhistogram::Histogram<u64>) -> R,
    ) -> (R, LatencySummary) {
        let mut latency = self.latency.borrow_mut();
        let result = f(latency.hop_interval());
        (result, latency.take_hop_interval())
    }

    /// Forgets the latency recorded so far (counters keep running), e.g. after a report.
    pub fn reset_latency(&self) {
        self.latency.borrow_mut().reset();
    }
}

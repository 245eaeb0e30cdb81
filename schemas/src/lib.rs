//! # parta-schemas
//!
//! Every type that crosses a parta process boundary, the names of the services they travel on,
//! the schema version, and the validation a receiver runs before it trusts a message.
//!
//! Each service is described by a [`Topic`]: a user header (which embeds the common
//! [`MessageHeader`]) and a payload that is always a slice of `Topic::Item`. Large data (depth
//! images, clouds) is the slice itself; fixed-size messages (robot state, setpoints) are slices of
//! exactly one item. Keeping one shape for every service lets the runtime offer one typed
//! publisher and subscriber, and lets a subscriber read the publisher's memory in place.
//!
//! All types are `#[repr(C)]`, contain no pointers, and derive iceoryx2's `ZeroCopySend`.
//! Enumerations travel as raw integers and are decoded by `TryFrom`, so an out-of-range value
//! from a foreign or buggy peer is a [`ValidationError`], never undefined behaviour.
//!
//! Units: metres, radians, seconds; stamps are nanoseconds of `CLOCK_MONOTONIC`, which every
//! process on a host shares, so latency can be computed across processes.
//!
//! ```
//! use parta_schemas::{topics::RobotStateTopic, Topic, MessageHeader, SCHEMA_VERSION};
//! let header = MessageHeader::new(7, 1_000, 2_000);
//! assert_eq!(header.schema_version, SCHEMA_VERSION);
//! assert_eq!(RobotStateTopic::NAME, "robot/state");
//! ```

#![warn(missing_docs)]

pub mod messages;
pub mod names;
pub mod topics;
mod validate;

pub use messages::*;
pub use validate::ValidationError;

use core::fmt::Debug;
use iceoryx2::prelude::ZeroCopySend;

/// The version of every wire type in this crate. Bump it whenever a layout or a meaning changes:
/// a receiver rejects messages whose header carries another version.
pub const SCHEMA_VERSION: u32 = 5;

/// The header every message starts with (inside each topic's user header).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct MessageHeader {
    /// [`SCHEMA_VERSION`] of the sender.
    pub schema_version: u32,
    /// Reserved; keeps the layout free of implicit padding. Always 0.
    pub reserved: u32,
    /// Per-publisher sequence number, starting at 0 and increasing by 1 per message.
    pub sequence: u64,
    /// When the camera frame that led to this message was taken (ns, `CLOCK_MONOTONIC`).
    /// Sources (camera, robot state) set it to their own sampling time.
    pub origin_stamp_ns: u64,
    /// When this message was published (ns, `CLOCK_MONOTONIC`).
    pub publish_stamp_ns: u64,
}

impl MessageHeader {
    /// A header of the current schema version.
    pub fn new(sequence: u64, origin_stamp_ns: u64, publish_stamp_ns: u64) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            reserved: 0,
            sequence,
            origin_stamp_ns,
            publish_stamp_ns,
        }
    }
}

/// A user header that embeds the common [`MessageHeader`].
pub trait Stamped {
    /// The common header.
    fn message(&self) -> &MessageHeader;
    /// The common header, for the runtime to stamp before sending.
    fn message_mut(&mut self) -> &mut MessageHeader;
}

/// One service of the graph: its name (relative to the graph namespace) and wire types.
pub trait Topic: 'static {
    /// Service name relative to the graph namespace, e.g. `camera/depth`.
    const NAME: &'static str;
    /// Default capacity of the payload slice, in items. Publishers may configure more.
    const DEFAULT_MAX_LEN: usize;
    /// Most publishers the topic's service accepts. Four covers one producer overlapping its
    /// restarted self plus tools; topics every node publishes (health) need one per node.
    const MAX_PUBLISHERS: usize = 4;
    /// The publisher keeps its newest message for a subscriber that connects later (a node
    /// restarted mid-episode). For the perception chain only: in lockstep the frozen scene is
    /// shown by exactly one frame, and a node that died holding it must get it again from its
    /// upstream, or the policy waits for a frame that never comes. Never for commands: a
    /// restarted trajectory must not execute the goal before last again.
    const LATCHED: bool = false;
    /// Topic-specific header, carried as iceoryx2's user header.
    type Header: Debug + Copy + Default + ZeroCopySend + Stamped + 'static;
    /// One element of the payload slice.
    type Item: Debug + Copy + Default + ZeroCopySend + 'static;

    /// Checks a received message before anyone uses it. The default checks the schema version
    /// only; topics add their own invariants.
    fn validate(header: &Self::Header, items: &[Self::Item]) -> Result<(), ValidationError> {
        let _ = items;
        validate::schema_version(Self::NAME, header.message())
    }
}

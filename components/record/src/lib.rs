//! # parta-record
//!
//! Recordings of a running graph as MCAP files: [`writer::record`] subscribes to a graph's
//! topics and writes every message twice, its exact wire bytes on a `parta/<topic>` channel
//! ([`raw`]: what replay publishes again and tests compare) and its Foxglove view
//! ([`views`]: point clouds with the affordance as a colour field, the depth image,
//! transforms of camera, gripper and parts, joint states, goals, status and health as JSON),
//! lz4-compressed. [`reader::Recording`] reads the raw messages back. [`live::serve`] serves the
//! same views live over the Foxglove WebSocket protocol. Both take the graph's messages through
//! [`capture`].

#![warn(missing_docs)]

pub mod capture;
pub mod live;
pub mod raw;
pub mod reader;
pub mod views;
pub mod writer;

/// Why recording or reading failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// iceoryx2 refused a port.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The MCAP writer or reader failed.
    #[error("mcap: {0}")]
    Mcap(String),
    /// A file could not be read.
    #[error("{0}")]
    Io(String),
    /// A topic no recorder knows.
    #[error("unknown topic {0}")]
    UnknownTopic(String),
    /// The recording was written by another schema version.
    #[error(
        "{file}: channel {channel} holds schema version {found:?}, this build speaks {}",
        parta_schemas::SCHEMA_VERSION
    )]
    Version {
        /// The file.
        file: String,
        /// The channel.
        channel: String,
        /// The version it holds.
        found: String,
    },
    /// A raw message does not decode.
    #[error("{channel} message {index}: {detail}")]
    Message {
        /// The channel.
        channel: String,
        /// Index among the channel's messages.
        index: usize,
        /// Why.
        detail: String,
    },
}

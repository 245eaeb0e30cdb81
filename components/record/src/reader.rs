//! Reading a recording back: the raw parta messages of chosen topics, in log-time order.

use std::path::Path;

use parta_schemas::Topic;

use crate::RecordError;
use crate::raw::{self, RAW_ENCODING};
use crate::writer::raw_channel;

/// One raw message of a recording.
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// The topic (without the `parta/` prefix).
    pub topic: String,
    /// When it was published (the recording's log time, Unix ns).
    pub log_time_ns: u64,
    /// Its wire bytes (header, then payload items).
    pub bytes: Vec<u8>,
}

/// One decoded message of topic `T`: log time (Unix ns), header, payload.
pub type Decoded<T> = (u64, <T as Topic>::Header, Vec<<T as Topic>::Item>);

/// A recording loaded into memory.
pub struct Recording {
    /// The raw messages, in log-time order.
    pub messages: Vec<RawMessage>,
    /// Every channel's topic (raw and Foxglove views), for tools that list them.
    pub channels: Vec<(String, String, String)>,
}

impl Recording {
    /// Reads every raw parta message of `path` (the Foxglove view channels are skipped; their
    /// names are kept in `channels`). A message written with another schema version is an
    /// error naming the channel.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let bytes =
            std::fs::read(path).map_err(|e| RecordError::Io(format!("{}: {e}", path.display())))?;
        let mut messages = Vec::new();
        let mut channels = std::collections::BTreeMap::new();
        let stream = mcap::MessageStream::new(&bytes)
            .map_err(|e| RecordError::Mcap(format!("{}: {e}", path.display())))?;
        for message in stream {
            let message =
                message.map_err(|e| RecordError::Mcap(format!("{}: {e}", path.display())))?;
            let channel = &message.channel;
            channels.entry(channel.topic.clone()).or_insert_with(|| {
                (
                    channel.topic.clone(),
                    channel.message_encoding.clone(),
                    channel
                        .schema
                        .as_ref()
                        .map_or(String::new(), |s| s.name.clone()),
                )
            });
            if channel.message_encoding != RAW_ENCODING {
                continue;
            }
            let version = channel
                .metadata
                .get("schema_version")
                .cloned()
                .unwrap_or_default();
            if version != parta_schemas::SCHEMA_VERSION.to_string() {
                return Err(RecordError::Version {
                    file: path.display().to_string(),
                    channel: channel.topic.clone(),
                    found: version,
                });
            }
            let Some(topic) = channel.topic.strip_prefix("parta/") else {
                continue;
            };
            messages.push(RawMessage {
                topic: topic.to_string(),
                log_time_ns: message.log_time,
                bytes: message.data.into_owned(),
            });
        }
        messages.sort_by_key(|m| m.log_time_ns);
        Ok(Self {
            messages,
            channels: channels.into_values().collect(),
        })
    }

    /// The raw messages of `T`, decoded and validated, in order.
    pub fn decoded<T: Topic>(&self) -> Result<Vec<Decoded<T>>, RecordError> {
        let channel = raw_channel(T::NAME);
        self.messages
            .iter()
            .filter(|m| m.topic == T::NAME)
            .enumerate()
            .map(|(i, m)| {
                raw::decode::<T>(&m.bytes)
                    .map(|(h, items)| (m.log_time_ns, h, items))
                    .map_err(|e| RecordError::Message {
                        channel: channel.clone(),
                        index: i,
                        detail: e.to_string(),
                    })
            })
            .collect()
    }
}

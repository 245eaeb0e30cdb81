//! Typed validation errors and the checks shared by topics.

use crate::{MessageHeader, SCHEMA_VERSION};

/// Why a received message was rejected. Every variant names the topic and the field, so a log
/// line says what to fix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// The sender speaks another schema version.
    #[error("{topic}: schema version {found}, this build speaks {expected}")]
    SchemaVersion {
        /// Topic name.
        topic: &'static str,
        /// Version in the message.
        found: u32,
        /// [`SCHEMA_VERSION`].
        expected: u32,
    },
    /// A count in the header disagrees with the payload length.
    #[error("{topic}: {field} says {declared} but the payload holds {actual}")]
    LengthMismatch {
        /// Topic name.
        topic: &'static str,
        /// Header field that declares the length.
        field: &'static str,
        /// What the header says.
        declared: u64,
        /// What the payload holds.
        actual: u64,
    },
    /// The message carries no data where data is required.
    #[error("{topic}: {field} is empty")]
    Empty {
        /// Topic name.
        topic: &'static str,
        /// What is empty.
        field: &'static str,
    },
    /// A value is NaN or infinite.
    #[error("{topic}: {field} is not finite (item {index})")]
    NonFinite {
        /// Topic name.
        topic: &'static str,
        /// Field.
        field: &'static str,
        /// Payload index, or 0 for header fields.
        index: usize,
    },
    /// A value lies outside its allowed range.
    #[error("{topic}: {field} = {value} is out of range ({allowed})")]
    OutOfRange {
        /// Topic name.
        topic: &'static str,
        /// Field.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// An enumeration carries a value no variant has.
    #[error("{topic}: {field} = {value} is not a known value")]
    UnknownEnum {
        /// Topic name.
        topic: &'static str,
        /// Field.
        field: &'static str,
        /// The raw value.
        value: u64,
    },
    /// A fixed-size name is not UTF-8.
    #[error("{topic}: {field} is not valid UTF-8")]
    NotUtf8 {
        /// Topic (or "wire name" when decoded outside a topic's check).
        topic: &'static str,
        /// Field.
        field: &'static str,
    },
}

pub(crate) fn schema_version(
    topic: &'static str,
    header: &MessageHeader,
) -> Result<(), ValidationError> {
    if header.schema_version != SCHEMA_VERSION {
        return Err(ValidationError::SchemaVersion {
            topic,
            found: header.schema_version,
            expected: SCHEMA_VERSION,
        });
    }
    Ok(())
}

pub(crate) fn length(
    topic: &'static str,
    field: &'static str,
    declared: u64,
    actual: usize,
) -> Result<(), ValidationError> {
    if declared != actual as u64 {
        return Err(ValidationError::LengthMismatch {
            topic,
            field,
            declared,
            actual: actual as u64,
        });
    }
    Ok(())
}

pub(crate) fn finite<I: IntoIterator<Item = f64>>(
    topic: &'static str,
    field: &'static str,
    index: usize,
    values: I,
) -> Result<(), ValidationError> {
    if values.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(ValidationError::NonFinite {
            topic,
            field,
            index,
        })
    }
}

pub(crate) fn enum_value<E: TryFrom<u8>>(
    topic: &'static str,
    field: &'static str,
    raw: u8,
) -> Result<E, ValidationError> {
    E::try_from(raw).map_err(|_| ValidationError::UnknownEnum {
        topic,
        field,
        value: raw as u64,
    })
}

pub(crate) fn in_range(
    topic: &'static str,
    field: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), ValidationError> {
    if ok {
        Ok(())
    } else {
        Err(ValidationError::OutOfRange {
            topic,
            field,
            value,
            allowed,
        })
    }
}

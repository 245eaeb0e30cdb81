//! The exact wire bytes of a parta message (user header, then payload items), as a recording
//! keeps them for replay: what a subscriber saw, byte for byte.

use parta_schemas::{Topic, ValidationError};

/// The message encoding of raw channels in a recording.
pub const RAW_ENCODING: &str = "parta-repr-c";

/// Appends `header` and `items` to `out` as their in-memory bytes.
pub fn encode<T: Topic>(header: &T::Header, items: &[T::Item], out: &mut Vec<u8>) {
    // SAFETY: parta's wire types are `#[repr(C)]`, hold only integers, floats and arrays of
    // them, and are laid out without implicit padding (reserved fields fill the gaps; iceoryx2
    // copies them across processes the same way), so every byte is initialised.
    let header_bytes = unsafe {
        std::slice::from_raw_parts(
            (header as *const T::Header).cast::<u8>(),
            size_of::<T::Header>(),
        )
    };
    // SAFETY: as above, for a slice of items.
    let item_bytes =
        unsafe { std::slice::from_raw_parts(items.as_ptr().cast::<u8>(), size_of_val(items)) };
    out.extend_from_slice(header_bytes);
    out.extend_from_slice(item_bytes);
}

/// Why raw bytes are not a message of a topic.
#[derive(Debug, thiserror::Error)]
pub enum RawError {
    /// The bytes cannot be a header plus whole items.
    #[error("{topic}: {len} bytes are not a {header}-byte header plus whole {item}-byte items")]
    Length {
        /// Topic.
        topic: &'static str,
        /// Bytes given.
        len: usize,
        /// Header size.
        header: usize,
        /// Item size.
        item: usize,
    },
    /// The message decodes but fails its topic's validation.
    #[error(transparent)]
    Invalid(#[from] ValidationError),
}

/// Reads a message of `T` from its raw bytes and validates it as a subscriber would.
pub fn decode<T: Topic>(bytes: &[u8]) -> Result<(T::Header, Vec<T::Item>), RawError> {
    let header_len = size_of::<T::Header>();
    let item_len = size_of::<T::Item>().max(1);
    if bytes.len() < header_len || !(bytes.len() - header_len).is_multiple_of(item_len) {
        return Err(RawError::Length {
            topic: T::NAME,
            len: bytes.len(),
            header: header_len,
            item: item_len,
        });
    }
    // SAFETY: the length was checked; every bit pattern is a valid value of parta's wire types
    // (integers, floats and arrays of them; enumerations travel as integers and are checked by
    // `validate` below), and `read_unaligned` needs no alignment.
    let header = unsafe { bytes.as_ptr().cast::<T::Header>().read_unaligned() };
    let items = bytes[header_len..]
        .chunks_exact(item_len)
        // SAFETY: as above, one item per chunk.
        .map(|chunk| unsafe { chunk.as_ptr().cast::<T::Item>().read_unaligned() })
        .collect::<Vec<_>>();
    T::validate(&header, &items)?;
    Ok((header, items))
}

#[cfg(test)]
mod tests {
    use super::*;
    use parta_schemas::topics::{CloudTopic, RobotStateTopic};
    use parta_schemas::{CloudHeader, CloudPoint, MessageHeader, PlainHeader, RobotState};

    #[test]
    fn messages_round_trip_byte_for_byte_and_are_validated() {
        let header = CloudHeader {
            message: MessageHeader::new(3, 10, 20),
            frame_sequence: 9,
            point_count: 2,
            ..Default::default()
        };
        let points = [
            CloudPoint {
                position: [0.1, 0.2, 0.3],
                normal: [0.0, 0.0, 1.0],
                label: 4,
                reserved: 0,
            },
            CloudPoint {
                position: [1.0, -2.0, 0.5],
                normal: [1.0, 0.0, 0.0],
                label: 0,
                reserved: 0,
            },
        ];
        let mut bytes = Vec::new();
        encode::<CloudTopic>(&header, &points, &mut bytes);
        assert_eq!(
            bytes.len(),
            size_of::<CloudHeader>() + 2 * size_of::<CloudPoint>()
        );
        let (h, p) = decode::<CloudTopic>(&bytes).unwrap();
        assert_eq!(h, header);
        assert_eq!(p, points);
        // A torn message is refused by length, a bad one by the topic's validation.
        let err = decode::<CloudTopic>(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(err.to_string().contains("not a"), "{err}");
        let mut nan = points;
        nan[1].position[0] = f32::NAN;
        bytes.clear();
        encode::<CloudTopic>(&header, &nan, &mut bytes);
        assert!(matches!(
            decode::<CloudTopic>(&bytes),
            Err(RawError::Invalid(ValidationError::NonFinite { .. }))
        ));
        bytes.clear();
        let state = PlainHeader {
            message: MessageHeader::new(0, 1, 2),
        };
        encode::<RobotStateTopic>(&state, &[RobotState::default()], &mut bytes);
        let (_, items) = decode::<RobotStateTopic>(&bytes).unwrap();
        assert_eq!(items.len(), 1);
    }
}

//! The device's byte protocol: what a vendor's SDK or a serial link would carry. Replace this
//! module with your device's protocol (or its SDK's calls) when you copy the template.
//!
//! Every message is an 8-byte header, `b"PD"`, a kind byte, a reserved byte and the payload
//! length (`u32`, little endian), then the payload (little endian throughout):
//!
//! | kind | direction | payload |
//! |---|---|---|
//! | `0x01` hello | device → host, once per connection | width, height (`u16`), fx, fy, cx, cy (`f64`, px) |
//! | `0x10` state | device → host, at the arm's rate | device time (`u64` ns), position (3 `f64`, m), orientation (4 `f64`, xyzw), velocity (3 `f64`, m/s), fingers (2 `f64`, m) |
//! | `0x11` frame | device → host, at the camera's rate | exposure device time (`u64` ns), width, height (`u16`), `width × height` depths (`u16` mm, 0 = no return) |
//! | `0x20` command | host → device | position (3 `f64`), orientation (4 `f64`), fingers (2 `f64`) |
//! | `0x21` hold | host → device | none |
//!
//! The device's clock is its own (nanoseconds since it booted), not the host's: the driver
//! maps it (`ClockMap` in the crate root).

/// The header's first two bytes.
pub const MAGIC: [u8; 2] = *b"PD";
/// Header length, bytes.
pub const HEADER_LEN: usize = 8;
/// The longest payload accepted (a 1280×1024 frame and its fields).
pub const MAX_PAYLOAD: usize = 12 + 1280 * 1024 * 2;

const HELLO: u8 = 0x01;
const STATE: u8 = 0x10;
const FRAME: u8 = 0x11;
const COMMAND: u8 = 0x20;
const HOLD: u8 = 0x21;

/// The camera the device announces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hello {
    /// Image width, px.
    pub width: u16,
    /// Image height, px.
    pub height: u16,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
}

/// The arm's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceState {
    /// Device clock, ns.
    pub device_time_ns: u64,
    /// Palm position, world frame, m.
    pub position: [f64; 3],
    /// Palm orientation, `[x, y, z, w]`.
    pub orientation: [f64; 4],
    /// Palm velocity, m/s.
    pub velocity: [f64; 3],
    /// Finger openings, m.
    pub fingers: [f64; 2],
}

/// A position command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Palm position, world frame, m.
    pub position: [f64; 3],
    /// Palm orientation, `[x, y, z, w]`.
    pub orientation: [f64; 4],
    /// Finger openings, m.
    pub fingers: [f64; 2],
}

/// One decoded message; a frame's pixels are borrowed from the receive buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message<'a> {
    /// The camera's intrinsics.
    Hello(Hello),
    /// The arm's state.
    State(DeviceState),
    /// A depth frame.
    Frame {
        /// Exposure, device clock, ns.
        exposure_device_ns: u64,
        /// Width, px.
        width: u16,
        /// Height, px.
        height: u16,
        /// `width × height` little-endian `u16` depths, mm.
        depth_mm_le: &'a [u8],
    },
    /// Go to a pose.
    Command(Command),
    /// Stay where you are.
    Hold,
}

/// Bytes that are not this protocol.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// The stream is out of step (or not this device).
    #[error(
        "bad magic {found:02x?} at a message start (expected {MAGIC:02x?}): not this protocol, or a lost byte"
    )]
    BadMagic {
        /// The two bytes found.
        found: [u8; 2],
    },
    /// A kind this build does not know.
    #[error("unknown message kind 0x{0:02x}")]
    UnknownKind(u8),
    /// A payload longer than any message.
    #[error("a {0}-byte payload is longer than any message ({MAX_PAYLOAD})")]
    TooLarge(usize),
    /// A payload of the wrong length for its kind.
    #[error("message kind 0x{kind:02x}: {len} payload bytes, expected {expected}")]
    BadLength {
        /// The kind.
        kind: u8,
        /// Its payload length.
        len: usize,
        /// What that kind needs.
        expected: usize,
    },
}

fn put_f64s(out: &mut Vec<u8>, values: &[f64]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

fn begin(out: &mut Vec<u8>, kind: u8, len: usize) {
    out.extend_from_slice(&MAGIC);
    out.push(kind);
    out.push(0);
    out.extend_from_slice(&(len as u32).to_le_bytes());
}

/// Appends `hello` to `out`.
pub fn encode_hello(out: &mut Vec<u8>, hello: &Hello) {
    begin(out, HELLO, 4 + 32);
    out.extend_from_slice(&hello.width.to_le_bytes());
    out.extend_from_slice(&hello.height.to_le_bytes());
    put_f64s(out, &[hello.fx, hello.fy, hello.cx, hello.cy]);
}

/// Appends `state` to `out`.
pub fn encode_state(out: &mut Vec<u8>, state: &DeviceState) {
    begin(out, STATE, 8 + 12 * 8);
    out.extend_from_slice(&state.device_time_ns.to_le_bytes());
    put_f64s(out, &state.position);
    put_f64s(out, &state.orientation);
    put_f64s(out, &state.velocity);
    put_f64s(out, &state.fingers);
}

/// Appends a frame to `out`.
pub fn encode_frame(
    out: &mut Vec<u8>,
    exposure_device_ns: u64,
    width: u16,
    height: u16,
    depth_mm: &[u16],
) {
    begin(out, FRAME, 12 + depth_mm.len() * 2);
    out.extend_from_slice(&exposure_device_ns.to_le_bytes());
    out.extend_from_slice(&width.to_le_bytes());
    out.extend_from_slice(&height.to_le_bytes());
    for d in depth_mm {
        out.extend_from_slice(&d.to_le_bytes());
    }
}

/// Appends `command` to `out`.
pub fn encode_command(out: &mut Vec<u8>, command: &Command) {
    begin(out, COMMAND, 9 * 8);
    put_f64s(out, &command.position);
    put_f64s(out, &command.orientation);
    put_f64s(out, &command.fingers);
}

/// Appends a hold to `out`.
pub fn encode_hold(out: &mut Vec<u8>) {
    begin(out, HOLD, 0);
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn f64s<const N: usize>(b: &[u8], at: usize) -> [f64; N] {
    std::array::from_fn(|i| f64::from_bits(u64_at(b, at + 8 * i)))
}

fn expect_len(kind: u8, payload: &[u8], expected: usize) -> Result<(), ProtocolError> {
    if payload.len() != expected {
        return Err(ProtocolError::BadLength {
            kind,
            len: payload.len(),
            expected,
        });
    }
    Ok(())
}

/// The first message of `buffer` and the bytes it took, or `None` while it is incomplete.
pub fn decode(buffer: &[u8]) -> Result<Option<(Message<'_>, usize)>, ProtocolError> {
    if buffer.len() < HEADER_LEN {
        return Ok(None);
    }
    let found = [buffer[0], buffer[1]];
    if found != MAGIC {
        return Err(ProtocolError::BadMagic { found });
    }
    let kind = buffer[2];
    let len = u32::from_le_bytes(buffer[4..8].try_into().expect("4 bytes")) as usize;
    if len > MAX_PAYLOAD {
        return Err(ProtocolError::TooLarge(len));
    }
    if buffer.len() < HEADER_LEN + len {
        return Ok(None);
    }
    let p = &buffer[HEADER_LEN..HEADER_LEN + len];
    let message = match kind {
        HELLO => {
            expect_len(kind, p, 36)?;
            let [fx, fy, cx, cy] = f64s::<4>(p, 4);
            Message::Hello(Hello {
                width: u16_at(p, 0),
                height: u16_at(p, 2),
                fx,
                fy,
                cx,
                cy,
            })
        }
        STATE => {
            expect_len(kind, p, 104)?;
            Message::State(DeviceState {
                device_time_ns: u64_at(p, 0),
                position: f64s(p, 8),
                orientation: f64s(p, 32),
                velocity: f64s(p, 64),
                fingers: f64s(p, 88),
            })
        }
        FRAME => {
            if p.len() < 12 {
                return Err(ProtocolError::BadLength {
                    kind,
                    len: p.len(),
                    expected: 12,
                });
            }
            let (width, height) = (u16_at(p, 8), u16_at(p, 10));
            expect_len(kind, p, 12 + width as usize * height as usize * 2)?;
            Message::Frame {
                exposure_device_ns: u64_at(p, 0),
                width,
                height,
                depth_mm_le: &p[12..],
            }
        }
        COMMAND => {
            expect_len(kind, p, 72)?;
            Message::Command(Command {
                position: f64s(p, 0),
                orientation: f64s(p, 24),
                fingers: f64s(p, 56),
            })
        }
        HOLD => {
            expect_len(kind, p, 0)?;
            Message::Hold
        }
        other => return Err(ProtocolError::UnknownKind(other)),
    };
    Ok(Some((message, HEADER_LEN + len)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(bytes: &[u8]) -> Message<'_> {
        let (message, used) = decode(bytes).unwrap().expect("a whole message");
        assert_eq!(used, bytes.len());
        message
    }

    #[test]
    fn every_message_round_trips_and_is_incomplete_until_its_last_byte() {
        let hello = Hello {
            width: 320,
            height: 240,
            fx: 280.0,
            fy: 281.0,
            cx: 159.5,
            cy: 119.5,
        };
        let state = DeviceState {
            device_time_ns: 123_456_789,
            position: [0.1, -0.2, 0.3],
            orientation: [0.0, 0.0, 0.6, 0.8],
            velocity: [1.0, 2.0, 3.0],
            fingers: [0.01, 0.02],
        };
        let command = Command {
            position: [0.4, 0.5, 0.6],
            orientation: [0.0, 0.0, 0.0, 1.0],
            fingers: [0.03, 0.04],
        };
        let mut bytes = Vec::new();
        encode_hello(&mut bytes, &hello);
        assert_eq!(one(&bytes), Message::Hello(hello));
        bytes.clear();
        encode_state(&mut bytes, &state);
        assert_eq!(one(&bytes), Message::State(state));
        bytes.clear();
        encode_command(&mut bytes, &command);
        assert_eq!(one(&bytes), Message::Command(command));
        bytes.clear();
        encode_hold(&mut bytes);
        assert_eq!(one(&bytes), Message::Hold);
        bytes.clear();
        encode_frame(&mut bytes, 42, 3, 2, &[1, 2, 3, 500, 0, 65535]);
        match one(&bytes) {
            Message::Frame {
                exposure_device_ns: 42,
                width: 3,
                height: 2,
                depth_mm_le,
            } => {
                let mm: Vec<u16> = depth_mm_le
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]))
                    .collect();
                assert_eq!(mm, [1, 2, 3, 500, 0, 65535]);
            }
            other => panic!("{other:?}"),
        }
        for cut in 0..bytes.len() {
            assert_eq!(decode(&bytes[..cut]).unwrap(), None, "{cut} bytes");
        }
        // Two messages back to back: the first, and what it took.
        let mut two = Vec::new();
        encode_hold(&mut two);
        encode_state(&mut two, &state);
        let (first, used) = decode(&two).unwrap().unwrap();
        assert_eq!((first, used), (Message::Hold, HEADER_LEN));
        assert_eq!(one(&two[used..]), Message::State(state));
    }

    #[test]
    fn bytes_that_are_not_the_protocol_are_errors_naming_what_is_wrong() {
        let mut bytes = Vec::new();
        encode_hold(&mut bytes);
        bytes[0] = b'X';
        let e = decode(&bytes).unwrap_err();
        assert!(
            matches!(
                e,
                ProtocolError::BadMagic {
                    found: [b'X', b'D']
                }
            ),
            "{e}"
        );
        let mut bytes = Vec::new();
        encode_hold(&mut bytes);
        bytes[2] = 0x7f;
        assert_eq!(
            decode(&bytes).unwrap_err(),
            ProtocolError::UnknownKind(0x7f)
        );
        let mut bytes = Vec::new();
        encode_hold(&mut bytes);
        bytes[4..8].copy_from_slice(&(MAX_PAYLOAD as u32 + 1).to_le_bytes());
        assert!(matches!(
            decode(&bytes).unwrap_err(),
            ProtocolError::TooLarge(_)
        ));
        // A state one f64 short.
        let mut bytes = Vec::new();
        encode_state(&mut bytes, &DeviceState::default());
        bytes.truncate(bytes.len() - 8);
        bytes[4..8].copy_from_slice(&96u32.to_le_bytes());
        let e = decode(&bytes).unwrap_err();
        assert_eq!(
            e,
            ProtocolError::BadLength {
                kind: 0x10,
                len: 96,
                expected: 104
            }
        );
        assert!(e.to_string().contains("expected 104"), "{e}");
        // A frame whose pixels do not fill its announced size.
        let mut bytes = Vec::new();
        encode_frame(&mut bytes, 0, 4, 4, &[0; 15]);
        assert!(matches!(
            decode(&bytes).unwrap_err(),
            ProtocolError::BadLength { expected: 44, .. }
        ));
    }

    #[test]
    fn the_largest_frame_fits_and_one_byte_more_does_not() {
        let mut bytes = Vec::new();
        encode_frame(&mut bytes, 0, 1280, 1024, &vec![7; 1280 * 1024]);
        assert_eq!(bytes.len(), HEADER_LEN + MAX_PAYLOAD);
        assert!(matches!(
            decode(&bytes).unwrap(),
            Some((
                Message::Frame {
                    width: 1280,
                    height: 1024,
                    ..
                },
                _
            ))
        ));
        let mut header = bytes[..HEADER_LEN].to_vec();
        header[4..8].copy_from_slice(&(MAX_PAYLOAD as u32 + 1).to_le_bytes());
        assert_eq!(
            decode(&header).unwrap_err(),
            ProtocolError::TooLarge(MAX_PAYLOAD + 1)
        );
    }

    #[test]
    fn a_frame_payload_too_short_for_its_fields_is_an_error_and_an_empty_frame_is_not() {
        let mut bytes = Vec::new();
        encode_hold(&mut bytes);
        bytes[2] = 0x11;
        bytes[4..8].copy_from_slice(&5u32.to_le_bytes());
        bytes.extend_from_slice(&[0; 5]);
        assert_eq!(
            decode(&bytes).unwrap_err(),
            ProtocolError::BadLength {
                kind: 0x11,
                len: 5,
                expected: 12
            }
        );
        let mut empty = Vec::new();
        encode_frame(&mut empty, 9, 0, 0, &[]);
        assert!(matches!(
            decode(&empty).unwrap(),
            Some((
                Message::Frame {
                    exposure_device_ns: 9,
                    width: 0,
                    height: 0,
                    depth_mm_le: &[],
                },
                20
            ))
        ));
    }
}

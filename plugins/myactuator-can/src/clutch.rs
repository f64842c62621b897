//! The module's electromagnetic clutch: switched by a frame to an IO node on the same bus, or by
//! a GPIO line of the PC.
//!
//! # IO node frames (pbt IO node protocol, v0)
//! The IO node is our own board, not a MyActuator product; its IDs stay clear of the motors'
//! (0x141–0x160, 0x241–0x260, 0x280).
//! - Request to `request_id` (default `0x301`): `[0x01, channel, state (0 off / 1 on), 0, 0, 0, 0, 0]`.
//! - Reply from `request_id + 0x80`: the same bytes once the output has switched.
//! - Read an input (the clutch's sensor, when it has one): `[0x02, channel, 0, 0, 0, 0, 0, 0]`;
//!   reply `[0x02, channel, level (0 / 1), 0, 0, 0, 0, 0]`.
//!
//! # GPIO
//! A GPIO line exported through sysfs: the driver writes `1` or `0` to its `value` file
//! (e.g. `/sys/class/gpio/gpio17/value`), and reads a sensor line's `value` file the same way.
//! Tests point them at ordinary files.
//!
//! # Sensed or commanded
//! Without a sensor the driver can only report what it last commanded (the output switched);
//! with one (`sense_channel` on the IO node, `sense_path` for GPIO) it reports what the sensor
//! reads, marked as sensed, and the host's `clutch_sensor = true` insists on that.

use pbt_myactuator_protocol::Frame;
use std::path::PathBuf;

/// Command byte of "set output" in the IO node protocol.
pub const IO_SET_OUTPUT: u8 = 0x01;
/// Command byte of "read input" in the IO node protocol.
pub const IO_READ_INPUT: u8 = 0x02;
/// An IO node replies from its request ID plus this.
pub const IO_REPLY_OFFSET: u16 = 0x80;

/// The request setting output `channel` of the IO node at `request_id` on or off.
pub fn io_request_frame(request_id: u16, channel: u8, on: bool) -> Frame {
    Frame::new8(
        request_id,
        [IO_SET_OUTPUT, channel, u8::from(on), 0, 0, 0, 0, 0],
    )
}

/// The IO node's reply to [`io_request_frame`].
pub fn io_reply_frame(request_id: u16, channel: u8, on: bool) -> Frame {
    Frame::new8(
        (request_id + IO_REPLY_OFFSET) & pbt_myactuator_protocol::MAX_STANDARD_ID,
        [IO_SET_OUTPUT, channel, u8::from(on), 0, 0, 0, 0, 0],
    )
}

/// The request reading input `channel` of the IO node at `request_id`.
pub fn io_read_frame(request_id: u16, channel: u8) -> Frame {
    Frame::new8(request_id, [IO_READ_INPUT, channel, 0, 0, 0, 0, 0, 0])
}

/// The IO node's reply to [`io_read_frame`]: input `channel` is at `level`.
pub fn io_input_reply_frame(request_id: u16, channel: u8, level: bool) -> Frame {
    Frame::new8(
        (request_id + IO_REPLY_OFFSET) & pbt_myactuator_protocol::MAX_STANDARD_ID,
        [IO_READ_INPUT, channel, u8::from(level), 0, 0, 0, 0, 0],
    )
}

/// The channel of a read-input request frame.
pub fn parse_io_read(frame: &Frame) -> Option<u8> {
    match frame.data() {
        [IO_READ_INPUT, channel, ..] if frame.data().len() == 8 => Some(*channel),
        _ => None,
    }
}

/// `(channel, level)` when `frame` is an input reply of the IO node at `request_id`.
pub fn parse_io_input_reply(frame: &Frame, request_id: u16) -> Option<(u8, bool)> {
    if frame.id() != (request_id + IO_REPLY_OFFSET) & pbt_myactuator_protocol::MAX_STANDARD_ID {
        return None;
    }
    match frame.data() {
        [IO_READ_INPUT, channel, level, ..] if frame.data().len() == 8 && *level <= 1 => {
            Some((*channel, *level == 1))
        }
        _ => None,
    }
}

/// The clutch's sensor, when it has one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClutchSensor {
    /// An input channel of the IO node that switches the clutch.
    IoInput {
        /// Input channel 0–7.
        channel: u8,
        /// True when a low level means engaged.
        active_low: bool,
    },
    /// A GPIO line's sysfs `value` file.
    Gpio {
        /// The file.
        value_path: PathBuf,
        /// True when a low level means engaged.
        active_low: bool,
    },
}

impl ClutchSensor {
    /// Whether a sensor `level` means engaged.
    pub fn engaged(&self, level: bool) -> bool {
        match self {
            ClutchSensor::IoInput { active_low, .. } | ClutchSensor::Gpio { active_low, .. } => {
                level != *active_low
            }
        }
    }
}

/// Reads a GPIO level (`0` or `1` in the file) into a stack buffer: it runs every cycle of the
/// driver loop, so it allocates nothing unless the file holds something else.
pub(crate) fn read_gpio(path: &std::path::Path) -> std::io::Result<bool> {
    use std::io::Read as _;
    let mut buf = [0u8; 8];
    let n = std::fs::File::open(path)?.read(&mut buf)?;
    match buf[..n].trim_ascii() {
        b"0" => Ok(false),
        b"1" => Ok(true),
        other => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("expected 0 or 1, read {:?}", String::from_utf8_lossy(other)),
        )),
    }
}

/// `(channel, on)` of an IO request frame.
pub fn parse_io_request(frame: &Frame) -> Option<(u8, bool)> {
    parse_io(frame.data())
}

/// `(channel, on)` when `frame` is the reply of the IO node at `request_id`.
pub fn parse_io_reply(frame: &Frame, request_id: u16) -> Option<(u8, bool)> {
    (frame.id() == (request_id + IO_REPLY_OFFSET) & pbt_myactuator_protocol::MAX_STANDARD_ID)
        .then(|| parse_io(frame.data()))
        .flatten()
}

fn parse_io(d: &[u8]) -> Option<(u8, bool)> {
    match d {
        [IO_SET_OUTPUT, channel, state, ..] if d.len() == 8 && *state <= 1 => {
            Some((*channel, *state == 1))
        }
        _ => None,
    }
}

/// How the clutch is switched.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClutchOutput {
    /// No clutch on this module (a clutch request is refused).
    None,
    /// A frame to an IO node on the module's bus.
    IoNode {
        /// The node's request ID.
        request_id: u16,
        /// Output channel 0–7.
        channel: u8,
        /// True when "on" releases the clutch (by default "on" engages it).
        on_releases: bool,
    },
    /// A GPIO line's sysfs `value` file.
    Gpio {
        /// The file.
        value_path: PathBuf,
        /// True when a low level engages the clutch.
        active_low: bool,
    },
}

impl ClutchOutput {
    /// The output level that puts the clutch in `engaged`.
    pub fn level(&self, engaged: bool) -> bool {
        match self {
            ClutchOutput::None => engaged,
            ClutchOutput::IoNode { on_releases, .. } => engaged != *on_releases,
            ClutchOutput::Gpio { active_low, .. } => engaged != *active_low,
        }
    }
}

/// Writes a GPIO level.
pub(crate) fn write_gpio(path: &std::path::Path, level: bool) -> std::io::Result<()> {
    std::fs::write(path, if level { "1\n" } else { "0\n" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_frames_round_trip() {
        let f = io_request_frame(0x301, 2, true);
        assert_eq!(f.to_cansend(), "301#0102010000000000");
        assert_eq!(parse_io_request(&f), Some((2, true)));
        let r = io_reply_frame(0x301, 2, true);
        assert_eq!(r.id(), 0x381);
        assert_eq!(parse_io_reply(&r, 0x301), Some((2, true)));
        assert_eq!(parse_io_reply(&r, 0x302), None);
        assert_eq!(
            parse_io_request(&Frame::new(0x301, &[1, 0, 5, 0, 0, 0, 0, 0]).unwrap()),
            None
        );
    }

    #[test]
    fn levels() {
        let io = ClutchOutput::IoNode {
            request_id: 0x301,
            channel: 0,
            on_releases: true,
        };
        assert!(!io.level(true));
        let g = ClutchOutput::Gpio {
            value_path: "/x".into(),
            active_low: false,
        };
        assert!(g.level(true));
    }
}

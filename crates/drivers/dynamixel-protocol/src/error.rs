//! Why bytes are not a packet.

/// A packet that could not be decoded, with what was wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the packet says it has (wait for more).
    #[error("incomplete: {have} of {need} bytes")]
    Incomplete {
        /// Bytes there.
        have: usize,
        /// Bytes the packet needs.
        need: usize,
    },
    /// The bytes do not start with `FF FF FD 00`.
    #[error("no header: {0:02X?}")]
    Header(Vec<u8>),
    /// The length field is below the 3 bytes of instruction and CRC.
    #[error("length field {0} is below 3")]
    Length(u16),
    /// The CRC does not match.
    #[error("CRC {received:#06x} received, {computed:#06x} computed")]
    Crc {
        /// In the packet.
        received: u16,
        /// Over its bytes.
        computed: u16,
    },
    /// `FF FF FD` not followed by the stuffing byte `FD` inside the packet.
    #[error("unstuffed FF FF FD at byte {0} of the instruction field")]
    Stuffing(usize),
    /// The ID byte is reserved (0xFD, 0xFF).
    #[error("reserved ID {0:#04x}")]
    Id(u8),
    /// An instruction this codec does not know.
    #[error("unknown instruction {0:#04x}")]
    Instruction(u8),
    /// Parameters that do not fit the instruction.
    #[error("{instruction}: {reason}")]
    Parameters {
        /// The instruction's name.
        instruction: &'static str,
        /// What does not fit.
        reason: String,
    },
}

/// An ID out of range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("Dynamixel ID {0} is not 0–252 or the broadcast ID 254")]
pub struct IdError(pub u8);

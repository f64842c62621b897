//! ROBOTIS Dynamixel Protocol 2.0, the wire format of the wrist's servos: packets with their
//! byte stuffing and CRC-16 ([`crc`]), typed instructions and status packets ([`Packet`]), a
//! stream decoder that resynchronises after garbage ([`Decoder`]), and the X-series control
//! table with units ([`control_table`]). No serial port here: the plugin, the simulated servo and
//! the CLI put these bytes on one.
//!
//! ```
//! use pbt_dynamixel_protocol::{encode, decode, Instruction, Packet, Id};
//!
//! // Read the present position (address 132, 4 bytes) of servo 1.
//! let bytes = encode(&Packet::Instruction {
//!     id: Id::new(1)?,
//!     instruction: Instruction::Read { address: 132, length: 4 },
//! });
//! assert_eq!(bytes, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15]);
//! let (packet, used) = decode(&bytes)?;
//! assert_eq!(used, bytes.len());
//! assert!(matches!(packet, Packet::Instruction { instruction: Instruction::Read { address: 132, length: 4 }, .. }));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod control_table;
pub mod crc;
mod error;
mod packet;
pub mod sim;

pub use error::{DecodeError, IdError};
pub use packet::{
    decode, encode, encode_into, Decoder, ErrorKind, FactoryReset, Id, Instruction, Packet,
    StatusError, BROADCAST, HEADER,
};

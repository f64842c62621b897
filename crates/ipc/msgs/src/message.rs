//! The [`Message`] trait, the common [`Header`] and the layout table.

use core::fmt;

use iceoryx2::prelude::ZeroCopySend;

use crate::qos::Qos;

/// First field of every message: who-comes-when bookkeeping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend)]
#[type_name("pbt::Header.v1")]
#[repr(C)]
pub struct Header {
    /// Per publisher, counts from 1; a reader sees gaps and restarts in it. Set by `pbt-ipc`.
    pub sequence: u64,
    /// Monotonic clock (`CLOCK_MONOTONIC`, system-wide) `[ns]` when the value was produced;
    /// `pbt-ipc` sets the publish time unless told otherwise.
    pub stamp_ns: u64,
}

impl Header {
    /// The header at the start of a message's bytes ([`plain_bytes`]): sequence, then stamp,
    /// little-endian; `None` for fewer than 16 bytes.
    pub fn from_bytes(bytes: &[u8]) -> Option<Header> {
        let word = |at: usize| Some(u64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?));
        Some(Header {
            sequence: word(0)?,
            stamp_ns: word(8)?,
        })
    }
}

pub use pbt_model::monotonic_ns;

/// iceoryx2's own reading of `CLOCK_MONOTONIC` (tests compare it with [`monotonic_ns`]).
#[cfg(test)]
pub(crate) fn raw_monotonic_ns() -> u64 {
    use iceoryx2_bb_posix::clock::{ClockType, Time};
    match Time::now_with_clock(ClockType::Monotonic) {
        Ok(t) => t.seconds() * 1_000_000_000 + u64::from(t.nanoseconds()),
        Err(_) => 0,
    }
}

/// A type that crosses process boundaries: `#[repr(C)]`, fixed size, `Copy`, with a versioned
/// iceoryx2 type name and the QoS of its topic.
///
/// Implemented by every message of this crate. A test or a tool may implement it for its own
/// type (for instance an older version of a message) and use it with `pbt-ipc`'s generic API.
pub trait Message: ZeroCopySend + Copy + Default + fmt::Debug + Send + 'static {
    /// The iceoryx2 type name, e.g. `"pbt::ModuleState.v1"`; equal to the `#[type_name]` attribute.
    /// The version is the message's own: change its layout or meaning and bump it, so that an
    /// old process meeting a new one fails with "incompatible message version" instead of
    /// reading garbage.
    const TYPE_NAME: &'static str;
    /// The topic settings every service of this type is built with.
    const QOS: Qos;
    /// The common header.
    fn header(&self) -> &Header;
    /// The common header, writable.
    fn header_mut(&mut self) -> &mut Header;
    /// The value as JSON, arrays cut to the counts in use (for `pbt echo --json` and logs).
    fn to_json(&self) -> serde_json::Value;
    /// The top-level fields in declaration order, with offsets and sizes: the layout a reader
    /// of raw samples needs (the schemas of `pbt record`'s MCAP files). Empty for a type that
    /// does not describe itself.
    fn fields() -> &'static [FieldLayout] {
        &[]
    }
}

/// One field of a message as it lies in memory (little-endian, `#[repr(C)]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldLayout {
    /// The field's name.
    pub name: &'static str,
    /// Its Rust type as declared (`u64`, `[f64; MAX_JOINTS]`, `Header`).
    pub ty: &'static str,
    /// Byte offset from the start of the message.
    pub offset: usize,
    /// Size `[bytes]`.
    pub size: usize,
}

/// True when `T` is one of this crate's messages (in [`crate::LAYOUTS`] with its size) and its
/// fields cover it without padding: every byte is a field's, and every field is an integer, a
/// float or an array or struct of them, so any bit pattern is a valid value.
fn is_plain<T: Message>() -> bool {
    let Some(l) = crate::layout_of(T::TYPE_NAME) else {
        return false;
    };
    let mut end = 0;
    for f in T::fields() {
        if f.offset != end {
            return false;
        }
        end += f.size;
    }
    l.size == size_of::<T>() && end == l.size
}

/// The bytes of a message as they lie in shared memory (what `pbt record` stores); `None` for a
/// type that is not one of this crate's padding-free messages.
#[allow(unsafe_code)]
pub fn plain_bytes<T: Message>(value: &T) -> Option<&[u8]> {
    if !is_plain::<T>() {
        return None;
    }
    // SAFETY: `is_plain` checked that every byte of `T` belongs to a field (no padding, so no
    // uninitialised byte), and the slice borrows `value` for its lifetime.
    Some(unsafe { core::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) })
}

/// A message from bytes written by [`plain_bytes`] (what `pbt replay` sends); `None` for a
/// length other than the type's size or a type that is not one of this crate's messages.
#[allow(unsafe_code)]
pub fn from_plain_bytes<T: Message>(bytes: &[u8]) -> Option<T> {
    if !is_plain::<T>() || bytes.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: the length is the type's size; the fields are integers, floats and arrays of
    // them (`is_plain`: this crate's messages only), for which every bit pattern is valid;
    // `read_unaligned` needs no alignment of the source.
    Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// Splits a type name like `"pbt::ModuleState.v1"` into base name and version.
pub fn split_type_name(type_name: &str) -> Option<(&str, u32)> {
    let (base, version) = type_name.rsplit_once(".v")?;
    Some((base, version.parse().ok()?))
}

/// Size and alignment of one message, as fixed by the compile-time asserts of this crate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeLayout {
    /// iceoryx2 type name.
    pub type_name: &'static str,
    /// `size_of` `[bytes]`.
    pub size: usize,
    /// `align_of` `[bytes]`.
    pub align: usize,
}

/// Declares a message struct: `#[repr(C)]`, `Copy`, `ZeroCopySend` with its type name, and its
/// [`Message`] impl (the JSON view comes from an inherent `json_value` method).
macro_rules! message {
    (
        $(#[$meta:meta])*
        pub struct $name:ident = $type_name:tt, qos = $qos:expr;
        {
            $( $(#[$fmeta:meta])* pub $field:ident : $fty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, iceoryx2::prelude::ZeroCopySend)]
        #[type_name($type_name)]
        #[repr(C)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $fty ),*
        }

        impl $crate::Message for $name {
            const TYPE_NAME: &'static str = $type_name;
            const QOS: $crate::Qos = $qos;
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
            fn to_json(&self) -> serde_json::Value {
                self.json_value()
            }
            fn fields() -> &'static [$crate::FieldLayout] {
                const FIELDS: &[$crate::FieldLayout] = &[
                    $( $crate::FieldLayout {
                        name: stringify!($field),
                        ty: stringify!($fty),
                        offset: core::mem::offset_of!($name, $field),
                        size: core::mem::size_of::<$fty>(),
                    }, )*
                ];
                FIELDS
            }
        }
    };
}
pub(crate) use message;

/// JSON helpers shared by the message modules.
pub(crate) mod json {
    use serde_json::{json, Value};

    use crate::Header;

    pub fn header(h: &Header) -> Value {
        json!({ "sequence": h.sequence, "stamp_ns": h.stamp_ns })
    }

    pub fn f64s(v: &[f64]) -> Value {
        Value::Array(v.iter().map(|&x| num(x)).collect())
    }

    /// JSON has no NaN/inf: they become null.
    pub fn num(x: f64) -> Value {
        serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
    }
}

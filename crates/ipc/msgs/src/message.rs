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

//! The gripper on the tool flange: what it is told ([`GripperCommand`]) and what it does
//! ([`GripperState`]).

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header};

message! {
    /// Where the fingers should go, on `pbt/<arm>/gripper/command` (latest value).
    pub struct GripperCommand = "pbt::GripperCommand.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and send time.
        pub header: Header,
        /// Finger opening `[m]` (0 closes; wider than a held object releases it).
        pub width_m: f64,
    }
}

impl Default for GripperCommand {
    fn default() -> Self {
        Self {
            header: Header::default(),
            width_m: 0.0,
        }
    }
}

impl GripperCommand {
    fn json_value(&self) -> Value {
        json!({"header": json::header(&self.header), "width_m": json::num(self.width_m)})
    }
}

message! {
    /// The gripper as measured, on `pbt/<arm>/gripper/state` (latest value).
    pub struct GripperState = "pbt::GripperState.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and measurement time.
        pub header: Header,
        /// Finger opening `[m]`.
        pub width_m: f64,
        /// Where the fingers are going `[m]`.
        pub target_m: f64,
        /// Grip force `[N]`.
        pub force_n: f64,
        /// Mass of the held object `[kg]` (0 when empty).
        pub held_mass_kg: f64,
        /// Centre of the held object, or of the last one released `[m]`.
        pub object_position_m: [f64; 3],
        /// 1 while an object is held.
        pub holding: u8,
        /// Always zero.
        pub pad0: [u8; 7],
        /// The held (or last released) object's name in the scene.
        pub object: FixedStr<48>,
    }
}

impl Default for GripperState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            width_m: 0.0,
            target_m: 0.0,
            force_n: 0.0,
            held_mass_kg: 0.0,
            object_position_m: [0.0; 3],
            holding: 0,
            pad0: [0; 7],
            object: FixedStr::EMPTY,
        }
    }
}

impl GripperState {
    fn json_value(&self) -> Value {
        json!({"header": json::header(&self.header), "width_m": json::num(self.width_m), "target_m": json::num(self.target_m), "force_n": json::num(self.force_n), "held_mass_kg": json::num(self.held_mass_kg), "holding": self.holding, "object": self.object.as_str(), "object_position_m": json::f64s(&self.object_position_m)})
    }
}

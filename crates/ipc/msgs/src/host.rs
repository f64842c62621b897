//! The host arm (the UR5 under the PBT wrist): what its driver measures ([`HostState`]) and
//! what it is told ([`HostCommand`]).

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header, MAX_HOST_JOINTS};

message! {
    /// The host arm's joints as its driver measures them, on `pbt/<arm>/host/state` (latest
    /// value), published at the driver's rate.
    pub struct HostState = "pbt::HostState.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and measurement time.
        pub header: Header,
        /// Joints in use.
        pub n_joints: u8,
        /// 1 while the driver holds (no fresh command, or a fault).
        pub holding: u8,
        /// Always zero.
        pub pad0: [u8; 2],
        /// Fault bits (`pbt_model::fault`).
        pub fault_flags: u32,
        /// Joint angles `[rad]`.
        pub q: [f64; MAX_HOST_JOINTS],
        /// Joint velocities `[rad/s]`.
        pub qd: [f64; MAX_HOST_JOINTS],
        /// Joint torques `[N·m]`.
        pub torque_nm: [f64; MAX_HOST_JOINTS],
        /// Short text for the fault bits.
        pub fault_text: FixedStr<48>,
    }
}

impl Default for HostState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_joints: 0,
            holding: 0,
            pad0: [0; 2],
            fault_flags: 0,
            q: [0.0; MAX_HOST_JOINTS],
            qd: [0.0; MAX_HOST_JOINTS],
            torque_nm: [0.0; MAX_HOST_JOINTS],
            fault_text: FixedStr::EMPTY,
        }
    }
}

impl HostState {
    /// The joints in use.
    pub fn q(&self) -> &[f64] {
        &self.q[..usize::from(self.n_joints).min(MAX_HOST_JOINTS)]
    }

    /// Their velocities.
    pub fn qd(&self) -> &[f64] {
        &self.qd[..usize::from(self.n_joints).min(MAX_HOST_JOINTS)]
    }

    fn json_value(&self) -> Value {
        let n = usize::from(self.n_joints).min(MAX_HOST_JOINTS);
        json!({"header": json::header(&self.header), "holding": self.holding, "fault_flags": self.fault_flags, "q": json::f64s(self.q()), "qd": json::f64s(self.qd()), "torque_nm": json::f64s(&self.torque_nm[..n]), "fault_text": self.fault_text.as_str()})
    }
}

message! {
    /// Joint setpoints for the host arm on `pbt/<arm>/host/command` (latest value: a newer
    /// setpoint replaces an older one).
    pub struct HostCommand = "pbt::HostCommand.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and send time.
        pub header: Header,
        /// Joints in use.
        pub n_joints: u8,
        /// Always zero.
        pub pad0: [u8; 7],
        /// Monotonic time `[ns]` after which the command must not be applied; 0 = none.
        pub deadline_ns: u64,
        /// Position setpoints `[rad]`.
        pub q: [f64; MAX_HOST_JOINTS],
        /// Velocity feed-forward `[rad/s]`.
        pub qd: [f64; MAX_HOST_JOINTS],
    }
}

impl Default for HostCommand {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_joints: 0,
            pad0: [0; 7],
            deadline_ns: 0,
            q: [0.0; MAX_HOST_JOINTS],
            qd: [0.0; MAX_HOST_JOINTS],
        }
    }
}

impl HostCommand {
    /// True when a deadline is set and `now_ns` is past it.
    pub fn is_expired(&self, now_ns: u64) -> bool {
        self.deadline_ns != 0 && now_ns > self.deadline_ns
    }

    fn json_value(&self) -> Value {
        let n = usize::from(self.n_joints).min(MAX_HOST_JOINTS);
        json!({"header": json::header(&self.header), "deadline_ns": self.deadline_ns, "q": json::f64s(&self.q[..n]), "qd": json::f64s(&self.qd[..n])})
    }
}

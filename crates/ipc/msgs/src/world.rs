//! The world process's message (`pbt-sim-world`): the world as a whole after each step, for
//! the logger, `pbt echo` and tests. (The sim plugins talk to the world over its own link,
//! `pbt-world-link`.)

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header, MAX_JOINTS};

/// Contacts at most in a [`WorldState`].
pub const MAX_CONTACTS: usize = 4;

/// One contact of a [`WorldState`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pbt::ContactReport.v1")]
#[repr(C)]
pub struct ContactReport {
    /// How far the capsules overlap `[m]`.
    pub depth_m: f64,
    /// The pair, e.g. `unit 2 upper link ↔ front wall`.
    pub pair: FixedStr<56>,
}

message! {
    /// The world as a whole after a step, on `pbt/<arm>/world/state` (latest value): the true
    /// joint state, the modes, the contacts.
    pub struct WorldState = "pbt::WorldState.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and the wall time of the step.
        pub header: Header,
        /// World step count.
        pub step: u64,
        /// Simulated time `[ns]`.
        pub sim_time_ns: u64,
        /// Joints in use.
        pub n_joints: u8,
        /// Mode bits of the arm (`ModeString::to_bits`: 1 = bending).
        pub modes: u8,
        /// Units.
        pub n_units: u8,
        /// Contacts in use.
        pub n_contacts: u8,
        /// 1 once a contact stopped the arm.
        pub stopped: u8,
        /// 1 when the world steps only once every driver has written ([`WorldState::step`]
        /// then counts driver cycles).
        pub lockstep: u8,
        /// Always zero.
        pub pad0: [u8; 2],
        /// True joint positions `q = [q_host…, φ₁, θ₁, …]`.
        pub q: [f64; MAX_JOINTS],
        /// True joint velocities.
        pub qd: [f64; MAX_JOINTS],
        /// Contacts found at the end of the step.
        pub contacts: [ContactReport; MAX_CONTACTS],
    }
}

impl Default for WorldState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            step: 0,
            sim_time_ns: 0,
            n_joints: 0,
            modes: 0,
            n_units: 0,
            n_contacts: 0,
            stopped: 0,
            lockstep: 0,
            pad0: [0; 2],
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            contacts: [ContactReport::default(); MAX_CONTACTS],
        }
    }
}

impl WorldState {
    /// The joints in use.
    pub fn q(&self) -> &[f64] {
        &self.q[..usize::from(self.n_joints).min(MAX_JOINTS)]
    }

    /// Their velocities.
    pub fn qd(&self) -> &[f64] {
        &self.qd[..usize::from(self.n_joints).min(MAX_JOINTS)]
    }

    /// The contacts in use.
    pub fn contacts(&self) -> &[ContactReport] {
        &self.contacts[..usize::from(self.n_contacts).min(MAX_CONTACTS)]
    }

    fn json_value(&self) -> Value {
        let c: Vec<Value> = self
            .contacts()
            .iter()
            .map(|c| json!({"pair": c.pair.as_str(), "depth_m": json::num(c.depth_m)}))
            .collect();
        json!({"header": json::header(&self.header), "step": self.step, "sim_time_ns": self.sim_time_ns, "modes": self.modes, "n_units": self.n_units, "stopped": self.stopped, "lockstep": self.lockstep, "q": json::f64s(self.q()), "qd": json::f64s(self.qd()), "contacts": c})
    }
}

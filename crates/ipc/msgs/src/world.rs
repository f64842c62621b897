//! The world process's message (`pbt-sim-world`): the world as a whole after each step, for
//! the logger, `pbt echo` and tests. (The sim plugins talk to the world over its own link,
//! `pbt-world-link`.)

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header, MAX_JOINTS};

/// Contacts at most in a [`WorldState`].
pub const MAX_CONTACTS: usize = 4;

/// Movable objects at most in a [`WorldState`].
pub const MAX_OBJECTS: usize = 8;

/// One contact of a [`WorldState`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pbt::ContactReport.v2")]
#[repr(C)]
pub struct ContactReport {
    /// How far the capsules overlap `[m]`.
    pub depth_m: f64,
    /// The point of the arm's piece deepest in the other side, world frame `[m]`.
    pub point_m: [f64; 3],
    /// The pair, e.g. `unit 2 upper link ↔ front wall`.
    pub pair: FixedStr<56>,
}

/// Where one of the scene's movable objects is after a step.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("pbt::ObjectPose.v1")]
#[repr(C)]
pub struct ObjectPose {
    /// Centre of its bounding box, world frame `[m]`.
    pub center_m: [f64; 3],
    /// How far it has moved from where the scene placed it `[m]` (objects only translate).
    pub offset_m: [f64; 3],
    /// Half the height of its bounding box `[m]`: its bottom is at `center_m[2] - half_height_m`.
    pub half_height_m: f64,
    /// 1 while the gripper holds it.
    pub held: u8,
    /// Always zero.
    pub pad0: [u8; 7],
    /// Its name in the scene.
    pub name: FixedStr<32>,
}

impl ObjectPose {
    /// Height of its bottom `[m]`.
    pub fn bottom_z(&self) -> f64 {
        self.center_m[2] - self.half_height_m
    }
}

message! {
    /// The world as a whole after a step, on `pbt/<arm>/world/state` (latest value): the true
    /// joint state, the modes, the contacts, where the movable objects are.
    pub struct WorldState = "pbt::WorldState.v2", qos = qos::LATEST_VALUE;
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
        /// Movable objects in use.
        pub n_objects: u8,
        /// Always zero.
        pub pad0: u8,
        /// True joint positions `q = [q_host…, φ₁, θ₁, …]`.
        pub q: [f64; MAX_JOINTS],
        /// True joint velocities.
        pub qd: [f64; MAX_JOINTS],
        /// Contacts found at the end of the step.
        pub contacts: [ContactReport; MAX_CONTACTS],
        /// The scene's movable objects, in the scene's order.
        pub objects: [ObjectPose; MAX_OBJECTS],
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
            n_objects: 0,
            pad0: 0,
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            contacts: [ContactReport::default(); MAX_CONTACTS],
            objects: [ObjectPose::default(); MAX_OBJECTS],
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

    /// The movable objects in use.
    pub fn objects(&self) -> &[ObjectPose] {
        &self.objects[..usize::from(self.n_objects).min(MAX_OBJECTS)]
    }

    /// The movable object named `name`.
    pub fn object(&self, name: &str) -> Option<&ObjectPose> {
        self.objects().iter().find(|o| o.name.as_str() == name)
    }

    fn json_value(&self) -> Value {
        let c: Vec<Value> = self
            .contacts()
            .iter()
            .map(|c| json!({"pair": c.pair.as_str(), "depth_m": json::num(c.depth_m), "point_m": json::f64s(&c.point_m)}))
            .collect();
        let o: Vec<Value> = self
            .objects()
            .iter()
            .map(|o| json!({"name": o.name.as_str(), "center_m": json::f64s(&o.center_m), "offset_m": json::f64s(&o.offset_m), "half_height_m": json::num(o.half_height_m), "held": o.held}))
            .collect();
        json!({"header": json::header(&self.header), "step": self.step, "sim_time_ns": self.sim_time_ns, "modes": self.modes, "n_units": self.n_units, "stopped": self.stopped, "lockstep": self.lockstep, "q": json::f64s(self.q()), "qd": json::f64s(self.qd()), "contacts": c, "objects": o})
    }
}

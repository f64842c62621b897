//! Whole-arm messages: [`ArmKinematics`] and [`DynamicsOutput`].

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, Header, FRAMES_PER_UNIT, MAX_FRAMES, MAX_JOINTS, MAX_MOTORS, MAX_UNITS};

/// A rigid transform as position and unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pbt::Pose.v1")]
#[repr(C)]
pub struct Pose {
    /// Origin in the world frame `[m]`.
    pub position_m: [f64; 3],
    /// Orientation as a unit quaternion `(x, y, z, w)`.
    pub orientation_xyzw: [f64; 4],
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Self = Self {
        position_m: [0.0; 3],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };

    fn json_value(&self) -> Value {
        json!({
            "position_m": json::f64s(&self.position_m),
            "orientation_xyzw": json::f64s(&self.orientation_xyzw),
        })
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// The named frames of a unit, in their order in [`ArmKinematics::frames`]
/// (`shared/CONVENTIONS.md`, "Named frames per unit").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UnitFrame {
    /// Before Rz(φ).
    UnitBase = 0,
    /// S1, on top of the base motor.
    MotorTop = 1,
    /// B: the bending joint S2 (y = bending axis); P: the rhombus centre.
    Mid = 2,
    /// S3, the end of the unit.
    UnitEnd = 3,
}

impl UnitFrame {
    /// All frames of a unit in wire order.
    pub const ALL: [UnitFrame; FRAMES_PER_UNIT] = [
        UnitFrame::UnitBase,
        UnitFrame::MotorTop,
        UnitFrame::Mid,
        UnitFrame::UnitEnd,
    ];

    /// The frame's name as in the conventions (`unit_base`, `motor_top`, `mid`, `unit_end`).
    pub fn name(self) -> &'static str {
        match self {
            UnitFrame::UnitBase => "unit_base",
            UnitFrame::MotorTop => "motor_top",
            UnitFrame::Mid => "mid",
            UnitFrame::UnitEnd => "unit_end",
        }
    }
}

/// Index into [`ArmKinematics::frames`] of `frame` of unit `unit` (0-based).
pub const fn frame_index(unit: usize, frame: UnitFrame) -> usize {
    unit * FRAMES_PER_UNIT + frame as usize
}

message! {
    /// Forward kinematics of the whole arm at one instant, on `pbt/<arm>/kinematics`
    /// (latest value).
    pub struct ArmKinematics = "pbt::ArmKinematics.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and the time of the newest module state used.
        pub header: Header,
        /// PBT units in use.
        pub n_units: u8,
        /// Joints in use (columns of the Jacobian): host arm joints + 2 per unit.
        pub n_joints: u8,
        /// Mode string as bits, bit i set when unit i+1 bends (`ModeString::to_bits`).
        pub modes: u8,
        /// 1 when the values are valid, 0 when the computation failed.
        pub valid: u8,
        /// Always zero.
        pub pad0: [u8; 4],
        /// `header.sequence` of each module state used, unit 1 first.
        pub source_state_seq: [u64; MAX_UNITS],
        /// Joint vector `[q_host…, φ₁, θ₁, φ₂, θ₂, …]` `[rad]`.
        pub q: [f64; MAX_JOINTS],
        /// World poses of every unit's named frames, [`frame_index`] order.
        pub frames: [Pose; MAX_FRAMES],
        /// End-effector pose (tool offset included).
        pub ee: Pose,
        /// Translational Jacobian `∂p_ee/∂q`, row-major 3 × `n_joints` `[m/rad]`.
        pub jacobian: [[f64; MAX_JOINTS]; 3],
        /// Yoshikawa translational manipulability `sqrt(det(J Jᵀ))`.
        pub manipulability: f64,
    }
}

impl Default for ArmKinematics {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_units: 0,
            n_joints: 0,
            modes: 0,
            valid: 0,
            pad0: [0; 4],
            source_state_seq: [0; MAX_UNITS],
            q: [0.0; MAX_JOINTS],
            frames: [Pose::IDENTITY; MAX_FRAMES],
            ee: Pose::IDENTITY,
            jacobian: [[0.0; MAX_JOINTS]; 3],
            manipulability: 0.0,
        }
    }
}

impl ArmKinematics {
    fn json_value(&self) -> Value {
        let units = usize::from(self.n_units).min(MAX_UNITS);
        let joints = usize::from(self.n_joints).min(MAX_JOINTS);
        let frames: Vec<Value> = (0..units)
            .map(|u| {
                let mut o = serde_json::Map::new();
                for f in UnitFrame::ALL {
                    o.insert(f.name().into(), self.frames[frame_index(u, f)].json_value());
                }
                Value::Object(o)
            })
            .collect();
        json!({
            "header": json::header(&self.header),
            "n_units": self.n_units,
            "n_joints": self.n_joints,
            "modes": self.modes,
            "valid": self.valid != 0,
            "source_state_seq": &self.source_state_seq[..units],
            "q": json::f64s(&self.q[..joints]),
            "frames": frames,
            "ee": self.ee.json_value(),
            "jacobian": self.jacobian.iter().map(|r| json::f64s(&r[..joints])).collect::<Vec<_>>(),
            "manipulability": json::num(self.manipulability),
        })
    }
}

message! {
    /// Inverse dynamics of the arm at one instant, on `pbt/<arm>/dynamics` (latest value).
    /// v2: computed from the module states directly (v1 waited for the kinematics process's
    /// output, one hop more); `woke_ns`/`computed_ns` replace v1's kinematics sequence.
    pub struct DynamicsOutput = "pbt::DynamicsOutput.v2", qos = qos::LATEST_VALUE;
    {
        /// Sequence and the measurement time of the newest module state used.
        pub header: Header,
        /// PBT units in use.
        pub n_units: u8,
        /// Joints in use.
        pub n_joints: u8,
        /// Mode string as bits.
        pub modes: u8,
        /// Unit (0-based) of the smallest margin.
        pub min_margin_unit: u8,
        /// Motor (0-based, within the unit) of the smallest margin.
        pub min_margin_motor: u8,
        /// Always zero.
        pub pad0: [u8; 3],
        /// When the dynamics process took the newest module state used (`CLOCK_MONOTONIC`)
        /// `[ns]`: `woke_ns − header.stamp_ns` is the hop from the driver to the process.
        pub woke_ns: u64,
        /// When the output was computed, just before it was published `[ns]`:
        /// `computed_ns − woke_ns` is the process's own time.
        pub computed_ns: u64,
        /// `header.sequence` of each module state used, unit 1 first.
        pub source_state_seq: [u64; MAX_UNITS],
        /// Joint torques (forces for a prismatic θ are expressed as torque on θ) `[N·m]`.
        pub joint_torque_nm: [f64; MAX_JOINTS],
        /// Torque at each motor of each unit `[N·m]`, motor order as in `ModuleState`.
        pub motor_torque_nm: [[f64; MAX_MOTORS]; MAX_UNITS],
        /// `1 − |τ| / τ_peak` per motor: 1 = idle, 0 = at the peak torque, < 0 = beyond it.
        pub motor_margin: [[f64; MAX_MOTORS]; MAX_UNITS],
        /// The smallest of the margins in use.
        pub min_margin: f64,
    }
}

impl Default for DynamicsOutput {
    fn default() -> Self {
        Self {
            header: Header::default(),
            n_units: 0,
            n_joints: 0,
            modes: 0,
            min_margin_unit: 0,
            min_margin_motor: 0,
            pad0: [0; 3],
            woke_ns: 0,
            computed_ns: 0,
            source_state_seq: [0; MAX_UNITS],
            joint_torque_nm: [0.0; MAX_JOINTS],
            motor_torque_nm: [[0.0; MAX_MOTORS]; MAX_UNITS],
            motor_margin: [[1.0; MAX_MOTORS]; MAX_UNITS],
            min_margin: 1.0,
        }
    }
}

impl DynamicsOutput {
    fn json_value(&self) -> Value {
        let units = usize::from(self.n_units).min(MAX_UNITS);
        let joints = usize::from(self.n_joints).min(MAX_JOINTS);
        json!({
            "header": json::header(&self.header),
            "n_units": self.n_units,
            "n_joints": self.n_joints,
            "modes": self.modes,
            "woke_ns": self.woke_ns,
            "computed_ns": self.computed_ns,
            "source_state_seq": &self.source_state_seq[..units],
            "joint_torque_nm": json::f64s(&self.joint_torque_nm[..joints]),
            "motor_torque_nm": self.motor_torque_nm[..units].iter().map(|m| json::f64s(m)).collect::<Vec<_>>(),
            "motor_margin": self.motor_margin[..units].iter().map(|m| json::f64s(m)).collect::<Vec<_>>(),
            "min_margin": json::num(self.min_margin),
            "min_margin_unit": self.min_margin_unit,
            "min_margin_motor": self.min_margin_motor,
        })
    }
}

//! Every message that crosses a process boundary in pbt, the service names and their QoS.
//!
//! Messages are `#[repr(C)]`, fixed-size, `Copy` and [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend)
//! with an explicit, versioned iceoryx2 type name (`"pbt::ModuleState.v1"`, `"pbt::Heartbeat.v3"`;
//! each message has its own version, bumped when its layout or meaning changes): an old process
//! meeting a new one fails with "incompatible message version" (see `pbt-ipc`) instead of reading
//! garbage. Every message starts with a [`Header`] (sequence number, monotonic time stamp) and
//! implements [`Message`], which also fixes the [`Qos`] of its topic.
//!
//! - Per module: [`ModuleState`], [`ModuleCommand`].
//! - Per arm: [`ArmKinematics`], [`DynamicsOutput`], [`TrajectorySegment`].
//! - Planner request-response: [`PlannerRequest`] → [`PlannerReply`].
//! - Health: [`Heartbeat`], [`Event`].
//! - The host arm: [`HostState`], [`HostCommand`]; the gripper: [`GripperCommand`],
//!   [`GripperState`].
//! - The simulated world: [`WorldState`]; lockstep runs: [`LockstepTurn`], [`LockstepDone`].
//! - Names: [`Namespace`] builds every service name, [`Topic`] / [`RpcTopic`] bind a name to its
//!   types.
//!
//! Capacity: [`MAX_UNITS`] units, [`MAX_MOTORS`] motors per module (a large unit has 5: base,
//! two linear, two bending), [`MAX_JOINTS`] joints (6 host-arm joints + 2 per unit).
//!
//! ```
//! use pbt_msgs::{split_type_name, Message, ModuleState, Namespace};
//! let ns = Namespace::new("demo")?;
//! let topic = ns.module_state(2)?;
//! assert_eq!(topic.name(), "pbt/demo/module/2/state");
//! assert_eq!(split_type_name(ModuleState::TYPE_NAME), Some(("pbt::ModuleState", 1)));
//! let s = ModuleState { module: 2, theta_rad: 0.4, ..Default::default() };
//! assert_eq!(s.to_json()["theta_rad"], 0.4);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Layouts are fixed by compile-time asserts (see [`LAYOUTS`]); the Python mirror is
//! `crates/ipc/ipc/python/subscribe_state.py`.
#![deny(missing_docs)]

mod arm;
mod driver;
mod gripper;
mod health;
mod host;
mod lockstep;
mod message;
mod module;
mod names;
mod plan;
pub mod qos;
mod text;
mod world;

pub use arm::{frame_index, ArmKinematics, DynamicsOutput, Pose, UnitFrame};
pub use driver::{
    DriverReply, DriverRequest, DRIVER_RPC, REQUEST_RELEASE, REQUEST_RESET, REQUEST_STATUS,
    REQUEST_SWAP,
};
pub use gripper::{GripperCommand, GripperState};
pub use health::{
    jitter_bucket, Event, EventKind, Heartbeat, NodeRunState, RtPolicy, CODE_GRIPPER,
    CODE_TRAJECTORY_DONE, CODE_TRAJECTORY_FAILED, CODE_TRAJECTORY_STARTED, JITTER_BUCKETS,
    JITTER_BUCKET_EDGES_NS, SEVERITY_CRITICAL, SEVERITY_INFO, SEVERITY_WARNING,
};
pub use host::{HostCommand, HostState};
pub use lockstep::{
    LockstepDone, LockstepReport, LockstepTurn, LAST_STAGE, STAGE_DRIVERS, STAGE_DYNAMICS,
    STAGE_KINEMATICS, STAGE_PLANNER, STAGE_RECORDER, STAGE_TASKS, STAGE_WORLD,
};
pub use message::{
    from_plain_bytes, monotonic_ns, plain_bytes, split_type_name, FieldLayout, Header, Message,
    TypeLayout,
};
pub use module::{
    fault, mode_code, mode_from_code, Clutch, Control, ModuleCommand, ModuleState, MotorState,
    MODE_BENDING, MODE_PRISMATIC, MODE_REQUEST_BENDING, MODE_REQUEST_KEEP, MODE_REQUEST_PRISMATIC,
};
pub use names::{NameError, Namespace, RpcTopic, Topic};
pub use plan::{
    PlannerReply, PlannerRequest, ReplyStatus, RequestKind, TrajectorySegment, SEGMENT_QUINTIC,
};
pub use qos::{Delivery, Qos, RpcQos};
pub use text::FixedStr;
pub use world::{ContactReport, ObjectPose, WorldState, MAX_CONTACTS, MAX_OBJECTS};

/// Most PBT units per arm (from `pbt-model`).
pub const MAX_UNITS: usize = pbt_model::MAX_UNITS;
pub use pbt_model::MAX_MOTORS;
/// Joints of a host arm (a UR5) in front of the PBT units.
pub const MAX_HOST_JOINTS: usize = 6;
/// Most joints: host arm + φ and θ per unit.
pub const MAX_JOINTS: usize = MAX_HOST_JOINTS + 2 * MAX_UNITS;
/// Named frames per unit (`unit_base`, `motor_top`, `mid`, `unit_end`).
pub const FRAMES_PER_UNIT: usize = 4;
/// Frames in [`ArmKinematics::frames`].
pub const MAX_FRAMES: usize = FRAMES_PER_UNIT * MAX_UNITS;
/// Most segments inline in a [`PlannerReply`].
pub const MAX_SEGMENTS: usize = 32;

macro_rules! layouts {
    ($($t:ty => $size:expr, $align:expr;)*) => {
        // Compile-time layout check: a change here is a wire change, bump the type's version.
        $(
            const _: () = assert!(core::mem::size_of::<$t>() == $size);
            const _: () = assert!(core::mem::align_of::<$t>() == $align);
        )*
        /// Type name, size and alignment of every message, as asserted at compile time.
        pub const LAYOUTS: &[TypeLayout] = &[
            $( TypeLayout { type_name: <$t as Message>::TYPE_NAME, size: $size, align: $align }, )*
        ];
    };
}

layouts! {
    ModuleState => 304, 8;
    ModuleCommand => 80, 8;
    ArmKinematics => 2648, 8;
    DynamicsOutput => 1056, 8;
    TrajectorySegment => 1112, 8;
    PlannerRequest => 456, 8;
    PlannerReply => 35792, 8;
    Heartbeat => 328, 8;
    Event => 152, 8;
    WorldState => 1512, 8;
    HostState => 216, 8;
    HostCommand => 128, 8;
    GripperCommand => 24, 8;
    GripperState => 128, 8;
    LockstepTurn => 40, 8;
    LockstepDone => 80, 8;
}

/// The layout entry for a type name, `None` for a type this build does not know.
pub fn layout_of(type_name: &str) -> Option<&'static TypeLayout> {
    LAYOUTS.iter().find(|l| l.type_name == type_name)
}

/// Something done with a message type chosen at run time by its name (see [`visit_type`]).
pub trait TypeVisitor {
    /// What the visit gives.
    type Output;
    /// Called with the type named.
    fn visit<T: Message>(self) -> Self::Output;
}

/// Calls `visitor.visit::<T>()` for the message type named `type_name` (any type of
/// [`LAYOUTS`]); `None` for another name.
/// Tools that handle any topic (`pbt echo`, `pbt record`, `pbt replay`) start here.
pub fn visit_type<V: TypeVisitor>(type_name: &str, visitor: V) -> Option<V::Output> {
    macro_rules! known {
        ($($t:ty),*) => {
            $( if type_name == <$t as Message>::TYPE_NAME { return Some(visitor.visit::<$t>()); } )*
        };
    }
    known!(
        ModuleState,
        ModuleCommand,
        ArmKinematics,
        DynamicsOutput,
        TrajectorySegment,
        Heartbeat,
        Event,
        PlannerRequest,
        PlannerReply,
        WorldState,
        HostState,
        HostCommand,
        GripperCommand,
        GripperState,
        LockstepTurn,
        LockstepDone
    );
    None
}

/// Checks at run time what the compile-time asserts already guarantee, plus the naming rule
/// (`pbt::<Name>.v<N>`, N ≥ 1, one entry per name); for tools and tests.
pub fn check_layouts() -> Result<(), String> {
    for (i, l) in LAYOUTS.iter().enumerate() {
        match split_type_name(l.type_name) {
            Some((base, v)) if base.starts_with("pbt::") && v >= 1 => {
                if LAYOUTS[..i]
                    .iter()
                    .any(|o| split_type_name(o.type_name).is_some_and(|(b, _)| b == base))
                {
                    return Err(format!("{base} is listed twice"));
                }
            }
            _ => {
                return Err(format!(
                    "type name {:?} does not follow pbt::<Name>.v<N>",
                    l.type_name
                ))
            }
        }
        if l.size % l.align != 0 {
            return Err(format!(
                "{}: size {} not a multiple of {}",
                l.type_name, l.size, l.align
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[allow(unsafe_code)]
    fn iox_name<T: ZeroCopySend>() -> &'static str {
        // SAFETY: reading the type name has no preconditions; the trait marks it unsafe only
        // because *implementing* it promises a layout.
        unsafe { <T as ZeroCopySend>::type_name() }
    }

    #[test]
    fn type_names_match_the_iceoryx2_attribute() {
        assert_eq!(iox_name::<ModuleState>(), ModuleState::TYPE_NAME);
        assert_eq!(iox_name::<ModuleCommand>(), ModuleCommand::TYPE_NAME);
        assert_eq!(iox_name::<ArmKinematics>(), ArmKinematics::TYPE_NAME);
        assert_eq!(iox_name::<DynamicsOutput>(), DynamicsOutput::TYPE_NAME);
        assert_eq!(
            iox_name::<TrajectorySegment>(),
            TrajectorySegment::TYPE_NAME
        );
        assert_eq!(iox_name::<PlannerRequest>(), PlannerRequest::TYPE_NAME);
        assert_eq!(iox_name::<PlannerReply>(), PlannerReply::TYPE_NAME);
        assert_eq!(iox_name::<Heartbeat>(), Heartbeat::TYPE_NAME);
        assert_eq!(iox_name::<Event>(), Event::TYPE_NAME);
    }

    struct Fields;
    impl TypeVisitor for Fields {
        type Output = (&'static [FieldLayout], usize, usize);
        fn visit<T: Message>(self) -> Self::Output {
            (T::fields(), size_of::<T>(), align_of::<T>())
        }
    }

    #[test]
    fn every_message_describes_its_fields_without_gaps_beyond_alignment() {
        for l in LAYOUTS {
            let (fields, size, align) = visit_type(l.type_name, Fields).unwrap();
            assert_eq!((size, align), (l.size, l.align), "{}", l.type_name);
            assert_eq!(fields[0].name, "header", "{}", l.type_name);
            assert_eq!((fields[0].offset, fields[0].size), (0, 16));
            let mut end = 0;
            for f in fields {
                assert_eq!(f.offset, end, "{}: padding before {}", l.type_name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, size, "{}: padding at the end", l.type_name);
        }
        let s = ModuleState {
            module: 2,
            theta_rad: -0.0,
            phi_rad: f64::NAN,
            ..Default::default()
        };
        let bytes = plain_bytes(&s).unwrap();
        assert_eq!(bytes.len(), 304);
        let back: ModuleState = from_plain_bytes(bytes).unwrap();
        assert_eq!(
            plain_bytes(&back).unwrap(),
            bytes,
            "bit for bit, NaN and -0.0 included"
        );
        assert!(from_plain_bytes::<ModuleState>(&bytes[1..]).is_none());
        let f = ModuleState::fields();
        let theta = f.iter().find(|f| f.name == "theta_rad").unwrap();
        assert_eq!((theta.ty, theta.size), ("f64", 8));
        assert_eq!(visit_type("pbt::Nothing.v1", Fields), None);
    }

    /// Size of `T` minus what its fields cover: its padding.
    macro_rules! padding {
        ($t:ty { $($f:ident),* }) => {
            size_of::<$t>() - (0usize $( + size_of_val(&<$t>::default().$f) )*)
        };
    }

    #[test]
    fn the_structs_inside_messages_have_no_padding_either() {
        // `plain_bytes` reads every byte of a message: the nested structs must have none
        // uninitialised.
        assert_eq!(padding!(Header { sequence, stamp_ns }), 0);
        assert_eq!(
            padding!(Pose {
                position_m,
                orientation_xyzw
            }),
            0
        );
        assert_eq!(
            padding!(MotorState {
                position_rad,
                velocity_rad_s,
                current_a,
                temperature_c,
                fault_flags,
                pad0
            }),
            0
        );
        assert_eq!(
            padding!(ContactReport {
                depth_m,
                point_m,
                pair
            }),
            0
        );
        assert_eq!(
            padding!(ObjectPose {
                center_m,
                offset_m,
                half_height_m,
                held,
                pad0,
                name
            }),
            0
        );
        assert_eq!(size_of::<FixedStr<56>>(), 56);
        // And no message holds another struct than these (or a message, checked above).
        let known = [
            "Header",
            "Pose",
            "MotorState",
            "ContactReport",
            "ObjectPose",
            "FixedStr",
            "TrajectorySegment",
        ];
        for l in LAYOUTS {
            let (fields, _, _) = visit_type(l.type_name, Fields).unwrap();
            for f in fields {
                let named: Vec<&str> = f
                    .ty
                    .split(|c: char| !c.is_alphanumeric() && c != '_')
                    .filter(|w| w.chars().next().is_some_and(char::is_uppercase))
                    .filter(|w| {
                        !w.starts_with("MAX_") && !w.chars().all(|c| c.is_uppercase() || c == '_')
                    })
                    .collect();
                for n in named {
                    assert!(
                        known.contains(&n),
                        "{}: field {} of type {}",
                        l.type_name,
                        f.name,
                        f.ty
                    );
                }
            }
        }
    }

    #[test]
    fn layouts_and_names_are_consistent() {
        check_layouts().unwrap();
        assert_eq!(layout_of("pbt::ModuleState.v1").map(|l| l.size), Some(304));
        assert_eq!(layout_of("pbt::Heartbeat.v3").map(|l| l.size), Some(328));
        assert_eq!(layout_of("pbt::Heartbeat.v1"), None);
        assert_eq!(split_type_name("pbt::Event.v12"), Some(("pbt::Event", 12)));
        assert_eq!(split_type_name("Event"), None);
    }

    #[test]
    fn json_cuts_arrays_to_counts() {
        let mut s = ModuleState {
            n_motors: 5,
            mode: MODE_BENDING,
            ..Default::default()
        };
        s.motors[4].temperature_c = 41.5;
        let j = s.to_json();
        assert_eq!(j["motors"].as_array().map(Vec::len), Some(5));
        assert_eq!(j["motors"][4]["temperature_c"], 41.5);
        assert_eq!(j["mode"], "B");
        let k = ArmKinematics {
            n_units: 2,
            n_joints: 4,
            ..Default::default()
        };
        let j = k.to_json();
        assert_eq!(j["frames"].as_array().map(Vec::len), Some(2));
        assert_eq!(j["jacobian"][2].as_array().map(Vec::len), Some(4));
        assert!(j["frames"][1]["unit_end"]["position_m"].is_array());
    }

    #[test]
    fn monotonic_clock_moves_forward_and_matches_the_raw_clock() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
        let raw = message::raw_monotonic_ns();
        let ours = monotonic_ns();
        // Same clock as iceoryx2's: ours is read after raw, never before it (no upper bound).
        assert!(ours + 1_000 >= raw, "ours {ours} raw {raw}");
    }
}

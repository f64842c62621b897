//! Lockstep runs (`pbt launch --lockstep`): the world process hands out turns
//! ([`LockstepTurn`]) and every process in the loop answers when its turn is over
//! ([`LockstepDone`]). One tick is one world step; within it the stages run one after another,
//! so each process reads exactly what the stages before it published, and a run is the same bit
//! for bit however loaded the machine is.

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::message::{json, message};
use crate::{qos, FixedStr, Header};

/// The world's own stage: it steps the physics and sends the motors' measurements.
pub const STAGE_WORLD: u8 = 0;
/// Driver hosts (and the host arm's driver): feedback in, setpoints to the world.
pub const STAGE_DRIVERS: u8 = 1;
/// The kinematics process, and beside it the dynamics process woken by the module states (the
/// default): neither reads what the other publishes.
pub const STAGE_KINEMATICS: u8 = 2;
/// The dynamics process when it reads the kinematics of the same tick (`--trigger kinematics`).
pub const STAGE_DYNAMICS: u8 = 3;
/// The task runner of `pbt launch` (plan requests, gripper commands, step checks).
pub const STAGE_TASKS: u8 = 4;
/// The planner and executor (answers the task runner's requests of the same tick, streams the
/// setpoints the drivers take at the next tick).
pub const STAGE_PLANNER: u8 = 5;
/// The IPC recorder (`pbt record --lockstep`): it takes everything the tick published, so a
/// lockstep recording holds every sample, stamped with its tick.
pub const STAGE_RECORDER: u8 = 6;
/// The last stage.
pub const LAST_STAGE: u8 = STAGE_RECORDER;

/// What a [`LockstepDone`] says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum LockstepReport {
    /// A participant is ready for its first turn (or back after a restart).
    Join = 0,
    /// Its turn at ([`LockstepDone::tick`], [`LockstepDone::stage`]) is over.
    Done = 1,
    /// It leaves the run (it is shutting down): the world stops waiting for it.
    Leave = 2,
}

message! {
    /// Whose turn it is, on `pbt/<arm>/lockstep/turn/<stage>` (latest value; only the world
    /// publishes).
    #[derive(Default)]
    pub struct LockstepTurn = "pbt::LockstepTurn.v1", qos = qos::LATEST_VALUE;
    {
        /// Sequence and the world's simulated time.
        pub header: Header,
        /// World step (1 for the first).
        pub tick: u64,
        /// Simulated time of the tick `[ns]`: every participant's clock during its turn.
        pub sim_time_ns: u64,
        /// The stage whose turn it is (`STAGE_*`).
        pub stage: u8,
        /// Always zero.
        pub pad0: [u8; 7],
    }
}

impl LockstepTurn {
    fn json_value(&self) -> Value {
        json!({"header": json::header(&self.header), "tick": self.tick, "sim_time_ns": self.sim_time_ns, "stage": self.stage})
    }
}

message! {
    /// A participant's report, on `pbt/<arm>/lockstep/done` (lossless; every participant
    /// publishes, the world reads).
    pub struct LockstepDone = "pbt::LockstepDone.v1", qos = qos::LOCKSTEP_DONE;
    {
        /// Sequence and send time.
        pub header: Header,
        /// The tick of the turn that is over (0 with a join).
        pub tick: u64,
        /// The participant's stage (`STAGE_*`).
        pub stage: u8,
        /// [`LockstepReport`] code.
        pub report: u8,
        /// Always zero.
        pub pad0: [u8; 6],
        /// The participant: its node name.
        pub participant: FixedStr<48>,
    }
}

impl Default for LockstepDone {
    fn default() -> Self {
        Self {
            header: Header::default(),
            tick: 0,
            stage: 0,
            report: LockstepReport::Done as u8,
            pad0: [0; 6],
            participant: FixedStr::default(),
        }
    }
}

impl LockstepDone {
    /// The report, `None` for an unknown code.
    pub fn report(&self) -> Option<LockstepReport> {
        match self.report {
            0 => Some(LockstepReport::Join),
            1 => Some(LockstepReport::Done),
            2 => Some(LockstepReport::Leave),
            _ => None,
        }
    }

    fn json_value(&self) -> Value {
        json!({"header": json::header(&self.header), "tick": self.tick, "stage": self.stage, "report": self.report, "participant": self.participant.as_str()})
    }
}

//! Planning messages: [`TrajectorySegment`] and the planner's request-response pair
//! [`PlannerRequest`] / [`PlannerReply`].

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Value};

use crate::arm::Pose;
use crate::message::{json, message};
use crate::{qos, FixedStr, Header, MAX_JOINTS, MAX_SEGMENTS};

/// [`TrajectorySegment::kind`]: quintic polynomial per joint through the boundary values.
pub const SEGMENT_QUINTIC: u8 = 0;

message! {
    /// One piece of a joint-space trajectory, on `pbt/<arm>/trajectory` (lossless) and inside
    /// [`PlannerReply`]. The modes hold for the whole segment (a mode switch is its own segment
    /// that starts and ends at θ = 0).
    pub struct TrajectorySegment = "pbt::TrajectorySegment.v1", qos = qos::TRAJECTORY;
    {
        /// Sequence and send time.
        pub header: Header,
        /// Identifies the trajectory the segment belongs to.
        pub trajectory_id: u64,
        /// Position of this segment, 0-based.
        pub segment_index: u32,
        /// Segments in the trajectory.
        pub segment_count: u32,
        /// Joints in use.
        pub n_joints: u8,
        /// Mode string as bits during the segment.
        pub modes: u8,
        /// Interpolation: [`SEGMENT_QUINTIC`].
        pub kind: u8,
        /// Always zero.
        pub pad0: [u8; 5],
        /// Monotonic start time `[ns]`; 0 = start on receipt.
        pub t_start_ns: u64,
        /// Duration `[ns]`.
        pub duration_ns: u64,
        /// Joint values at the start `[rad]`.
        pub q_start: [f64; MAX_JOINTS],
        /// Joint values at the end `[rad]`.
        pub q_end: [f64; MAX_JOINTS],
        /// Joint velocities at the start `[rad/s]`.
        pub qd_start: [f64; MAX_JOINTS],
        /// Joint velocities at the end `[rad/s]`.
        pub qd_end: [f64; MAX_JOINTS],
        /// Joint accelerations at the start `[rad/s²]`.
        pub qdd_start: [f64; MAX_JOINTS],
        /// Joint accelerations at the end `[rad/s²]`.
        pub qdd_end: [f64; MAX_JOINTS],
    }
}

impl Default for TrajectorySegment {
    fn default() -> Self {
        Self {
            header: Header::default(),
            trajectory_id: 0,
            segment_index: 0,
            segment_count: 0,
            n_joints: 0,
            modes: 0,
            kind: SEGMENT_QUINTIC,
            pad0: [0; 5],
            t_start_ns: 0,
            duration_ns: 0,
            q_start: [0.0; MAX_JOINTS],
            q_end: [0.0; MAX_JOINTS],
            qd_start: [0.0; MAX_JOINTS],
            qd_end: [0.0; MAX_JOINTS],
            qdd_start: [0.0; MAX_JOINTS],
            qdd_end: [0.0; MAX_JOINTS],
        }
    }
}

impl TrajectorySegment {
    fn json_value(&self) -> Value {
        let n = usize::from(self.n_joints).min(MAX_JOINTS);
        json!({
            "header": json::header(&self.header),
            "trajectory_id": self.trajectory_id,
            "segment_index": self.segment_index,
            "segment_count": self.segment_count,
            "n_joints": self.n_joints,
            "modes": self.modes,
            "kind": self.kind,
            "t_start_ns": self.t_start_ns,
            "duration_ns": self.duration_ns,
            "q_start": json::f64s(&self.q_start[..n]),
            "q_end": json::f64s(&self.q_end[..n]),
            "qd_start": json::f64s(&self.qd_start[..n]),
            "qd_end": json::f64s(&self.qd_end[..n]),
            "qdd_start": json::f64s(&self.qdd_start[..n]),
            "qdd_end": json::f64s(&self.qdd_end[..n]),
        })
    }
}

/// What a [`PlannerRequest`] asks for: [`PlannerRequest::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RequestKind {
    /// Reach `q_goal` (joint space).
    JointGoal = 0,
    /// Bring the end effector to `ee_goal.position_m` (orientation ignored).
    PositionGoal = 1,
    /// Switch from `modes_start` to `modes_goal` (passing through θ = 0 where needed).
    ModeSwitch = 2,
}

impl RequestKind {
    /// Decodes a wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::JointGoal),
            1 => Some(Self::PositionGoal),
            2 => Some(Self::ModeSwitch),
            _ => None,
        }
    }
}

message! {
    /// A planning query on the request-response service `pbt/<arm>/planner`.
    pub struct PlannerRequest = "pbt::PlannerRequest.v1", qos = qos::LOSSLESS;
    {
        /// Sequence and send time.
        pub header: Header,
        /// Chosen by the client, echoed in the reply.
        pub request_id: u64,
        /// [`RequestKind`] code.
        pub kind: u8,
        /// Joints in use.
        pub n_joints: u8,
        /// Mode bits at the start.
        pub modes_start: u8,
        /// Mode bits wanted at the goal.
        pub modes_goal: u8,
        /// Always zero.
        pub pad0: [u8; 4],
        /// Monotonic time `[ns]` by which a reply is useful; 0 = none.
        pub deadline_ns: u64,
        /// Fraction of the velocity limits to plan with, (0, 1].
        pub velocity_scale: f64,
        /// Start joint vector `[rad]`.
        pub q_start: [f64; MAX_JOINTS],
        /// Goal joint vector `[rad]` ([`RequestKind::JointGoal`]).
        pub q_goal: [f64; MAX_JOINTS],
        /// Goal pose ([`RequestKind::PositionGoal`]).
        pub ee_goal: Pose,
    }
}

impl Default for PlannerRequest {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            kind: RequestKind::JointGoal as u8,
            n_joints: 0,
            modes_start: 0,
            modes_goal: 0,
            pad0: [0; 4],
            deadline_ns: 0,
            velocity_scale: 1.0,
            q_start: [0.0; MAX_JOINTS],
            q_goal: [0.0; MAX_JOINTS],
            ee_goal: Pose::IDENTITY,
        }
    }
}

impl PlannerRequest {
    fn json_value(&self) -> Value {
        let n = usize::from(self.n_joints).min(MAX_JOINTS);
        json!({
            "header": json::header(&self.header),
            "request_id": self.request_id,
            "kind": self.kind,
            "n_joints": self.n_joints,
            "modes_start": self.modes_start,
            "modes_goal": self.modes_goal,
            "deadline_ns": self.deadline_ns,
            "velocity_scale": json::num(self.velocity_scale),
            "q_start": json::f64s(&self.q_start[..n]),
            "q_goal": json::f64s(&self.q_goal[..n]),
            "ee_goal": {
                "position_m": json::f64s(&self.ee_goal.position_m),
                "orientation_xyzw": json::f64s(&self.ee_goal.orientation_xyzw),
            },
        })
    }
}

/// Outcome of a planning query: [`PlannerReply::status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ReplyStatus {
    /// A trajectory was found; see the segments.
    Ok = 0,
    /// The goal is outside the workspace.
    Unreachable = 1,
    /// No trajectory within the limits.
    Infeasible = 2,
    /// The deadline passed.
    Timeout = 3,
    /// The request was malformed (see the message).
    BadRequest = 4,
}

impl ReplyStatus {
    /// Decodes a wire code; unknown codes read as [`ReplyStatus::BadRequest`].
    pub fn from_code(code: u8) -> Self {
        match code {
            0 => Self::Ok,
            1 => Self::Unreachable,
            2 => Self::Infeasible,
            3 => Self::Timeout,
            _ => Self::BadRequest,
        }
    }

    /// Lower-case name for logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Unreachable => "unreachable",
            Self::Infeasible => "infeasible",
            Self::Timeout => "timeout",
            Self::BadRequest => "bad_request",
        }
    }
}

message! {
    /// The planner's answer to a [`PlannerRequest`], with the trajectory inline.
    pub struct PlannerReply = "pbt::PlannerReply.v2", qos = qos::LOSSLESS;
    {
        /// Sequence and send time.
        pub header: Header,
        /// The request's `request_id`.
        pub request_id: u64,
        /// [`ReplyStatus`] code.
        pub status: u8,
        /// Segments in use.
        pub n_segments: u8,
        /// Always zero.
        pub pad0: [u8; 6],
        /// Id of the planned trajectory (also in every segment).
        pub trajectory_id: u64,
        /// Time spent planning `[ns]`.
        pub planning_time_ns: u64,
        /// Why there is no trajectory (e.g. what the goal collides with), empty on success.
        pub message: FixedStr<160>,
        /// The trajectory, first `n_segments` valid.
        pub segments: [TrajectorySegment; MAX_SEGMENTS],
    }
}

impl Default for PlannerReply {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            status: ReplyStatus::Ok as u8,
            n_segments: 0,
            pad0: [0; 6],
            trajectory_id: 0,
            planning_time_ns: 0,
            message: FixedStr::EMPTY,
            segments: [TrajectorySegment::default(); MAX_SEGMENTS],
        }
    }
}

impl PlannerReply {
    /// The segments in use.
    pub fn segments(&self) -> &[TrajectorySegment] {
        &self.segments[..usize::from(self.n_segments).min(MAX_SEGMENTS)]
    }

    /// The status.
    pub fn status(&self) -> ReplyStatus {
        ReplyStatus::from_code(self.status)
    }

    fn json_value(&self) -> Value {
        json!({
            "header": json::header(&self.header),
            "request_id": self.request_id,
            "status": self.status().name(),
            "n_segments": self.n_segments,
            "trajectory_id": self.trajectory_id,
            "planning_time_ns": self.planning_time_ns,
            "message": self.message.as_str(),
            "segments": self.segments().iter().map(|s| s.json_value()).collect::<Vec<_>>(),
        })
    }
}

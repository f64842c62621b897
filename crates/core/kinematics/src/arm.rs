//! Forward kinematics: named frames, end effector and link segments of any PBT arm.

use crate::error::KinematicsError;
use crate::pose::Pose;
use nalgebra::Vector3;
use pbt_model::{ArmSpec, Mode, ModeString, MAX_UNITS};
use std::fmt;

/// Most joints an arm can have: a 6-joint host plus two per unit.
pub const MAX_DOF: usize = 6 + 2 * MAX_UNITS;

/// The named frames of a unit (see the conventions).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameName {
    /// Before the base motor's Rz(φ).
    UnitBase,
    /// S1: top of the base motor.
    MotorTop,
    /// B: the bending joint S2 before Ry (its y axis is the bending axis). P: rhombus centre.
    Mid,
    /// P only: side hinge at `S1 + (+l sin(θ/2), 0, l cos(θ/2))`.
    HingePos,
    /// P only: side hinge at `S1 + (−l sin(θ/2), 0, l cos(θ/2))`.
    HingeNeg,
    /// S3: end of the unit.
    UnitEnd,
    /// Host-arm DH frame k (1–6); frame 6 is the flange.
    Host(u8),
    /// The end effector: last `unit_end` plus the tool offset along its z.
    EndEffector,
}

impl fmt::Display for FrameName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FrameName::UnitBase => f.write_str("unit_base"),
            FrameName::MotorTop => f.write_str("motor_top"),
            FrameName::Mid => f.write_str("mid"),
            FrameName::HingePos => f.write_str("hinge_pos"),
            FrameName::HingeNeg => f.write_str("hinge_neg"),
            FrameName::UnitEnd => f.write_str("unit_end"),
            FrameName::Host(k) => write!(f, "host_{k}"),
            FrameName::EndEffector => f.write_str("ee"),
        }
    }
}

/// A frame's world pose; `unit` is 1-based, 0 for host frames and the end effector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NamedFrame {
    /// Unit the frame belongs to (1-based; 0 = host arm or end effector).
    pub unit: usize,
    /// Which frame.
    pub name: FrameName,
    /// World pose.
    pub pose: Pose,
}

/// What a straight piece of the arm is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentKind {
    /// The base motor (unit_base → motor_top).
    Motor,
    /// A half-link of a bending unit.
    HalfLink,
    /// One of the four scissor rods of a prismatic unit.
    Rod,
    /// Tool (last unit_end → end effector).
    Tool,
    /// A host-arm link piece.
    HostLink,
}

/// A straight piece between two points with a radius: for drawing and collision checks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Unit (1-based; 0 = host or tool).
    pub unit: usize,
    /// Kind of piece.
    pub kind: SegmentKind,
    /// Start point, world `[m]`.
    pub a: Vector3<f64>,
    /// End point, world `[m]`.
    pub b: Vector3<f64>,
    /// Radius `[m]`.
    pub radius: f64,
}

/// How a joint moves the end effector: what the Jacobian columns are built from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum JointAxis {
    /// Revolute about `axis` through `origin`.
    Revolute {
        origin: Vector3<f64>,
        axis: Vector3<f64>,
    },
    /// Scissor θ: translation along `axis` with rate `−l sin(θ/2)` per radian.
    Scissor { axis: Vector3<f64>, rate: f64 },
}

/// Callbacks of one forward pass; every method defaults to nothing so FK alone stays cheap.
pub(crate) trait Visit {
    #[inline]
    fn joint(&mut self, _index: usize, _axis: JointAxis) {}
    #[inline]
    fn frame(&mut self, _unit: usize, _name: FrameName, _pose: &Pose) {}
    #[inline]
    fn segment(&mut self, _seg: Segment) {}
    /// False skips frames and segments (and their arithmetic).
    const GEOMETRY: bool = false;
}

struct NoVisit;
impl Visit for NoVisit {}

/// A PBT arm ready for kinematics; built once from an [`ArmSpec`].
#[derive(Debug, Clone)]
pub struct Arm {
    spec: ArmSpec,
}

impl Arm {
    /// Kinematics for an arm description.
    pub fn new(spec: &ArmSpec) -> Self {
        Arm { spec: spec.clone() }
    }

    /// The description.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }

    /// Joints in q.
    pub fn dof(&self) -> usize {
        self.spec.dof()
    }

    /// Names of the joints of q, e.g. `["φ1", "θ1", "φ2", "θ2"]` (host joints `q_host1…`).
    pub fn joint_names(&self) -> Vec<String> {
        let mut names: Vec<String> = (1..=self.spec.host_dof())
            .map(|k| format!("q_host{k}"))
            .collect();
        for i in 1..=self.spec.n_units() {
            names.push(format!("φ{i}"));
            names.push(format!("θ{i}"));
        }
        names
    }

    /// Checks q's length and finiteness and the mode string's length.
    pub fn check(&self, q: &[f64], modes: &ModeString) -> Result<(), KinematicsError> {
        if modes.len() != self.spec.n_units() {
            return Err(KinematicsError::ModeCount {
                modes: *modes,
                units: self.spec.n_units(),
            });
        }
        if q.len() != self.dof() {
            return Err(KinematicsError::JointCount {
                got: q.len(),
                expected: self.dof(),
                layout: format!("[{}]", self.joint_names().join(", ")),
            });
        }
        if let Some((index, value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                index,
                value: *value,
            });
        }
        Ok(())
    }

    /// Checks q against the joint ranges of the modes (and what [`Arm::check`] checks).
    pub fn check_limits(&self, q: &[f64], modes: &ModeString) -> Result<(), KinematicsError> {
        self.check(q, modes)?;
        let (lo, hi) = self.spec.joint_ranges(modes);
        let names = self.joint_names();
        for j in 0..q.len() {
            if q[j] < lo[j] - 1e-9 || q[j] > hi[j] + 1e-9 {
                return Err(KinematicsError::OutOfLimits {
                    joint: names[j].clone(),
                    value: q[j],
                    lo: lo[j],
                    hi: hi[j],
                });
            }
        }
        Ok(())
    }

    /// End-effector pose.
    pub fn ee_pose(&self, q: &[f64], modes: &ModeString) -> Result<Pose, KinematicsError> {
        self.check(q, modes)?;
        Ok(self.walk(q, modes.modes(), &mut NoVisit))
    }

    /// End-effector position `[m]`.
    pub fn ee(&self, q: &[f64], modes: &ModeString) -> Result<Vector3<f64>, KinematicsError> {
        self.ee_pose(q, modes).map(|p| p.p)
    }

    /// Every named frame, base to tip, ending with the end effector.
    pub fn frames(
        &self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Vec<NamedFrame>, KinematicsError> {
        let mut out = Vec::with_capacity(8 * self.spec.n_units() + 8);
        self.frames_into(q, modes, &mut out)?;
        Ok(out)
    }

    /// [`Arm::frames`] into a buffer the caller keeps (cleared first), so hot loops such as
    /// collision checks run without allocating once it has grown.
    pub fn frames_into(
        &self,
        q: &[f64],
        modes: &ModeString,
        out: &mut Vec<NamedFrame>,
    ) -> Result<(), KinematicsError> {
        self.check(q, modes)?;
        struct Frames<'a>(&'a mut Vec<NamedFrame>);
        impl Visit for Frames<'_> {
            const GEOMETRY: bool = true;
            fn frame(&mut self, unit: usize, name: FrameName, pose: &Pose) {
                self.0.push(NamedFrame {
                    unit,
                    name,
                    pose: *pose,
                });
            }
        }
        out.clear();
        self.walk(q, modes.modes(), &mut Frames(out));
        Ok(())
    }

    /// The straight link pieces (motors, half-links or scissor rods, host links, tool).
    pub fn segments(&self, q: &[f64], modes: &ModeString) -> Result<Vec<Segment>, KinematicsError> {
        self.check(q, modes)?;
        struct Segs(Vec<Segment>);
        impl Visit for Segs {
            const GEOMETRY: bool = true;
            fn segment(&mut self, seg: Segment) {
                self.0.push(seg);
            }
        }
        let mut v = Segs(Vec::with_capacity(5 * self.spec.n_units() + 13));
        self.walk(q, modes.modes(), &mut v);
        Ok(v.0)
    }

    /// The host arm's DH chain up to its flange (DH frame 6, before the mount), joints 0–5.
    #[inline]
    pub(crate) fn walk_host<V: Visit>(h: &pbt_model::HostArm, q: &[f64], v: &mut V) -> Pose {
        let mut pose = Pose::identity();
        for (k, &qk) in q[..6].iter().enumerate() {
            v.joint(
                k,
                JointAxis::Revolute {
                    origin: pose.p,
                    axis: pose.z(),
                },
            );
            let start = pose.p;
            pose.rz(qk);
            pose.tz(h.dh.d[k]);
            let elbow = pose.p;
            pose.tx(h.dh.a[k]);
            pose.rx(h.dh.alpha[k]);
            if V::GEOMETRY {
                for (a, b) in [(start, elbow), (elbow, pose.p)] {
                    if (b - a).norm() > 1e-9 {
                        v.segment(Segment {
                            unit: 0,
                            kind: SegmentKind::HostLink,
                            a,
                            b,
                            radius: 0.045,
                        });
                    }
                }
                v.frame(0, FrameName::Host(k as u8 + 1), &pose);
            }
        }
        pose
    }

    /// The one forward pass everything else is built on. Inputs are checked by the caller.
    #[inline]
    pub(crate) fn walk<V: Visit>(&self, q: &[f64], modes: &[Mode], v: &mut V) -> Pose {
        let mut pose = Pose::identity();
        let mut j = 0;
        if let Some(h) = &self.spec.host {
            pose = Self::walk_host(h, q, v);
            j = 6;
            pose = pose.then(&Pose::from_isometry(&h.mount));
        }
        for (i, (u, mode)) in self.spec.units.iter().zip(modes).enumerate() {
            let unit = i + 1;
            let (phi, theta) = (q[j], q[j + 1]);
            if V::GEOMETRY {
                v.frame(unit, FrameName::UnitBase, &pose);
            }
            v.joint(
                j,
                JointAxis::Revolute {
                    origin: pose.p,
                    axis: pose.z(),
                },
            );
            let base = pose.p;
            pose.rz(phi);
            pose.tz(u.t);
            if V::GEOMETRY {
                v.frame(unit, FrameName::MotorTop, &pose);
                v.segment(Segment {
                    unit,
                    kind: SegmentKind::Motor,
                    a: base,
                    b: pose.p,
                    radius: u.radius,
                });
            }
            match mode {
                Mode::Prismatic => {
                    let (s, c) = (0.5 * theta).sin_cos();
                    v.joint(
                        j + 1,
                        JointAxis::Scissor {
                            axis: pose.z(),
                            rate: -u.l * s,
                        },
                    );
                    if V::GEOMETRY {
                        let s1 = pose.p;
                        let mut mid = pose;
                        mid.tz(u.l * c);
                        let hp = pose.point(Vector3::new(u.l * s, 0.0, u.l * c));
                        let hn = pose.point(Vector3::new(-u.l * s, 0.0, u.l * c));
                        let mut hinge_pos = pose;
                        hinge_pos.p = hp;
                        let mut hinge_neg = pose;
                        hinge_neg.p = hn;
                        v.frame(unit, FrameName::Mid, &mid);
                        v.frame(unit, FrameName::HingePos, &hinge_pos);
                        v.frame(unit, FrameName::HingeNeg, &hinge_neg);
                        let s3 = pose.point(Vector3::new(0.0, 0.0, 2.0 * u.l * c));
                        for (a, b) in [(s1, hp), (s1, hn), (hp, s3), (hn, s3)] {
                            v.segment(Segment {
                                unit,
                                kind: SegmentKind::Rod,
                                a,
                                b,
                                radius: u.radius,
                            });
                        }
                    }
                    pose.tz(2.0 * u.l * c);
                }
                Mode::Bending => {
                    let s1 = pose.p;
                    pose.tz(u.l);
                    if V::GEOMETRY {
                        v.frame(unit, FrameName::Mid, &pose);
                    }
                    v.joint(
                        j + 1,
                        JointAxis::Revolute {
                            origin: pose.p,
                            axis: pose.y(),
                        },
                    );
                    let s2 = pose.p;
                    pose.ry(theta);
                    pose.tz(u.l);
                    if V::GEOMETRY {
                        for (a, b) in [(s1, s2), (s2, pose.p)] {
                            v.segment(Segment {
                                unit,
                                kind: SegmentKind::HalfLink,
                                a,
                                b,
                                radius: u.radius,
                            });
                        }
                    }
                }
            }
            if V::GEOMETRY {
                v.frame(unit, FrameName::UnitEnd, &pose);
            }
            j += 2;
        }
        let last = pose.p;
        pose.tz(self.spec.tool_offset);
        if V::GEOMETRY {
            if self.spec.tool_offset.abs() > 0.0 {
                let radius = self.spec.units.last().map_or(0.01, |u| 0.5 * u.radius);
                v.segment(Segment {
                    unit: 0,
                    kind: SegmentKind::Tool,
                    a: last,
                    b: pose.p,
                    radius,
                });
            }
            v.frame(0, FrameName::EndEffector, &pose);
        }
        pose
    }
}

pub use pbt_model::wrap_angle;

//! The arm as capsules: which straight pieces there are and where they are for a given q.

use nalgebra::Vector3;
use pbt_kinematics::{FrameName, NamedFrame};
use pbt_model::Mode;
use std::fmt;

type V3 = Vector3<f64>;

/// Which piece of the arm a capsule is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Piece {
    /// The PBT unit (1-based from the base); 0 for host-arm links and the tool.
    pub unit: usize,
    /// What it is.
    pub kind: PieceKind,
}

/// The kinds of piece (shared/CONVENTIONS.md, "Reference scenes → Collision model").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PieceKind {
    /// The base motor, `unit_base → motor_top`.
    Motor,
    /// `motor_top → mid`: the lower half-link (B) or the lower half of the scissor's axis (P).
    Lower,
    /// `mid → unit_end`: the upper half-link (B) or the upper half of the scissor's axis (P).
    Upper,
    /// A scissor rod of the `rhombus` model: `lower` ones start at `motor_top`, the others end
    /// at `unit_end`; `positive` ones pass the `+x` side hinge.
    Rod {
        /// Starts at `motor_top` (else ends at `unit_end`).
        lower: bool,
        /// Through the `+l sin(θ/2)` side hinge (else the `−` one).
        positive: bool,
    },
    /// The tool offset, last `unit_end → ee`.
    Tool,
    /// Host-arm (UR5) link `k` (1–6), DH origin `o_{k−1} → o_k`.
    HostLink(u8),
}

impl fmt::Display for Piece {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let u = self.unit;
        match self.kind {
            PieceKind::Motor => write!(f, "unit {u} motor"),
            PieceKind::Lower => write!(f, "unit {u} lower link"),
            PieceKind::Upper => write!(f, "unit {u} upper link"),
            PieceKind::Rod { lower, positive } => {
                let half = if lower { "lower" } else { "upper" };
                let side = if positive { '+' } else { '-' };
                write!(f, "unit {u} {half} rod {side}")
            }
            PieceKind::Tool => f.write_str("tool"),
            PieceKind::HostLink(k) => write!(f, "host link {k}"),
        }
    }
}

/// How a prismatic unit's scissor is modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ScissorModel {
    /// Two capsules along the axis, `motor_top → mid → unit_end` (the conventions' default).
    #[default]
    Axis,
    /// The four rods `motor_top → side± → unit_end`.
    Rhombus,
}

/// One capsule of the arm at a configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmCapsule {
    /// Which piece.
    pub piece: Piece,
    /// Start of the axis, world `[m]`.
    pub a: V3,
    /// End of the axis, world `[m]`.
    pub b: V3,
    /// Radius `[m]`.
    pub radius: f64,
    /// Where the piece starts and ends along the arm's axis, measured from the base `[m]`
    /// (a rod spans its half of the scissor's axis): pieces nearer each other along the arm than
    /// their radii add up to touch through the joints between them and are not self-checked.
    pub along: [f64; 2],
}

/// What the capsules are built from; fixed when the model is built.
pub(crate) struct Layout<'a> {
    pub unit_radii: &'a [f64],
    pub tool_radius: f64,
    pub host_radii: &'a [f64; 6],
    pub scissor: ScissorModel,
    pub has_tool: bool,
}

impl Layout<'_> {
    /// The capsules of the frames of one forward pass, base to tip, into `out`.
    pub(crate) fn build(&self, frames: &[NamedFrame], modes: &[Mode], out: &mut Vec<ArmCapsule>) {
        out.clear();
        let mut push = |piece: Piece, a: V3, b: V3, radius: f64, along: [f64; 2]| {
            out.push(ArmCapsule {
                piece,
                a,
                b,
                radius,
                along,
            })
        };
        let (mut prev, mut s) = (V3::zeros(), 0.0);
        let (mut top, mut mid, mut hinge_pos, mut hinge_neg) = (prev, prev, prev, prev);
        let (mut s_top, mut s_mid) = (0.0, 0.0);
        for f in frames {
            let p = f.pose.p;
            let unit = f.unit;
            let piece = |kind| Piece { unit, kind };
            match f.name {
                FrameName::Host(k) => {
                    let s1 = s + (p - prev).norm();
                    let r = self.host_radii[usize::from(k.clamp(1, 6)) - 1];
                    push(piece(PieceKind::HostLink(k)), prev, p, r, [s, s1]);
                    (prev, s) = (p, s1);
                }
                FrameName::UnitBase => {
                    s += (p - prev).norm();
                    prev = p;
                }
                FrameName::MotorTop => {
                    s_top = s + (p - prev).norm();
                    let r = self.unit_radii[unit - 1];
                    push(piece(PieceKind::Motor), prev, p, r, [s, s_top]);
                    top = p;
                }
                FrameName::Mid => {
                    mid = p;
                    s_mid = s_top + (mid - top).norm();
                }
                FrameName::HingePos => hinge_pos = p,
                FrameName::HingeNeg => hinge_neg = p,
                FrameName::UnitEnd => {
                    let s_end = s_mid + (p - mid).norm();
                    let r = self.unit_radii[unit - 1];
                    let rhombus =
                        self.scissor == ScissorModel::Rhombus && modes[unit - 1] == Mode::Prismatic;
                    if rhombus {
                        for (positive, hinge) in [(true, hinge_pos), (false, hinge_neg)] {
                            let rod = PieceKind::Rod {
                                lower: true,
                                positive,
                            };
                            push(piece(rod), top, hinge, r, [s_top, s_mid]);
                        }
                        for (positive, hinge) in [(true, hinge_pos), (false, hinge_neg)] {
                            let rod = PieceKind::Rod {
                                lower: false,
                                positive,
                            };
                            push(piece(rod), hinge, p, r, [s_mid, s_end]);
                        }
                    } else {
                        push(piece(PieceKind::Lower), top, mid, r, [s_top, s_mid]);
                        push(piece(PieceKind::Upper), mid, p, r, [s_mid, s_end]);
                    }
                    (prev, s) = (p, s_end);
                }
                FrameName::EndEffector => {
                    if self.has_tool {
                        let s1 = s + (p - prev).norm();
                        push(piece(PieceKind::Tool), prev, p, self.tool_radius, [s, s1]);
                    }
                }
            }
        }
    }
}

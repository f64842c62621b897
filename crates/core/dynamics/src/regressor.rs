//! Inverse dynamics linear in the inertial parameters: `τ = Y(q, q̇, q̈) π`.
//!
//! π holds, link by link of the compiled chain, the ten parameters of each rigid body about its
//! link origin in link axes (`m, h = m c, I` — the body's inertia about the origin, so every
//! term of the Newton–Euler equations is linear in them), for every P unit's four scissor rods
//! their mass and their inertias across and along the rod (the rods' geometry is fixed by the
//! unit's `l`), and per joint an armature (reflected rotor inertia), a viscous and a Coulomb
//! friction coefficient. A column of Y is the inverse dynamics of an arm whose only nonzero
//! parameter is that column's, set to 1: exact, and whatever the chain (host, P or B units).

use crate::algo::MAX_DOF;
use crate::dynamics::Dynamics;
use crate::error::DynamicsError;
use crate::model::{Chain, Inertia, Joint, M3, V3};

/// What one entry of π is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParameterKind {
    /// A rigid body's parameter: its link and the field (0 `m`, 1–3 `h`, 4–9 `I` as xx, xy,
    /// xz, yy, yz, zz).
    Body {
        /// Link of the chain.
        link: usize,
        /// Field index 0–9.
        field: u8,
    },
    /// A scissor rod's parameter: link, rod 0–3, field (0 `m`, 1 inertia across, 2 along).
    Rod {
        /// Link of the chain (the scissor).
        link: usize,
        /// Rod 0–3 (two lower, two upper).
        rod: u8,
        /// Field index 0–2.
        field: u8,
    },
    /// A joint's parameter: coordinate and field (0 armature, 1 viscous, 2 Coulomb).
    Joint {
        /// Index in q.
        joint: usize,
        /// Field index 0–2.
        field: u8,
    },
}

/// One entry of π with its name, e.g. `unit 1 upper: m`, `unit 2 rod 3: I⊥`, `θ₁: viscous`.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    /// Where it acts.
    pub kind: ParameterKind,
    /// Human-readable name, unique within the arm's π.
    pub name: String,
    /// Unit `[kg]`, `[kg·m]`, `[kg·m²]`, `[N·m·s/rad]`, `[N·m]`.
    pub unit: &'static str,
}

const BODY_FIELDS: [(&str, &str); 10] = [
    ("m", "kg"),
    ("hx", "kg·m"),
    ("hy", "kg·m"),
    ("hz", "kg·m"),
    ("Ixx", "kg·m²"),
    ("Ixy", "kg·m²"),
    ("Ixz", "kg·m²"),
    ("Iyy", "kg·m²"),
    ("Iyz", "kg·m²"),
    ("Izz", "kg·m²"),
];
const ROD_FIELDS: [(&str, &str); 3] = [("m", "kg"), ("I⊥", "kg·m²"), ("I∥", "kg·m²")];
const JOINT_FIELDS: [(&str, &str); 3] = [
    ("armature", "kg·m²"),
    ("viscous", "N·m·s/rad"),
    ("coulomb", "N·m"),
];

/// Joint-space terms outside the rigid bodies: `τ_j += Ia q̈ + Fv q̇ + Fc sign(q̇)` per joint.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct JointTerms {
    /// Armature: rotor inertia reflected to the joint `[kg·m²]`.
    pub armature: f64,
    /// Viscous friction `[N·m·s/rad]`.
    pub viscous: f64,
    /// Coulomb friction `[N·m]`.
    pub coulomb: f64,
}

impl JointTerms {
    /// The torque these terms add at (q̇, q̈).
    pub fn torque(&self, qd: f64, qdd: f64) -> f64 {
        self.armature * qdd + self.viscous * qd + self.coulomb * sign(qd)
    }
}

/// sign(x) with sign(0) = 0: a joint at rest has no Coulomb term.
fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

fn body_params(b: &Inertia) -> [f64; 10] {
    let i = &b.i;
    [
        b.m,
        b.h.x,
        b.h.y,
        b.h.z,
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)],
    ]
}

fn body_from(p: &[f64]) -> Inertia {
    Inertia {
        m: p[0],
        h: V3::new(p[1], p[2], p[3]),
        i: M3::new(p[4], p[5], p[6], p[5], p[7], p[8], p[6], p[8], p[9]),
    }
}

impl Chain {
    /// Whether link `k` has body parameters in π: every revolute link, and a scissor's distal
    /// body only at the chain's end (where the payload sits; elsewhere it carries nothing).
    fn has_body(&self, k: usize) -> bool {
        matches!(self.links[k].joint, Joint::Revolute(_)) || k + 1 == self.links.len()
    }

    /// The inertial entries (bodies and rods) in the layout's order.
    fn inertial(&self) -> Vec<f64> {
        let mut pi = Vec::new();
        for k in 0..self.links.len() {
            if self.has_body(k) {
                pi.extend(body_params(&self.links[k].body));
            }
            if let Joint::Scissor(sc) = &self.links[k].joint {
                for rod in &sc.rods {
                    pi.extend([rod.m, rod.perp, rod.axial]);
                }
            }
        }
        pi
    }

    /// The chain with every body and rod zero.
    fn zeroed(&self) -> Chain {
        let mut c = self.clone();
        for link in &mut c.links {
            link.body = Inertia::zero();
            if let Joint::Scissor(sc) = &mut link.joint {
                for rod in &mut sc.rods {
                    rod.m = 0.0;
                    rod.perp = 0.0;
                    rod.axial = 0.0;
                }
            }
        }
        c
    }

    /// Sets the inertial entries (bodies and rods) from `pi`, in the layout's order.
    fn set_inertial(&mut self, pi: &[f64]) -> usize {
        let mut at = 0;
        for k in 0..self.links.len() {
            if self.has_body(k) {
                self.links[k].body = body_from(&pi[at..at + 10]);
                at += 10;
            }
            if let Joint::Scissor(sc) = &mut self.links[k].joint {
                for rod in &mut sc.rods {
                    rod.m = pi[at];
                    rod.perp = pi[at + 1];
                    rod.axial = pi[at + 2];
                    at += 3;
                }
            }
        }
        at
    }
}

/// The names and kinds of π's entries for a chain with `host` host joints.
pub(crate) fn layout_of(chain: &Chain, host: usize) -> Vec<Parameter> {
    let joint_name = |qi: usize| -> String {
        if qi < host {
            format!("host {}", qi + 1)
        } else {
            let u = (qi - host) / 2 + 1;
            if (qi - host) % 2 == 0 {
                format!("φ{u}")
            } else {
                format!("θ{u}")
            }
        }
    };
    let link_name = |k: usize| -> String {
        let qi = chain.links[k].qi;
        if qi < host {
            return format!("host link {}", qi + 1);
        }
        let u = (qi - host) / 2 + 1;
        match (&chain.links[k].joint, (qi - host) % 2) {
            (_, 0) => format!("unit {u} base"),
            (Joint::Scissor(_), _) => format!("unit {u} distal"),
            _ => format!("unit {u} upper"),
        }
    };
    let mut layout = Vec::new();
    for k in 0..chain.links.len() {
        if chain.has_body(k) {
            for (f, (field, unit)) in BODY_FIELDS.iter().enumerate() {
                layout.push(Parameter {
                    kind: ParameterKind::Body {
                        link: k,
                        field: f as u8,
                    },
                    name: format!("{}: {field}", link_name(k)),
                    unit,
                });
            }
        }
        if let Joint::Scissor(_) = &chain.links[k].joint {
            let u = (chain.links[k].qi - host) / 2 + 1;
            for r in 0..4 {
                for (f, (field, unit)) in ROD_FIELDS.iter().enumerate() {
                    layout.push(Parameter {
                        kind: ParameterKind::Rod {
                            link: k,
                            rod: r as u8,
                            field: f as u8,
                        },
                        name: format!("unit {u} rod {}: {field}", r + 1),
                        unit,
                    });
                }
            }
        }
    }
    for qi in 0..chain.dof {
        for (f, (field, unit)) in JOINT_FIELDS.iter().enumerate() {
            layout.push(Parameter {
                kind: ParameterKind::Joint {
                    joint: qi,
                    field: f as u8,
                },
                name: format!("{}: {field}", joint_name(qi)),
                unit,
            });
        }
    }
    layout
}

/// The regressor of one arm in one mode string: `Y(q, q̇, q̈)` with `Y π = τ` for the
/// parameters π of [`Regressor::parameters`] (the arm's own) or any other π.
#[derive(Debug, Clone)]
pub struct Regressor {
    layout: Vec<Parameter>,
    /// One chain per inertial parameter, that parameter 1 and everything else 0.
    unit_chains: Vec<Chain>,
    nominal: Vec<f64>,
    dynamics: Dynamics,
}

impl Regressor {
    /// The regressor of `dynamics`' chain; π's nominal values are its bodies and joint terms.
    pub fn new(dynamics: &Dynamics) -> Self {
        let chain = &dynamics.chain;
        let layout = layout_of(chain, dynamics.host_dof());
        let mut nominal = chain.inertial();
        let zero = chain.zeroed();
        let mut unit_chains = Vec::new();
        let inertial = nominal.len();
        for j in 0..inertial {
            let mut pi = vec![0.0; inertial];
            pi[j] = 1.0;
            let mut c = zero.clone();
            c.set_inertial(&pi);
            unit_chains.push(c);
        }
        for t in dynamics.joint_terms() {
            nominal.extend([t.armature, t.viscous, t.coulomb]);
        }
        Regressor {
            layout,
            unit_chains,
            nominal,
            dynamics: dynamics.clone(),
        }
    }

    /// Number of parameters (columns of Y).
    pub fn len(&self) -> usize {
        self.layout.len()
    }

    /// Whether π is empty (an arm without links).
    pub fn is_empty(&self) -> bool {
        self.layout.is_empty()
    }

    /// Number of inertial parameters (the first ones; the joint terms follow, three per joint).
    pub fn inertial_len(&self) -> usize {
        self.unit_chains.len()
    }

    /// Joints (rows of Y per sample).
    pub fn dof(&self) -> usize {
        self.dynamics.dof()
    }

    /// What each entry of π is, in order.
    pub fn layout(&self) -> &[Parameter] {
        &self.layout
    }

    /// The arm's own π: its mass model (or identified parameters) and joint terms.
    pub fn parameters(&self) -> &[f64] {
        &self.nominal
    }

    /// Y at (q, q̇, q̈) into `out`, row-major `dof × len` (no allocation).
    pub fn compute_into(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        out: &mut [f64],
    ) -> Result<(), DynamicsError> {
        let d = &self.dynamics;
        d.check("q", q)?;
        d.check("qd", qd)?;
        d.check("qdd", qdd)?;
        let (n, p) = (self.dof(), self.len());
        if out.len() != n * p {
            return Err(DynamicsError::Length {
                what: "regressor buffer",
                got: out.len(),
                expected: n * p,
            });
        }
        out.fill(0.0);
        let base = d.base(true);
        let mut tau = [0.0; MAX_DOF];
        for (j, c) in self.unit_chains.iter().enumerate() {
            c.rnea(q, qd, qdd, &base, &mut tau[..n]);
            for (i, t) in tau[..n].iter().enumerate() {
                out[i * p + j] = *t;
            }
        }
        let first = self.inertial_len();
        for i in 0..n {
            let row = &mut out[i * p + first + 3 * i..i * p + first + 3 * i + 3];
            row[0] = qdd[i];
            row[1] = qd[i];
            row[2] = sign(qd[i]);
        }
        Ok(())
    }

    /// Y at (q, q̇, q̈), `dof × len`.
    pub fn compute(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<nalgebra::DMatrix<f64>, DynamicsError> {
        let mut out = vec![0.0; self.dof() * self.len()];
        self.compute_into(q, qd, qdd, &mut out)?;
        Ok(nalgebra::DMatrix::from_row_slice(
            self.dof(),
            self.len(),
            &out,
        ))
    }

    /// The dynamics of the same arm with the inertial parameters of `pi` (full length; its
    /// joint terms are returned separately, since [`Dynamics`] holds rigid bodies only).
    pub fn dynamics_with(&self, pi: &[f64]) -> Result<(Dynamics, Vec<JointTerms>), DynamicsError> {
        if pi.len() != self.len() {
            return Err(DynamicsError::Length {
                what: "parameter vector",
                got: pi.len(),
                expected: self.len(),
            });
        }
        if let Some((index, value)) = pi.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DynamicsError::NonFinite {
                what: "parameter vector",
                index,
                value: *value,
            });
        }
        let mut d = self.dynamics.clone();
        d.chain.set_inertial(&pi[..self.inertial_len()]);
        let joints = pi[self.inertial_len()..]
            .chunks(3)
            .map(|c| JointTerms {
                armature: c[0],
                viscous: c[1],
                coulomb: c[2],
            })
            .collect();
        Ok((d, joints))
    }
}

impl Dynamics {
    /// This arm's inertial parameters (bodies and rods, in [`Regressor::layout`]'s order).
    pub fn inertial_parameters(&self) -> Vec<f64> {
        self.chain.inertial()
    }

    /// Replaces the inertial parameters (as from [`Dynamics::inertial_parameters`], e.g.
    /// identified ones).
    pub fn set_inertial_parameters(&mut self, pi: &[f64]) -> Result<(), DynamicsError> {
        let expected = self.inertial_parameters().len();
        if pi.len() != expected {
            return Err(DynamicsError::Length {
                what: "inertial parameters",
                got: pi.len(),
                expected,
            });
        }
        if let Some((index, value)) = pi.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DynamicsError::NonFinite {
                what: "inertial parameters",
                index,
                value: *value,
            });
        }
        self.chain.set_inertial(pi);
        Ok(())
    }
}

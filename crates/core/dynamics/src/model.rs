//! The arm compiled into a serial chain of links for the recursive algorithms.
//!
//! Every link is reached from its parent by a fixed transform `(fixed_r, fixed_p)` followed by one
//! joint: a revolute about the link's local z or y, or the scissor of a P unit (a translation by
//! `2 l cos(θ/2)` along z, with the four rods of the rhombus hanging off the scissor's parent).
//! Link bodies are rigid and given about the link origin in link axes.

use crate::error::DynamicsError;
use nalgebra::{Matrix3, Vector3};
use pbt_model::mass::Body;
use pbt_model::{ArmSpec, Mode, ModeString, UnitSpec, MAX_UNITS};

pub(crate) type V3 = Vector3<f64>;
pub(crate) type M3 = Matrix3<f64>;

/// Most links a chain can have: 6 host links and two per unit.
pub(crate) const MAX_LINKS: usize = 6 + 2 * MAX_UNITS;

/// Spatial inertia about a frame origin: mass, first moment `h = m c`, inertia about the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Inertia {
    pub m: f64,
    pub h: V3,
    pub i: M3,
}

impl Inertia {
    pub fn zero() -> Self {
        Inertia {
            m: 0.0,
            h: V3::zeros(),
            i: M3::zeros(),
        }
    }

    /// From a body (COM inertia) in the same frame.
    pub fn from_body(b: &Body) -> Self {
        let c = b.com;
        Inertia {
            m: b.mass,
            h: c * b.mass,
            i: b.inertia + (M3::identity() * c.dot(&c) - c * c.transpose()) * b.mass,
        }
    }

    pub fn add(&mut self, o: &Inertia) {
        self.m += o.m;
        self.h += o.h;
        self.i += o.i;
    }

    /// This inertia, given in a child frame at `p` with axes `r`, expressed in the parent frame.
    pub fn moved_to_parent(&self, r: Option<&M3>, p: &V3) -> Inertia {
        let (h, i) = match r {
            Some(r) => (r * self.h, r * self.i * r.transpose()),
            None => (self.h, self.i),
        };
        Inertia {
            m: self.m,
            h: h + p * self.m,
            i: i + (M3::identity() * p.dot(p) - p * p.transpose()) * self.m
                + M3::identity() * (2.0 * p.dot(&h))
                - p * h.transpose()
                - h * p.transpose(),
        }
    }
}

/// Axis of a revolute joint in the child frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Axis {
    Z,
    Y,
}

/// One of the four scissor rods: COM at `(ξ l s/2, 0, k l c/2)`, direction `(σ s, 0, c)` in the
/// `motor_top` frame (s, c of θ/2), turning at `σ θ̇/2` about y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rod {
    pub m: f64,
    pub xi: f64,
    pub k: f64,
    pub sigma: f64,
    /// Inertia about the COM across the rod `[kg·m²]`.
    pub perp: f64,
    /// Inertia about the COM along the rod `[kg·m²]`.
    pub axial: f64,
}

/// What a rod does at one θ, in the `motor_top` frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RodState {
    /// COM.
    pub c: V3,
    /// dc/dθ.
    pub dc: V3,
    /// d²c/dθ².
    pub ddc: V3,
    /// Direction of the rod (unit).
    pub d: V3,
}

impl Rod {
    #[inline(always)]
    pub fn state(&self, l: f64, s: f64, c: f64) -> RodState {
        let (xi, k) = (self.xi * l, self.k * l);
        RodState {
            c: V3::new(0.5 * xi * s, 0.0, 0.5 * k * c),
            dc: V3::new(0.25 * xi * c, 0.0, -0.25 * k * s),
            ddc: V3::new(-0.125 * xi * s, 0.0, -0.125 * k * c),
            d: V3::new(self.sigma * s, 0.0, c),
        }
    }

    /// Inertia about the COM times x, for the rod along unit `d`.
    #[inline(always)]
    pub fn ic_mul(&self, d: &V3, x: &V3) -> V3 {
        x * self.perp + d * ((self.axial - self.perp) * d.dot(x))
    }

    /// Inertia about the COM as a matrix, for the rod along unit `d`.
    pub fn ic_matrix(&self, d: &V3) -> M3 {
        M3::identity() * self.perp + d * d.transpose() * (self.axial - self.perp)
    }
}

/// The scissor of a P unit: `motor_top` at `Tz(t)` from the parent link, the distal frame at
/// `Tz(t + 2 l cos(θ/2))`, same axes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Scissor {
    pub l: f64,
    pub t: f64,
    pub rods: [Rod; 4],
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Joint {
    Revolute(Axis),
    Scissor(Box<Scissor>),
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Link {
    /// Fixed rotation before the joint (None = identity).
    pub fixed_r: Option<M3>,
    /// Fixed translation before the joint.
    pub fixed_p: V3,
    pub joint: Joint,
    /// Index of the joint's coordinate in q.
    pub qi: usize,
    /// Rigid body moving with the link, about its origin.
    pub body: Inertia,
}

/// The compiled chain.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Chain {
    pub links: Vec<Link>,
    pub dof: usize,
    /// The end effector in the last link's frame (where a payload sits).
    pub tool: V3,
}

fn tz(d: f64) -> V3 {
    V3::new(0.0, 0.0, d)
}

fn shifted(body: &Body, dz: f64) -> Body {
    let mut b = *body;
    b.com.z += dz;
    b
}

fn rods(u: &UnitSpec) -> [Rod; 4] {
    let lower = 0.5 * u.lower_mass();
    let upper = 0.5 * u.upper_mass();
    let rod = |m: f64, xi: f64, k: f64, sigma: f64| Rod {
        m,
        xi,
        k,
        sigma,
        perp: m * (3.0 * u.radius * u.radius + u.l * u.l) / 12.0,
        axial: 0.5 * m * u.radius * u.radius,
    };
    // Same rods as `UnitSpec::scissor_rods`: two lower from S1, two upper meeting at S3.
    [
        rod(lower, 1.0, 1.0, 1.0),
        rod(lower, -1.0, 1.0, -1.0),
        rod(upper, 1.0, 3.0, -1.0),
        rod(upper, -1.0, 3.0, 1.0),
    ]
}

impl Chain {
    pub fn new(spec: &ArmSpec, modes: &ModeString) -> Result<Chain, DynamicsError> {
        let n = spec.n_units();
        if n > MAX_UNITS {
            return Err(DynamicsError::TooManyUnits {
                units: n,
                max: MAX_UNITS,
            });
        }
        if modes.len() != n {
            return Err(DynamicsError::ModeCount {
                modes: modes.to_string(),
                units: n,
            });
        }
        let mut links = Vec::with_capacity(MAX_LINKS);
        // Fixed transform from the last link to the next joint.
        let mut next_r: Option<M3> = None;
        let mut next_p = V3::zeros();
        if let Some(h) = &spec.host {
            for k in 0..6 {
                let body = h.link_body(k);
                let (r, p) = h.link_offset(k);
                links.push(Link {
                    fixed_r: next_r,
                    fixed_p: next_p,
                    joint: Joint::Revolute(Axis::Z),
                    qi: k,
                    body: Inertia::from_body(&body),
                });
                next_r = Some(r);
                next_p = p;
            }
            let mount_r = h.mount.rotation.to_rotation_matrix().into_inner();
            let mount_p = h.mount.translation.vector;
            let r = next_r.unwrap_or_else(M3::identity);
            next_p += r * mount_p;
            next_r = Some(r * mount_r);
            if let Some(r) = next_r {
                if (r - M3::identity()).amax() == 0.0 {
                    next_r = None;
                }
            }
        }
        for (i, (u, mode)) in spec.units.iter().zip(modes.modes()).enumerate() {
            let mut motor = Inertia::from_body(&u.motor_body());
            let base = links.len();
            match mode {
                Mode::Bending => {
                    motor.add(&Inertia::from_body(&shifted(&u.lower_link_body(), u.t)));
                    links.push(Link {
                        fixed_r: next_r,
                        fixed_p: next_p,
                        joint: Joint::Revolute(Axis::Z),
                        qi: spec.phi_index(i),
                        body: motor,
                    });
                    links.push(Link {
                        fixed_r: None,
                        fixed_p: tz(u.t + u.l),
                        joint: Joint::Revolute(Axis::Y),
                        qi: spec.theta_index(i),
                        body: Inertia::from_body(&u.upper_link_body()),
                    });
                    next_p = tz(u.l);
                }
                Mode::Prismatic => {
                    links.push(Link {
                        fixed_r: next_r,
                        fixed_p: next_p,
                        joint: Joint::Revolute(Axis::Z),
                        qi: spec.phi_index(i),
                        body: motor,
                    });
                    links.push(Link {
                        fixed_r: None,
                        fixed_p: tz(u.t),
                        joint: Joint::Scissor(Box::new(Scissor {
                            l: u.l,
                            t: u.t,
                            rods: rods(u),
                        })),
                        qi: spec.theta_index(i),
                        body: Inertia::zero(),
                    });
                    next_p = V3::zeros();
                }
            }
            debug_assert_eq!(links.len(), base + 2);
            next_r = None;
        }
        let mut chain = Chain {
            links,
            dof: spec.dof(),
            tool: next_p + tz(spec.tool_offset),
        };
        chain.add_payload(spec.payload);
        Ok(chain)
    }

    /// Adds a point mass at the end effector, carried by the last link.
    pub fn add_payload(&mut self, mass: f64) {
        if mass != 0.0 {
            let at = self.tool;
            if let Some(last) = self.links.last_mut() {
                last.body.add(&Inertia::from_body(&Body::point(mass, at)));
            }
        }
    }
}

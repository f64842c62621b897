//! The public dynamics of one arm in one mode string.

use crate::algo::{cholesky, cholesky_solve, Mot, MAX_DOF};
use crate::error::DynamicsError;
use crate::model::{Chain, V3};
use nalgebra::{DMatrix, Vector3};
use pbt_model::{ArmSpec, ModeString};

/// Standard gravity in the world frame `[m/s²]` (z up).
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Motion of the arm's base for [`Dynamics::inverse_dynamics_with_base`], in the base frame.
///
/// The base's linear velocity does not enter the torques, so it is not asked for.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseMotion {
    /// Angular velocity `[rad/s]`.
    pub angular_velocity: Vector3<f64>,
    /// Angular acceleration `[rad/s²]`.
    pub angular_acceleration: Vector3<f64>,
    /// Linear acceleration of the base origin `[m/s²]` (gravity is added separately).
    pub linear_acceleration: Vector3<f64>,
}

/// Kinetic and potential energy of the arm `[J]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Energy {
    /// Kinetic energy `½ q̇ᵀ M q̇`, summed body by body.
    pub kinetic: f64,
    /// Potential energy `−Σ m gᵀ c` (zero with every COM at the world origin).
    pub potential: f64,
}

impl Energy {
    /// Kinetic plus potential.
    pub fn total(&self) -> f64 {
        self.kinetic + self.potential
    }
}

/// Rigid-body dynamics of an arm in one mode string; build once, query at any rate.
///
/// Coordinates `q = [q_host(6)?, φ₁, θ₁, φ₂, θ₂, …]`; in P units θ is the scissor coordinate.
/// Every method takes `&self` and allocates nothing except the `Vec`/`DMatrix` it returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics {
    pub(crate) chain: Chain,
    /// Per joint: armature and friction, zero unless identified.
    joint_terms: Vec<crate::JointTerms>,
    identified: bool,
    modes: ModeString,
    gravity: V3,
    n_units: usize,
    host_dof: usize,
}

impl Dynamics {
    /// Compiles the arm (mass model, payload, host) for a mode string; gravity [`GRAVITY`].
    /// When the spec has identified parameters for the mode string (`identified` in the
    /// config), they replace the mass model's bodies (the spec's payload is added to them)
    /// and give the joint terms.
    pub fn new(spec: &ArmSpec, modes: &ModeString) -> Result<Self, DynamicsError> {
        let chain = Chain::new(spec, modes)?;
        let dof = chain.dof;
        let mut d = Dynamics {
            chain,
            joint_terms: vec![crate::JointTerms::default(); dof],
            identified: false,
            modes: *modes,
            gravity: GRAVITY,
            n_units: spec.n_units(),
            host_dof: spec.host_dof(),
        };
        if let Some(set) = spec.identified.iter().find(|s| s.modes == *modes) {
            // Identified without a payload: the spec's (the config's, a held object's) is
            // added on top.
            d.apply_identified(set)?;
            d.chain.add_payload(spec.payload);
        }
        Ok(d)
    }

    /// Replaces bodies and joint terms with an identified set, whose names must be this arm's
    /// layout ([`crate::Regressor::layout`]).
    pub fn apply_identified(
        &mut self,
        set: &pbt_model::IdentifiedSet,
    ) -> Result<(), DynamicsError> {
        let layout = crate::regressor::layout_of(&self.chain, self.host_dof);
        let bad = |reason: String| DynamicsError::Identified {
            modes: self.modes.to_string(),
            reason,
        };
        if set.names.len() != layout.len() {
            return Err(bad(format!(
                "{} parameters; this arm has {} in {}",
                set.names.len(),
                layout.len(),
                self.modes
            )));
        }
        if let Some((i, (name, p))) = set
            .names
            .iter()
            .zip(&layout)
            .enumerate()
            .find(|(_, (n, p))| **n != p.name)
        {
            return Err(bad(format!(
                "parameter {i} is `{name}`, this arm's is `{}`",
                p.name
            )));
        }
        let inertial = layout.len() - 3 * self.dof();
        self.set_inertial_parameters(&set.parameters[..inertial])?;
        self.joint_terms = set.parameters[inertial..]
            .chunks(3)
            .map(|c| crate::JointTerms {
                armature: c[0],
                viscous: c[1],
                coulomb: c[2],
            })
            .collect();
        self.identified = true;
        Ok(())
    }

    /// Armature and friction per joint (zero unless identified); the rigid-body methods leave
    /// them out, a feed-forward adds [`crate::JointTerms::torque`].
    pub fn joint_terms(&self) -> &[crate::JointTerms] {
        &self.joint_terms
    }

    /// Whether identified parameters replaced the mass model.
    pub fn is_identified(&self) -> bool {
        self.identified
    }

    /// Number of coordinates (length of q).
    pub fn dof(&self) -> usize {
        self.chain.dof
    }

    /// The mode string this was built for.
    pub fn modes(&self) -> &ModeString {
        &self.modes
    }

    /// Number of PBT units.
    pub fn n_units(&self) -> usize {
        self.n_units
    }

    /// Joints of the host arm before the units (0 or 6).
    pub fn host_dof(&self) -> usize {
        self.host_dof
    }

    /// Gravity in the world frame `[m/s²]`.
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets gravity in the world frame. By default, [`GRAVITY`] = (0, 0, −9.81) m/s².
    pub fn set_gravity(&mut self, g: Vector3<f64>) -> &mut Self {
        self.gravity = g;
        self
    }

    pub(crate) fn check(&self, what: &'static str, x: &[f64]) -> Result<(), DynamicsError> {
        if x.len() != self.dof() {
            return Err(DynamicsError::Length {
                what,
                got: x.len(),
                expected: self.dof(),
            });
        }
        if let Some((index, value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DynamicsError::NonFinite {
                what,
                index,
                value: *value,
            });
        }
        Ok(())
    }

    fn check_out(
        &self,
        what: &'static str,
        len: usize,
        expected: usize,
    ) -> Result<(), DynamicsError> {
        if len == expected {
            Ok(())
        } else {
            Err(DynamicsError::Length {
                what,
                got: len,
                expected,
            })
        }
    }

    pub(crate) fn base(&self, with_gravity: bool) -> Mot {
        Mot {
            w: V3::zeros(),
            dw: V3::zeros(),
            a: if with_gravity {
                -self.gravity
            } else {
                V3::zeros()
            },
        }
    }

    /// Inverse dynamics τ(q, q̇, q̈) `[N·m]` (recursive Newton–Euler), fixed base, with gravity.
    pub fn inverse_dynamics(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
    ) -> Result<Vec<f64>, DynamicsError> {
        let mut tau = vec![0.0; self.dof()];
        self.inverse_dynamics_into(q, qd, qdd, &mut tau)?;
        Ok(tau)
    }

    /// [`Dynamics::inverse_dynamics`] into a caller's buffer of length `dof` (no allocation).
    pub fn inverse_dynamics_into(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        tau: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("qdd", qdd)?;
        self.check_out("tau", tau.len(), self.dof())?;
        self.chain.rnea(q, qd, qdd, &self.base(true), tau);
        Ok(())
    }

    /// Inverse dynamics on a moving base: `base` in the base frame, gravity as set.
    pub fn inverse_dynamics_with_base(
        &self,
        q: &[f64],
        qd: &[f64],
        qdd: &[f64],
        base: &BaseMotion,
        tau: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("qdd", qdd)?;
        self.check_out("tau", tau.len(), self.dof())?;
        let m = Mot {
            w: base.angular_velocity,
            dw: base.angular_acceleration,
            a: base.linear_acceleration - self.gravity,
        };
        self.chain.rnea(q, qd, qdd, &m, tau);
        Ok(())
    }

    /// Gravity torques g(q) `[N·m]`: τ holding the arm still.
    pub fn gravity_torques(&self, q: &[f64]) -> Result<Vec<f64>, DynamicsError> {
        self.check("q", q)?;
        let zero = [0.0; MAX_DOF];
        let n = self.dof();
        let mut tau = vec![0.0; n];
        self.chain
            .rnea(q, &zero[..n], &zero[..n], &self.base(true), &mut tau);
        Ok(tau)
    }

    /// Coriolis and centrifugal torques C(q, q̇) q̇ `[N·m]` (no gravity).
    pub fn coriolis(&self, q: &[f64], qd: &[f64]) -> Result<Vec<f64>, DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        let zero = [0.0; MAX_DOF];
        let n = self.dof();
        let mut tau = vec![0.0; n];
        self.chain
            .rnea(q, qd, &zero[..n], &self.base(false), &mut tau);
        Ok(tau)
    }

    /// Nonlinear effects h(q, q̇) = C(q, q̇) q̇ + g(q) `[N·m]`, so that τ = M q̈ + h.
    pub fn nonlinear_effects(&self, q: &[f64], qd: &[f64]) -> Result<Vec<f64>, DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        let zero = [0.0; MAX_DOF];
        let n = self.dof();
        let mut tau = vec![0.0; n];
        self.chain
            .rnea(q, qd, &zero[..n], &self.base(true), &mut tau);
        Ok(tau)
    }

    /// The joint-space mass matrix M(q) (composite rigid bodies), symmetric positive definite.
    pub fn mass_matrix(&self, q: &[f64]) -> Result<DMatrix<f64>, DynamicsError> {
        let n = self.dof();
        let mut m = vec![0.0; n * n];
        self.mass_matrix_into(q, &mut m)?;
        Ok(DMatrix::from_row_slice(n, n, &m))
    }

    /// M(q) into a caller's row-major buffer of length `dof²` (no allocation).
    pub fn mass_matrix_into(&self, q: &[f64], m: &mut [f64]) -> Result<(), DynamicsError> {
        self.check("q", q)?;
        self.check_out("mass matrix buffer", m.len(), self.dof() * self.dof())?;
        self.chain.crba(q, m);
        Ok(())
    }

    /// Forward dynamics q̈ = M⁻¹ (τ − h(q, q̇)) `[rad/s², …]`, by Cholesky.
    pub fn forward_dynamics(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
    ) -> Result<Vec<f64>, DynamicsError> {
        let mut qdd = vec![0.0; self.dof()];
        self.forward_dynamics_into(q, qd, tau, &mut qdd)?;
        Ok(qdd)
    }

    /// [`Dynamics::forward_dynamics`] into a caller's buffer of length `dof` (no allocation).
    pub fn forward_dynamics_into(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        self.check("tau", tau)?;
        self.check_out("qdd", qdd.len(), self.dof())?;
        self.forward_unchecked(q, qd, tau, qdd)
    }

    pub(crate) fn forward_unchecked(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), DynamicsError> {
        // A stack buffer just large enough for M: clearing the largest costs as much as the solve.
        match self.dof() {
            0..=8 => self.forward_in::<64>(q, qd, tau, qdd),
            9..=14 => self.forward_in::<196>(q, qd, tau, qdd),
            _ => self.forward_in::<{ MAX_DOF * MAX_DOF }>(q, qd, tau, qdd),
        }
    }

    #[inline(always)]
    fn forward_in<const N: usize>(
        &self,
        q: &[f64],
        qd: &[f64],
        tau: &[f64],
        qdd: &mut [f64],
    ) -> Result<(), DynamicsError> {
        let n = self.dof();
        let mut m = [0.0; N];
        let m = &mut m[..n * n];
        self.chain.crba(q, m);
        cholesky(m, n)
            .map_err(|(pivot, value)| DynamicsError::NotPositiveDefinite { pivot, value })?;
        // qdd first holds h = RNEA(q, q̇, 0), then τ − h, then the solution.
        let zero = [0.0; MAX_DOF];
        self.chain.rnea(q, qd, &zero[..n], &self.base(true), qdd);
        for (x, t) in qdd.iter_mut().zip(tau) {
            *x = t - *x;
        }
        cholesky_solve(m, n, qdd);
        Ok(())
    }

    /// Kinetic and potential energy at (q, q̇), summed over every body (rods included).
    pub fn energy(&self, q: &[f64], qd: &[f64]) -> Result<Energy, DynamicsError> {
        self.check("q", q)?;
        self.check("qd", qd)?;
        let (kinetic, potential) = self.chain.energy(q, qd, &self.gravity);
        Ok(Energy { kinetic, potential })
    }

    /// Kinetic energy `[J]`.
    pub fn kinetic_energy(&self, q: &[f64], qd: &[f64]) -> Result<f64, DynamicsError> {
        self.energy(q, qd).map(|e| e.kinetic)
    }

    /// Potential energy `[J]`, `−Σ m gᵀ c`.
    pub fn potential_energy(&self, q: &[f64]) -> Result<f64, DynamicsError> {
        self.check("q", q)?;
        let zero = [0.0; MAX_DOF];
        Ok(self.chain.energy(q, &zero[..self.dof()], &self.gravity).1)
    }
}

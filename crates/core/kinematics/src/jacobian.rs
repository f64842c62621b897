//! Analytic Jacobians and Yoshikawa manipulability.

use crate::arm::{Arm, JointAxis, Visit, MAX_DOF};
use crate::error::KinematicsError;
use crate::pose::Pose;
use nalgebra::{Matrix3, Matrix3xX, Matrix6xX, SMatrix, Vector3};
use pbt_model::{Mode, ModeString};

struct Axes {
    axes: [JointAxis; MAX_DOF],
}

impl Visit for Axes {
    #[inline]
    fn joint(&mut self, index: usize, axis: JointAxis) {
        self.axes[index] = axis;
    }
}

impl Axes {
    fn new() -> Self {
        Axes {
            axes: [JointAxis::Scissor {
                axis: Vector3::zeros(),
                rate: 0.0,
            }; MAX_DOF],
        }
    }
}

/// Accumulates `J Jᵀ` during the forward pass without storing J: a revolute column is
/// `c = a × (p − o) = −([p]× a + b)` with `b = a × o`, so `Σ c cᵀ = P A Pᵀ + P C + Cᵀ Pᵀ + B`
/// with `P = [p]×`, `A = Σ a aᵀ`, `C = Σ a bᵀ`, `B = Σ b bᵀ`; scissor columns add directly.
struct JjtSums {
    a: Matrix3<f64>,
    c: Matrix3<f64>,
    b: Matrix3<f64>,
    direct: Matrix3<f64>,
}

impl Visit for JjtSums {
    #[inline]
    fn joint(&mut self, _index: usize, axis: JointAxis) {
        match axis {
            JointAxis::Revolute { origin, axis } => {
                let b = axis.cross(&origin);
                self.a += axis * axis.transpose();
                self.c += axis * b.transpose();
                self.b += b * b.transpose();
            }
            JointAxis::Scissor { axis, rate } => {
                self.direct += axis * axis.transpose() * (rate * rate);
            }
        }
    }
}

impl JjtSums {
    fn new() -> Self {
        JjtSums {
            a: Matrix3::zeros(),
            c: Matrix3::zeros(),
            b: Matrix3::zeros(),
            direct: Matrix3::zeros(),
        }
    }

    /// `J Jᵀ` at the point `p` the translational Jacobian is taken at.
    #[inline]
    fn jjt(&self, p: &Vector3<f64>) -> Matrix3<f64> {
        let p = p.cross_matrix();
        let pc = p * self.c;
        p * self.a * p.transpose() + pc + pc.transpose() + self.b + self.direct
    }
}

/// Translational manipulability `w = sqrt(det(J Jᵀ))` of a 3×n Jacobian (0 when rank < 3).
pub fn manipulability_of(jjt: &Matrix3<f64>) -> f64 {
    jjt.determinant().max(0.0).sqrt()
}

impl Arm {
    /// End-effector pose and the translational Jacobian in a fixed buffer (first `dof` columns).
    #[inline]
    pub(crate) fn jacobian_fixed(
        &self,
        q: &[f64],
        modes: &[Mode],
    ) -> (Pose, SMatrix<f64, 3, MAX_DOF>) {
        let mut v = Axes::new();
        let pose = self.walk(q, modes, &mut v);
        let mut j = SMatrix::<f64, 3, MAX_DOF>::zeros();
        for (k, a) in v.axes.iter().take(self.dof()).enumerate() {
            let col = match *a {
                JointAxis::Revolute { origin, axis } => axis.cross(&(pose.p - origin)),
                JointAxis::Scissor { axis, rate } => axis * rate,
            };
            j.set_column(k, &col);
        }
        (pose, j)
    }

    /// End-effector pose and `J Jᵀ` (3×3) in one forward pass, without forming J.
    #[inline]
    pub(crate) fn ee_and_jjt(&self, q: &[f64], modes: &[Mode]) -> (Pose, Matrix3<f64>) {
        let mut v = JjtSums::new();
        let pose = self.walk(q, modes, &mut v);
        (pose, v.jjt(&pose.p))
    }

    /// End-effector position and its manipulability in one forward pass (what workspace
    /// sampling needs per sample).
    pub fn ee_and_manipulability(
        &self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<(Vector3<f64>, f64), KinematicsError> {
        self.check(q, modes)?;
        let (pose, jjt) = self.ee_and_jjt(q, modes.modes());
        Ok((pose.p, manipulability_of(&jjt)))
    }

    /// The host arm alone: its flange origin (DH frame 6) and the manipulability of the 6 host
    /// joints there; `None` without a host arm. `q` starts with the host joints (the rest is
    /// ignored).
    pub fn host_flange_and_manipulability(
        &self,
        q: &[f64],
    ) -> Result<Option<(Vector3<f64>, f64)>, KinematicsError> {
        let Some(h) = &self.spec().host else {
            return Ok(None);
        };
        if q.len() < 6 {
            return Err(KinematicsError::JointCount {
                got: q.len(),
                expected: 6,
                layout: "[q1, …, q6] of the host arm".into(),
            });
        }
        if let Some((index, value)) = q[..6].iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(KinematicsError::NonFinite {
                index,
                value: *value,
            });
        }
        let mut v = JjtSums::new();
        let pose = Self::walk_host(h, q, &mut v);
        Ok(Some((pose.p, manipulability_of(&v.jjt(&pose.p)))))
    }

    /// Translational Jacobian `∂p_ee/∂q` (3×n).
    pub fn jacobian(
        &self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Matrix3xX<f64>, KinematicsError> {
        self.check(q, modes)?;
        let (_, j) = self.jacobian_fixed(q, modes.modes());
        Ok(Matrix3xX::from_fn(self.dof(), |r, c| j[(r, c)]))
    }

    /// Geometric Jacobian (6×n): rows 0–2 linear velocity of the end effector, rows 3–5 angular
    /// velocity, both in the world frame.
    pub fn geometric_jacobian(
        &self,
        q: &[f64],
        modes: &ModeString,
    ) -> Result<Matrix6xX<f64>, KinematicsError> {
        self.check(q, modes)?;
        let mut v = Axes::new();
        let pose = self.walk(q, modes.modes(), &mut v);
        let mut j = Matrix6xX::zeros(self.dof());
        for (k, a) in v.axes.iter().take(self.dof()).enumerate() {
            let (lin, ang) = match *a {
                JointAxis::Revolute { origin, axis } => (axis.cross(&(pose.p - origin)), axis),
                JointAxis::Scissor { axis, rate } => (axis * rate, Vector3::zeros()),
            };
            j.fixed_view_mut::<3, 1>(0, k).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, k).copy_from(&ang);
        }
        Ok(j)
    }

    /// Yoshikawa translational manipulability `sqrt(det(J Jᵀ))`, J the 3×n translational Jacobian.
    pub fn manipulability(&self, q: &[f64], modes: &ModeString) -> Result<f64, KinematicsError> {
        self.check(q, modes)?;
        let (_, jjt) = self.ee_and_jjt(q, modes.modes());
        Ok(manipulability_of(&jjt))
    }
}

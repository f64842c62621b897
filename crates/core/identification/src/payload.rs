//! A payload's mass alone, with everything else known: `τ − τ_model = y_m m`.

use crate::solve::Prepared;
use crate::IdentError;
use pbt_dynamics::Dynamics;
use pbt_model::ArmSpec;
use pbt_model::ModeString;

/// The estimated payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadEstimate {
    /// Mass `[kg]`.
    pub mass_kg: f64,
    /// Its standard deviation `[kg]`.
    pub std_kg: f64,
    /// Rows used.
    pub rows: usize,
}

/// Estimates the point mass at the tool (`spec.tool_offset` beyond the last unit) from
/// `data`, with the arm's own bodies known (`spec` without a payload) and `extra` the joint
/// terms' torque per sample the model adds (friction, armature; zero when unknown). Rows are
/// the joints in `rows`, samples from `trim` to the end minus `trim`.
pub fn payload(
    spec: &ArmSpec,
    modes: &ModeString,
    data: &Prepared,
    rows: &[usize],
    trim: usize,
    extra: &dyn Fn(usize, usize) -> f64,
) -> Result<PayloadEstimate, IdentError> {
    let mut bare = spec.clone();
    bare.payload = 0.0;
    let mut unit = spec.clone();
    unit.payload = 1.0;
    let d0 = Dynamics::new(&bare, modes)?;
    let d1 = Dynamics::new(&unit, modes)?;
    let len = data.t.len();
    if len <= 2 * trim {
        return Err(IdentError::Samples(format!(
            "{len} samples, {trim} trimmed at each end"
        )));
    }
    let (mut yy, mut yr, mut rr, mut m) = (0.0, 0.0, 0.0, 0usize);
    for s in trim..len - trim {
        let (q, qd, qdd) = (&data.q[s], &data.qd[s], &data.qdd[s]);
        let t0 = d0.inverse_dynamics(q, qd, qdd)?;
        let t1 = d1.inverse_dynamics(q, qd, qdd)?;
        for &j in rows {
            let y = t1[j] - t0[j];
            let r = data.tau[s][j] - t0[j] - extra(s, j);
            yy += y * y;
            yr += y * r;
            rr += r * r;
            m += 1;
        }
    }
    if m < 2 || yy == 0.0 {
        return Err(IdentError::TooFewRows { rows: m, params: 1 });
    }
    let mass = yr / yy;
    let sse = (rr - 2.0 * mass * yr + mass * mass * yy).max(0.0);
    Ok(PayloadEstimate {
        mass_kg: mass,
        std_kg: (sse / (m - 1) as f64 / yy).sqrt(),
        rows: m,
    })
}

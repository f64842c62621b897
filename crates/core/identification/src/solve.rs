//! Stacking recorded motion into `A β = b` and solving it by weighted least squares (faer).

use crate::filter::{derivative, Butterworth};
use crate::{BaseParameters, IdentError};
use faer::prelude::*;
use faer::Mat;
use pbt_dynamics::Regressor;

/// A recorded motion, sample by sample: times, joint positions, velocities (measured, or
/// `None` to differentiate the positions) and joint torques (q layout; only the measured
/// joints' entries are read).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// Sample times `[s]`, increasing.
    pub t: Vec<f64>,
    /// q per sample.
    pub q: Vec<Vec<f64>>,
    /// q̇ per sample, if measured.
    pub qd: Option<Vec<Vec<f64>>>,
    /// τ per sample `[N·m]`.
    pub tau: Vec<Vec<f64>>,
}

/// The filtered states and torques the regressor is evaluated on.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// Sample times `[s]`.
    pub t: Vec<f64>,
    /// Filtered q per sample.
    pub q: Vec<Vec<f64>>,
    /// Filtered q̇.
    pub qd: Vec<Vec<f64>>,
    /// q̈: the filtered q̇ differentiated and filtered again.
    pub qdd: Vec<Vec<f64>>,
    /// τ as measured.
    pub tau: Vec<Vec<f64>>,
}

fn columns(x: &[Vec<f64>], n: usize) -> Vec<Vec<f64>> {
    (0..n).map(|j| x.iter().map(|s| s[j]).collect()).collect()
}

fn rows(cols: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let len = cols.first().map_or(0, Vec::len);
    (0..len)
        .map(|i| cols.iter().map(|c| c[i]).collect())
        .collect()
}

impl Recording {
    /// Filters q and q̇ with a zero-phase Butterworth of `cutoff_hz` (the sample rate is the
    /// recording's mean) and differentiates q̇ into q̈ (filtered again); τ stays as measured.
    pub fn prepare(&self, cutoff_hz: f64) -> Result<Prepared, IdentError> {
        let len = self.t.len();
        let bad = |why: String| Err(IdentError::Samples(why));
        if len < 10 {
            return bad(format!("{len} samples; at least 10 are needed"));
        }
        let n = self.q[0].len();
        if self.q.len() != len || self.tau.len() != len {
            return bad(format!(
                "{len} times, {} positions, {} torques",
                self.q.len(),
                self.tau.len()
            ));
        }
        if let Some(i) = (1..len).find(|&i| self.t[i] <= self.t[i - 1]) {
            return bad(format!("time goes back or stands at sample {i}"));
        }
        let rate = (len - 1) as f64 / (self.t[len - 1] - self.t[0]);
        let f = Butterworth::new(cutoff_hz, rate)?;
        let q: Vec<Vec<f64>> = columns(&self.q, n).iter().map(|c| f.filtfilt(c)).collect();
        let qd: Vec<Vec<f64>> = match &self.qd {
            Some(v) => columns(v, n).iter().map(|c| f.filtfilt(c)).collect(),
            None => q.iter().map(|c| derivative(&self.t, c)).collect(),
        };
        let qdd: Vec<Vec<f64>> = qd
            .iter()
            .map(|c| f.filtfilt(&derivative(&self.t, c)))
            .collect();
        // τ is left as measured: its noise averages out in the least squares, while a low-pass
        // would smear the Coulomb friction's step at every reversal that the regressor (built
        // on sign(q̇)) keeps sharp, and bias friction and gravity terms (5–15 % here).
        Ok(Prepared {
            t: self.t.clone(),
            q: rows(&q),
            qd: rows(&qd),
            qdd: rows(&qdd),
            tau: self.tau.clone(),
        })
    }
}

/// How [`identify`] uses the data.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Samples dropped at each end (the filter's edges). By default, 100.
    pub trim: usize,
    /// Every `stride`-th sample is stacked. By default, 1.
    pub stride: usize,
    /// Weight each joint's rows by the inverse of its residual's standard deviation from a
    /// first, unweighted solve. By default, true.
    pub weighted: bool,
    /// A joint's row is left out while the joint moves slower than this `[rad/s]`: there the
    /// sign of a noisy q̇ (the Coulomb term's) is a guess. By default, 0.02 rad/s.
    pub min_speed: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            trim: 100,
            stride: 1,
            weighted: true,
            min_speed: 0.02,
        }
    }
}

/// What [`identify`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Identification {
    /// Estimated base parameters, in [`BaseParameters::independent`]'s order.
    pub beta: Vec<f64>,
    /// Their standard deviations (from the weighted residual).
    pub std: Vec<f64>,
    /// The base parameters of the prior π (the config's model), for comparison.
    pub prior_beta: Vec<f64>,
    /// The full π: identified where identifiable, the prior elsewhere.
    pub pi: Vec<f64>,
    /// Condition number of the stacked base regressor, columns scaled to unit norm.
    pub condition: f64,
    /// Per measured joint: (joint, RMS residual, RMS torque) `[N·m]`.
    pub residual: Vec<(usize, f64, f64)>,
    /// Rows stacked (samples × measured joints).
    pub rows: usize,
}

/// A stacked system: the base regressor's rows and the torques, per measured joint.
#[derive(Debug, Clone)]
pub struct Stack {
    /// `rows × base` regressor.
    pub a: Mat<f64>,
    /// `rows` torques.
    pub b: Vec<f64>,
    /// Measured joint of each row.
    pub joint: Vec<usize>,
}

/// Stacks the base regressor of `data` (every `stride`-th sample after `trim`).
pub fn stack(
    regressor: &Regressor,
    base: &BaseParameters,
    data: &Prepared,
    options: &Options,
) -> Result<Stack, IdentError> {
    let (n, p) = (regressor.dof(), regressor.len());
    let len = data.t.len();
    if len <= 2 * options.trim {
        return Err(IdentError::Samples(format!(
            "{len} samples, {} trimmed at each end",
            options.trim
        )));
    }
    let picks: Vec<usize> = (options.trim..len - options.trim)
        .step_by(options.stride.max(1))
        .collect();
    let moving = |s: usize, j: usize| data.qd[s][j].abs() >= options.min_speed;
    let m = picks
        .iter()
        .map(|&s| base.rows.iter().filter(|&&j| moving(s, j)).count())
        .sum::<usize>();
    if m < base.len() {
        return Err(IdentError::TooFewRows {
            rows: m,
            params: base.len(),
        });
    }
    let mut a = Mat::<f64>::zeros(m, base.len());
    let mut b = vec![0.0; m];
    let mut joint = vec![0; m];
    let mut y = vec![0.0; n * p];
    let mut row = 0;
    for &s in &picks {
        regressor.compute_into(&data.q[s], &data.qd[s], &data.qdd[s], &mut y)?;
        for &j in base.rows.iter().filter(|&&j| moving(s, j)) {
            for (c, &col) in base.independent.iter().enumerate() {
                a[(row, c)] = y[j * p + col];
            }
            b[row] = data.tau[s][j];
            joint[row] = j;
            row += 1;
        }
    }
    Ok(Stack { a, b, joint })
}

/// Least squares `min ‖W (A β − b)‖` by faer's column-pivoted QR; returns β and the diagonal
/// of `(AᵀW²A)⁻¹`.
fn solve(a: &Mat<f64>, b: &[f64], w: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (m, r) = (a.nrows(), a.ncols());
    let aw = Mat::from_fn(m, r, |i, j| a[(i, j)] * w[i]);
    let bw = Mat::from_fn(m, 1, |i, _| b[i] * w[i]);
    let qr = aw.col_piv_qr();
    let x = qr.solve_lstsq(&bw);
    let beta: Vec<f64> = (0..r).map(|i| x[(i, 0)]).collect();
    // (AᵀA)⁻¹ = P R⁻¹ R⁻ᵀ Pᵀ: the row norms of R⁻¹, put back in column order.
    let rr = qr.thin_R();
    let mut inv = vec![0.0; r * r];
    for j in 0..r {
        for i in (0..=j).rev() {
            let mut s = if i == j { 1.0 } else { 0.0 };
            for l in i + 1..=j {
                s -= rr[(i, l)] * inv[l * r + j];
            }
            inv[i * r + j] = s / rr[(i, i)];
        }
    }
    let (fwd, _) = qr.P().arrays();
    let mut diag = vec![0.0; r];
    for (i, &c) in fwd.iter().enumerate() {
        diag[c] = (0..r).map(|k| inv[i * r + k].powi(2)).sum();
    }
    (beta, diag)
}

/// Condition number of `A` with its columns scaled to unit norm (faer's singular values).
pub fn condition(a: &Mat<f64>) -> f64 {
    let (m, r) = (a.nrows(), a.ncols());
    let norms: Vec<f64> = (0..r)
        .map(|j| {
            (0..m)
                .map(|i| a[(i, j)].powi(2))
                .sum::<f64>()
                .sqrt()
                .max(1e-300)
        })
        .collect();
    let scaled = Mat::from_fn(m, r, |i, j| a[(i, j)] / norms[j]);
    match scaled.singular_values() {
        Ok(s) if !s.is_empty() => {
            let hi = s.iter().cloned().fold(0.0, f64::max);
            let lo = s.iter().cloned().fold(f64::INFINITY, f64::min);
            hi / lo
        }
        _ => f64::INFINITY,
    }
}

/// Identifies the base parameters from prepared data: stack, solve (weighted if asked), and
/// report with the prior π (the model's parameters) completing the unidentifiable part.
pub fn identify(
    regressor: &Regressor,
    base: &BaseParameters,
    data: &Prepared,
    prior: &[f64],
    options: &Options,
) -> Result<Identification, IdentError> {
    let s = stack(regressor, base, data, options)?;
    identify_stack(base, &s, prior, options)
}

/// [`identify`] on a stack already built.
pub fn identify_stack(
    base: &BaseParameters,
    s: &Stack,
    prior: &[f64],
    options: &Options,
) -> Result<Identification, IdentError> {
    let m = s.b.len();
    let r = base.len();
    if m <= r {
        return Err(IdentError::TooFewRows { rows: m, params: r });
    }
    let residual_of = |beta: &[f64]| -> Vec<f64> {
        (0..m)
            .map(|i| s.b[i] - (0..r).map(|c| s.a[(i, c)] * beta[c]).sum::<f64>())
            .collect()
    };
    let per_joint = |res: &[f64]| -> Vec<(usize, f64, f64)> {
        base.rows
            .iter()
            .map(|&j| {
                let (mut e, mut t, mut k) = (0.0, 0.0, 0usize);
                for i in (0..m).filter(|&i| s.joint[i] == j) {
                    e += res[i] * res[i];
                    t += s.b[i] * s.b[i];
                    k += 1;
                }
                let k = k.max(1) as f64;
                (j, (e / k).sqrt(), (t / k).sqrt())
            })
            .collect()
    };
    let mut w = vec![1.0; m];
    let (mut beta, mut diag) = solve(&s.a, &s.b, &w);
    if options.weighted {
        let first = per_joint(&residual_of(&beta));
        for (i, wi) in w.iter_mut().enumerate() {
            let sigma = first
                .iter()
                .find(|(j, _, _)| *j == s.joint[i])
                .map_or(1.0, |x| x.1);
            *wi = 1.0 / sigma.max(1e-9);
        }
        (beta, diag) = solve(&s.a, &s.b, &w);
    }
    let res = residual_of(&beta);
    let weighted_sq: f64 = res.iter().zip(&w).map(|(e, w)| (e * w).powi(2)).sum();
    let sigma2 = weighted_sq / (m - r) as f64;
    let std = diag.iter().map(|d| (sigma2 * d).sqrt()).collect();
    let aw = Mat::from_fn(m, r, |i, j| s.a[(i, j)] * w[i]);
    Ok(Identification {
        prior_beta: base.beta(prior),
        pi: base.complete(&beta, prior),
        beta,
        std,
        condition: condition(&aw),
        residual: per_joint(&res),
        rows: m,
    })
}

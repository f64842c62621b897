//! The base (identifiable) parameters of a regressor: which combinations of π the torques of
//! the measured joints determine, found numerically by a column-pivoted QR of regressors
//! stacked at random states.

use crate::IdentError;
use faer::Mat;
use pbt_dynamics::Regressor;
use pbt_model::sampling::SplitMix64;
use pbt_model::{ArmSpec, ModeString};

/// `β = π[independent] + K π[dependent]`: every torque the measured joints can see is
/// `Y[:, independent] β`, whatever the dependent parameters are.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseParameters {
    /// Columns of π that are estimated, in pivot order (best determined first).
    pub independent: Vec<usize>,
    /// Columns of π folded into the independent ones (or seen by no measured joint).
    pub dependent: Vec<usize>,
    /// K, `independent.len() × dependent.len()`, row-major; entries below 1e-10 are 0.
    pub k: Vec<f64>,
    /// The joints whose torques were stacked.
    pub rows: Vec<usize>,
}

impl BaseParameters {
    /// The base parameters of `regressor` (built for `spec` in `modes`) when the torques of the
    /// joints `rows` are measured: `states` random states inside the joint ranges (velocities
    /// and accelerations up to 2 rad/s and 5 rad/s²), columns scaled to unit norm, and a column
    /// counts as dependent when its pivot is below `1e-8` of the first.
    pub fn find(
        regressor: &Regressor,
        spec: &ArmSpec,
        modes: &ModeString,
        rows: &[usize],
        states: usize,
        seed: u64,
    ) -> Result<Self, IdentError> {
        let (n, p) = (regressor.dof(), regressor.len());
        if let Some(r) = rows.iter().find(|&&r| r >= n) {
            return Err(IdentError::Invalid {
                what: "rows",
                why: format!("joint {r} does not exist (the arm has {n})"),
            });
        }
        let (lo, hi) = spec.joint_ranges(modes);
        let mut rng = SplitMix64::new(seed);
        let mut draw = |a: f64, b: f64| a + (b - a) * rng.next_f64();
        let m = states * rows.len();
        let mut a = Mat::<f64>::zeros(m, p);
        let mut y = vec![0.0; n * p];
        for s in 0..states {
            let q: Vec<f64> = lo
                .iter()
                .zip(&hi)
                .map(|(&l, &h)| {
                    let (l, h) = (l.max(-3.0), h.min(3.0));
                    draw(l + 0.02 * (h - l), h - 0.02 * (h - l))
                })
                .collect();
            let qd: Vec<f64> = (0..n).map(|_| draw(-2.0, 2.0)).collect();
            let qdd: Vec<f64> = (0..n).map(|_| draw(-5.0, 5.0)).collect();
            regressor.compute_into(&q, &qd, &qdd, &mut y)?;
            for (ri, &r) in rows.iter().enumerate() {
                for c in 0..p {
                    a[(s * rows.len() + ri, c)] = y[r * p + c];
                }
            }
        }
        Ok(Self::from_stack(a, rows.to_vec()))
    }

    /// The base parameters of a stacked regressor `a` (rows of samples × columns of π).
    pub fn from_stack(mut a: Mat<f64>, rows: Vec<usize>) -> Self {
        let p = a.ncols();
        let norms: Vec<f64> = (0..p)
            .map(|c| {
                (0..a.nrows())
                    .map(|r| a[(r, c)].powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect();
        let biggest = norms.iter().cloned().fold(0.0, f64::max);
        // Columns no measured joint sees are dependent with K = 0; the rest go into the QR.
        let seen: Vec<usize> = (0..p).filter(|&c| norms[c] > 1e-12 * biggest).collect();
        let unseen: Vec<usize> = (0..p).filter(|&c| norms[c] <= 1e-12 * biggest).collect();
        let mut scaled = Mat::<f64>::zeros(a.nrows(), seen.len());
        for (j, &c) in seen.iter().enumerate() {
            for r in 0..a.nrows() {
                scaled[(r, j)] = a[(r, c)] / norms[c];
            }
        }
        a = scaled;
        let qr = a.col_piv_qr();
        let r = qr.thin_R();
        let (fwd, _) = qr.P().arrays();
        let order: Vec<usize> = fwd.iter().map(|&i| seen[i]).collect();
        let size = r.nrows().min(r.ncols());
        let first = if size > 0 { r[(0, 0)].abs() } else { 0.0 };
        let rank = (0..size)
            .take_while(|&i| r[(i, i)].abs() > 1e-8 * first)
            .count();
        let independent: Vec<usize> = order[..rank].to_vec();
        let mut dependent: Vec<usize> = order[rank..].to_vec();
        // K (scaled) = R11⁻¹ R12, by back substitution, then unscaled: D1⁻¹ (R11⁻¹ R12) D2.
        let nd = dependent.len();
        let mut k = vec![0.0; rank * (nd + unseen.len())];
        let width = nd + unseen.len();
        for j in 0..nd {
            for i in (0..rank).rev() {
                let mut x = r[(i, rank + j)];
                for l in i + 1..rank {
                    x -= r[(i, l)] * k[l * width + j];
                }
                k[i * width + j] = x / r[(i, i)];
            }
        }
        for i in 0..rank {
            for j in 0..nd {
                let v = k[i * width + j] * norms[dependent[j]] / norms[independent[i]];
                k[i * width + j] = if v.abs() < 1e-10 { 0.0 } else { v };
            }
        }
        dependent.extend(unseen);
        BaseParameters {
            independent,
            dependent,
            k,
            rows,
        }
    }

    /// Number of base parameters.
    pub fn len(&self) -> usize {
        self.independent.len()
    }

    /// Whether nothing is identifiable.
    pub fn is_empty(&self) -> bool {
        self.independent.is_empty()
    }

    /// β for a full π: `π[independent] + K π[dependent]`.
    pub fn beta(&self, pi: &[f64]) -> Vec<f64> {
        let w = self.dependent.len();
        self.independent
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                pi[c]
                    + self
                        .dependent
                        .iter()
                        .enumerate()
                        .map(|(j, &d)| self.k[i * w + j] * pi[d])
                        .sum::<f64>()
            })
            .collect()
    }

    /// A full π with base parameters `beta` that keeps the dependent entries of `prior`: the
    /// identified arm, completed by the model where the data cannot tell.
    pub fn complete(&self, beta: &[f64], prior: &[f64]) -> Vec<f64> {
        let mut pi = prior.to_vec();
        let from_prior = self.beta(prior);
        for (i, &c) in self.independent.iter().enumerate() {
            pi[c] = prior[c] + beta[i] - from_prior[i];
        }
        pi
    }

    /// β's `i`-th entry written out: `name + 0.25·other + …` with the regressor's names.
    pub fn describe(&self, regressor: &Regressor, i: usize) -> String {
        let names = regressor.layout();
        let w = self.dependent.len();
        let mut s = names[self.independent[i]].name.clone();
        for (j, &d) in self.dependent.iter().enumerate() {
            let v = self.k[i * w + j];
            if v != 0.0 {
                s.push_str(&format!(
                    " {} {:.4}·({})",
                    if v < 0.0 { "−" } else { "+" },
                    v.abs(),
                    names[d].name
                ));
            }
        }
        s
    }
}

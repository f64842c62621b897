//! Excitation trajectories: periodic finite Fourier series per joint, starting and ending each
//! period at rest, chosen for a well-conditioned stacked regressor within the arm's limits.
//!
//! `q_j(t) = q0_j + Σ_l (a_jl / (ω l)) sin(ω l t) − (b_jl / (ω l)) cos(ω l t)`, ω = 2π / T.
//! With `Σ_l a_jl = 0` and `Σ_l l b_jl = 0`, q̇ and q̈ vanish at t = 0 (and every period), so a
//! run can be entered from a plain move to `q(0)` and left standing.

use crate::solve::condition;
use crate::{BaseParameters, IdentError};
use faer::Mat;
use pbt_dynamics::Regressor;
use pbt_model::sampling::SplitMix64;
use std::f64::consts::TAU;

/// One periodic excitation trajectory.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fourier {
    /// Period T `[s]`.
    pub period_s: f64,
    /// Offsets q0 (q layout).
    pub q0: Vec<f64>,
    /// `a[j][l]`: sine coefficients of joint j's velocity, harmonic l + 1 `[rad/s]`.
    pub a: Vec<Vec<f64>>,
    /// `b[j][l]`: cosine coefficients `[rad/s]`.
    pub b: Vec<Vec<f64>>,
}

impl Fourier {
    /// q, q̇, q̈ at time `t` `[s]`.
    pub fn eval(&self, t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let w = TAU / self.period_s;
        let n = self.q0.len();
        let (mut q, mut qd, mut qdd) = (self.q0.clone(), vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            for (l, (&a, &b)) in self.a[j].iter().zip(&self.b[j]).enumerate() {
                let wl = w * (l + 1) as f64;
                let (s, c) = (wl * t).sin_cos();
                q[j] += a / wl * s - b / wl * c;
                qd[j] += a * c + b * s;
                qdd[j] += -a * wl * s + b * wl * c;
            }
        }
        (q, qd, qdd)
    }

    /// Harmonics per joint.
    pub fn harmonics(&self) -> usize {
        self.a.first().map_or(0, Vec::len)
    }

    /// Makes the first harmonic cancel the others at t = 0: q̇(0) = q̈(0) = 0.
    fn rest_at_start(&mut self) {
        for j in 0..self.q0.len() {
            let a: f64 = self.a[j][1..].iter().sum();
            self.a[j][0] = -a;
            let b: f64 = self.b[j][1..]
                .iter()
                .enumerate()
                .map(|(l, b)| (l + 2) as f64 * b)
                .sum();
            self.b[j][0] = -b;
        }
    }
}

/// An excitation file (`pbt excite -o`, a task's `excite` step): the trajectory, its mode
/// string and how many periods run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationFile {
    /// Mode string the excitation is for.
    pub modes: String,
    /// Periods to run.
    pub periods: u32,
    /// The Fourier series.
    #[serde(flatten)]
    pub fourier: Fourier,
}

impl ExcitationFile {
    /// Parses an excitation file's text; errors name the file, line and field.
    pub fn parse(text: &str, path: &std::path::Path) -> Result<Self, pbt_model::ConfigError> {
        let f: ExcitationFile = pbt_model::parse_as(text, path)?;
        let invalid = |field: &str, reason: String| pbt_model::ConfigError::Invalid {
            path: path.to_path_buf(),
            line: None,
            unit: None,
            field: field.to_string(),
            reason,
        };
        let n = f.fourier.q0.len();
        if f.fourier.a.len() != n || f.fourier.b.len() != n {
            return Err(invalid(
                "a",
                format!(
                    "{} and {} rows for {n} joints",
                    f.fourier.a.len(),
                    f.fourier.b.len()
                ),
            ));
        }
        let h = f.fourier.harmonics();
        if f.fourier.a.iter().chain(&f.fourier.b).any(|r| r.len() != h) {
            return Err(invalid("b", format!("every row needs {h} harmonics")));
        }
        if !(f.fourier.period_s > 0.0 && f.fourier.period_s.is_finite()) {
            return Err(invalid(
                "period_s",
                format!("{}: must be positive", f.fourier.period_s),
            ));
        }
        if f.periods == 0 {
            return Err(invalid("periods", "must be at least 1".into()));
        }
        Ok(f)
    }

    /// How long it runs `[s]`.
    pub fn duration_s(&self) -> f64 {
        self.fourier.period_s * f64::from(self.periods)
    }
}

/// The limits an excitation must keep, checked on its sampled grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Joint ranges (q layout) `[rad]`, kept with `margin`.
    pub lo: Vec<f64>,
    /// Upper ends.
    pub hi: Vec<f64>,
    /// Distance kept from the range ends `[rad]`.
    pub margin: f64,
    /// |q̇| bound per joint `[rad/s]`.
    pub qd_max: Vec<f64>,
    /// |q̈| bound per joint `[rad/s²]`.
    pub qdd_max: Vec<f64>,
    /// Joints that move; the others stay at q0 (e.g. the host arm's, or a joint held still).
    pub moving: Vec<bool>,
}

/// How [`optimise`] searches.
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    /// Period `[s]`.
    pub period_s: f64,
    /// Harmonics per joint (≥ 2).
    pub harmonics: usize,
    /// Grid points per period the limits and the condition number are evaluated on.
    pub grid: usize,
    /// Candidates tried.
    pub iterations: usize,
    /// Seed of the search.
    pub seed: u64,
}

impl Default for Search {
    fn default() -> Self {
        Search {
            period_s: 10.0,
            harmonics: 5,
            grid: 100,
            iterations: 300,
            seed: 1,
        }
    }
}

/// The outcome of [`optimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    /// The trajectory.
    pub fourier: Fourier,
    /// Condition number of its stacked base regressor (columns scaled to unit norm).
    pub condition: f64,
    /// Candidates that met every limit.
    pub feasible: usize,
    /// Candidates tried.
    pub tried: usize,
}

/// The caller's check of one grid state (q, q̇, q̈): why it is refused, or `None`.
pub type Accept<'a> = dyn FnMut(&[f64], &[f64], &[f64]) -> Option<String> + 'a;

/// Why a candidate fails a limit, or None.
fn violation(f: &Fourier, limits: &Limits, grid: usize, accept: &mut Accept<'_>) -> Option<String> {
    for g in 0..grid {
        let t = f.period_s * g as f64 / grid as f64;
        let (q, qd, qdd) = f.eval(t);
        for j in 0..q.len() {
            if !limits.moving[j] {
                continue;
            }
            if q[j] < limits.lo[j] + limits.margin || q[j] > limits.hi[j] - limits.margin {
                return Some(format!(
                    "joint {j} leaves its range at t = {t:.2} s ({:.3} rad)",
                    q[j]
                ));
            }
            if qd[j].abs() > limits.qd_max[j] {
                return Some(format!("joint {j} faster than {} rad/s", limits.qd_max[j]));
            }
            if qdd[j].abs() > limits.qdd_max[j] {
                return Some(format!(
                    "joint {j} accelerates beyond {} rad/s²",
                    limits.qdd_max[j]
                ));
            }
        }
        if let Some(why) = accept(&q, &qd, &qdd) {
            return Some(format!("at t = {t:.2} s: {why}"));
        }
    }
    None
}

/// Condition number of the stacked base regressor of `f` on its grid.
pub fn trajectory_condition(
    f: &Fourier,
    regressor: &Regressor,
    base: &BaseParameters,
    grid: usize,
) -> Result<f64, IdentError> {
    let (n, p) = (regressor.dof(), regressor.len());
    let mut a = Mat::<f64>::zeros(grid * base.rows.len(), base.len());
    let mut y = vec![0.0; n * p];
    for g in 0..grid {
        let (q, qd, qdd) = f.eval(f.period_s * g as f64 / grid as f64);
        regressor.compute_into(&q, &qd, &qdd, &mut y)?;
        for (ri, &j) in base.rows.iter().enumerate() {
            for (c, &col) in base.independent.iter().enumerate() {
                a[(g * base.rows.len() + ri, c)] = y[j * p + col];
            }
        }
    }
    Ok(condition(&a))
}

/// Searches for an excitation around `center` (q layout): random candidates scaled to the
/// limits, then a (1+1) evolution strategy on the best, keeping only candidates that meet
/// every limit and `accept` (torques, collisions: the caller's checks on each grid state).
pub fn optimise(
    regressor: &Regressor,
    base: &BaseParameters,
    center: &[f64],
    limits: &Limits,
    search: &Search,
    accept: &mut Accept<'_>,
) -> Result<Excitation, IdentError> {
    let n = center.len();
    if search.harmonics < 2 {
        return Err(IdentError::Invalid {
            what: "harmonics",
            why: format!(
                "{} (at least 2, to start and end at rest)",
                search.harmonics
            ),
        });
    }
    if !(search.period_s > 0.0 && search.period_s.is_finite()) {
        return Err(IdentError::Invalid {
            what: "period",
            why: format!("{} s", search.period_s),
        });
    }
    let h = search.harmonics;
    let w = TAU / search.period_s;
    let mut rng = SplitMix64::new(search.seed);
    // A coefficient's scale: what keeps q̇ and the position swing of its harmonic in bounds.
    let scale: Vec<f64> = (0..n)
        .map(|j| {
            if !limits.moving[j] {
                return 0.0;
            }
            let half = 0.5 * (limits.hi[j] - limits.lo[j] - 2.0 * limits.margin).max(0.0);
            (limits.qd_max[j] / h as f64)
                .min(half * w / h as f64)
                .min(limits.qdd_max[j] / (w * h as f64 * h as f64))
        })
        .collect();
    let candidate = |rng: &mut SplitMix64, from: Option<&Fourier>, step: f64| -> Fourier {
        let mut f = from.cloned().unwrap_or_else(|| Fourier {
            period_s: search.period_s,
            q0: center.to_vec(),
            a: vec![vec![0.0; h]; n],
            b: vec![vec![0.0; h]; n],
        });
        for ((a, b), sc) in f.a.iter_mut().zip(f.b.iter_mut()).zip(&scale) {
            for (al, bl) in a.iter_mut().zip(b.iter_mut()) {
                *al += sc * step * rng.gaussian();
                *bl += sc * step * rng.gaussian();
            }
        }
        f.rest_at_start();
        f
    };
    let mut best: Option<(Fourier, f64)> = None;
    let (mut feasible, mut tried) = (0, 0);
    let mut step = 1.0;
    let mut last_why = String::new();
    for it in 0..search.iterations {
        tried += 1;
        let local = it >= search.iterations / 4 && best.is_some();
        let from = if local {
            best.as_ref().map(|b| &b.0)
        } else {
            None
        };
        let f = candidate(&mut rng, from, if local { step } else { 0.5 });
        if let Some(why) = violation(&f, limits, search.grid, accept) {
            last_why = why;
            if local {
                step = (step * 0.9).max(0.02);
            }
            continue;
        }
        feasible += 1;
        let c = trajectory_condition(&f, regressor, base, search.grid)?;
        if best.as_ref().is_none_or(|b| c < b.1) {
            best = Some((f, c));
            if local {
                step = (step * 1.5).min(1.0);
            }
        } else if local {
            step = (step * 0.9).max(0.02);
        }
    }
    match best {
        Some((fourier, condition)) => Ok(Excitation {
            fourier,
            condition,
            feasible,
            tried,
        }),
        None => Err(IdentError::Infeasible(format!(
            "{tried} candidates, the last: {last_why}"
        ))),
    }
}

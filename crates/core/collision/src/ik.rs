//! Collision-free inverse kinematics: the arm's redundancy (the closed forms' free angle and
//! discrete branches for two units, the null space of the Jacobian for any arm) spent on
//! keeping away from the scene's obstacles.

use crate::model::{Checker, Clearance, CollisionModel, Survey};
use nalgebra::{DMatrix, DVector, Vector3};
use pbt_kinematics::{IkError, IkSolution, NumericIkOptions};
use pbt_model::sampling::SplitMix64;
use pbt_model::{Mode, ModeString};
use std::collections::BTreeMap;
use std::f64::consts::PI;

/// Settings of [`CollisionModel::ik_clear`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClearIkOptions {
    /// Values of the free angle tried per mode string (two units). By default 24.
    pub sweep: usize,
    /// Golden-section steps refining the free angle around the best solutions of a mode
    /// string (on the soft minimum of the pieces' gaps). By default 14 (the sweep's step
    /// shrinks to 0.1 %).
    pub refine_iterations: usize,
    /// How many of a mode string's best solutions are refined. By default 2.
    pub refine_best: usize,
    /// Solutions returned at most. By default 8.
    pub max_solutions: usize,
    /// Solutions whose joints all differ by less than this are one `[rad]`. By default 0.2.
    pub distinct_rad: f64,
    /// The numeric solver (arms without a closed form), and its starts' first seed.
    pub numeric: NumericIkOptions,
    /// Numeric starts (seeds `numeric.seed`, `+1`, …). By default 6.
    pub starts: u64,
    /// Null-space steps raising the clearance after each numeric solution. By default 40.
    pub null_space_steps: usize,
    /// Extra numeric starts tried first, each the first joints of a configuration, e.g. a
    /// scene's nominal host poses. The joints a guess leaves out (the PBT units') start at each
    /// of [`UNIT_SEEDS`] in turn, so that a bent wrist is found from a host pose as readily as a
    /// straight one. By default none.
    pub initial_guesses: Vec<Vec<f64>>,
}

impl Default for ClearIkOptions {
    fn default() -> Self {
        ClearIkOptions {
            sweep: 24,
            refine_iterations: 14,
            refine_best: 2,
            max_solutions: 8,
            distinct_rad: 0.2,
            numeric: NumericIkOptions::default(),
            starts: 6,
            null_space_steps: 40,
            initial_guesses: Vec::new(),
        }
    }
}

/// The (φ, θ) starts every PBT unit takes in turn when an initial guess leaves its joints
/// out: straight, and bent either way (1.5 rad) with the base turned by quarter turns.
pub const UNIT_SEEDS: [(f64, f64); 9] = [
    (0.0, 0.0),
    (0.0, 1.5),
    (0.0, -1.5),
    (PI / 2.0, 1.5),
    (PI / 2.0, -1.5),
    (-PI / 2.0, 1.5),
    (-PI / 2.0, -1.5),
    (PI, 1.5),
    (PI, -1.5),
];

/// A collision-free solution with its clearance.
#[derive(Debug, Clone, PartialEq)]
pub struct ClearSolution {
    /// The configuration (modes, q, residual, manipulability).
    pub solution: IkSolution,
    /// The closest obstacle and the gap to it (every piece of the arm); `None` in a scene
    /// without obstacles.
    pub clearance: Option<Clearance>,
    /// The closed form's free angle it was found at (two units), else `None`.
    pub free: Option<f64>,
    /// Every piece's gap to its nearest obstacle, ascending: the order solutions are sorted in
    /// (smallest gap first, ties broken by the next).
    pub gaps: Vec<f64>,
}

impl ClearSolution {
    /// The gap to the nearest obstacle, `+∞` without obstacles.
    pub fn gap(&self) -> f64 {
        self.clearance.map_or(f64::INFINITY, |c| c.distance)
    }
}

/// Why no collision-free configuration was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ClearIkError {
    /// The target is not reachable at all, obstacles aside.
    #[error(transparent)]
    Ik(#[from] IkError),
    /// Configurations reach the target, but each of them collides.
    #[error("every branch collides with {}: {tried} configurations reaching the target tried (modes {modes}{})", blockers(.objects), self_note(*.self_collisions))]
    Blocked {
        /// Mode strings searched.
        modes: String,
        /// Configurations tried.
        tried: usize,
        /// Obstacles hit, with how many configurations hit each, most first.
        objects: Vec<(String, usize)>,
        /// Configurations clear of the scene but touching themselves.
        self_collisions: usize,
    },
}

fn blockers(objects: &[(String, usize)]) -> String {
    match objects {
        [] => "the arm itself".into(),
        [(name, _)] => format!("`{name}`"),
        more => more
            .iter()
            .map(|(n, c)| format!("`{n}` ({c})"))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

fn self_note(n: usize) -> String {
    if n == 0 {
        String::new()
    } else {
        format!("; {n} clear of the scene touch the arm itself")
    }
}

/// What one configuration is.
enum Verdict {
    /// Clear of the scene and of itself: the nearest obstacle, and the leximin key.
    Clear(Option<Clearance>, Vec<f64>),
    Hits(usize),
    SelfHit,
}

/// Width of the soft minimum the continuous searches climb `[m]`.
const SOFT_MIN_M: f64 = 0.005;

/// Solutions compare by their pieces' gaps sorted ascending: the smallest gap, then the next
/// one, … (leximin). The first pieces of the chain hang from the fixed base and keep the same
/// gap in every solution (unit 1's motor sits 5 mm over the reference tables); comparing only
/// the minimum would call such solutions equal however far the rest of the arm is.
fn leximin_cmp(a: &[f64], b: &[f64]) -> std::cmp::Ordering {
    for (x, y) in a.iter().zip(b) {
        if (x - y).abs() > 1e-9 {
            return x.total_cmp(y);
        }
    }
    std::cmp::Ordering::Equal
}

/// A smooth stand-in for the leximin order: `−τ log Σ exp(−gᵢ/τ)` over the finite gaps (every
/// piece pulls, the nearest the most); `+∞` without obstacles.
fn soft_min(gaps: &[f64]) -> f64 {
    let finite = || gaps.iter().copied().filter(|g| g.is_finite());
    let Some(lo) = finite().reduce(f64::min) else {
        return f64::INFINITY;
    };
    let sum: f64 = finite().map(|g| (-(g - lo) / SOFT_MIN_M).exp()).sum();
    lo - SOFT_MIN_M * sum.ln()
}

fn judge(checker: &mut Checker<'_>, q: &[f64], modes: &ModeString) -> Result<Verdict, IkError> {
    let mut gaps = Vec::new();
    Ok(match checker.survey(q, modes, &mut gaps)? {
        Survey::Contact(c) => Verdict::Hits(c.object),
        Survey::SelfContact(_) => Verdict::SelfHit,
        Survey::Clear(nearest) => {
            gaps.sort_by(f64::total_cmp);
            Verdict::Clear(nearest, gaps)
        }
    })
}

/// What the continuous searches climb: the soft minimum of the pieces' gaps, `−∞` when the
/// arm touches itself (a colliding configuration still has a gradient out of the obstacle).
fn objective(checker: &mut Checker<'_>, q: &[f64], modes: &ModeString) -> f64 {
    let mut gaps = Vec::new();
    match checker.gaps_and_self_contact(q, modes, &mut gaps) {
        Ok(false) => soft_min(&gaps),
        _ => f64::NEG_INFINITY,
    }
}

fn shape_of(capsules: &[crate::ArmCapsule]) -> Vec<[f64; 6]> {
    capsules
        .iter()
        .map(|c| [c.a.x, c.a.y, c.a.z, c.b.x, c.b.y, c.b.z])
        .collect()
}

/// Every capsule end within 0.1 mm.
fn same_shape(a: &[[f64; 6]], b: &[[f64; 6]]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.iter().zip(y).all(|(u, v)| (u - v).abs() < 1e-4))
}

fn joint_gap(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| pbt_kinematics::wrap_angle(x - y).abs())
        .fold(0.0, f64::max)
}

#[derive(Default)]
struct Tally {
    tried: usize,
    objects: BTreeMap<usize, usize>,
    self_collisions: usize,
}

impl CollisionModel {
    /// Configurations reaching `target` clear of the scene (and of the arm itself), farthest
    /// from the obstacles first — by the smallest of the pieces' gaps, then the next smallest,
    /// … (leximin), then manipulability — one per shape; in `modes`, or every mode string
    /// when `None`.
    /// Two units without a host: every closed-form branch over a sweep of the free angle, the
    /// best of each refined by golden section on the free angle. Other arms: numeric IK from
    /// several starts, then steps in the Jacobian's null space that raise the clearance while
    /// the end effector stays on the target.
    pub fn ik_clear(
        &self,
        target: &Vector3<f64>,
        modes: Option<&ModeString>,
        options: &ClearIkOptions,
    ) -> Result<Vec<ClearSolution>, ClearIkError> {
        let spec = self.arm().spec();
        let all: Vec<ModeString> = match modes {
            Some(m) => vec![*m],
            None => ModeString::enumerate(spec.n_units()),
        };
        let closed_form = spec.n_units() == 2 && spec.host.is_none();
        let mut checker = self.checker();
        let mut tally = Tally::default();
        let mut found: Vec<ClearSolution> = Vec::new();
        let mut first_err = None;
        for m in &all {
            let r = if closed_form {
                self.sweep_closed_form(&mut checker, target, m, options, &mut tally)
            } else {
                self.numeric_clear(&mut checker, target, m, options, &mut tally)
            };
            match r {
                Ok(s) => found.extend(s),
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        if found.is_empty() {
            if tally.tried == 0 {
                return Err(first_err
                    .unwrap_or(IkError::NoClosedForm {
                        units: spec.n_units(),
                        host: "",
                    })
                    .into());
            }
            let mut objects: Vec<(String, usize)> = tally
                .objects
                .iter()
                .map(|(o, c)| (self.object_name(*o).to_string(), *c))
                .collect();
            objects.sort_by_key(|o| std::cmp::Reverse(o.1));
            return Err(ClearIkError::Blocked {
                modes: all
                    .iter()
                    .map(ModeString::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
                tried: tally.tried,
                objects,
                self_collisions: tally.self_collisions,
            });
        }
        found.sort_by(|a, b| {
            b.gap().total_cmp(&a.gap()).then(
                b.solution
                    .manipulability
                    .total_cmp(&a.solution.manipulability),
            )
        });
        // One of each shape: near-equal joints, or the same capsules reached another way (in B,
        // φ + π with −θ is the same pose of the links).
        let mut kept: Vec<(ClearSolution, Vec<[f64; 6]>)> = Vec::new();
        for s in found {
            if kept.len() >= options.max_solutions {
                break;
            }
            let shape = shape_of(
                checker
                    .capsules(&s.solution.q, &s.solution.modes)
                    .map_err(IkError::from)?,
            );
            let same = kept.iter().any(|(k, k_shape)| {
                k.solution.modes == s.solution.modes
                    && (joint_gap(&k.solution.q, &s.solution.q) < options.distinct_rad
                        || same_shape(k_shape, &shape))
            });
            if !same {
                kept.push((s, shape));
            }
        }
        Ok(kept.into_iter().map(|(s, _)| s).collect())
    }

    fn free_range(modes: &ModeString) -> (f64, f64, bool) {
        match modes.modes() {
            [Mode::Prismatic, Mode::Prismatic] => (0.0, PI, false),
            _ => (-PI, PI, true),
        }
    }

    fn sweep_closed_form(
        &self,
        checker: &mut Checker<'_>,
        target: &Vector3<f64>,
        modes: &ModeString,
        options: &ClearIkOptions,
        tally: &mut Tally,
    ) -> Result<Vec<ClearSolution>, IkError> {
        let arm = self.arm();
        let (lo, hi, periodic) = Self::free_range(modes);
        // Where the free angle only spins a unit about its own axis (PB and BP with the axis
        // model), every value gives the same capsules: one value is the whole sweep.
        let spins = self.free_angle_only_spins(checker, target, modes, lo)?;
        let k = if spins { 1 } else { options.sweep.max(1) };
        let step = (hi - lo)
            / if periodic {
                k as f64
            } else {
                (k - 1).max(1) as f64
            };
        let mut candidates: Vec<(f64, IkSolution, Vec<f64>)> = Vec::new();
        let mut first_err = None;
        for i in 0..k {
            let free = lo + step * i as f64;
            let sols = match arm.ik_analytic(target, modes, Some(free)) {
                Ok(s) => s,
                Err(e) => {
                    first_err.get_or_insert(e);
                    continue;
                }
            };
            for s in sols {
                tally.tried += 1;
                match judge(checker, &s.q, modes)? {
                    Verdict::Clear(_, key) => candidates.push((free, s, key)),
                    Verdict::Hits(o) => *tally.objects.entry(o).or_default() += 1,
                    Verdict::SelfHit => tally.self_collisions += 1,
                }
            }
        }
        if candidates.is_empty() && tally.tried == 0 {
            return Err(first_err.unwrap_or(IkError::NoClosedForm { units: 2, host: "" }));
        }
        candidates.sort_by(|a, b| leximin_cmp(&b.2, &a.2));
        let mut picked: Vec<(f64, IkSolution, Vec<f64>)> = Vec::new();
        for c in candidates {
            if picked.len() >= options.max_solutions {
                break;
            }
            if picked
                .iter()
                .all(|p| joint_gap(&p.1.q, &c.1.q) >= options.distinct_rad)
            {
                picked.push(c);
            }
        }
        let mut out = Vec::with_capacity(picked.len());
        for (rank, (free, sol, key)) in picked.into_iter().enumerate() {
            let worth =
                !spins && rank < options.refine_best && key.first().is_some_and(|g| g.is_finite());
            let (free, sol) = if worth {
                self.refine(checker, target, modes, free, sol, step, options)
            } else {
                (free, sol)
            };
            // Refinement keeps only collision-free improvements, so this is clear.
            if let Verdict::Clear(clearance, gaps) = judge(checker, &sol.q, modes)? {
                out.push(ClearSolution {
                    solution: sol,
                    clearance,
                    free: Some(free),
                    gaps,
                });
            }
        }
        Ok(out)
    }

    /// Whether two values of the free angle give the same capsules for every branch.
    fn free_angle_only_spins(
        &self,
        checker: &mut Checker<'_>,
        target: &Vector3<f64>,
        modes: &ModeString,
        at: f64,
    ) -> Result<bool, IkError> {
        let arm = self.arm();
        let (Ok(a), Ok(b)) = (
            arm.ik_analytic(target, modes, Some(at)),
            arm.ik_analytic(target, modes, Some(at + 1.0)),
        ) else {
            return Ok(false);
        };
        if a.len() != b.len() || a.is_empty() {
            return Ok(false);
        }
        let mut shapes = |sols: &[IkSolution]| -> Result<Vec<Vec<[f64; 6]>>, IkError> {
            sols.iter()
                .map(|s| Ok(shape_of(checker.capsules(&s.q, modes)?)))
                .collect()
        };
        let (sa, sb) = (shapes(&a)?, shapes(&b)?);
        Ok(sb.iter().all(|x| sa.iter().any(|y| same_shape(x, y))))
    }

    /// Golden-section search of the free angle in `free ± step`, following the branch nearest
    /// to `sol`; keeps the start when nothing better is found.
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        checker: &mut Checker<'_>,
        target: &Vector3<f64>,
        modes: &ModeString,
        free: f64,
        sol: IkSolution,
        step: f64,
        options: &ClearIkOptions,
    ) -> (f64, IkSolution) {
        let (lo_limit, hi_limit, periodic) = Self::free_range(modes);
        let arm = self.arm();
        let reference = sol.q.clone();
        let start_gap = objective(checker, &sol.q, modes);
        let mut eval = |f: f64| -> Option<(f64, IkSolution)> {
            let f = if periodic {
                f
            } else {
                f.clamp(lo_limit, hi_limit)
            };
            let sols = arm.ik_analytic(target, modes, Some(f)).ok()?;
            let s = sols.into_iter().min_by(|a, b| {
                joint_gap(&a.q, &reference).total_cmp(&joint_gap(&b.q, &reference))
            })?;
            if joint_gap(&s.q, &reference) > 4.0 * step + 0.5 {
                return None;
            }
            if checker.collides(&s.q, modes).ok()?.is_some() {
                return Some((f64::NEG_INFINITY, s));
            }
            Some((objective(checker, &s.q, modes), s))
        };
        let mut best = (start_gap, free, sol);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let (mut a, mut b) = (free - step, free + step);
        let mut c = b - g * (b - a);
        let mut d = a + g * (b - a);
        let mut fc = eval(c);
        let mut fd = eval(d);
        for _ in 0..options.refine_iterations {
            let vc = fc.as_ref().map_or(f64::NEG_INFINITY, |x| x.0);
            let vd = fd.as_ref().map_or(f64::NEG_INFINITY, |x| x.0);
            for (v, x, at) in [(vc, &fc, c), (vd, &fd, d)] {
                if let Some((_, s)) = x {
                    if v > best.0 {
                        best = (v, at, s.clone());
                    }
                }
            }
            if vc >= vd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = eval(c);
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = eval(d);
            }
        }
        let free = if periodic {
            pbt_kinematics::wrap_angle(best.1)
        } else {
            best.1.clamp(lo_limit, hi_limit)
        };
        (free, best.2)
    }

    fn numeric_clear(
        &self,
        checker: &mut Checker<'_>,
        target: &Vector3<f64>,
        modes: &ModeString,
        options: &ClearIkOptions,
        tally: &mut Tally,
    ) -> Result<Vec<ClearSolution>, IkError> {
        let arm = self.arm();
        let mut out = Vec::new();
        let mut first_err = None;
        let (lo, hi) = arm.spec().joint_ranges(modes);
        let mut rng = SplitMix64::new(options.numeric.seed);
        let dof = arm.dof();
        let mut guesses: Vec<Vec<f64>> = Vec::new();
        for g in &options.initial_guesses {
            let seeds: &[(f64, f64)] = if g.len() < dof {
                &UNIT_SEEDS
            } else {
                &UNIT_SEEDS[..1]
            };
            for &(phi, theta) in seeds {
                let mut q = g.clone();
                let host = arm.spec().host_dof();
                while q.len() < dof {
                    // A host's joints come first (0 where the guess stops short of them); the
                    // units' are pairs (φ, θ).
                    q.push(match q.len().checked_sub(host) {
                        None => 0.0,
                        Some(j) if j % 2 == 0 => phi,
                        Some(_) => theta,
                    });
                }
                q.truncate(dof);
                for (j, v) in q.iter_mut().enumerate() {
                    *v = v.clamp(lo[j], hi[j]);
                }
                if !guesses.contains(&q) {
                    guesses.push(q);
                }
            }
        }
        let seeded = guesses.len() as u64;
        for s in 0..options.starts.max(1) + seeded {
            // The caller's guesses first (e.g. a scene's nominal poses), then the solver's own
            // start (the middle of the ranges), then random configurations, so they can end
            // on other branches.
            let initial = if s < seeded {
                Some(guesses[s as usize].clone())
            } else if s == seeded {
                options.numeric.initial.clone()
            } else {
                Some(
                    lo.iter()
                        .zip(&hi)
                        .map(|(a, b)| a + (b - a) * rng.next_f64())
                        .collect(),
                )
            };
            let opts = NumericIkOptions {
                seed: options.numeric.seed.wrapping_add(s),
                initial,
                ..options.numeric.clone()
            };
            let sol = match arm.ik_numeric(target, modes, &opts) {
                Ok(sol) => sol,
                Err(e) => {
                    first_err.get_or_insert(e);
                    continue;
                }
            };
            let q = self.climb(checker, target, modes, sol.q.clone(), options);
            tally.tried += 1;
            let (p, w) = arm.ee_and_manipulability(&q, modes)?;
            let solution = IkSolution {
                modes: *modes,
                residual_m: (p - target).norm(),
                manipulability: w,
                q,
            };
            if solution.residual_m > 10.0 * options.numeric.tolerance_m.max(1e-9) {
                continue;
            }
            match judge(checker, &solution.q, modes)? {
                Verdict::Clear(clearance, gaps) => out.push(ClearSolution {
                    solution,
                    clearance,
                    free: None,
                    gaps,
                }),
                Verdict::Hits(o) => *tally.objects.entry(o).or_default() += 1,
                Verdict::SelfHit => tally.self_collisions += 1,
            }
        }
        if out.is_empty() && tally.tried == 0 {
            if let Some(e) = first_err {
                return Err(e);
            }
        }
        Ok(out)
    }

    /// Raises the clearance of `q` by steps in the null space of the translational Jacobian,
    /// each followed by Newton corrections back onto the target; a step is kept only when the
    /// clearance grows and the target is still reached.
    fn climb(
        &self,
        checker: &mut Checker<'_>,
        target: &Vector3<f64>,
        modes: &ModeString,
        mut q: Vec<f64>,
        options: &ClearIkOptions,
    ) -> Vec<f64> {
        let arm = self.arm();
        let n = q.len();
        let (lo, hi) = arm.spec().joint_ranges(modes);
        let tolerance = options.numeric.tolerance_m.max(1e-9);
        let mut value = objective(checker, &q, modes);
        if !value.is_finite() && value > 0.0 {
            return q;
        }
        let mut rate = 0.05;
        let h = 1e-5;
        for _ in 0..options.null_space_steps {
            let mut grad = DVector::zeros(n);
            let mut probe = q.clone();
            for k in 0..n {
                probe[k] = q[k] + h;
                let up = objective(checker, &probe, modes);
                probe[k] = q[k] - h;
                let down = objective(checker, &probe, modes);
                probe[k] = q[k];
                if up.is_finite() && down.is_finite() {
                    grad[k] = (up - down) / (2.0 * h);
                }
            }
            let Ok(j) = arm.jacobian(&q, modes) else {
                break;
            };
            let j = DMatrix::from_fn(3, n, |r, c| j[(r, c)]);
            let Some(pinv) = damped_pinv(&j) else {
                break;
            };
            let null = DMatrix::identity(n, n) - &pinv * &j;
            let mut dq = null * grad;
            let big = dq.amax();
            if big < 1e-12 {
                break;
            }
            dq *= rate / big;
            let mut next: Vec<f64> = (0..n).map(|k| (q[k] + dq[k]).clamp(lo[k], hi[k])).collect();
            for _ in 0..4 {
                let Ok(p) = arm.ee(&next, modes) else { break };
                let e = target - p;
                if e.norm() < 0.1 * tolerance {
                    break;
                }
                let Ok(jn) = arm.jacobian(&next, modes) else {
                    break;
                };
                let jn = DMatrix::from_fn(3, n, |r, c| jn[(r, c)]);
                let Some(pn) = damped_pinv(&jn) else { break };
                let step = pn * DVector::from_column_slice(e.as_slice());
                for k in 0..n {
                    next[k] = (next[k] + step[k]).clamp(lo[k], hi[k]);
                }
            }
            let reached = arm
                .ee(&next, modes)
                .is_ok_and(|p| (p - target).norm() <= tolerance);
            let v = objective(checker, &next, modes);
            if reached && v > value {
                q = next;
                value = v;
                rate = (rate * 1.5).min(0.2);
            } else {
                rate *= 0.5;
                if rate < 1e-4 {
                    break;
                }
            }
        }
        q
    }
}

/// `Jᵀ (J Jᵀ + λ² I)⁻¹` with a small λ, or `None` when that is singular.
fn damped_pinv(j: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let jjt = j * j.transpose() + DMatrix::identity(3, 3) * 1e-10;
    jjt.try_inverse().map(|inv| j.transpose() * inv)
}

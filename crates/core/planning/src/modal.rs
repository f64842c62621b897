//! Collision-free paths across mode strings: RRT-Connect inside each mode string's joint space,
//! mode switches as explicit edges at θ = 0 of the switching unit, a search over mode sequences
//! (fewest switches first, then the shortest path), shortcutting. Deterministic for a seed.
//!
//! The configuration space of an arm is the union of its mode strings' boxes, glued where a unit
//! is at θ = 0 (the pose is the same in P and B there, so a configuration with θᵢ = 0 is valid in
//! both or in neither). A path is a list of [`State`]s: consecutive states with equal modes are a
//! straight joint-space edge; a change of modes is a switch at one q.

use crate::State;
use pbt_collision::{Checker, CollisionModel, Survey};
use pbt_model::sampling::SplitMix64;
use pbt_model::{Mode, ModeString};
use std::time::{Duration, Instant};

/// Settings of [`plan_path`].
#[derive(Debug, Clone, PartialEq)]
pub struct PathOptions {
    /// Edge validation step: no joint moves more than this between checked states `[rad]`.
    /// By default, 0.01 rad.
    pub resolution: f64,
    /// Longest RRT extension (largest joint change) `[rad]`. By default, 0.5 rad.
    pub step: f64,
    /// Samples per RRT-Connect query before it gives up. By default, 4000.
    pub max_samples: usize,
    /// Candidate configurations at θ = 0 tried for each mode switch. By default, 12.
    pub transition_samples: usize,
    /// Most mode switches searched. By default, 2 × units.
    pub max_switches: Option<usize>,
    /// Shortcut attempts on the found path. By default, 200.
    pub shortcut_rounds: usize,
    /// Wall-clock budget for the whole search. By default, 2 s.
    pub time_budget: Duration,
    /// Seed of every random choice (SplitMix64). By default, 1.
    pub seed: u64,
}

impl Default for PathOptions {
    fn default() -> Self {
        PathOptions {
            resolution: 0.01,
            step: 0.5,
            max_samples: 4000,
            transition_samples: 12,
            max_switches: None,
            shortcut_rounds: 200,
            time_budget: Duration::from_secs(2),
            seed: 1,
        }
    }
}

/// What the search did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PathStats {
    /// Mode sequences tried.
    pub sequences: usize,
    /// RRT samples drawn.
    pub samples: usize,
    /// States checked for collision.
    pub checks: usize,
    /// Wall-clock time `[s]`.
    pub seconds: f64,
}

/// Why no path was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PathError {
    /// A state has the wrong size, modes or values beyond the joint limits.
    #[error("{which}: {reason}")]
    Input {
        /// `start` or `goal`.
        which: &'static str,
        /// Why.
        reason: String,
    },
    /// The start collides.
    #[error("the start is in collision: {what}")]
    StartInCollision {
        /// With what.
        what: String,
    },
    /// Every goal collides.
    #[error("the goal is in collision: {what}")]
    GoalInCollision {
        /// With what.
        what: String,
    },
    /// No goal configuration at all (an end-effector target nothing reaches).
    #[error("goal unreachable in any mode: {0}")]
    GoalUnreachable(String),
    /// The search ran out of samples or time.
    #[error("no path within the budget: {sequences} mode sequence(s) with up to {max_switches} switch(es), {samples} samples, {seconds:.3} s")]
    NoPath {
        /// Sequences tried.
        sequences: usize,
        /// Most switches searched.
        max_switches: usize,
        /// Samples drawn.
        samples: usize,
        /// Time spent `[s]`.
        seconds: f64,
    },
}

/// A collision-free path: straight edges between states of equal modes, switches where the
/// modes change (at one q, the switching unit at θ = 0).
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricPath {
    /// Start to goal.
    pub states: Vec<State>,
}

impl GeometricPath {
    /// Joint-space length: the sum of the edges' Euclidean lengths `[rad]`.
    pub fn length(&self) -> f64 {
        self.states.windows(2).map(|w| dist(&w[0].q, &w[1].q)).sum()
    }

    /// Number of mode switches.
    pub fn switches(&self) -> usize {
        self.states
            .windows(2)
            .filter(|w| w[0].modes != w[1].modes)
            .count()
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

fn linf(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// The search's state: the model, a checker, the random stream, the counters.
struct Search<'m> {
    model: &'m CollisionModel,
    checker: Checker<'m>,
    rng: SplitMix64,
    options: PathOptions,
    stats: PathStats,
    started: Instant,
    /// The state buffer of edge checks (grows once).
    edge_q: Vec<f64>,
}

impl Search<'_> {
    fn out_of_time(&self) -> bool {
        self.started.elapsed() > self.options.time_budget
    }

    /// What `q` touches in `modes`, `None` when it is free (for the reasons of a refusal; the
    /// search itself asks [`Search::free`]).
    fn blocked(&mut self, q: &[f64], modes: &ModeString) -> Option<String> {
        self.stats.checks += 1;
        match self.checker.touches(q, modes) {
            Ok(Survey::Clear(_)) => None,
            Ok(Survey::Contact(c)) => Some(format!(
                "{} touches `{}`",
                c.piece,
                self.model.object_name(c.object)
            )),
            Ok(Survey::SelfContact(c)) => Some(format!("{} touches {}", c.a, c.b)),
            Err(e) => Some(e.to_string()),
        }
    }

    /// Whether `q` touches nothing in `modes` (one forward pass, no allocation).
    fn free(&mut self, q: &[f64], modes: &ModeString) -> bool {
        self.stats.checks += 1;
        matches!(self.checker.touches(q, modes), Ok(Survey::Clear(_)))
    }

    /// Every state on the straight edge `a → b` at the resolution, `b` included (`a` is
    /// known free), and where a bending unit's θ crosses 0 (its clutch point).
    fn edge_free(&mut self, a: &[f64], b: &[f64], modes: &ModeString) -> bool {
        let n = (linf(a, b) / self.options.resolution).ceil().max(1.0) as usize;
        let mut q = std::mem::take(&mut self.edge_q);
        q.clear();
        q.extend_from_slice(a);
        let free = self.edge_states_free(a, b, n, modes, &mut q);
        self.edge_q = q;
        free
    }

    /// [`Search::edge_free`] with the state buffer `q`, the states in [`coarse_to_fine`] order
    /// (a blocked edge is usually found early).
    fn edge_states_free(
        &mut self,
        a: &[f64],
        b: &[f64],
        n: usize,
        modes: &ModeString,
        q: &mut [f64],
    ) -> bool {
        let all_free = coarse_to_fine(n, |k| {
            let s = k as f64 / n as f64;
            for j in 0..q.len() {
                q[j] = a[j] + (b[j] - a[j]) * s;
            }
            self.free(q, modes)
        });
        if !all_free {
            return false;
        }
        let spec = self.model.arm().spec();
        for i in 0..spec.n_units() {
            let t = spec.theta_index(i);
            if modes.get(i) == Some(Mode::Bending) && a[t] * b[t] < 0.0 {
                let s = a[t] / (a[t] - b[t]);
                for j in 0..q.len() {
                    q[j] = a[j] + (b[j] - a[j]) * s;
                }
                q[t] = 0.0;
                if !self.free(q, modes) {
                    return false;
                }
            }
        }
        true
    }

    fn uniform(&mut self, lo: &[f64], hi: &[f64]) -> Vec<f64> {
        lo.iter()
            .zip(hi)
            .map(|(a, b)| a + (b - a) * self.rng.next_f64())
            .collect()
    }

    /// RRT-Connect in `modes` from any of `starts` to any of `goals` (forests rooted there);
    /// the path from a start to a goal, both included.
    fn connect(
        &mut self,
        modes: &ModeString,
        starts: &[Vec<f64>],
        goals: &[Vec<f64>],
    ) -> Option<Vec<Vec<f64>>> {
        if starts.is_empty() || goals.is_empty() {
            return None;
        }
        for s in starts {
            for g in goals {
                if self.edge_free(s, g, modes) {
                    return Some(vec![s.clone(), g.clone()]);
                }
            }
        }
        let (lo, hi) = self.model.arm().spec().joint_ranges(modes);
        let mut a = Tree::new(starts);
        let mut b = Tree::new(goals);
        let mut a_is_start = true;
        for _ in 0..self.options.max_samples {
            if self.out_of_time() {
                return None;
            }
            self.stats.samples += 1;
            let target = self.uniform(&lo, &hi);
            if let Some(new) = self.extend(&mut a, &target, modes) {
                let q_new = a.q(new).to_vec();
                if let Some(reached) = self.connect_tree(&mut b, &q_new, modes) {
                    let (from_a, from_b) = (a.path_to_root(new), b.path_to_root(reached));
                    let (mut path, tail) = if a_is_start {
                        (from_a, from_b)
                    } else {
                        (from_b, from_a)
                    };
                    path.reverse();
                    path.extend(tail.into_iter().skip(1));
                    return Some(path);
                }
            }
            std::mem::swap(&mut a, &mut b);
            a_is_start = !a_is_start;
        }
        None
    }

    /// One step of at most `step` from the tree's nearest node towards `target`.
    fn extend(&mut self, tree: &mut Tree, target: &[f64], modes: &ModeString) -> Option<usize> {
        let near = tree.nearest(target);
        let from = tree.q(near).to_vec();
        let d = linf(&from, target);
        if d < 1e-12 {
            return None;
        }
        let s = (self.options.step / d).min(1.0);
        let to: Vec<f64> = from
            .iter()
            .zip(target)
            .map(|(a, b)| a + (b - a) * s)
            .collect();
        if self.edge_free(&from, &to, modes) {
            Some(tree.add(&to, near))
        } else {
            None
        }
    }

    /// Extends `tree` towards `target` until it is reached (the node's index) or blocked.
    fn connect_tree(
        &mut self,
        tree: &mut Tree,
        target: &[f64],
        modes: &ModeString,
    ) -> Option<usize> {
        loop {
            let new = self.extend(tree, target, modes)?;
            if linf(tree.q(new), target) < 1e-12 {
                return Some(new);
            }
        }
    }

    /// Candidate switch configurations of `unit` (θ = 0) in `modes`: the ends' own q with θ
    /// straightened first, then random ones.
    fn transitions(&mut self, unit: usize, modes: &ModeString, near: &[&[f64]]) -> Vec<Vec<f64>> {
        let spec = self.model.arm().spec();
        let t = spec.theta_index(unit);
        let (lo, hi) = spec.joint_ranges(modes);
        let mut out = Vec::new();
        for q in near {
            let mut q = q.to_vec();
            q[t] = 0.0;
            if self.free(&q, modes) {
                out.push(q);
            }
        }
        let mut tries = 0;
        while out.len() < self.options.transition_samples
            && tries < 50 * self.options.transition_samples
        {
            tries += 1;
            let mut q = self.uniform(&lo, &hi);
            q[t] = 0.0;
            if self.free(&q, modes) {
                out.push(q);
            }
        }
        out
    }

    /// A path along one mode sequence, or `None`.
    fn along(
        &mut self,
        seq: &[ModeString],
        start: &[f64],
        goals: &[Vec<f64>],
    ) -> Option<Vec<State>> {
        let mut path = vec![State {
            q: start.to_vec(),
            modes: seq[0],
        }];
        let mut here = start.to_vec();
        for w in seq.windows(2) {
            let (from, to) = (w[0], w[1]);
            let unit = (0..from.len()).find(|&i| from.get(i) != to.get(i))?;
            let goal_ref = goals.first().map(Vec::as_slice).unwrap_or(&here).to_vec();
            let candidates = self.transitions(unit, &from, &[&here, &goal_ref]);
            let leg = self.connect(&from, &[here.clone()], &candidates)?;
            let switch_q = leg.last()?.clone();
            path.extend(leg.into_iter().skip(1).map(|q| State { q, modes: from }));
            path.push(State {
                q: switch_q.clone(),
                modes: to,
            });
            here = switch_q;
        }
        let last = *seq.last()?;
        let leg = self.connect(&last, &[here], goals)?;
        path.extend(leg.into_iter().skip(1).map(|q| State { q, modes: last }));
        Some(path)
    }

    /// Random shortcuts inside each stretch of equal modes (switch states stay).
    fn shortcut(&mut self, path: &mut Vec<State>) {
        // Stops early once shortcuts keep failing (each failed try costs a whole edge check).
        let mut misses = 0;
        for _ in 0..self.options.shortcut_rounds {
            if path.len() < 3 || self.out_of_time() || misses >= 24 {
                break;
            }
            let n = path.len();
            let i = (self.rng.next_f64() * (n - 2) as f64) as usize;
            let j = i + 2 + (self.rng.next_f64() * (n - i - 2) as f64) as usize;
            let j = j.min(n - 1);
            let modes = path[i].modes;
            if path[i..=j].iter().any(|s| s.modes != modes) {
                continue;
            }
            let (a, b) = (path[i].q.clone(), path[j].q.clone());
            if self.edge_free(&a, &b, &modes) {
                path.drain(i + 1..j);
                misses = 0;
            } else {
                misses += 1;
            }
        }
        // Collinear-free clean-up: drop states whose edges can be merged.
        let mut k = 1;
        while k + 1 < path.len() {
            let same = path[k - 1].modes == path[k].modes && path[k].modes == path[k + 1].modes;
            let (a, b) = (path[k - 1].q.clone(), path[k + 1].q.clone());
            if same && self.edge_free(&a, &b, &path[k].modes) {
                path.remove(k);
            } else {
                k += 1;
            }
        }
    }
}

/// Calls `f` with every k in 1..=n once, `n` first, then the odd multiples of the largest power
/// of two below n, then of its half, … (coarse to fine, no allocation); stops at the first
/// `false`, which it returns.
fn coarse_to_fine(n: usize, mut f: impl FnMut(usize) -> bool) -> bool {
    if n == 0 {
        return true;
    }
    if !f(n) {
        return false;
    }
    let mut stride = 1usize << (usize::BITS - 1 - n.leading_zeros());
    while stride >= 1 {
        let mut k = stride;
        while k < n {
            if (k / stride) % 2 == 1 && !f(k) {
                return false;
            }
            k += stride;
        }
        stride /= 2;
    }
    true
}

/// RRT nodes, flat.
struct Tree {
    dim: usize,
    q: Vec<f64>,
    parent: Vec<usize>,
}

impl Tree {
    fn new(roots: &[Vec<f64>]) -> Self {
        let dim = roots[0].len();
        let mut t = Tree {
            dim,
            q: Vec::with_capacity(dim * 256),
            parent: Vec::with_capacity(256),
        };
        for r in roots {
            t.q.extend_from_slice(r);
            t.parent.push(usize::MAX);
        }
        t
    }

    fn q(&self, i: usize) -> &[f64] {
        &self.q[i * self.dim..(i + 1) * self.dim]
    }

    fn add(&mut self, q: &[f64], parent: usize) -> usize {
        self.q.extend_from_slice(q);
        self.parent.push(parent);
        self.parent.len() - 1
    }

    fn nearest(&self, target: &[f64]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, q) in self.q.chunks_exact(self.dim).enumerate() {
            let d: f64 = q.iter().zip(target).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// Node `i` back to its root, `i` first.
    fn path_to_root(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut out = Vec::new();
        while i != usize::MAX {
            out.push(self.q(i).to_vec());
            i = self.parent[i];
        }
        out
    }
}

/// Mode sequences from `start` to any of `ends`, fewest switches first (each switch flips one
/// unit; a unit is not flipped back and forth in a row).
fn sequences(start: ModeString, ends: &[ModeString], max_switches: usize) -> Vec<Vec<ModeString>> {
    let mut out = Vec::new();
    let mut layer: Vec<Vec<ModeString>> = vec![vec![start]];
    for k in 0..=max_switches {
        for seq in &layer {
            if ends.contains(seq.last().unwrap_or(&start)) {
                out.push(seq.clone());
            }
        }
        if k == max_switches {
            break;
        }
        let mut next = Vec::new();
        for seq in &layer {
            let last = *seq.last().unwrap_or(&start);
            for i in 0..last.len() {
                let mut m = last.modes().to_vec();
                m[i] = m[i].other();
                let Ok(m) = ModeString::new(m) else { continue };
                if seq.len() >= 2 && seq[seq.len() - 2] == m {
                    continue;
                }
                let mut s = seq.clone();
                s.push(m);
                next.push(s);
            }
        }
        layer = next;
    }
    out
}

/// A collision-free path from `start` to any of `goals` (several goals: e.g. the IK solutions
/// of an end-effector target in every mode). Sequences with fewer switches are tried first;
/// among those with the fewest switches that succeed, the shortest path is kept.
pub fn plan_path(
    model: &CollisionModel,
    start: &State,
    goals: &[State],
    options: &PathOptions,
) -> Result<(GeometricPath, PathStats), PathError> {
    let arm = model.arm();
    let input = |which, e: pbt_kinematics::KinematicsError| PathError::Input {
        which,
        reason: e.to_string(),
    };
    arm.check_limits(&start.q, &start.modes)
        .map_err(|e| input("start", e))?;
    if goals.is_empty() {
        return Err(PathError::GoalUnreachable("no goal configuration".into()));
    }
    for g in goals {
        arm.check_limits(&g.q, &g.modes)
            .map_err(|e| input("goal", e))?;
    }
    let mut search = Search {
        model,
        checker: model.checker(),
        rng: SplitMix64::new(options.seed),
        options: options.clone(),
        stats: PathStats::default(),
        started: Instant::now(),
        edge_q: Vec::new(),
    };
    if let Some(what) = search.blocked(&start.q, &start.modes) {
        return Err(PathError::StartInCollision { what });
    }
    let mut free_goals = Vec::new();
    let mut first_block = None;
    for g in goals {
        match search.blocked(&g.q, &g.modes) {
            None => free_goals.push(g.clone()),
            Some(what) => {
                first_block.get_or_insert(what);
            }
        }
    }
    if free_goals.is_empty() {
        return Err(PathError::GoalInCollision {
            what: first_block.unwrap_or_default(),
        });
    }
    let mut ends: Vec<ModeString> = free_goals.iter().map(|g| g.modes).collect();
    ends.dedup();
    let n = arm.spec().n_units();
    let max_switches = options.max_switches.unwrap_or(2 * n);
    let mut best: Option<(usize, Vec<State>)> = None;
    for seq in sequences(start.modes, &ends, max_switches) {
        let switches = seq.len() - 1;
        if best.as_ref().is_some_and(|(s, _)| switches > *s) || search.out_of_time() {
            break;
        }
        search.stats.sequences += 1;
        let last = *seq.last().unwrap_or(&start.modes);
        let targets: Vec<Vec<f64>> = free_goals
            .iter()
            .filter(|g| g.modes == last)
            .map(|g| g.q.clone())
            .collect();
        // The switch configurations are drawn at random: a sequence gets three draws.
        let found = (0..3).find_map(|_| search.along(&seq, &start.q, &targets));
        if let Some(mut path) = found {
            search.shortcut(&mut path);
            let len = GeometricPath {
                states: path.clone(),
            }
            .length();
            let better = best
                .as_ref()
                .is_none_or(|(_, p)| len < GeometricPath { states: p.clone() }.length());
            if better {
                best = Some((switches, path));
            }
        }
    }
    search.stats.seconds = search.started.elapsed().as_secs_f64();
    match best {
        Some((_, states)) => Ok((GeometricPath { states }, search.stats)),
        None => Err(PathError::NoPath {
            sequences: search.stats.sequences,
            max_switches,
            samples: search.stats.samples,
            seconds: search.stats.seconds,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coarse_to_fine_visits_every_step_once_end_first() {
        for n in 1..200 {
            let mut seen = Vec::new();
            assert!(coarse_to_fine(n, |k| {
                seen.push(k);
                true
            }));
            assert_eq!(seen[0], n);
            seen.sort_unstable();
            assert_eq!(seen, (1..=n).collect::<Vec<_>>(), "n = {n}");
        }
        let mut calls = 0;
        assert!(!coarse_to_fine(9, |k| {
            calls += 1;
            k != 4
        }));
        assert_eq!(calls, 3, "9, then 8, then 4: stops there");
    }

    #[test]
    fn sequences_come_fewest_switches_first() {
        let pp: ModeString = "PP".parse().unwrap();
        let bb: ModeString = "BB".parse().unwrap();
        let s = sequences(pp, &[bb], 3);
        assert_eq!(s[0].len(), 3, "two switches at least");
        assert!(s.windows(2).all(|w| w[0].len() <= w[1].len()));
        assert!(s.iter().all(|q| q.last() == Some(&bb) && q[0] == pp));
        assert_eq!(sequences(pp, &[pp], 2)[0], vec![pp]);
    }
}

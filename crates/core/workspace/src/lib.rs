//! Workspace analysis of PBT arms among obstacles, the paper's Fig. 8 made reproducible:
//! joint-space samples from SplitMix64 (the same numbers in any language), a collision filter
//! with exact capsule distances, the reachable end-effector points, their occupied voxels and
//! 26-connected components, counts in the scene's named regions, and a manipulability
//! histogram. Rules: `shared/CONVENTIONS.md`, "Reproducible sampling" and "Reference scenes".
//! ```
//! use pbt_workspace::{analyse, Options, Subject};
//! let scene = pbt_scene::reference("tunnel")?;
//! let arm = pbt_model::ArmSpec::demo_two_units();
//! let model = pbt_collision::CollisionModel::new(
//!     &arm, &scene, pbt_collision::ModelOptions::for_scene(&scene))?;
//! let options = Options { samples: 2000, ..Options::default() };
//! let bb = analyse(&model, &scene, &Subject::Units("BB".parse()?), &options, &|_| {})?;
//! assert!(bb.n_free > 0 && bb.n_free < 2000);
//! assert_eq!(bb.w_hist.iter().sum::<usize>(), bb.n_free);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod error;
mod voxel;

pub use error::WorkspaceError;
pub use voxel::{components, voxel_of, VoxelHasher, VoxelSet};

use pbt_collision::{CollisionModel, PieceKind};
use pbt_kinematics::MAX_DOF;
use pbt_model::{sampling::SplitMix64, ArmSpec, ModeString};
use pbt_scene::{Nominal, Scene};
use rayon::prelude::*;
use std::f64::consts::PI;

/// Bins of the manipulability histogram.
pub const W_BINS: usize = 12;

/// The seed of the conventions' reference counts.
pub const REFERENCE_SEED: u64 = 20240607;

/// What is analysed: the PBT units in one mode string (with the host arm, if any), or the host
/// arm alone (its flange origin as the tool point, only its links checked).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subject {
    /// The whole arm, its units in these modes.
    Units(ModeString),
    /// The host arm without the PBT units.
    Host,
}

impl Subject {
    /// `BP`, or `host` for the host arm alone.
    pub fn label(&self) -> String {
        match self {
            Subject::Units(m) => m.to_string(),
            Subject::Host => "host".into(),
        }
    }
}

/// How joint vectors are drawn.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Sampling {
    /// φ and host joints in [−π, π), θ over its mode's range.
    #[default]
    Uniform,
    /// The first joints in `q ± spread` of a nominal configuration, the rest as `Uniform`.
    Focused(Nominal),
}

/// Parameters of an analysis; the defaults are the conventions' reference counts.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Samples per subject (30 000).
    pub samples: usize,
    /// SplitMix64 seed ([`REFERENCE_SEED`]).
    pub seed: u64,
    /// How to draw them.
    pub sampling: Sampling,
    /// Voxel edge `[m]` (0.02): a point's voxel is `floor(p / voxel)`.
    pub voxel: f64,
    /// Width of a manipulability bin (0.001); values beyond the last bin count in it.
    pub w_bin: f64,
    /// Keep every collision-free point in [`Stats::points`] (for plots).
    pub keep_points: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            samples: 30_000,
            seed: REFERENCE_SEED,
            sampling: Sampling::Uniform,
            voxel: 0.02,
            w_bin: 0.001,
            keep_points: false,
        }
    }
}

/// A collision-free sample: its tool point and manipulability there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// End effector (host alone: flange origin) `[m]`.
    pub p: [f64; 3],
    /// Translational manipulability.
    pub w: f64,
}

/// The statistics of one scene × subject.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Scene name.
    pub scene: String,
    /// [`Subject::label`].
    pub mode: String,
    /// Samples drawn.
    pub n_samples: usize,
    /// Samples where nothing collides.
    pub n_free: usize,
    /// Occupied voxels of the collision-free points.
    pub voxels: usize,
    /// Their 26-connected components.
    pub components: usize,
    /// Voxels in the largest component.
    pub largest_component: usize,
    /// Collision-free points in each of the scene's regions, in the scene's order.
    pub regions: Vec<(String, usize)>,
    /// Manipulability histogram of the collision-free points.
    pub w_hist: [usize; W_BINS],
    /// The collision-free points, when [`Options::keep_points`].
    pub points: Vec<Point>,
}

/// The sampling interval of every joint for `subject` (host alone: the host's 6 joints).
pub fn ranges(
    arm: &ArmSpec,
    subject: &Subject,
    sampling: &Sampling,
) -> Result<(Vec<f64>, Vec<f64>), WorkspaceError> {
    let (mut lo, mut hi) = (Vec::new(), Vec::new());
    match subject {
        Subject::Host => {
            if arm.host.is_none() {
                return Err(WorkspaceError::NoHost);
            }
            lo.resize(6, -PI);
            hi.resize(6, PI);
        }
        Subject::Units(modes) => {
            if modes.len() != arm.n_units() {
                return Err(WorkspaceError::Modes {
                    modes: modes.to_string(),
                    units: arm.n_units(),
                });
            }
            lo.resize(arm.host_dof(), -PI);
            hi.resize(arm.host_dof(), PI);
            for (u, m) in arm.units.iter().zip(modes.modes()) {
                let (a, b) = u.theta_range(*m);
                lo.extend([-PI, a]);
                hi.extend([PI, b]);
            }
        }
    }
    if let Sampling::Focused(n) = sampling {
        if n.q.len() > lo.len() {
            return Err(WorkspaceError::Nominal {
                name: n.name.clone(),
                len: n.q.len(),
                dof: lo.len(),
            });
        }
        for (j, (q, d)) in n.q.iter().zip(&n.spread).enumerate() {
            lo[j] = q - d;
            hi[j] = q + d;
        }
    }
    Ok((lo, hi))
}

/// Samples the arm of `model` in `scene` and computes the statistics. Results do not depend
/// on the number of threads (rayon's pool); `progress` is called with the number of samples
/// done since its last call, from any thread.
pub fn analyse(
    model: &CollisionModel,
    scene: &Scene,
    subject: &Subject,
    options: &Options,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Stats, WorkspaceError> {
    for (field, value) in [("voxel", options.voxel), ("w_bin", options.w_bin)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(WorkspaceError::NotPositive { field, value });
        }
    }
    let arm = model.arm();
    let spec = arm.spec();
    let (lo, hi) = ranges(spec, subject, &options.sampling)?;
    let n = lo.len();
    let dof = arm.dof();
    let modes = match subject {
        Subject::Units(m) => *m,
        Subject::Host => spec.modes,
    };
    const CHUNK: usize = 1024;
    let chunks = options.samples.div_ceil(CHUNK);
    let per_chunk: Vec<Vec<Option<Point>>> = (0..chunks)
        .into_par_iter()
        .map_init(
            || model.checker(),
            |checker, c| {
                let samples = c * CHUNK..((c + 1) * CHUNK).min(options.samples);
                let done = samples.len() as u64;
                let mut q = [0.0; MAX_DOF];
                let out = samples
                    .map(|s| {
                        for j in 0..n {
                            let u = SplitMix64::uniform_at(options.seed, (s * n + j + 1) as u64);
                            q[j] = lo[j] + (hi[j] - lo[j]) * u;
                        }
                        let q = &q[..dof];
                        let hit = match subject {
                            Subject::Units(_) => checker.collides(q, &modes)?,
                            Subject::Host => checker.collides_where(q, &modes, |p| {
                                matches!(p.kind, PieceKind::HostLink(_))
                            })?,
                        };
                        if hit.is_some() {
                            return Ok(None);
                        }
                        let (p, w) = match subject {
                            Subject::Units(m) => arm.ee_and_manipulability(q, m)?,
                            Subject::Host => arm
                                .host_flange_and_manipulability(q)?
                                .ok_or(WorkspaceError::NoHost)?,
                        };
                        Ok(Some(Point { p: p.into(), w }))
                    })
                    .collect::<Result<Vec<_>, WorkspaceError>>();
                progress(done);
                out
            },
        )
        .collect::<Result<_, _>>()?;

    let mut stats = Stats {
        scene: scene.name.clone(),
        mode: subject.label(),
        n_samples: options.samples,
        n_free: 0,
        voxels: 0,
        components: 0,
        largest_component: 0,
        regions: scene.regions.iter().map(|r| (r.name.clone(), 0)).collect(),
        w_hist: [0; W_BINS],
        points: Vec::new(),
    };
    let mut occupied = VoxelSet::default();
    for point in per_chunk.iter().flatten().flatten() {
        stats.n_free += 1;
        let p = point.p.into();
        occupied.insert(voxel_of(&p, options.voxel));
        for (count, region) in stats.regions.iter_mut().zip(&scene.regions) {
            if region.contains(&p) {
                count.1 += 1;
            }
        }
        let bin = (point.w / options.w_bin).floor();
        stats.w_hist[if bin >= 0.0 {
            (bin as usize).min(W_BINS - 1)
        } else {
            0
        }] += 1;
        if options.keep_points {
            stats.points.push(*point);
        }
    }
    stats.voxels = occupied.len();
    let sizes = components(&occupied);
    stats.components = sizes.len();
    stats.largest_component = sizes.first().copied().unwrap_or(0);
    Ok(stats)
}

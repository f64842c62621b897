//! `pbt workspace`: the paper's workspace analysis (Fig. 8) on reference or user scenes.

use crate::args::ArmArgs;
use crate::kin::load_arm;
use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use pbt_collision::{CollisionModel, ModelOptions, ScissorModel};
use pbt_model::{ArmSpec, ModeString};
use pbt_scene::Scene;
use pbt_workspace::{analyse, Options, Sampling, Stats, Subject};
use serde_json::{json, Value};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args, Clone)]
pub struct WorkspaceArgs {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Scenes: reference names (free, tunnel, table, cavity_compact, cavity_open) or scene files,
    /// comma-separated.
    #[arg(long, short = 's', value_delimiter = ',', default_value = "free")]
    pub scene: Vec<String>,
    /// Mode strings of the PBT units, comma-separated, and `host` for the host arm alone. By
    /// default every mode string (and `host` when the arm has one).
    #[arg(long, short = 'm', value_delimiter = ',')]
    pub modes: Option<Vec<String>>,
    /// Samples per scene and mode.
    #[arg(long, default_value_t = 30_000)]
    pub samples: usize,
    /// SplitMix64 seed.
    #[arg(long, default_value_t = pbt_workspace::REFERENCE_SEED)]
    pub seed: u64,
    /// `uniform`, or `focused:<name>` to draw the first joints around a nominal configuration
    /// of the scene (cavity scenes: over_gap, over_gap_tilted, into_mouth).
    #[arg(long, default_value = "uniform")]
    pub sampling: String,
    /// How prismatic units are modelled: `axis` (one capsule along the axis) or `rhombus` (four
    /// scissor rods).
    #[arg(long, default_value = "axis")]
    pub prismatic_model: String,
    /// One capsule radius for every PBT piece [m]. By default the scene's `capsule_radius`, else
    /// each unit's own radius.
    #[arg(long)]
    pub radius: Option<f64>,
    /// Override the config's tool offset [m] (the reference counts use an arm without a tool).
    #[arg(long)]
    pub tool_offset: Option<f64>,
    /// Worker threads (rayon). By default, one per core. Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print `{"results": [...]}` instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write scatter plots (per scene × mode, three views, coloured by manipulability) as PNG
    /// files into this folder.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Stream the point clouds to rerun: `save:FILE.rrd` or `spawn` (a viewer).
    #[arg(long)]
    pub rerun: Option<String>,
}

/// One analysed scene × subject, with what the pictures need.
pub struct Run {
    pub scene: Scene,
    pub stats: Stats,
}

fn subjects(spec: &ArmSpec, modes: Option<&[String]>) -> Result<Vec<Subject>> {
    let Some(modes) = modes else {
        let mut all: Vec<Subject> = ModeString::enumerate(spec.n_units())
            .into_iter()
            .map(Subject::Units)
            .collect();
        if spec.host.is_some() {
            all.push(Subject::Host);
        }
        return Ok(all);
    };
    modes
        .iter()
        .map(|m| {
            if m.eq_ignore_ascii_case("host") {
                if spec.host.is_none() {
                    bail!("--modes host: the arm `{}` has no host arm", spec.name);
                }
                return Ok(Subject::Host);
            }
            let modes: ModeString = m.parse().with_context(|| format!("--modes {m:?}"))?;
            if modes.len() != spec.n_units() {
                bail!(
                    "--modes {m}: the arm `{}` has {} PBT unit(s)",
                    spec.name,
                    spec.n_units()
                );
            }
            Ok(Subject::Units(modes))
        })
        .collect()
}

fn sampling(arg: &str, scene: &Scene) -> Result<Sampling> {
    if arg == "uniform" {
        return Ok(Sampling::Uniform);
    }
    let Some(name) = arg.strip_prefix("focused:") else {
        bail!("--sampling {arg:?}: give `uniform` or `focused:<name>`");
    };
    match scene.nominal(name) {
        Some(n) => Ok(Sampling::Focused(n.clone())),
        None => {
            let known: Vec<&str> = scene.nominals.iter().map(|n| n.name.as_str()).collect();
            bail!(
                "--sampling {arg}: scene `{}` has no nominal configuration `{name}` (it has: {})",
                scene.name,
                if known.is_empty() {
                    "none".to_string()
                } else {
                    known.join(", ")
                }
            )
        }
    }
}

/// Runs every scene × subject; shared by the table, the JSON, the plots and rerun.
pub fn run_all(a: &WorkspaceArgs) -> Result<(ArmSpec, Vec<Run>)> {
    let mut spec = load_arm(&a.arm)?;
    if let Some(t) = a.tool_offset {
        if !(t.is_finite() && t >= 0.0) {
            bail!("--tool-offset {t}: must be finite and ≥ 0");
        }
        spec.tool_offset = t;
    }
    let scissor = match a.prismatic_model.as_str() {
        "axis" => ScissorModel::Axis,
        "rhombus" => ScissorModel::Rhombus,
        other => bail!("--prismatic-model {other:?}: give `axis` or `rhombus`"),
    };
    let subjects = subjects(&spec, a.modes.as_deref())?;
    let scenes: Vec<Scene> = a
        .scene
        .iter()
        .map(|s| pbt_scene::resolve(s).with_context(|| format!("--scene {s}")))
        .collect::<Result<_>>()?;
    let mut plans = Vec::new();
    for scene in &scenes {
        let options = Options {
            samples: a.samples,
            seed: a.seed,
            sampling: sampling(&a.sampling, scene)?,
            keep_points: a.png.is_some() || a.rerun.is_some(),
            ..Options::default()
        };
        let model_options = ModelOptions {
            radius: a.radius.or(scene.capsule_radius),
            scissor,
            ..ModelOptions::default()
        };
        let model = CollisionModel::new(&spec, scene, model_options)
            .with_context(|| format!("scene `{}`", scene.name))?;
        plans.push((scene, options, model));
    }
    let total = (plans.len() * subjects.len() * a.samples) as u64;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{msg:>24} [{bar:30}] {pos}/{len} samples, {eta} left")
            .context("progress template")?
            .progress_chars("=> "),
    );
    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(n) = a.threads {
            b = b.num_threads(n.max(1));
        }
        b.build().context("thread pool")?
    };
    let mut runs = Vec::new();
    for (scene, options, model) in &plans {
        for subject in &subjects {
            bar.set_message(format!("{} {}", scene.name, subject.label()));
            let stats = pool.install(|| analyse(model, scene, subject, options, &|n| bar.inc(n)));
            let stats = stats.with_context(|| format!("{} {}", scene.name, subject.label()))?;
            runs.push(Run {
                scene: (*scene).clone(),
                stats,
            });
        }
    }
    bar.finish_and_clear();
    Ok((spec, runs))
}

pub fn stats_value(s: &Stats) -> Value {
    let regions: serde_json::Map<String, Value> = s
        .regions
        .iter()
        .map(|(name, count)| (name.clone(), json!(count)))
        .collect();
    json!({
        "scene": s.scene,
        "mode": s.mode,
        "n_samples": s.n_samples,
        "n_free": s.n_free,
        "voxels": s.voxels,
        "components": s.components,
        "largest_component": s.largest_component,
        "regions": regions,
        "w_hist": s.w_hist,
    })
}

pub fn workspace(a: &WorkspaceArgs) -> Result<ExitCode> {
    let (spec, runs) = run_all(a)?;
    if let Some(dir) = &a.png {
        let written = crate::plot::write_pngs(dir, &spec, &runs)?;
        eprintln!("pbt: wrote {} plot(s) into {}", written, dir.display());
    }
    if let Some(target) = &a.rerun {
        crate::plot::to_rerun(target, &runs)?;
    }
    let mut out = std::io::stdout().lock();
    if a.json {
        let results: Vec<Value> = runs.iter().map(|r| stats_value(&r.stats)).collect();
        serde_json::to_writer(&mut out, &json!({ "results": results }))?;
        writeln!(out)?;
        return Ok(ExitCode::SUCCESS);
    }
    writeln!(
        out,
        "arm {}  {} samples per row, seed {}, sampling {}",
        spec.name, a.samples, a.seed, a.sampling
    )?;
    writeln!(
        out,
        "{:<16} {:<5} {:>7} {:>7} {:>6} {:>8}  regions; w histogram (bins of 0.001)",
        "scene", "mode", "free", "voxels", "comps", "largest"
    )?;
    for r in &runs {
        let s = &r.stats;
        let regions: Vec<String> = s.regions.iter().map(|(n, c)| format!("{n} {c}")).collect();
        writeln!(
            out,
            "{:<16} {:<5} {:>7} {:>7} {:>6} {:>8}  {}; {:?}",
            s.scene,
            s.mode,
            s.n_free,
            s.voxels,
            s.components,
            s.largest_component,
            if regions.is_empty() {
                "-".to_string()
            } else {
                regions.join(", ")
            },
            s.w_hist
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

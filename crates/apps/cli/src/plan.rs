//! `pbt plan`: a collision-free, time-parameterized path among a scene's obstacles, switching
//! modes where that helps, printed densely enough to replay.

use crate::args::ArmArgs;
use crate::kin::load_arm;
use anyhow::{bail, Context, Result};
use clap::Args;
use nalgebra::Vector3;
use pbt_collision::{CollisionModel, ModelOptions};
use pbt_kinematics::Arm;
use pbt_model::{ArmSpec, ModeString};
use pbt_planning::{Goal, PathOptions, Planner, State};
use serde_json::{json, Value};
use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Debug, Args, Clone)]
pub struct PlanArgs {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Scene: a reference name (free, tunnel, table, cavity_compact, cavity_open) or a file.
    #[arg(long, short = 's', default_value = "free")]
    pub scene: String,
    /// Start as MODES:q1,q2,… (e.g. PP:0,3.1416,0,3.1416). By default, the config's modes and q0.
    #[arg(long, allow_hyphen_values = true)]
    pub from: Option<String>,
    /// Goal as MODES:q1,q2,….
    #[arg(
        long,
        allow_hyphen_values = true,
        conflicts_with = "target",
        required_unless_present = "target"
    )]
    pub to: Option<String>,
    /// Goal as a tool position x,y,z [m], in whichever modes reach it clear of the scene.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub target: Option<Vec<f64>>,
    /// With --target: only in these modes (e.g. `P`: the wrist straight, not bending).
    #[arg(long, requires = "target")]
    pub modes: Option<String>,
    /// Seed of the planner's random choices (same seed, same path).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Edge validation step and waypoint spacing [rad].
    #[arg(long, default_value_t = 0.01)]
    pub resolution: f64,
    /// Give up after this long [ms].
    #[arg(long, default_value_t = 2000)]
    pub budget_ms: u64,
    /// One capsule radius for every PBT piece [m]. By default the scene's `capsule_radius`,
    /// else each unit's own radius.
    #[arg(long)]
    pub radius: Option<f64>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
}

fn parse_state(spec: &ArmSpec, text: &str, flag: &str) -> Result<State> {
    let (modes, q) = text
        .split_once(':')
        .with_context(|| format!("{flag} {text:?}: write MODES:q1,q2,… (e.g. PP:0,3.14,0,3.14)"))?;
    let modes: ModeString = modes
        .parse()
        .with_context(|| format!("{flag}: modes {modes:?}"))?;
    let q = q
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("{flag}: joint value {v:?}"))
        })
        .collect::<Result<Vec<f64>>>()?;
    if q.len() != Arm::new(spec).dof() || modes.len() != spec.n_units() {
        bail!(
            "{flag}: the arm `{}` has {} joints and {} unit(s); got {} values and modes {modes}",
            spec.name,
            Arm::new(spec).dof(),
            spec.n_units(),
            q.len()
        );
    }
    Ok(State { q, modes })
}

/// The plan as JSON, or the reason there is none (`Err` only for bad arguments).
fn plan_value(a: &PlanArgs) -> Result<std::result::Result<Value, String>> {
    let spec = load_arm(&a.arm)?;
    let scene = pbt_scene::resolve(&a.scene).with_context(|| format!("--scene {}", a.scene))?;
    // The scene's `capsule_radius` where it sets one (the reference scenes: 0.03; with the
    // large unit's own 0.04 its motor would sit 5 mm inside the table 35 mm below the base),
    // else each unit's own radius.
    let model_options = ModelOptions {
        radius: a.radius.or(scene.capsule_radius),
        ..ModelOptions::default()
    };
    let model = CollisionModel::new(&spec, &scene, model_options)
        .with_context(|| format!("scene `{}`", scene.name))?;
    if !(a.resolution.is_finite() && a.resolution > 0.0) {
        bail!("--resolution {}: must be positive", a.resolution);
    }
    let start = match &a.from {
        Some(t) => parse_state(&spec, t, "--from")?,
        None => State {
            q: spec.q0.clone(),
            modes: spec.modes,
        },
    };
    let started = Instant::now();
    let goal = match (&a.to, &a.target) {
        (Some(t), _) => {
            let s = parse_state(&spec, t, "--to")?;
            Goal::Joint {
                q: s.q,
                modes: s.modes,
            }
        }
        (None, Some(t)) => {
            if t.len() != 3 {
                bail!("--target takes x,y,z (3 values), got {}", t.len());
            }
            let modes = match &a.modes {
                Some(m) => Some(
                    m.parse::<ModeString>()
                        .with_context(|| format!("--modes {m:?}"))?,
                ),
                None => None,
            };
            if let Some(m) = &modes {
                if m.len() != spec.n_units() {
                    bail!(
                        "--modes {m}: the arm `{}` has {} unit(s)",
                        spec.name,
                        spec.n_units()
                    );
                }
            }
            Goal::Position {
                target: Vector3::new(t[0], t[1], t[2]),
                modes,
            }
        }
        (None, None) => bail!("give --to MODES:q… or --target x,y,z"),
    };
    let options = PathOptions {
        resolution: a.resolution,
        seed: a.seed,
        time_budget: Duration::from_millis(a.budget_ms),
        ..PathOptions::default()
    };
    // Timed within the velocity, acceleration and motor-torque limits (the dynamics library).
    let planner = Planner::new(Arm::new(&spec)).with_torque_limit(
        pbt_planning::MotorTorqueLimit::new(&spec).context("the arm's motor torque limits")?,
    );
    let guesses: Vec<Vec<f64>> = scene.nominals.iter().map(|n| n.q.clone()).collect();
    let planned = match planner.plan_among(&model, &start, &goal, &guesses, &options) {
        Ok(p) => p,
        Err(e) => return Ok(Err(e.to_string())),
    };
    let (path, stats, traj) = (planned.path, planned.stats, planned.trajectory);
    let planning_time_us = started.elapsed().as_secs_f64() * 1e6;
    let waypoints: Vec<Value> = traj
        .waypoints(a.resolution)
        .into_iter()
        .map(|w| json!({"t": w.t, "modes": w.modes.to_string(), "q": w.q}))
        .collect();
    Ok(Ok(json!({
        "ok": true,
        "scene": scene.name,
        "planning_time_us": planning_time_us,
        "mode_switches": path.switches(),
        "path_length_rad": path.length(),
        "duration_s": traj.duration(),
        "samples": stats.samples,
        "collision_checks": stats.checks,
        "waypoints": waypoints,
    })))
}

pub fn plan(a: &PlanArgs) -> Result<ExitCode> {
    let v = plan_value(a)?;
    let mut out = std::io::stdout().lock();
    match v {
        Ok(v) if a.json => {
            writeln!(out, "{v}")?;
            Ok(ExitCode::SUCCESS)
        }
        Ok(v) => {
            let w = v["waypoints"].as_array().map_or(0, Vec::len);
            writeln!(
                out,
                "planned in {:.0} µs: {} mode switch(es), {:.3} rad of joint motion, {:.2} s, {w} waypoints (--json prints them)",
                v["planning_time_us"].as_f64().unwrap_or(0.0),
                v["mode_switches"],
                v["path_length_rad"].as_f64().unwrap_or(0.0),
                v["duration_s"].as_f64().unwrap_or(0.0),
            )?;
            let mut last = String::new();
            for p in v["waypoints"].as_array().into_iter().flatten() {
                let m = p["modes"].as_str().unwrap_or("").to_string();
                if m != last {
                    writeln!(
                        out,
                        "  t = {:>7.3} s  {m}  q = {}",
                        p["t"].as_f64().unwrap_or(0.0),
                        p["q"]
                    )?;
                    last = m;
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if a.json {
                writeln!(out, "{}", json!({"ok": false, "error": e}))?;
            } else {
                eprintln!("pbt: no plan: {e}");
            }
            Ok(ExitCode::from(1))
        }
    }
}

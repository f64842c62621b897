//! `pbt excite` and `pbt identify`: an excitation trajectory for the arm, and its dynamics
//! identified from a recording of it (`pbt-identification`).

use crate::args::ArmArgs;
use crate::kin::load_arm;
use anyhow::{ensure, Context, Result};
use pbt_collision::{CollisionModel, ModelOptions};
use pbt_dynamics::{Dynamics, MotorMap, Regressor};
use pbt_identification::{
    identify, optimise, payload, BaseParameters, ExcitationFile, Identification, Limits, Options,
    Recording, Search,
};
use pbt_model::{ArmSpec, IdentifiedSet, ModeString};
use pbt_msgs::{GripperState, HostState, ModuleState};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `pbt excite`.
#[derive(Debug, clap::Args)]
pub struct ExciteArgs {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Mode string. By default, the config's modes.
    #[arg(long, short = 'm')]
    pub modes: Option<String>,
    /// How long the excitation runs [s]: whole periods, at least this long.
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Period of the Fourier series [s].
    #[arg(long, default_value_t = 10.0)]
    pub period: f64,
    /// Harmonics per joint (≥ 2).
    #[arg(long, default_value_t = 5)]
    pub harmonics: usize,
    /// Candidates the search tries.
    #[arg(long, default_value_t = 300)]
    pub iterations: usize,
    /// Seed of the search.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Centre of the motion [rad] (q layout). By default, the middle of each joint's range
    /// (host joints: the config's q0, held still).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub center: Option<Vec<f64>>,
    /// Largest joint acceleration [rad/s²].
    #[arg(long, default_value_t = 4.0)]
    pub qdd_max: f64,
    /// Share of each joint's velocity limit the excitation may use.
    #[arg(long, default_value_t = 0.8)]
    pub speed: f64,
    /// Distance kept from every joint range's ends [rad].
    #[arg(long, default_value_t = 0.15)]
    pub margin: f64,
    /// Check collisions against this scene (a reference name or a file). By default the arm
    /// config's `scene`; `free` for none.
    #[arg(long)]
    pub scene: Option<String>,
    /// Where to write the trajectory (TOML).
    #[arg(long, short = 'o')]
    pub output: PathBuf,
}

fn parse_modes(spec: &ArmSpec, modes: Option<&str>) -> Result<ModeString> {
    match modes {
        None => Ok(spec.modes),
        Some(m) => m.parse().with_context(|| format!("--modes {m:?}")),
    }
}

/// The PBT joints (every joint but the host's): the ones whose torques a module reports.
fn pbt_rows(spec: &ArmSpec) -> Vec<usize> {
    (spec.host_dof()..spec.dof()).collect()
}

pub fn excite(a: &ExciteArgs) -> Result<ExitCode> {
    let spec = load_arm(&a.arm)?;
    let modes = parse_modes(&spec, a.modes.as_deref())?;
    ensure!(
        a.duration.is_finite() && a.duration > 0.0,
        "--duration {}: must be positive",
        a.duration
    );
    ensure!(
        a.speed > 0.0 && a.speed <= 1.0,
        "--speed {}: a share in (0, 1]",
        a.speed
    );
    let dynamics = Dynamics::new(&spec, &modes)?;
    let regressor = Regressor::new(&dynamics);
    let rows = pbt_rows(&spec);
    let base = BaseParameters::find(&regressor, &spec, &modes, &rows, 200, 7)?;
    let (lo, hi) = spec.joint_ranges(&modes);
    let host = spec.host_dof();
    let center = match &a.center {
        Some(c) => {
            ensure!(
                c.len() == spec.dof(),
                "--center has {} values, the arm has {} joints",
                c.len(),
                spec.dof()
            );
            c.clone()
        }
        None => (0..spec.dof())
            .map(|j| {
                if j < host {
                    spec.q0.get(j).copied().unwrap_or(0.0)
                } else {
                    0.5 * (lo[j].max(-3.0) + hi[j].min(3.0))
                }
            })
            .collect(),
    };
    let mut qd_max = vec![0.0; spec.dof()];
    for (i, u) in spec.units.iter().enumerate() {
        qd_max[spec.phi_index(i)] = a.speed * u.phi_rate_max;
        qd_max[spec.theta_index(i)] = a.speed * u.theta_rate_max;
    }
    let limits = Limits {
        lo: lo.clone(),
        hi: hi.clone(),
        margin: a.margin,
        qd_max,
        qdd_max: vec![a.qdd_max; spec.dof()],
        moving: (0..spec.dof()).map(|j| j >= host).collect(),
    };
    let scene_name = a
        .scene
        .clone()
        .or_else(|| spec.scene.clone())
        .unwrap_or_else(|| "free".into());
    let scene = pbt_scene::resolve(&scene_name).with_context(|| format!("scene {scene_name}"))?;
    let model = CollisionModel::new(
        &spec,
        &scene,
        ModelOptions {
            radius: scene.capsule_radius,
            ..ModelOptions::default()
        },
    )
    .with_context(|| format!("scene `{}`", scene.name))?;
    let mut checker = model.checker();
    let map = MotorMap::new(&spec)?;
    let active = map.active(&modes)?;
    let search = Search {
        period_s: a.period,
        harmonics: a.harmonics,
        grid: 100,
        iterations: a.iterations,
        seed: a.seed,
    };
    let mut accept = |q: &[f64], qd: &[f64], qdd: &[f64]| -> Option<String> {
        let tau = dynamics.inverse_dynamics(q, qd, qdd).ok()?;
        let motor = map.motor_torques(&modes, &tau).ok()?;
        for ((m, t), on) in map.motors().iter().zip(&motor).zip(&active) {
            if *on && t.abs() > m.rated_torque_nm {
                return Some(format!(
                    "unit {} {} motor at {:.1} N·m, rated {:.1}",
                    m.unit,
                    m.role.name(),
                    t.abs(),
                    m.rated_torque_nm
                ));
            }
        }
        match checker.collides(q, &modes) {
            Ok(Some(hit)) => Some(format!(
                "unit {} touches {}",
                hit.piece.unit,
                model.object_name(hit.object)
            )),
            Ok(None) => match checker.self_collides(q, &modes) {
                Ok(Some(_)) => Some("the arm touches itself".into()),
                _ => None,
            },
            Err(e) => Some(e.to_string()),
        }
    };
    let ex = optimise(&regressor, &base, &center, &limits, &search, &mut accept)?;
    let periods = (a.duration / a.period).ceil().max(1.0) as u32;
    let file = ExcitationFile {
        modes: modes.to_string(),
        periods,
        fourier: ex.fourier.clone(),
    };
    let text = format!(
        "# pbt excite: {modes}, {periods} × {} s, {} harmonics; condition number {:.1} of the \
         stacked base regressor ({} base parameters, columns scaled to unit norm); {} of {} \
         candidates met the limits (scene {}).\n{}",
        a.period,
        a.harmonics,
        ex.condition,
        base.len(),
        ex.feasible,
        ex.tried,
        scene.name,
        toml::to_string(&file)?
    );
    std::fs::write(&a.output, text).with_context(|| format!("{}", a.output.display()))?;
    let (q0, _, _) = ex.fourier.eval(0.0);
    println!(
        "excitation: {modes}, {periods} × {:.1} s, condition number {:.1} ({} base parameters), {} of {} candidates feasible",
        a.period,
        ex.condition,
        base.len(),
        ex.feasible,
        ex.tried
    );
    println!(
        "starts (and ends) at rest at q = [{}]",
        q0.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("wrote {}", a.output.display());
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `pbt identify`.
#[derive(Debug, clap::Args)]
pub struct IdentifyArgs {
    /// The recording: an MCAP file of the arm's IPC (`pbt record`, `pbt launch --record-ipc`).
    pub recording: PathBuf,
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Mode string: only samples in which every module reports it are used. By default, the
    /// config's modes.
    #[arg(long, short = 'm')]
    pub modes: Option<String>,
    /// Cutoff of the zero-phase low-pass on positions, velocities and torques [Hz].
    #[arg(long, default_value_t = 8.0)]
    pub cutoff_hz: f64,
    /// Stack every N-th sample.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Ordinary instead of weighted least squares.
    #[arg(long)]
    pub unweighted: bool,
    /// Estimate only the payload at the tool (the config's bodies known).
    #[arg(long)]
    pub payload: bool,
    /// Only the samples taken while the gripper reported holding an object (its
    /// `gripper/state`): with `--payload`, the mass of what it grasped.
    #[arg(long)]
    pub holding: bool,
    /// Write the identified parameters as an overlay (`identified = "…"` in an arm config).
    #[arg(long, short = 'o')]
    pub output: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Joint samples of a recording: module states (held to the newest of each module at every
/// state of module 1), the host's state when there is a host, joint torques from the motor
/// currents. Samples in other modes (or before every module was seen) are skipped.
/// What [`read_recording`] takes besides the mode filter.
#[derive(Debug, Default)]
struct Held {
    /// Keep only samples while the gripper holds something.
    only_holding: bool,
    /// The largest mass the gripper reported holding (a simulator knows it; 0 otherwise).
    reported_kg: f64,
    /// Gripper states seen.
    gripper_states: usize,
}

fn read_recording(
    path: &Path,
    spec: &ArmSpec,
    modes: &ModeString,
    held: &mut Held,
) -> Result<(Recording, usize)> {
    let rec = pbt_mcap::Recording::open(path).with_context(|| format!("{}", path.display()))?;
    let map = MotorMap::new(spec)?;
    let n = spec.n_units();
    let host = spec.host_dof();
    let mut latest: Vec<Option<ModuleState>> = vec![None; n];
    let mut host_state: Option<HostState> = None;
    let mut out = Recording {
        qd: Some(Vec::new()),
        ..Recording::default()
    };
    let mut skipped = 0usize;
    let mut last_t = f64::NEG_INFINITY;
    let mut holding = false;
    for s in rec.samples() {
        let s = s?;
        if host > 0 && s.topic == "host/state" {
            host_state = Some(s.decode::<HostState>()?);
            continue;
        }
        if s.topic == "gripper/state" {
            let g = s.decode::<GripperState>()?;
            holding = g.holding != 0;
            held.gripper_states += 1;
            if holding {
                held.reported_kg = held.reported_kg.max(g.held_mass_kg);
            }
            continue;
        }
        let Some(k) = s
            .topic
            .strip_prefix("module/")
            .and_then(|t| t.strip_suffix("/state"))
            .and_then(|k| k.parse::<usize>().ok())
        else {
            continue;
        };
        if k == 0 || k > n {
            continue;
        }
        let state = s.decode::<ModuleState>()?;
        latest[k - 1] = Some(state);
        if k != 1 {
            continue;
        }
        let all: Option<Vec<&ModuleState>> = latest.iter().map(Option::as_ref).collect();
        let (Some(all), true) = (all, host == 0 || host_state.is_some()) else {
            skipped += 1;
            continue;
        };
        let in_modes = all
            .iter()
            .zip(modes.modes())
            .all(|(m, want)| m.mode() == Some(*want));
        let t = state.header.stamp_ns as f64 * 1e-9;
        if !in_modes || t <= last_t || (held.only_holding && !holding) {
            skipped += 1;
            continue;
        }
        last_t = t;
        let mut q = vec![0.0; spec.dof()];
        let mut qd = vec![0.0; spec.dof()];
        if let Some(h) = &host_state {
            q[..host].copy_from_slice(&h.q()[..host]);
            qd[..host].copy_from_slice(&h.qd()[..host]);
        }
        let mut motor_tau = vec![0.0; map.len()];
        let mut next = vec![0usize; n];
        for (slot, m) in map.motors().iter().enumerate() {
            let u = m.unit - 1;
            let st = all[u];
            let i = next[u];
            next[u] += 1;
            if i < usize::from(st.n_motors) {
                motor_tau[slot] = f64::from(st.motors[i].current_a) * m.torque_constant_nm_per_a;
            }
        }
        for (u, st) in all.iter().enumerate() {
            q[spec.phi_index(u)] = st.phi_rad;
            q[spec.theta_index(u)] = st.theta_rad;
            qd[spec.phi_index(u)] = st.phi_rate_rad_s;
            qd[spec.theta_index(u)] = st.theta_rate_rad_s;
        }
        let tau = map.joint_torques(modes, &motor_tau)?;
        out.t.push(t);
        out.q.push(q);
        if let Some(v) = out.qd.as_mut() {
            v.push(qd);
        }
        out.tau.push(tau);
    }
    // φ is wrapped to [−π, π): unwrap it so that differences stay small.
    for j in 0..spec.dof() {
        for i in 1..out.q.len() {
            let d = out.q[i][j] - out.q[i - 1][j];
            if d.abs() > std::f64::consts::PI {
                let turn = std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
                for s in out.q[i..].iter_mut() {
                    s[j] -= turn;
                }
            }
        }
    }
    Ok((out, skipped))
}

fn overlay_set(regressor: &Regressor, modes: &ModeString, pi: &[f64]) -> IdentifiedSet {
    IdentifiedSet {
        modes: *modes,
        names: regressor.layout().iter().map(|p| p.name.clone()).collect(),
        parameters: pi.to_vec(),
    }
}

pub fn identify_cmd(a: &IdentifyArgs) -> Result<ExitCode> {
    let mut spec = load_arm(&a.arm)?;
    let modes = parse_modes(&spec, a.modes.as_deref())?;
    ensure!(
        a.recording.extension().is_none_or(|e| e != "rrd"),
        "{}: a rerun recording; identify reads IPC recordings (MCAP: `pbt record`, \
         `pbt launch --record-ipc`), which hold the same states, the motor currents included",
        a.recording.display()
    );
    let mut held = Held {
        only_holding: a.holding,
        ..Held::default()
    };
    let (rec, skipped) = read_recording(&a.recording, &spec, &modes, &mut held)?;
    ensure!(
        !a.holding || held.gripper_states > 0,
        "{}: --holding, but the recording has no gripper/state (record it with the gripper's topics)",
        a.recording.display()
    );
    let holding_note = if a.holding { " while holding" } else { "" };
    ensure!(
        rec.t.len() >= 500,
        "{}: {} samples of module 1 in {modes}{holding_note} ({skipped} others skipped); at least 500 are needed",
        a.recording.display(),
        rec.t.len()
    );
    let duration = rec.t[rec.t.len() - 1] - rec.t[0];
    let data = rec.prepare(a.cutoff_hz)?;
    let rows = pbt_rows(&spec);
    let options = Options {
        weighted: !a.unweighted,
        stride: a.stride.max(1),
        ..Options::default()
    };
    if a.payload {
        // The bodies as modelled, without a payload; its mass is what the torques need more.
        let config_payload = spec.payload;
        spec.payload = 0.0;
        let d = Dynamics::new(&spec, &modes)?;
        let terms = d.joint_terms().to_vec();
        let extra = |s: usize, j: usize| terms[j].torque(data.qd[s][j], data.qdd[s][j]);
        let est = payload(&spec, &modes, &data, &rows, options.trim, &extra)?;
        let reported = (held.reported_kg > 0.0).then_some(held.reported_kg);
        if a.json {
            println!(
                "{}",
                json!({"payload_kg": est.mass_kg, "std_kg": est.std_kg, "rows": est.rows,
                       "config_payload_kg": config_payload, "samples": data.t.len(),
                       "duration_s": duration, "holding_only": a.holding,
                       "gripper_reported_kg": reported})
            );
        } else {
            let gripper = reported
                .map(|m| format!("; the gripper reported holding {m} kg"))
                .unwrap_or_default();
            println!(
                "payload: {:.4} kg ± {:.4} kg ({} rows, {:.1} s of {modes}{holding_note}; the config says {config_payload} kg{gripper})",
                est.mass_kg, est.std_kg, est.rows, duration
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let dynamics = Dynamics::new(&spec, &modes)?;
    let regressor = Regressor::new(&dynamics);
    let base = BaseParameters::find(&regressor, &spec, &modes, &rows, 200, 7)?;
    let id = identify(&regressor, &base, &data, regressor.parameters(), &options)?;
    if let Some(out) = &a.output {
        write_overlay(out, &spec, &regressor, &modes, &id, &a.recording)?;
    }
    if a.json {
        let params: Vec<_> = (0..base.len())
            .map(|i| {
                json!({"name": base.describe(&regressor, i), "value": id.beta[i],
                       "std": id.std[i], "prior": id.prior_beta[i]})
            })
            .collect();
        let residual: Vec<_> = id
            .residual
            .iter()
            .map(|(j, r, t)| json!({"joint": j, "rms_residual_nm": r, "rms_torque_nm": t}))
            .collect();
        println!(
            "{}",
            json!({"modes": modes.to_string(), "samples": data.t.len(), "duration_s": duration,
                   "rows": id.rows, "condition": id.condition, "base_parameters": params,
                   "residual": residual, "parameters": id.pi,
                   "names": regressor.layout().iter().map(|p| p.name.clone()).collect::<Vec<_>>()})
        );
    } else {
        print_report(&regressor, &base, &id, &modes, data.t.len(), duration);
        if let Some(out) = &a.output {
            println!(
                "wrote {} (use it with `identified = \"{}\"` in the arm config)",
                out.display(),
                out.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_report(
    regressor: &Regressor,
    base: &BaseParameters,
    id: &Identification,
    modes: &ModeString,
    samples: usize,
    duration: f64,
) {
    println!(
        "identified {} base parameters of {} from {samples} samples ({duration:.1} s of {modes}, {} rows); condition number {:.1}",
        base.len(),
        regressor.len(),
        id.rows,
        id.condition
    );
    println!(
        "{:>14} {:>12} {:>8} {:>14}  parameter",
        "value", "σ", "σ %", "model"
    );
    for i in 0..base.len() {
        let rel = 100.0 * id.std[i] / id.beta[i].abs().max(1e-12);
        println!(
            "{:>14.6} {:>12.2e} {:>8.2} {:>14.6}  {}",
            id.beta[i],
            id.std[i],
            rel,
            id.prior_beta[i],
            base.describe(regressor, i)
        );
    }
    for (j, r, t) in &id.residual {
        println!(
            "joint {j}: residual {r:.4} N·m RMS of {t:.4} N·m ({:.1} %)",
            100.0 * r / t.max(1e-12)
        );
    }
}

fn write_overlay(
    out: &Path,
    spec: &ArmSpec,
    regressor: &Regressor,
    modes: &ModeString,
    id: &Identification,
    from: &Path,
) -> Result<()> {
    // Other mode strings' sets of an existing overlay are kept.
    let mut sets: Vec<IdentifiedSet> = if out.is_file() {
        pbt_model::load_identified(out)?
    } else {
        Vec::new()
    };
    sets.retain(|s| s.modes != *modes);
    sets.push(overlay_set(regressor, modes, &id.pi));
    let comment = format!(
        "Identified by pbt identify from {} for arm `{}`: parameters in the regressor's layout\n\
         (identified base parameters; the model's values where the data cannot tell). The\n\
         arm's payload is added on top. Condition number {:.1}, {} rows.",
        from.display(),
        spec.name,
        id.condition,
        id.rows
    );
    std::fs::write(out, pbt_model::identified_text(&sets, &comment))
        .with_context(|| format!("{}", out.display()))?;
    Ok(())
}

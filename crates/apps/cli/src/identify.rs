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

/// One source's samples in stamp order (a module's or the host's states, the gripper's).
struct Stream<T> {
    t: Vec<f64>,
    v: Vec<T>,
}

impl<T> Stream<T> {
    fn new() -> Self {
        Stream {
            t: Vec::new(),
            v: Vec::new(),
        }
    }

    /// Sorts by stamp and keeps the first sample of each stamp (a republished one adds nothing).
    fn sorted(self) -> Self {
        let mut pairs: Vec<(f64, T)> = self.t.into_iter().zip(self.v).collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        pairs.dedup_by(|b, a| a.0 == b.0);
        let (t, v) = pairs.into_iter().unzip();
        Stream { t, v }
    }

    /// The median time between samples `[s]` (0 for fewer than two).
    fn period(&self) -> f64 {
        let mut d: Vec<f64> = self.t.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return 0.0;
        }
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }

    /// The sample stamped nearest `t`, if one is within `tol`.
    fn nearest(&self, t: f64, tol: f64) -> Option<&T> {
        let i = self.t.partition_point(|&x| x < t);
        [i.checked_sub(1), (i < self.t.len()).then_some(i)]
            .into_iter()
            .flatten()
            .filter(|&k| (self.t[k] - t).abs() <= tol)
            .min_by(|&a, &b| (self.t[a] - t).abs().total_cmp(&(self.t[b] - t).abs()))
            .map(|k| &self.v[k])
    }

    /// The last sample stamped at or before `t`.
    fn latest(&self, t: f64) -> Option<&T> {
        let i = self.t.partition_point(|&x| x <= t);
        i.checked_sub(1).map(|k| &self.v[k])
    }
}

/// The recording's samples, one per state of module 1, each joined with the other modules' (and
/// the host's) states of the same stamp, or the nearest within one period: the recorder writes
/// states in the order they arrived, and a tick's state of module 2 may come after module 1's,
/// so "the latest seen" paired module 1 with module 2 one period old (a 1 ms skew between the
/// modules' joints; in a lockstep recording, at every tick).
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
    let mut modules: Vec<Stream<ModuleState>> = (0..n).map(|_| Stream::new()).collect();
    let mut host_states: Stream<HostState> = Stream::new();
    let mut gripper: Stream<bool> = Stream::new();
    for s in rec.samples() {
        let s = s?;
        if host > 0 && s.topic == "host/state" {
            let h = s.decode::<HostState>()?;
            host_states.t.push(h.header.stamp_ns as f64 * 1e-9);
            host_states.v.push(h);
            continue;
        }
        if s.topic == "gripper/state" {
            let g = s.decode::<GripperState>()?;
            held.gripper_states += 1;
            if g.holding != 0 {
                held.reported_kg = held.reported_kg.max(g.held_mass_kg);
            }
            gripper.t.push(g.header.stamp_ns as f64 * 1e-9);
            gripper.v.push(g.holding != 0);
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
        modules[k - 1].t.push(state.header.stamp_ns as f64 * 1e-9);
        modules[k - 1].v.push(state);
    }
    let modules: Vec<Stream<ModuleState>> = modules.into_iter().map(Stream::sorted).collect();
    let host_states = host_states.sorted();
    let gripper = gripper.sorted();
    let tol: Vec<f64> = modules.iter().map(Stream::period).collect();
    let host_tol = host_states.period();
    let mut out = Recording {
        qd: Some(Vec::new()),
        ..Recording::default()
    };
    let mut skipped = 0usize;
    for (&t, first) in modules[0].t.iter().zip(&modules[0].v) {
        let all: Option<Vec<&ModuleState>> = std::iter::once(Some(first))
            .chain((1..n).map(|k| modules[k].nearest(t, tol[k])))
            .collect();
        let host_state = if host > 0 {
            host_states.nearest(t, host_tol).map(Some)
        } else {
            Some(None)
        };
        let (Some(all), Some(host_state)) = (all, host_state) else {
            skipped += 1;
            continue;
        };
        let holding = gripper.latest(t).copied().unwrap_or(false);
        let in_modes = all
            .iter()
            .zip(modes.modes())
            .all(|(m, want)| m.mode() == Some(*want));
        if !in_modes || (held.only_holding && !holding) {
            skipped += 1;
            continue;
        }
        let mut q = vec![0.0; spec.dof()];
        let mut qd = vec![0.0; spec.dof()];
        if let Some(h) = host_state {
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

#[cfg(test)]
mod tests {
    use super::*;
    use pbt_mcap::McapWriter;
    use pbt_msgs::MODE_BENDING;

    fn two_modules() -> ArmSpec {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../configs");
        pbt_model::load(root.join("two_module_arm.toml")).unwrap()
    }

    /// A recording of both modules' states, each with its stamp `[ns]` as φ; module 2's state
    /// of a tick is written after module 1's, as the recorder receives them.
    fn recording(name: &str, stamps: &[(u64, Option<u64>)]) -> std::path::PathBuf {
        let path =
            std::env::temp_dir().join(format!("pbt-join-{name}-{}.mcap", std::process::id()));
        let mut w = McapWriter::create(&path, "join").unwrap();
        let ch = [
            w.channel::<ModuleState>("module/1/state").unwrap(),
            w.channel::<ModuleState>("module/2/state").unwrap(),
        ];
        for (i, (t1, t2)) in stamps.iter().enumerate() {
            for (k, t) in [(0usize, Some(*t1)), (1, *t2)] {
                let Some(t) = t else { continue };
                let mut s = ModuleState {
                    module: k as u16 + 1,
                    mode: MODE_BENDING,
                    phi_rad: t as f64 * 1e-9,
                    ..ModuleState::default()
                };
                s.header.sequence = i as u64 + 1;
                s.header.stamp_ns = t;
                w.write(ch[k], &s, t).unwrap();
            }
        }
        w.finish().unwrap();
        path
    }

    fn read(path: &Path) -> (Recording, usize) {
        let spec = two_modules();
        let modes: ModeString = "BB".parse().unwrap();
        let out = read_recording(path, &spec, &modes, &mut Held::default()).unwrap();
        std::fs::remove_file(path).unwrap();
        out
    }

    #[test]
    fn each_sample_joins_the_other_modules_state_of_the_same_stamp() {
        let ms = 1_000_000u64;
        let stamps: Vec<_> = (1..=50).map(|i| (i * ms, Some(i * ms))).collect();
        let (rec, skipped) = read(&recording("same", &stamps));
        assert_eq!((rec.t.len(), skipped), (50, 0));
        let spec = two_modules();
        for (t, q) in rec.t.iter().zip(&rec.q) {
            // Not module 2's state of the tick before, though it was the latest one seen.
            assert_eq!(q[spec.phi_index(0)], *t);
            assert_eq!(q[spec.phi_index(1)], *t);
        }
    }

    #[test]
    fn free_running_modules_join_the_nearest_state_and_a_gap_skips_the_sample() {
        let ms = 1_000_000u64;
        // Module 2 reads 0.4 ms after module 1; its state of tick 20 is missing.
        let stamps: Vec<_> = (1..=50)
            .map(|i| (i * ms, (i != 20).then_some(i * ms + 400_000)))
            .collect();
        let (rec, skipped) = read(&recording("free", &stamps));
        let spec = two_modules();
        // Tick 20's nearest is tick 19's or 21's, 0.6 ms off: within the 1 ms period, so kept.
        assert_eq!((rec.t.len(), skipped), (50, 0));
        for (i, (t, q)) in rec.t.iter().zip(&rec.q).enumerate() {
            let d = q[spec.phi_index(1)] - t;
            if i + 1 == 20 {
                assert!((d + 0.0006).abs() < 1e-12, "{d}");
            } else {
                assert!((d - 0.0004).abs() < 1e-12, "{d}");
            }
        }
        // Module 2 silent for 5 ms: the three states of module 1 more than a period from any of
        // module 2's have no partner.
        let stamps: Vec<_> = (1..=50)
            .map(|i| (i * ms, (!(20..25).contains(&i)).then_some(i * ms)))
            .collect();
        let (rec, skipped) = read(&recording("gap", &stamps));
        assert_eq!((rec.t.len(), skipped), (47, 3));
    }
}

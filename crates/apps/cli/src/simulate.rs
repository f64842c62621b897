//! `pbt simulate`: the coupled forward dynamics alone (no processes), every step printed.

use crate::args::ArmArgs;
use crate::kin::load_arm;
use anyhow::{bail, ensure, Context, Result};
use pbt_dynamics::{Dynamics, Integrator, Simulator};
use pbt_model::{ArmSpec, ModeString};
use pbt_world::{ClutchRequest, MotorMode, Setpoint, Settings, World, WorldOptions};
use serde_json::json;
use std::path::Path;
use std::process::ExitCode;

/// Arguments of `pbt simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Mode string. By default, the config's modes.
    #[arg(long, short = 'm')]
    pub modes: Option<String>,
    /// Initial joint values [rad]. By default, the config's q0.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub q0: Option<Vec<f64>>,
    /// Initial joint velocities [rad/s]. By default, 0.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub qd0: Option<Vec<f64>>,
    /// Simulated time [s].
    #[arg(long)]
    pub duration: f64,
    /// Fixed step [s].
    #[arg(long, default_value_t = 0.001)]
    pub dt: f64,
    /// Joint torques: `zero` (passive), `gravity` (g(q) at every step: a perfect gravity
    /// compensation) or a CSV file of rows `t, τ1, …, τn` held until the next row.
    #[arg(long, default_value = "zero")]
    pub torque: String,
    /// Rigid-body integrator: rk4, stormer-verlet, symplectic-euler, semi-implicit-euler.
    #[arg(long)]
    pub integrator: Option<Integrator>,
    /// Add the motors: rotor inertia and friction of every drive, the clutch as configured
    /// (unpowered motors; the torques act on the joints). Steps with the world's
    /// semi-implicit Euler substeps.
    #[arg(long)]
    pub motors: bool,
    /// Payload at the end effector [kg] (overrides the config's).
    #[arg(long, allow_hyphen_values = true)]
    pub payload: Option<f64>,
    /// Print one JSON object with every step instead of a summary.
    #[arg(long)]
    pub json: bool,
}

enum Torque {
    Zero,
    Gravity,
    Table(Vec<(f64, Vec<f64>)>),
}

impl Torque {
    fn parse(arg: &str, dof: usize) -> Result<Self> {
        match arg {
            "zero" => Ok(Torque::Zero),
            "gravity" => Ok(Torque::Gravity),
            path => Ok(Torque::Table(read_table(Path::new(path), dof)?)),
        }
    }

    fn at(&self, t: f64, q: &[f64], dynamics: &Dynamics, out: &mut [f64]) -> Result<()> {
        match self {
            Torque::Zero => out.fill(0.0),
            Torque::Gravity => out.copy_from_slice(&dynamics.gravity_torques(q)?),
            Torque::Table(rows) => {
                let i = rows.partition_point(|(ti, _)| *ti <= t + 1e-12);
                match i.checked_sub(1) {
                    Some(i) => out.copy_from_slice(&rows[i].1),
                    None => out.fill(0.0),
                }
            }
        }
        Ok(())
    }
}

fn read_table(path: &Path, dof: usize) -> Result<Vec<(f64, Vec<f64>)>> {
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "--torque {}: not `zero`, `gravity` or a readable file",
            path.display()
        )
    })?;
    let mut rows: Vec<(f64, Vec<f64>)> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let values: Result<Vec<f64>, _> = fields.iter().map(|f| f.parse::<f64>()).collect();
        let Ok(values) = values else {
            if rows.is_empty() && fields[0].parse::<f64>().is_err() {
                continue; // a header
            }
            bail!(
                "{}:{}: not a row of numbers: {line:?}",
                path.display(),
                n + 1
            );
        };
        ensure!(
            values.len() == dof + 1,
            "{}:{}: {} values; a row is t and {dof} joint torques",
            path.display(),
            n + 1,
            values.len()
        );
        ensure!(
            values.iter().all(|v| v.is_finite()),
            "{}:{}: a value is not finite",
            path.display(),
            n + 1
        );
        if let Some((last, _)) = rows.last() {
            ensure!(
                values[0] > *last,
                "{}:{}: t = {} is not after the previous row's {last}",
                path.display(),
                n + 1,
                values[0]
            );
        }
        rows.push((values[0], values[1..].to_vec()));
    }
    ensure!(!rows.is_empty(), "{}: no rows", path.display());
    Ok(rows)
}

struct Trace {
    t: Vec<f64>,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    energy: Vec<f64>,
}

impl Trace {
    fn push(&mut self, t: f64, q: &[f64], qd: &[f64], dynamics: &Dynamics) -> Result<()> {
        self.t.push(t);
        self.q.push(q.to_vec());
        self.qd.push(qd.to_vec());
        self.energy.push(dynamics.energy(q, qd)?.total());
        Ok(())
    }
}

fn setup(a: &SimulateArgs) -> Result<(ArmSpec, ModeString, Vec<f64>, Vec<f64>)> {
    let mut spec = load_arm(&a.arm)?;
    if let Some(p) = a.payload {
        ensure!(
            p.is_finite() && p >= 0.0,
            "--payload must be ≥ 0 kg, got {p}"
        );
        spec.payload = p;
    }
    let modes: ModeString = match &a.modes {
        Some(m) => m.parse().with_context(|| format!("--modes {m:?}"))?,
        None => spec.modes,
    };
    let dof = spec.dof();
    let q0 = a.q0.clone().unwrap_or_else(|| spec.q0.clone());
    let qd0 = a.qd0.clone().unwrap_or_else(|| vec![0.0; dof]);
    ensure!(
        q0.len() == dof,
        "--q0 has {} values; the arm has {dof} joints",
        q0.len()
    );
    ensure!(
        qd0.len() == dof,
        "--qd0 has {} values; the arm has {dof} joints",
        qd0.len()
    );
    ensure!(
        a.dt > 0.0 && a.dt.is_finite() && a.dt <= 0.1,
        "--dt must be in (0, 0.1] s, got {}",
        a.dt
    );
    ensure!(
        a.duration >= 0.0 && a.duration.is_finite() && a.duration / a.dt <= 1e7,
        "--duration must be ≥ 0 s and at most 10⁷ steps, got {} s",
        a.duration
    );
    spec.modes = modes;
    spec.q0.clone_from(&q0);
    Ok((spec, modes, q0, qd0))
}

pub fn simulate(a: &SimulateArgs) -> Result<ExitCode> {
    let (spec, modes, q0, qd0) = setup(a)?;
    let dynamics = Dynamics::new(&spec, &modes)?;
    let dof = dynamics.dof();
    let torque = Torque::parse(&a.torque, dof)?;
    let steps = (a.duration / a.dt).round() as usize;
    let mut trace = Trace {
        t: Vec::with_capacity(steps + 1),
        q: Vec::with_capacity(steps + 1),
        qd: Vec::with_capacity(steps + 1),
        energy: Vec::with_capacity(steps + 1),
    };
    let mut tau = vec![0.0; dof];
    trace.push(0.0, &q0, &qd0, &dynamics)?;
    let method = if a.motors {
        if a.integrator.is_some() {
            bail!("--integrator is for the rigid bodies alone; --motors steps with the world's semi-implicit Euler substeps");
        }
        anyhow::ensure!(
            qd0[..spec.host_dof()].iter().all(|v| *v == 0.0),
            "--motors starts the host arm's joints at rest: give 0 for their --qd0"
        );
        let mut world = World::new(&spec, &[Settings::default()], WorldOptions::default())?;
        for k in 1..=spec.n_units() {
            let off = vec![
                Setpoint {
                    mode: MotorMode::Off,
                    ..Setpoint::default()
                };
                pbt_model::MAX_MOTORS
            ];
            world.command_module(k, &off, ClutchRequest::Keep)?;
        }
        if spec.host_dof() > 0 {
            let off = vec![
                Setpoint {
                    mode: MotorMode::Off,
                    ..Setpoint::default()
                };
                spec.host_dof()
            ];
            world.command_host(&off)?;
        }
        for k in 1..=spec.n_units() {
            let (p, t) = (spec.phi_index(k - 1), spec.theta_index(k - 1));
            world.set_module_state(k, [q0[p], q0[t]], [qd0[p], qd0[t]])?;
        }
        for i in 1..=steps {
            torque.at(world.time_s(), world.q(), &dynamics, &mut tau)?;
            world.set_external_torques(&tau)?;
            world.step(a.dt)?;
            trace.push(i as f64 * a.dt, world.q(), world.qd(), &dynamics)?;
        }
        "world-semi-implicit-euler".to_string()
    } else {
        let method = a.integrator.unwrap_or_default();
        let mut sim = Simulator::new(dynamics.clone(), method, &q0, &qd0)?;
        for i in 1..=steps {
            torque.at(sim.time(), sim.q(), &dynamics, &mut tau)?;
            sim.step(&tau, a.dt)?;
            trace.push(i as f64 * a.dt, sim.q(), sim.qd(), &dynamics)?;
        }
        method.to_string()
    };
    let e0 = trace.energy[0];
    let e1 = *trace.energy.last().expect("the initial state is in");
    let drift = (e1 - e0).abs() / e0.abs().max(1e-12);
    if a.json {
        let out = json!({
            "modes": modes.to_string(),
            "dt": a.dt,
            "integrator": method,
            "motors": a.motors,
            "torque": a.torque,
            "t": trace.t,
            "q": trace.q,
            "qd": trace.qd,
            "energy": trace.energy,
        });
        println!("{}", serde_json::to_string(&out)?);
    } else {
        let fmt = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:+.6}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "modes {modes}, {steps} steps of {} s with {method}, torque {}",
            a.dt, a.torque
        );
        println!("q0   {}", fmt(&q0));
        println!("q    {}", fmt(trace.q.last().expect("in")));
        println!("q̇    {}", fmt(trace.qd.last().expect("in")));
        println!("energy {e0:.9} J → {e1:.9} J (relative change {drift:.3e})");
    }
    Ok(ExitCode::SUCCESS)
}

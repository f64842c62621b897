//! `pbt-host-driver`: the host arm's driver (the UR5 under the PBT wrist). Every cycle it
//! reads the joints, publishes `host/state`, and sends the newest `host/command` (position with
//! velocity feed-forward, clamped to the UR5's joint ranges and speed limit) to the arm, or
//! holds where the arm was when commands stop coming (older than `--watchdog-ms`). The dynamics
//! process's torques for the host joints (gravity and the trajectory's inertia, when fresher
//! than 50 ms) go along as feed-forward, as the module drivers do it.
//!
//! Backends ([`HostBackend`]): `sim`, the host's joints in the world process (`pbt-world-link`,
//! module 0), the only one built. A real UR5 needs RTDE (Universal Robots' Real-Time Data
//! Exchange, TCP port 30004): a session that negotiates the protocol version, sets up an output
//! recipe (`actual_q`, `actual_qd`, `actual_current`, `joint_mode`, `safety_mode`,
//! `runtime_state`, `robot_status_bits`) and an input recipe (six `input_double_register`s for
//! q and a watchdog counter), a URScript program on the controller that reads those registers
//! and calls `servoj(q, t=0.002 (e-series; 0.008 on CB3), lookahead_time, gain)` every control
//! period and stops when the watchdog counter stalls, and the protective-stop and safety states
//! reported as faults. RTDE runs at 500 Hz on e-series (125 Hz on CB3), so the driver's rate
//! comes from the backend. Nothing here talks to a UR controller.

use anyhow::{bail, Result};
use clap::Parser;
use pbt_ipc::{ArmArgs, CycleOptions, Flow};
use pbt_model::fault;
use pbt_msgs::{FixedStr, HostState, MAX_HOST_JOINTS};
use pbt_world::{ClutchRequest, MotorMode, Reading, Setpoint};
use pbt_world_link::{Command, WorldClient};
use std::time::Duration;

/// The UR5's joint speed limit (180 °/s on every joint) `[rad/s]`.
pub const UR5_MAX_SPEED_RAD_S: f64 = std::f64::consts::PI;

#[derive(Parser)]
#[command(about = "The host arm's driver (a UR5 under the PBT wrist), on the simulated world")]
struct Args {
    #[command(flatten)]
    node: ArmArgs,
    /// Control rate `[Hz]`.
    #[arg(long, default_value_t = 1000)]
    rate_hz: u32,
    /// A command older than this holds the arm `[ms]`.
    #[arg(long, default_value_t = 100)]
    watchdog_ms: u64,
    /// Where the joints are: `sim` (the world process).
    #[arg(long, default_value = "sim")]
    backend: String,
}

/// One joint as measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct Joint {
    /// Angle `[rad]`.
    pub q: f64,
    /// Velocity `[rad/s]`.
    pub qd: f64,
    /// Torque `[N·m]`.
    pub torque: f64,
}

/// Where a host arm's joints are read and commanded.
pub trait HostBackend {
    /// The newest measurement, `None` before the first; an error when the arm is unreachable.
    fn read(&mut self, out: &mut Vec<Joint>) -> Result<Option<u64>>;
    /// Position setpoints with velocity and torque feed-forward, within the limits already.
    fn write(&mut self, q: &[f64], qd: &[f64], torque: &[f64]) -> Result<()>;
}

/// The host arm in the world process.
struct SimBackend {
    client: WorldClient,
    latest: pbt_world_link::State,
    command: Command,
}

impl HostBackend for SimBackend {
    fn read(&mut self, out: &mut Vec<Joint>) -> Result<Option<u64>> {
        if let Some(s) = self.client.latest()? {
            self.latest = s;
        }
        out.clear();
        out.extend(self.latest.motors.iter().map(|m: &Reading| Joint {
            q: m.position_rad,
            qd: m.velocity_rad_s,
            torque: m.torque_nm,
        }));
        Ok(Some(self.latest.step))
    }

    fn write(&mut self, q: &[f64], qd: &[f64], torque: &[f64]) -> Result<()> {
        self.command.setpoints.clear();
        self.command
            .setpoints
            .extend(q.iter().zip(qd).zip(torque).map(|((q, qd), t)| Setpoint {
                mode: MotorMode::Position,
                position_rad: *q,
                velocity_rad_s: *qd,
                torque_nm: *t,
                max_velocity_rad_s: UR5_MAX_SPEED_RAD_S,
                ..Setpoint::default()
            }));
        self.command.clutch = ClutchRequest::Keep;
        self.client.send(&self.command)?;
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-host-driver: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<()> {
    let (spec, ns) = args.node.load()?;
    let Some(host) = spec.host.clone() else {
        bail!("{}: the arm has no host arm ([host] table)", spec.name);
    };
    let n = spec.host_dof().min(MAX_HOST_JOINTS);
    let mut backend: Box<dyn HostBackend> = match args.backend.as_str() {
        "sim" => {
            let path = pbt_world_link::socket_path(&pbt_ipc::arm_root(&ns));
            let Some((client, latest)) = WorldClient::connect(&path, 0, Duration::from_secs(2))?
            else {
                bail!(
                    "no world process answered at {} (the sim backend drives the host joints of \
                     pbt-sim-world; `pbt launch` starts both)",
                    path.display()
                );
            };
            Box::new(SimBackend {
                client,
                latest,
                command: Command::default(),
            })
        }
        "rtde" => bail!(
            "no RTDE backend in this build: a real UR5 needs the RTDE session, recipes and \
             servoj program described in `pbt-host-driver --help`'s crate documentation"
        ),
        other => bail!("unknown --backend {other:?}: use sim"),
    };
    let node = pbt_ipc::Node::new(&ns, "host-driver")?;
    if args.node.lockstep {
        node.set_lockstep(pbt_msgs::STAGE_DRIVERS);
    }
    let commands = node.subscriber(&ns.host_command())?;
    let state = node.publisher(&ns.host_state())?;
    let dynamics = node.subscriber(&ns.dynamics())?;
    let mut feed_forward: Option<(pbt_msgs::DynamicsOutput, u64)> = None;
    let mut torque = vec![0.0; n];
    let period = Duration::from_secs_f64(1.0 / f64::from(args.rate_hz.clamp(1, 10_000)));
    let watchdog_ns = args.watchdog_ms.saturating_mul(1_000_000);
    let mut joints = Vec::with_capacity(n);
    let mut target: Option<(pbt_msgs::HostCommand, u64)> = None;
    let mut hold: Option<Vec<f64>> = None;
    let mut last_step = (0u64, 0u64);
    let zero = vec![0.0; n];
    pbt_ipc::say!(
        "pbt-host-driver: {n} joints on the {} backend at {} Hz",
        args.backend,
        args.rate_hz
    );
    node.run_cycle(&CycleOptions::new(period), |_cycle| -> Result<Flow> {
        let now = pbt_msgs::monotonic_ns();
        let mut flags = 0;
        let mut text = String::new();
        // A lost world (or arm) is a fault to report and hold through, not an exit: the link
        // reconnects when the world comes back.
        let step = match backend.read(&mut joints) {
            Ok(step) => step,
            Err(e) => {
                flags |= fault::COMM_TIMEOUT;
                text = format!("{e:#}");
                None
            }
        };
        if let Some(step) = step {
            if step != last_step.0 || last_step.1 == 0 {
                last_step = (step, now);
            }
        }
        if now.saturating_sub(last_step.1) > watchdog_ns {
            flags |= fault::COMM_TIMEOUT;
            text = "the host arm's measurements stopped".into();
        }
        if let Some(c) = commands.latest_value()? {
            target = Some((c, now));
        }
        let fresh = target.as_ref().filter(|(c, at)| {
            !c.is_expired(now)
                && now.saturating_sub(*at) <= watchdog_ns
                && usize::from(c.n_joints) == n
        });
        if let Some(d) = dynamics.latest_value()? {
            feed_forward = Some((d, now));
        }
        torque.fill(0.0);
        if let Some((d, at)) = &feed_forward {
            if now.saturating_sub(*at) < 50_000_000 && usize::from(d.n_joints) >= n {
                torque.copy_from_slice(&d.joint_torque_nm[..n]);
            }
        }
        let measured: Vec<f64> = joints.iter().map(|j| j.q).collect();
        let holding = match fresh {
            Some((c, _)) if flags == 0 && measured.len() == n => {
                hold = None;
                let q: Vec<f64> = (0..n)
                    .map(|j| c.q[j].clamp(host.q_min[j], host.q_max[j]))
                    .collect();
                let qd: Vec<f64> = (0..n)
                    .map(|j| c.qd[j].clamp(-UR5_MAX_SPEED_RAD_S, UR5_MAX_SPEED_RAD_S))
                    .collect();
                if let Err(e) = backend.write(&q, &qd, &torque) {
                    flags |= fault::COMM_TIMEOUT;
                    text = format!("{e:#}");
                }
                false
            }
            _ if measured.len() == n => {
                let q = hold.get_or_insert_with(|| measured.clone()).clone();
                if let Err(e) = backend.write(&q, &zero, &torque) {
                    flags |= fault::COMM_TIMEOUT;
                    text = format!("{e:#}");
                }
                true
            }
            _ => true,
        };
        state.publish_with(|s| {
            *s = HostState {
                n_joints: n as u8,
                holding: u8::from(holding),
                fault_flags: flags,
                fault_text: FixedStr::new(&text),
                ..HostState::default()
            };
            for (j, m) in joints.iter().enumerate().take(MAX_HOST_JOINTS) {
                s.q[j] = m.q;
                s.qd[j] = m.qd;
                s.torque_nm[j] = m.torque;
            }
            s.header.stamp_ns = now;
        })?;
        Ok(Flow::Continue)
    })?;
    Ok(())
}

//! `pbt-dynamics-node`: on every new module state, publishes the gravity-compensation
//! and feed-forward joint torques τ = ID(q, q̇, q̈_ref) (q̈_ref from the executor's commanded
//! velocities), the motor torques and their margins to the peak torque, computed by
//! `pbt-dynamics`, with what the gripper holds (`gripper/state`) as payload.

use anyhow::Result;
use clap::Parser;
use pbt_dynamics::{Dynamics, MotorMap};
use pbt_ipc::arm::{module_state_subscribers, run_on_samples, ArmState};
use pbt_ipc::ArmArgs;
use pbt_msgs::{DynamicsOutput, ModuleCommand, MAX_JOINTS, MAX_MOTORS, MAX_UNITS};
use std::collections::HashMap;
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Publishes gravity-compensation and feed-forward torques for the arm")]
struct Args {
    #[command(flatten)]
    node: ArmArgs,
    /// What wakes the process: the module states themselves, or the kinematics process's
    /// output (the path before `DynamicsOutput.v2`, one hop more: the pipeline bench's baseline).
    #[arg(long, value_enum, default_value_t = Trigger::States)]
    trigger: Trigger,
}

/// What a dynamics step waits for.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Trigger {
    /// A new module state.
    States,
    /// A new kinematics sample (computed from the module states by the kinematics process).
    Kinematics,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-dynamics-node: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Commanded velocities of one module and when they were sent, to difference into q̈_ref.
#[derive(Default, Clone, Copy)]
struct CommandRate {
    last: Option<(u64, f64, f64)>,
    accel: (f64, f64),
}

fn run(args: Args) -> Result<()> {
    let (mut spec, ns) = args.node.load()?;
    let base_payload = spec.payload;
    let node = pbt_ipc::Node::new(&ns, "dynamics")?;
    node.set_wait_strategy(args.node.wait);
    if args.node.lockstep {
        // Woken by the module states, it reads nothing the kinematics process publishes: both
        // take their turn in one stage, side by side on two cores.
        node.set_lockstep(match args.trigger {
            Trigger::States => pbt_msgs::STAGE_KINEMATICS,
            Trigger::Kinematics => pbt_msgs::STAGE_DYNAMICS,
        });
    }
    // What the gripper holds loads the arm: the payload follows the gripper's state.
    let gripper = node.subscriber(&ns.gripper_state())?;
    let n = spec.n_units();
    let host = spec.host_dof();
    // Woken by the module states themselves: the joint vector and the modes are theirs, so the
    // feed-forward does not wait for the kinematics process (one hop less to the drivers).
    let states = module_state_subscribers(&node, &ns, n)?;
    let kinematics = match args.trigger {
        Trigger::Kinematics => Some(node.waking_subscriber(&ns.kinematics())?),
        Trigger::States => None,
    };
    let host_state = pbt_ipc::arm::host_state_subscriber(&node, &ns, &spec)?;
    let commands = (1..=n)
        .map(|k| Ok(node.subscriber(&ns.module_command(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let publisher = node.publisher(&ns.dynamics())?;
    let map = MotorMap::new(&spec)?;
    let mut models: HashMap<u8, Dynamics> = HashMap::new();
    let mut arm_state = ArmState::new(&spec);
    let mut rates = vec![CommandRate::default(); n];
    let step = || -> Result<bool> {
        let mut fresh = match &kinematics {
            Some(k) => {
                if k.latest()?.is_none() {
                    return Ok(false);
                }
                true
            }
            None => false,
        };
        for (k, s) in states.iter().enumerate() {
            if let Some(r) = s.latest()? {
                arm_state.modules[k] = Some(*r.value());
                fresh = true;
            }
        }
        if !fresh {
            return Ok(false);
        }
        let woke_ns = pbt_msgs::monotonic_ns();
        arm_state.update_host(host_state.as_ref())?;
        if let Some(g) = gripper.latest_value()? {
            let payload = base_payload + g.held_mass_kg.max(0.0);
            if payload != spec.payload {
                spec.payload = payload;
                models.clear();
            }
        }
        for (k, c) in commands.iter().enumerate() {
            while let Some(cmd) = c.next()? {
                let cmd: &ModuleCommand = cmd.value();
                let r = &mut rates[k];
                let t = cmd.header.stamp_ns;
                if let Some((t0, p0, th0)) = r.last {
                    let dt = t.saturating_sub(t0) as f64 * 1e-9;
                    if dt > 1e-5 {
                        r.accel = (
                            (cmd.phi_rate_rad_s - p0) / dt,
                            (cmd.theta_rate_rad_s - th0) / dt,
                        );
                    }
                }
                r.last = Some((t, cmd.phi_rate_rad_s, cmd.theta_rate_rad_s));
            }
        }
        let Some(js) = arm_state.joint_state() else {
            return Ok(false);
        };
        let (q, qd, modes, seqs) = (js.q, js.qd, js.modes, js.seqs);
        let nj = q.len().min(MAX_JOINTS);
        let q = &q[..nj];
        let mut qdd = vec![0.0; nj];
        for (k, r) in rates.iter().enumerate() {
            qdd[host + 2 * k] = r.accel.0;
            qdd[host + 2 * k + 1] = r.accel.1;
        }
        let model = match models.entry(modes.to_bits()) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(Dynamics::new(&spec, &modes)?),
        };
        let mut tau = model.inverse_dynamics(q, &qd, &qdd)?;
        // Identified armature and friction (zero with the mass model).
        for (j, t) in model.joint_terms().iter().enumerate() {
            tau[j] += t.torque(qd[j], qdd[j]);
        }
        let motor_tau = map.motor_torques(&modes, &tau)?;
        let mut out = DynamicsOutput {
            n_units: n as u8,
            n_joints: nj as u8,
            modes: modes.to_bits(),
            woke_ns,
            ..Default::default()
        };
        for (k, s) in seqs.iter().enumerate().take(MAX_UNITS) {
            out.source_state_seq[k] = *s;
        }
        out.joint_torque_nm[..nj].copy_from_slice(&tau[..nj]);
        let mut slot = [0usize; MAX_UNITS];
        let active = map.active(&modes)?;
        for ((m, t), on) in map.motors().iter().zip(&motor_tau).zip(&active) {
            let u = m.unit - 1;
            if u >= MAX_UNITS || slot[u] >= MAX_MOTORS {
                continue;
            }
            out.motor_torque_nm[u][slot[u]] = *t;
            let margin = if *on {
                1.0 - t.abs() / m.peak_torque_nm
            } else {
                1.0
            };
            out.motor_margin[u][slot[u]] = margin;
            if margin < out.min_margin {
                out.min_margin = margin;
                out.min_margin_unit = u as u8;
                out.min_margin_motor = slot[u] as u8;
            }
            slot[u] += 1;
        }
        out.computed_ns = pbt_msgs::monotonic_ns();
        publisher.publish_stamped(&out, arm_state.newest_stamp_ns())?;
        Ok(true)
    };
    let idle = Duration::from_millis(100);
    match &kinematics {
        Some(k) => run_on_samples(&node, std::slice::from_ref(k), idle, step)?,
        None => run_on_samples(&node, &states, idle, step)?,
    };
    Ok(())
}

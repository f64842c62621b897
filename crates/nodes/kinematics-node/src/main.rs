//! `pbt-kinematics-node`: on every new module state, publishes the arm's kinematics (all
//! frames, end-effector pose, Jacobian, manipulability) computed by `pbt-kinematics`.

use anyhow::Result;
use clap::Parser;
use nalgebra::UnitQuaternion;
use pbt_ipc::arm::{module_state_subscribers, run_on_samples, ArmState};
use pbt_ipc::ArmArgs;
use pbt_kinematics::{Arm, FrameName, Pose};
use pbt_msgs::{frame_index, ArmKinematics, UnitFrame, MAX_JOINTS, MAX_UNITS};
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Publishes the arm's kinematics for every new module state")]
struct Args {
    #[command(flatten)]
    node: ArmArgs,
}

fn to_msg(p: &Pose) -> pbt_msgs::Pose {
    // FK's rotations are orthonormal: the closed-form conversion, not `from_matrix`'s iterative
    // nearest-rotation search (which took most of this process's time in debug builds).
    let q = UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(p.r));
    pbt_msgs::Pose {
        position_m: [p.p.x, p.p.y, p.p.z],
        orientation_xyzw: [q.i, q.j, q.k, q.w],
    }
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-kinematics-node: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<()> {
    let (spec, ns) = args.node.load()?;
    let node = pbt_ipc::Node::new(&ns, "kinematics")?;
    node.set_wait_strategy(args.node.wait);
    if args.node.lockstep {
        node.set_lockstep(pbt_msgs::STAGE_KINEMATICS);
    }
    let arm = Arm::new(&spec);
    let subs = module_state_subscribers(&node, &ns, spec.n_units())?;
    let host = pbt_ipc::arm::host_state_subscriber(&node, &ns, &spec)?;
    let publisher = node.publisher(&ns.kinematics())?;
    let mut state = ArmState::new(&spec);
    run_on_samples::<_, anyhow::Error>(&node, &subs, Duration::from_millis(100), || {
        let mut fresh = false;
        for (k, s) in subs.iter().enumerate() {
            if let Some(r) = s.latest()? {
                state.modules[k] = Some(*r.value());
                fresh = true;
            }
        }
        state.update_host(host.as_ref())?;
        let Some(js) = state.joint_state().filter(|_| fresh) else {
            return Ok(false);
        };
        let (q, modes, seqs) = (js.q, js.modes, js.seqs);
        let mut msg = ArmKinematics {
            n_units: spec.n_units() as u8,
            n_joints: q.len().min(MAX_JOINTS) as u8,
            modes: modes.to_bits(),
            ..Default::default()
        };
        for (k, s) in seqs.iter().enumerate().take(MAX_UNITS) {
            msg.source_state_seq[k] = *s;
        }
        for (j, v) in q.iter().enumerate().take(MAX_JOINTS) {
            msg.q[j] = *v;
        }
        if let (Ok(frames), Ok(j)) = (arm.frames(&q, &modes), arm.jacobian(&q, &modes)) {
            let w = pbt_kinematics::manipulability_of(&(&j * j.transpose()));
            for f in &frames {
                let slot = match f.name {
                    FrameName::UnitBase => Some(UnitFrame::UnitBase),
                    FrameName::MotorTop => Some(UnitFrame::MotorTop),
                    FrameName::Mid => Some(UnitFrame::Mid),
                    FrameName::UnitEnd => Some(UnitFrame::UnitEnd),
                    FrameName::EndEffector => {
                        msg.ee = to_msg(&f.pose);
                        None
                    }
                    _ => None,
                };
                if let (Some(slot), true) = (slot, f.unit >= 1) {
                    msg.frames[frame_index(f.unit - 1, slot)] = to_msg(&f.pose);
                }
            }
            for r in 0..3 {
                for c in 0..j.ncols().min(MAX_JOINTS) {
                    msg.jacobian[r][c] = j[(r, c)];
                }
            }
            msg.manipulability = w;
            msg.valid = 1;
        }
        publisher.publish_stamped(&msg, state.newest_stamp_ns())?;
        Ok(true)
    })?;
    Ok(())
}

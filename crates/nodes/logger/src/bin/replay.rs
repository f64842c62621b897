//! `pbt-logger-replay`: publishes a synthetic run of an arm over real pbt-ipc, from its own
//! process, so that the logger can be tested and measured without an arm.
//!
//! Every module unfolds in P mode (θ from 0.8π to 0), switches its clutch at θ = 0 and bends
//! (B mode) while its base turns; with states go commands (setpoints slightly ahead), the arm's
//! kinematics (from `pbt-kinematics`), synthetic dynamics (smooth made-up torques, not physics),
//! events (start, mode switches, one fault and its clearing, end) and the replay's own
//! heartbeats. Stamps are the cycle slots (`t0 + i·period`), so a reader can check the logger
//! used the samples' time. `--published FILE` writes what was sent as JSON.
//!
//! ```text
//! pbt-logger-replay --config configs/two_module_arm.toml --namespace t1 --seconds 5 --published sent.json
//! ```

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser;
use nalgebra::{Rotation3, UnitQuaternion};
use pbt_ipc::{CycleOptions, Flow, Node, Publisher};
use pbt_kinematics::{Arm, FrameName};
use pbt_model::{ArmSpec, Mode, ModeString};
use pbt_msgs::{
    fault, frame_index, ArmKinematics, Clutch, ContactReport, Control, DynamicsOutput, Event,
    EventKind, FixedStr, ModuleCommand, ModuleState, MotorState, ObjectPose, Pose, UnitFrame,
    WorldState, MAX_FRAMES, MAX_JOINTS, MAX_MOTORS, MAX_OBJECTS, MAX_UNITS, MODE_BENDING,
    MODE_PRISMATIC,
};
use serde_json::json;

/// Publishes a synthetic arm run for the logger.
#[derive(Debug, Parser)]
#[command(name = "pbt-logger-replay", version)]
struct Args {
    /// The arm config (TOML).
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    namespace: pbt_ipc::NamespaceArgs,
    /// Samples per second per module.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Length of the run in seconds.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Wait at most this many seconds for a subscriber on every module's state topic first.
    #[arg(long, default_value_t = 20.0)]
    wait_subscribers: f64,
    /// Keep the process alive this long after the last sample (ms), so readers get it.
    #[arg(long, default_value_t = 500)]
    linger_ms: u64,
    /// Publish module states only (no commands, kinematics, dynamics, events).
    #[arg(long)]
    states_only: bool,
    /// Write what was published (per-module sequence, stamp, φ, θ; counts) to this JSON file.
    #[arg(long)]
    published: Option<PathBuf>,
    /// Publish `world/state` too (every 10th cycle): the config scene's movable objects carried
    /// along a line, and one contact from 50 % to 60 % of the run.
    #[arg(long)]
    world: bool,
    /// iceoryx2 node name (and heartbeat name).
    #[arg(long, default_value = "replay")]
    name: String,
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-logger-replay: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// The scripted motion of one module at time `tau` `[s]` into a run of `total` seconds.
struct Motion {
    phi: f64,
    theta: f64,
    phi_rate: f64,
    theta_rate: f64,
    mode: Mode,
    clutch: Clutch,
}

fn motion(k: usize, tau: f64, total: f64) -> Motion {
    use std::f64::consts::{PI, TAU};
    let kf = k as f64;
    let w_phi = TAU * 0.5;
    let phi = 0.3 * (w_phi * tau + kf).sin();
    let phi_rate = 0.3 * w_phi * (w_phi * tau + kf).cos();
    let unfold_end = 0.4 * total;
    let switch_end = 0.45 * total;
    if tau < unfold_end {
        // θ from 0.8π to 0 along a half cosine.
        let s = tau / unfold_end;
        let theta = 0.4 * PI * (1.0 + (PI * s).cos());
        let theta_rate = -0.4 * PI * PI / unfold_end * (PI * s).sin();
        Motion {
            phi,
            theta,
            phi_rate,
            theta_rate,
            mode: Mode::Prismatic,
            clutch: Clutch::Released,
        }
    } else if tau < switch_end {
        Motion {
            phi,
            theta: 0.0,
            phi_rate,
            theta_rate: 0.0,
            mode: Mode::Prismatic,
            clutch: Clutch::Moving,
        }
    } else {
        let w = TAU * 0.4;
        let x = tau - switch_end;
        Motion {
            phi,
            theta: 0.6 * (w * x).sin() * if k % 2 == 0 { -1.0 } else { 1.0 },
            phi_rate,
            theta_rate: 0.6 * w * (w * x).cos() * if k % 2 == 0 { -1.0 } else { 1.0 },
            mode: Mode::Bending,
            clutch: Clutch::Engaged,
        }
    }
}

fn quat(r: &nalgebra::Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    [q.coords.x, q.coords.y, q.coords.z, q.coords.w]
}

struct Pubs {
    states: Vec<Publisher<ModuleState>>,
    commands: Vec<Publisher<ModuleCommand>>,
    kinematics: Publisher<ArmKinematics>,
    dynamics: Publisher<DynamicsOutput>,
    events: Publisher<Event>,
    world: Option<Publisher<WorldState>>,
}

#[derive(Default)]
struct Sent {
    states: BTreeMap<usize, Vec<[f64; 4]>>,
    commands: BTreeMap<usize, u64>,
    kinematics: u64,
    dynamics: u64,
    events: Vec<String>,
    mode_changes: BTreeMap<usize, Vec<String>>,
    world: u64,
    world_last: Vec<(String, [f64; 3])>,
    contact_samples: u64,
}

fn run(args: Args) -> anyhow::Result<()> {
    let spec = pbt_model::load(&args.config)
        .with_context(|| format!("reading the arm config {}", args.config.display()))?;
    let ns = args.namespace.resolve(Some(&spec.name))?;
    let n = spec.n_units();
    anyhow::ensure!((1..=MAX_UNITS).contains(&n), "the arm has {n} units");
    anyhow::ensure!(
        args.rate > 0.0 && args.rate <= 20_000.0,
        "--rate {} Hz",
        args.rate
    );
    let node = Node::new(&ns, &args.name)?;
    let mut pubs = Pubs {
        states: (1..=n)
            .map(|k| node.publisher(&ns.module_state(k)?).map_err(Into::into))
            .collect::<anyhow::Result<_>>()?,
        commands: (1..=n)
            .map(|k| node.publisher(&ns.module_command(k)?).map_err(Into::into))
            .collect::<anyhow::Result<_>>()?,
        kinematics: node.publisher(&ns.kinematics())?,
        dynamics: node.publisher(&ns.dynamics())?,
        events: node.publisher(&ns.events())?,
        world: if args.world {
            Some(node.publisher(&ns.world_state())?)
        } else {
            None
        },
    };
    let movables: Vec<(String, [f64; 3], f64)> = match (&spec.scene, args.world) {
        (Some(name), true) => pbt_scene::resolve(name)?
            .objects
            .iter()
            .filter(|o| o.is_movable())
            .map(|o| {
                let b = o.shape.bounding_box();
                let c = (b.lo + b.hi) * 0.5;
                (o.name.clone(), [c.x, c.y, c.z], (b.hi.z - b.lo.z) / 2.0)
            })
            .collect(),
        _ => Vec::new(),
    };
    // Samples sent before a subscriber exists are lost (history 1): wait for the logger.
    let until = Instant::now() + Duration::from_secs_f64(args.wait_subscribers.max(0.0));
    while pubs.states.iter().any(|p| p.subscribers() == 0) {
        anyhow::ensure!(
            Instant::now() < until,
            "no subscriber on {} after {} s: start pbt-logger first",
            pubs.states[0].name(),
            args.wait_subscribers
        );
        if !node.wait(Duration::from_millis(10)) {
            return Ok(());
        }
    }
    let arm = Arm::new(&spec);
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let total_cycles = (args.seconds * args.rate).round().max(1.0) as u64;
    let mut sent = Sent::default();
    let mut last_mode: Vec<Option<Mode>> = vec![None; n];
    let mut t0: Option<u64> = None;
    let mut count = 0u64;
    let states_only = args.states_only;
    if !states_only {
        send_event(
            &mut pubs,
            &mut sent,
            EventKind::Info,
            0,
            "replay started",
            0,
        )?;
    }
    let summary = node.run_cycle(&CycleOptions::new(period), |cycle| {
        let stamp = cycle.scheduled_ns;
        let t0 = *t0.get_or_insert(stamp);
        let tau = (stamp - t0) as f64 * 1e-9;
        let mut q = vec![0.0; spec.host_dof()];
        let mut modes = Vec::with_capacity(n);
        for k in 1..=n {
            let m = motion(k, tau, args.seconds);
            let state = module_state(&spec, k, &m, count, total_cycles);
            pubs.states[k - 1].publish_stamped(&state, stamp)?;
            let seq = pubs.states[k - 1].sequence();
            sent.states
                .entry(k)
                .or_default()
                .push([seq as f64, stamp as f64, m.phi, m.theta]);
            if last_mode[k - 1] != Some(m.mode) {
                sent.mode_changes
                    .entry(k)
                    .or_default()
                    .push(m.mode.letter().to_string());
                if last_mode[k - 1].is_some() && !states_only {
                    send_event(
                        &mut pubs,
                        &mut sent,
                        EventKind::ModeSwitchDone,
                        k as u16,
                        "clutch engaged",
                        0,
                    )?;
                }
                last_mode[k - 1] = Some(m.mode);
            }
            if !states_only {
                let ahead = 0.002;
                let a = motion(k, tau + ahead, args.seconds);
                let cmd = ModuleCommand {
                    module: k as u16,
                    control: Control::Position as u8,
                    phi_rad: a.phi,
                    theta_rad: a.theta,
                    phi_rate_rad_s: a.phi_rate,
                    theta_rate_rad_s: a.theta_rate,
                    phi_torque_ff_nm: 0.5 * a.phi_rate,
                    theta_torque_ff_nm: -2.0 * a.theta.sin(),
                    ..Default::default()
                };
                pubs.commands[k - 1].publish_stamped(&cmd, stamp)?;
                *sent.commands.entry(k).or_default() += 1;
            }
            q.push(m.phi);
            q.push(m.theta);
            modes.push(m.mode);
        }
        if !states_only {
            let modes = ModeString::new(modes).map_err(|e| e.to_string())?;
            let kin = kinematics(&arm, &q, &modes);
            pubs.kinematics.publish_stamped(&kin, stamp)?;
            sent.kinematics += 1;
            let dynm = dynamics(&spec, &q, &modes);
            pubs.dynamics.publish_stamped(&dynm, stamp)?;
            sent.dynamics += 1;
            if count == total_cycles * 7 / 10 {
                send_event(
                    &mut pubs,
                    &mut sent,
                    EventKind::Fault,
                    1,
                    "motor 2 over temperature",
                    fault::OVER_TEMPERATURE,
                )?;
            }
        }
        if let (Some(p), true) = (&pubs.world, count % 10 == 0) {
            let w = world_state(
                &q,
                modes_bits(&spec, tau, args.seconds),
                tau / args.seconds,
                &movables,
            );
            p.publish_stamped(&w, stamp)?;
            sent.world += 1;
            sent.world_last = w
                .objects()
                .iter()
                .map(|o| (o.name.as_str().to_string(), o.offset_m))
                .collect();
            if w.n_contacts > 0 {
                sent.contact_samples += 1;
            }
        }
        count += 1;
        Ok::<_, Box<dyn std::error::Error + Send + Sync>>(if count >= total_cycles {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    if !states_only {
        send_event(
            &mut pubs,
            &mut sent,
            EventKind::Info,
            0,
            "replay finished",
            0,
        )?;
    }
    node.wait(Duration::from_millis(args.linger_ms));
    let first = sent
        .states
        .values()
        .next()
        .and_then(|v| v.first())
        .map(|s| s[1] as u64);
    let last = sent
        .states
        .values()
        .next()
        .and_then(|v| v.last())
        .map(|s| s[1] as u64);
    println!(
        "pbt-logger-replay: {count} cycles of {n} module(s) at {} Hz, {} missed cycles, stamps {}…{} ns",
        args.rate,
        summary.stats.missed_cycles,
        first.unwrap_or(0),
        last.unwrap_or(0)
    );
    if let Some(path) = &args.published {
        let v = json!({
            "modules": n,
            "period_ns": (1e9 / args.rate).round() as u64,
            "cycles": count,
            "missed_cycles": summary.stats.missed_cycles,
            "states": sent.states.iter().map(|(k, v)| (k.to_string(), json!(v.iter().map(|s| json!([s[0] as u64, s[1] as u64, s[2], s[3]])).collect::<Vec<_>>()))).collect::<serde_json::Map<_, _>>(),
            "commands": sent.commands.iter().map(|(k, c)| (k.to_string(), json!(c))).collect::<serde_json::Map<_, _>>(),
            "mode_changes": sent.mode_changes.iter().map(|(k, c)| (k.to_string(), json!(c))).collect::<serde_json::Map<_, _>>(),
            "kinematics": sent.kinematics,
            "dynamics": sent.dynamics,
            "events": sent.events,
            "node_name": args.name,
            "states_only": states_only,
            "radii": spec.units.iter().map(|u| u.radius).collect::<Vec<_>>(),
            "world": sent.world,
            "world_last": sent.world_last.iter().map(|(n, o)| (n.clone(), json!(o))).collect::<serde_json::Map<_, _>>(),
            "contact_samples": sent.contact_samples,
        });
        std::fs::write(path, v.to_string())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn send_event(
    pubs: &mut Pubs,
    sent: &mut Sent,
    kind: EventKind,
    module: u16,
    text: &str,
    code: u32,
) -> Result<(), pbt_ipc::SendError> {
    let mut e = Event::new(kind, "replay", text);
    e.module = module;
    e.code = code;
    pubs.events.publish(&e)?;
    sent.events.push(format!("{} {module} {text}", kind.name()));
    Ok(())
}

/// The modes of every module at `tau` (as [`motion`] has them), as mode bits.
fn modes_bits(spec: &ArmSpec, tau: f64, total: f64) -> u8 {
    let modes: Vec<Mode> = (1..=spec.n_units())
        .map(|k| motion(k, tau, total).mode)
        .collect();
    ModeString::new(modes).map_or(0, |m| m.to_bits())
}

/// A world state at fraction `s` of the run: the objects carried `s · (0.1, −0.2, 0.05)` m
/// (held from 20 % to 80 %), one contact from 50 % to 60 %.
fn world_state(q: &[f64], modes: u8, s: f64, movables: &[(String, [f64; 3], f64)]) -> WorldState {
    let mut w = WorldState {
        n_joints: q.len().min(MAX_JOINTS) as u8,
        modes,
        n_objects: movables.len().min(MAX_OBJECTS) as u8,
        ..WorldState::default()
    };
    for (o, v) in w.q.iter_mut().zip(q) {
        *o = *v;
    }
    for (o, (name, c, half)) in w.objects.iter_mut().zip(movables) {
        let d = [0.1 * s, -0.2 * s, 0.05 * s];
        *o = ObjectPose {
            center_m: [c[0] + d[0], c[1] + d[1], c[2] + d[2]],
            offset_m: d,
            half_height_m: *half,
            held: u8::from((0.2..0.8).contains(&s)),
            name: FixedStr::new(name),
            ..ObjectPose::default()
        };
    }
    if (0.5..0.6).contains(&s) {
        w.n_contacts = 1;
        w.contacts[0] = ContactReport {
            depth_m: 0.002,
            point_m: [0.26, 0.0, 0.3],
            pair: FixedStr::new("unit 2 upper link ↔ screen"),
        };
    }
    w
}

fn module_state(spec: &ArmSpec, k: usize, m: &Motion, count: u64, total: u64) -> ModuleState {
    let u = &spec.units[k - 1];
    let n_motors = (1 + u.motors.linear.len() + u.motors.bending.len()).min(MAX_MOTORS);
    let mut motors = [MotorState::default(); MAX_MOTORS];
    for (j, mo) in motors.iter_mut().enumerate().take(n_motors) {
        let rate = if j == 0 { m.phi_rate } else { m.theta_rate };
        mo.position_rad = if j == 0 {
            m.phi
        } else {
            u.transmission().theta_ratio(Mode::Prismatic) * m.theta
        };
        mo.velocity_rad_s = rate;
        mo.current_a = (0.8 * rate + 0.05 * j as f64) as f32;
        // Temperatures rise by 0.1 °C steps (an on-change series).
        mo.temperature_c = 30.0 + 0.1 * ((count / 500) as f32 + j as f32);
    }
    let mut s = ModuleState {
        module: k as u16,
        n_motors: n_motors as u8,
        mode: if m.mode == Mode::Bending {
            MODE_BENDING
        } else {
            MODE_PRISMATIC
        },
        clutch: m.clutch as u8,
        phi_rad: m.phi,
        theta_rad: m.theta,
        phi_rate_rad_s: m.phi_rate,
        theta_rate_rad_s: m.theta_rate,
        motors,
        ..Default::default()
    };
    // Module 1 reports an over-temperature fault from 60 % to 70 % of the run.
    if k == 1 && (total * 6 / 10..total * 7 / 10).contains(&count) {
        s.fault_flags = fault::OVER_TEMPERATURE;
        s.motors[1].fault_flags = fault::OVER_TEMPERATURE;
        s.fault_text = "motor 2 over temperature".into();
    }
    s
}

fn kinematics(arm: &Arm, q: &[f64], modes: &ModeString) -> ArmKinematics {
    let mut k = ArmKinematics {
        n_units: modes.len() as u8,
        n_joints: q.len().min(MAX_JOINTS) as u8,
        modes: modes.to_bits(),
        ..Default::default()
    };
    k.q[..q.len().min(MAX_JOINTS)].copy_from_slice(&q[..q.len().min(MAX_JOINTS)]);
    let (Ok(frames), Ok(w)) = (arm.frames(q, modes), arm.manipulability(q, modes)) else {
        return k;
    };
    for f in &frames {
        let slot = match f.name {
            FrameName::UnitBase => UnitFrame::UnitBase,
            FrameName::MotorTop => UnitFrame::MotorTop,
            FrameName::Mid => UnitFrame::Mid,
            FrameName::UnitEnd => UnitFrame::UnitEnd,
            FrameName::EndEffector => {
                k.ee = Pose {
                    position_m: [f.pose.p.x, f.pose.p.y, f.pose.p.z],
                    orientation_xyzw: quat(&f.pose.r),
                };
                continue;
            }
            _ => continue,
        };
        if f.unit >= 1 {
            let i = frame_index(f.unit - 1, slot);
            if i < MAX_FRAMES {
                k.frames[i] = Pose {
                    position_m: [f.pose.p.x, f.pose.p.y, f.pose.p.z],
                    orientation_xyzw: quat(&f.pose.r),
                };
            }
        }
    }
    k.manipulability = w;
    k.valid = 1;
    k
}

/// Smooth made-up torques (the logger only records them; this is not dynamics).
fn dynamics(spec: &ArmSpec, q: &[f64], modes: &ModeString) -> DynamicsOutput {
    let host = spec.host_dof();
    let mut d = DynamicsOutput {
        n_units: modes.len() as u8,
        n_joints: q.len().min(MAX_JOINTS) as u8,
        modes: modes.to_bits(),
        ..Default::default()
    };
    let mut min_margin = 1.0f64;
    for (i, u) in spec.units.iter().enumerate().take(MAX_UNITS) {
        let (phi, theta) = (q[host + 2 * i], q[host + 2 * i + 1]);
        let tau_phi = 0.4 * phi;
        let tau_theta = -3.0 * theta.sin() - 1.0;
        d.joint_torque_nm[host + 2 * i] = tau_phi;
        d.joint_torque_nm[host + 2 * i + 1] = tau_theta;
        let lin = u.motors.linear.len();
        let ben = u.motors.bending.len();
        let mut torques = vec![tau_phi];
        for _ in &u.motors.linear {
            torques.push(if modes.get(i) == Some(Mode::Prismatic) {
                u.transmission()
                    .motor_torque(Mode::Prismatic, tau_theta, lin)
            } else {
                0.0
            });
        }
        for _ in &u.motors.bending {
            torques.push(if modes.get(i) == Some(Mode::Bending) {
                u.transmission().motor_torque(Mode::Bending, tau_theta, ben)
            } else {
                0.0
            });
        }
        let refs = std::iter::once(&u.motors.base)
            .chain(&u.motors.linear)
            .chain(&u.motors.bending);
        for (j, (tau, r)) in torques.iter().zip(refs).enumerate().take(MAX_MOTORS) {
            d.motor_torque_nm[i][j] = *tau;
            let peak = spec
                .motor_spec(&r.model)
                .map_or(f64::INFINITY, |m| m.peak_torque_nm);
            let margin = 1.0 - tau.abs() / peak;
            d.motor_margin[i][j] = margin;
            min_margin = min_margin.min(margin);
        }
    }
    d.min_margin = min_margin;
    d
}

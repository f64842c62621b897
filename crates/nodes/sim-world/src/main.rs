//! `pbt-sim-world`: one simulated world for the whole arm. Every module coupled on one
//! rigid-body model in the modes its clutches give, the host arm's joints, each motor's model
//! and the clutches (`pbt-world`), stepped at a fixed rate. Each module's sim plugin sends its
//! motors' setpoints and reads the world's measurement of them over `pbt-world-link` (the
//! socket `<arm root>/world.sock`); `world/state` carries the true joint state and the contacts.
//!
//! Started by `pbt launch` before the driver hosts whenever every module uses the sim plugin.
//! A restarted world starts from the modules' last published states, so the arm does not jump.

use anyhow::{Context, Result};
use clap::Parser;
use pbt_ipc::{ArmArgs, CycleOptions, Flow};
use pbt_model::{fault, ArmSpec};
use pbt_msgs::{
    ContactReport, Event, EventKind, FixedStr, ObjectPose, WorldState, MAX_CONTACTS, MAX_JOINTS,
    MAX_OBJECTS, SEVERITY_CRITICAL,
};
use pbt_world::{ClutchState, ModuleReading, Settings, Touched, World, WorldOptions};
use pbt_world_link::{State, WorldServer};
use std::time::{Duration, Instant};

/// Missed slots a step makes up at most.
const MAX_CATCH_UP: u64 = 50;

#[derive(Parser)]
#[command(about = "One simulated world for the whole arm, served to the sim plugins")]
struct Args {
    #[command(flatten)]
    node: ArmArgs,
    /// Steps per second (each step advances the world by 1/rate of simulated time).
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Check contacts against this scene (a reference name or a file). By default the arm
    /// config's `scene`; without one, self-contacts only.
    #[arg(long)]
    scene: Option<String>,
    /// Stop after this many steps (tests, benchmarks).
    #[arg(long)]
    max_steps: Option<u64>,
    /// Run the stepping loop under SCHED_FIFO at this priority (1–99; 0 = do not ask), so that
    /// the physics keeps its 1 kHz beside ordinary processes. `pbt launch` asks for 5 below the
    /// drivers' `[launch] rt_priority`.
    #[arg(long, default_value_t = 0)]
    rt_priority: i32,
    /// With `--lockstep`: the node names of every process in the loop (driver-1, …,
    /// kinematics, dynamics, planner, the launcher's task runner); the world steps only once
    /// each has had its turn, and starts only once all have joined.
    #[arg(long, value_delimiter = ',', requires = "lockstep")]
    participants: Vec<String>,
    /// Simulate the masses of this config instead (`[launch] world_truth`): the same arm with
    /// other masses, payload, identified parameters or sim settings, so that what the other
    /// processes model differs from what the world does (identification, robustness tests).
    #[arg(long)]
    truth: Option<std::path::PathBuf>,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-sim-world: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

/// Each module's sim settings: its driver's own table when the driver is `sim`.
fn module_settings(spec: &ArmSpec) -> Result<Vec<Settings>> {
    spec.units
        .iter()
        .enumerate()
        .map(|(i, u)| {
            if u.driver.plugin != "sim" {
                return Ok(Settings::default());
            }
            let table = u.driver.config.clone();
            table
                .try_into()
                .with_context(|| format!("module {}: driver.config of the sim plugin", i + 1))
        })
        .collect()
}

/// Starts from the modules' last published states when there are any (a restart).
fn resume(node: &pbt_ipc::Node, ns: &pbt_msgs::Namespace, spec: &mut ArmSpec) -> Result<usize> {
    let subs = pbt_ipc::arm::module_state_subscribers(node, ns, spec.n_units())?;
    let deadline = Instant::now() + Duration::from_millis(100);
    let mut found = 0;
    let mut modes = spec.modes.modes().to_vec();
    for (i, s) in subs.iter().enumerate() {
        let state = loop {
            if let Some(v) = s.latest_value()? {
                break Some(v);
            }
            if Instant::now() >= deadline {
                break None;
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        if let Some(v) = state.filter(|v| v.phi_rad.is_finite() && v.theta_rad.is_finite()) {
            let (p, t) = (spec.phi_index(i), spec.theta_index(i));
            spec.q0[p] = v.phi_rad;
            spec.q0[t] = v.theta_rad;
            if let Some(m) = v.mode() {
                modes[i] = m;
            }
            found += 1;
        }
    }
    spec.modes = pbt_model::ModeString::new(modes)?;
    if let Some(h) = pbt_ipc::arm::host_state_subscriber(node, ns, spec)? {
        let deadline = Instant::now() + Duration::from_millis(100);
        while Instant::now() < deadline {
            if let Some(v) = h
                .latest_value()?
                .filter(|v| v.q().iter().all(|q| q.is_finite()))
            {
                for (o, q) in spec.q0.iter_mut().zip(v.q()) {
                    *o = *q;
                }
                found += 1;
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    Ok(found)
}

fn run(args: Args) -> Result<()> {
    let (mut spec, ns) = args.node.load()?;
    if let Some(path) = &args.truth {
        let truth = pbt_model::load(path)?;
        spec = spec
            .with_masses_of(&truth)
            .map_err(|e| anyhow::anyhow!("--truth {}: {e}", path.display()))?;
    }
    anyhow::ensure!(
        args.rate.is_finite() && (10.0..=100_000.0).contains(&args.rate),
        "--rate must be 10 to 100000 steps per second, got {}",
        args.rate
    );
    let node = pbt_ipc::Node::new(&ns, "world")?;
    let n = spec.n_units();
    spec.q0.resize(spec.dof(), 0.0);
    let resumed = resume(&node, &ns, &mut spec)?;
    let settings = module_settings(&spec)?;
    let first = settings.first().cloned().unwrap_or_default();
    let options = WorldOptions {
        substeps_per_ms: first.substeps,
        seed: first.seed,
        contact: first
            .contact
            .response()
            .context("module 1: driver.config of the sim plugin")?,
        ..WorldOptions::default()
    };
    let scene = match args.scene.as_ref().or(spec.scene.as_ref()) {
        Some(name) => pbt_scene::resolve(name).with_context(|| format!("scene {name}"))?,
        None => pbt_scene::reference("free")?,
    };
    let mut world = World::new(&spec, &settings, options)?.with_scene(&scene)?;
    let host_dof = spec.host_dof();
    let names: Vec<String> = scene
        .objects
        .iter()
        .filter(|o| !o.is_movable())
        .map(|o| o.name.clone())
        .collect();
    let socket = pbt_world_link::socket_path(&pbt_ipc::arm_root(&ns));
    let mut link = WorldServer::bind(&socket, n)?;
    let whole = node.publisher(&ns.world_state())?;
    let gripper_in = node.subscriber(&ns.gripper_command())?;
    let gripper_out = node.publisher(&ns.gripper_state())?;
    let mut last_object: Option<usize> = None;
    let events = node.publisher(&ns.events())?;
    pbt_ipc::say!(
        "pbt-sim-world: {n} module(s){} at {} Hz, contacts against `{}` ({} obstacle(s), {} movable; response {:?}){}",
        if spec.host.is_some() {
            " on a host arm"
        } else {
            ""
        },
        args.rate,
        scene.name,
        names.len(),
        scene.objects.len() - names.len(),
        first.contact.response,
        if resumed > 0 {
            format!(", resumed from {resumed} measured state(s)")
        } else {
            String::new()
        }
    );
    if args.rt_priority > 0 {
        match pbt_ipc::realtime::try_fifo(args.rt_priority) {
            Ok(()) => pbt_ipc::say!(
                "pbt-sim-world: stepping under SCHED_FIFO priority {}",
                args.rt_priority
            ),
            Err(e) => pbt_ipc::say!("pbt-sim-world: SCHED_FIFO refused ({e}); stepping without"),
        }
    }
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let mut opts = CycleOptions::new(period);
    opts.max_cycles = args.max_steps;
    // Half a period after the drivers' grid (they tick at phase 0): the world's step and the
    // drivers' cycles do not compete for the cores at one instant.
    opts.phase = Some(period / 2);
    let mut reading = ModuleReading::default();
    let mut at_rest: Vec<State> = Vec::new();
    let mut state = State {
        module: 0,
        step: 0,
        sim_time_ns: 0,
        clutch: ClutchState::Released,
        stopped: false,
        fault_flags: 0,
        motors: Vec::new(),
        fault_text: String::new(),
    };
    let mut refused: Option<String> = None;
    let mut last_index: Option<u64> = None;
    let mut step: u64 = 0;
    let mut was_touching = false;
    let lockstep = args.node.lockstep;
    let period_ns = period.as_nanos() as u64;
    let mut step_world = |slots: u64| -> Result<()> {
        link.poll(|c| {
            let k = usize::from(c.module);
            let done = if k == 0 {
                world.command_host(&c.setpoints)
            } else {
                world.command_module(k, &c.setpoints, c.clutch)
            };
            if let Err(e) = done {
                refused.get_or_insert(e.to_string());
            }
        })?;
        if let Some(why) = refused.take() {
            pbt_ipc::say!("pbt-sim-world: refused a command: {why}");
        }
        if let Some(g) = gripper_in.latest_value()? {
            if let Err(e) = world.command_gripper(g.width_m) {
                pbt_ipc::say!("pbt-sim-world: refused a gripper command: {e}");
            }
        }
        if slots > 0 {
            world.step(slots as f64 * period.as_secs_f64())?;
            step += 1;
        }
        let now = pbt_msgs::monotonic_ns();
        let sim_ns = (world.time_s() * 1e9) as u64;
        let stopped = world.stopped();
        // Unstepped (a lockstep run waiting for its participants): the first reading again,
        // so that the noise generator is drawn from the same number of times in every run.
        let again = slots == 0 && !at_rest.is_empty();
        if again {
            for s in &at_rest {
                link.send_state(s)?;
            }
        } else {
            for k in 1..=n {
                world.read_module(k, &mut reading)?;
                state.module = k as u16;
                state.step = step;
                state.sim_time_ns = sim_ns;
                state.clutch = reading.clutch.unwrap_or(ClutchState::Released);
                state.stopped = stopped;
                state.fault_flags = reading.fault_flags | if stopped { fault::CONTACT } else { 0 };
                std::mem::swap(&mut state.motors, &mut reading.motors);
                std::mem::swap(&mut state.fault_text, &mut reading.fault_text);
                link.send_state(&state)?;
                if slots == 0 {
                    at_rest.push(state.clone());
                }
            }
            if host_dof > 0 {
                world.read_host(&mut state.motors);
                state.module = 0;
                state.clutch = ClutchState::Released;
                state.fault_flags = if stopped { fault::CONTACT } else { 0 };
                state.fault_text.clear();
                link.send_state(&state)?;
                if slots == 0 {
                    at_rest.push(state.clone());
                }
            }
        }
        let describe = |c: &pbt_world::WorldContact| match c.other {
            Touched::Object(o) => {
                format!("{} ↔ {}", c.piece, names.get(o).map_or("?", String::as_str))
            }
            Touched::Piece(p) => format!("{} ↔ {p}", c.piece),
        };
        if again {
            // Nothing changed: the topics keep their last sample (a lockstep recorder would
            // otherwise take a thousand copies a second of the wait).
            return Ok(());
        }
        let contacts = world.contacts();
        whole.publish_with(|w| {
            *w = WorldState {
                step,
                sim_time_ns: sim_ns,
                n_joints: world.q().len().min(MAX_JOINTS) as u8,
                modes: world.modes().to_bits(),
                n_units: n as u8,
                n_contacts: contacts.len().min(MAX_CONTACTS) as u8,
                stopped: u8::from(stopped),
                lockstep: u8::from(lockstep),
                ..WorldState::default()
            };
            for (o, q) in w.q.iter_mut().zip(world.q()) {
                *o = *q;
            }
            for (o, v) in w.qd.iter_mut().zip(world.qd()) {
                *o = *v;
            }
            for (o, c) in w.contacts.iter_mut().zip(contacts) {
                *o = ContactReport {
                    depth_m: c.depth,
                    point_m: [c.point.x, c.point.y, c.point.z],
                    pair: FixedStr::new(&describe(c)),
                };
            }
            let held = world.gripper().and_then(|g| g.held);
            for (i, (o, m)) in w.objects.iter_mut().zip(world.movables()).enumerate() {
                let c = m.center();
                *o = ObjectPose {
                    center_m: [c.x, c.y, c.z],
                    offset_m: [m.offset.x, m.offset.y, m.offset.z],
                    half_height_m: m.half_height(),
                    held: u8::from(held == Some(i)),
                    name: FixedStr::new(&m.name),
                    ..ObjectPose::default()
                };
            }
            w.n_objects = world.movables().len().min(MAX_OBJECTS) as u8;
            w.header.stamp_ns = now;
        })?;
        if let Some(g) = world.gripper() {
            let g = *g;
            if g.held.is_some() {
                last_object = g.held;
            }
            let object = last_object.map(|i| &world.movables()[i]);
            gripper_out.publish_with(|s| {
                *s = pbt_msgs::GripperState {
                    width_m: g.width_m,
                    target_m: g.target_m,
                    force_n: g.force_n,
                    held_mass_kg: g.held.map_or(0.0, |i| world.movables()[i].mass_kg),
                    holding: u8::from(g.held.is_some()),
                    ..pbt_msgs::GripperState::default()
                };
                if let Some(o) = object {
                    let c = o.center();
                    s.object_position_m = [c.x, c.y, c.z];
                    s.object = FixedStr::new(&o.name);
                }
                s.header.stamp_ns = now;
            })?;
        }
        let touching = !contacts.is_empty();
        if touching && !was_touching {
            let c = contacts[0];
            let text = format!("contact: {}, {:.1} mm", describe(&c), c.depth * 1e3);
            pbt_ipc::say!(
                "pbt-sim-world: {text}{}",
                if stopped { "; the arm stops" } else { "" }
            );
            events.publish(&Event {
                kind: EventKind::Fault as u16,
                severity: SEVERITY_CRITICAL,
                code: fault::CONTACT,
                value: (c.depth * 1e6) as i64,
                source: FixedStr::new("world"),
                text: FixedStr::new(&text),
                ..Event::default()
            })?;
        }
        was_touching = touching;
        Ok(())
    };
    if lockstep {
        return run_lockstep(&node, &args.participants, period_ns, &mut step_world);
    }
    node.run_cycle(&opts, |cycle| -> Result<Flow> {
        // Missed slots are simulated, up to 50 ms at once: after a longer stall the world
        // goes on from where it was rather than leaping ahead on old setpoints.
        let slots = last_index.map_or(1, |l| cycle.index.saturating_sub(l).clamp(1, MAX_CATCH_UP));
        last_index = Some(cycle.index);
        step_world(slots)?;
        Ok(Flow::Continue)
    })?;
    Ok(())
}

/// The world as the clock of a lockstep run: waits until every participant has joined
/// (answering the plugins meanwhile), then per tick steps once and runs the tick's turns.
fn run_lockstep(
    node: &pbt_ipc::Node,
    participants: &[String],
    period_ns: u64,
    step_world: &mut dyn FnMut(u64) -> Result<()>,
) -> Result<()> {
    use pbt_ipc::lockstep::{Coordinator, Stages, EPOCH_NS};
    anyhow::ensure!(
        !participants.is_empty(),
        "--lockstep needs --participants (the node names of the processes in the loop)"
    );
    let mut coordinator = Coordinator::new(node, participants)?;
    let mut hb = node.heartbeat_sender()?;
    let mut stats = pbt_ipc::CycleStats::new(Duration::from_nanos(period_ns));
    let mut next_hb = Instant::now();
    let mut beat = |hb: &mut pbt_ipc::HeartbeatSender, stats: &pbt_ipc::CycleStats| -> Result<()> {
        if Instant::now() >= next_hb {
            hb.send(pbt_msgs::NodeRunState::Running, stats)?;
            next_hb = Instant::now() + Duration::from_millis(100);
        }
        Ok(())
    };
    let mut notice = |text: String| pbt_ipc::say!("pbt-sim-world: lockstep: {text}");
    pbt_model::clock::set_lockstep_ns(EPOCH_NS);
    let waiting_since = Instant::now();
    let mut told = Instant::now();
    loop {
        coordinator.poll(&mut notice)?;
        let missing = coordinator.missing();
        if missing.is_empty() {
            break;
        }
        if !node.wait(Duration::ZERO) {
            return Ok(());
        }
        if told.elapsed() >= Duration::from_secs(5) {
            notice(format!(
                "waited {:.0} s for {} to join",
                waiting_since.elapsed().as_secs_f64(),
                missing.join(", ")
            ));
            told = Instant::now();
        }
        // Not stepping: the plugins' hellos are answered with the state at rest.
        step_world(0)?;
        beat(&mut hb, &stats)?;
        coordinator.wait(Duration::from_millis(1))?;
    }
    pbt_ipc::say!(
        "pbt-sim-world: lockstep: {} participant(s) joined in {} ms; stepping",
        participants.len(),
        waiting_since.elapsed().as_millis()
    );
    let mut tick: u64 = 0;
    loop {
        coordinator.poll(&mut notice)?;
        if coordinator.holding() {
            // A participant left (its task ended, or it stopped): no step until it is back.
            if !node.wait(Duration::ZERO) {
                break;
            }
            beat(&mut hb, &stats)?;
            coordinator.wait(Duration::from_millis(10))?;
            continue;
        }
        let started = Instant::now();
        tick += 1;
        let now = EPOCH_NS + tick * period_ns;
        pbt_model::clock::set_lockstep_ns(now);
        step_world(1)?;
        let mut idle = || -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
            beat(&mut hb, &stats).map_err(|e| e.into())
        };
        match coordinator
            .run_stages(node, tick, now, &mut idle, &mut notice)
            .map_err(|e| anyhow::anyhow!(e))?
        {
            Stages::Done => {}
            Stages::Shutdown => break,
        }
        stats.record(now, 0, started.elapsed().as_nanos() as u64);
        beat(&mut hb, &stats)?;
    }
    let _ = hb.send(pbt_msgs::NodeRunState::Stopping, &stats);
    pbt_ipc::say!("pbt-sim-world: lockstep: stopped after {tick} ticks");
    Ok(())
}

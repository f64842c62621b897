//! `pbt-planner-node`: answers planning requests (request-response on `pbt/<arm>/planner`) with
//! trajectories from `pbt-planning`, and executes trajectories published on
//! `pbt/<arm>/trajectory`: streams position setpoints to every module at the loop rate, waits at
//! clutch segments until the modules report the new mode, pauses while a module is silent, and
//! reports progress as events.

use anyhow::{Context, Result};
use clap::Parser;
use nalgebra::Vector3;
use pbt_ipc::arm::{module_state_subscribers, ArmState};
use pbt_ipc::ArmArgs;
use pbt_ipc::{CycleOptions, Flow};
use pbt_kinematics::Arm;
use pbt_model::{Mode, ModeString};
use pbt_msgs::{
    Control, Event, EventKind, ModuleCommand, PlannerReply, PlannerRequest, ReplyStatus,
    RequestKind, TrajectorySegment, CODE_TRAJECTORY_DONE, CODE_TRAJECTORY_FAILED,
    CODE_TRAJECTORY_STARTED, MAX_JOINTS, MAX_SEGMENTS, MODE_REQUEST_BENDING, MODE_REQUEST_KEEP,
    MODE_REQUEST_PRISMATIC,
};
use pbt_planning::{Goal, JointQuintics, PlanError, Planner, State};
use std::collections::BTreeMap;
use std::time::Duration;

#[derive(Parser)]
#[command(about = "Plans and executes trajectories for a PBT arm")]
struct Args {
    #[command(flatten)]
    node: ArmArgs,
    /// Executor rate [Hz].
    #[arg(long, default_value_t = 1000)]
    rate_hz: u32,
    /// How long a clutch may take before the trajectory is aborted [s].
    #[arg(long, default_value_t = 3.0)]
    clutch_timeout_s: f64,
    /// Module (or host driver) silence after which execution pauses [ms].
    #[arg(long, default_value_t = 50)]
    stale_ms: u64,
    /// A trajectory is done only when every measured joint is this close to its end [rad].
    #[arg(long, default_value_t = 0.02)]
    goal_tolerance_rad: f64,
    /// Time the arm has after a trajectory's end to come within the tolerance [s]; also how
    /// long the clock may nearly stand for lag before the trajectory fails.
    #[arg(long, default_value_t = 3.0)]
    settle_timeout_s: f64,
    /// Most a measured joint may trail its setpoint [rad]: beyond half of it the trajectory's
    /// clock slows, at it the clock stops, so that a starved driver or a slow joint delays the
    /// motion instead of letting the arm cut across the planned path.
    #[arg(long, default_value_t = 0.03)]
    max_lag_rad: f64,
    /// Plan around this scene (a reference name or a scene file). By default the arm config's
    /// `scene`; none: free space.
    #[arg(long)]
    scene: Option<String>,
    /// Give up on a plan among obstacles after this long [ms].
    #[arg(long, default_value_t = 2000)]
    plan_budget_ms: u64,
}

/// Fault bits under which a module holds by itself (e-stop, latched feedback or driver
/// faults): the executor pauses the trajectory's clock meanwhile.
const HOLDING: u32 = pbt_msgs::fault::ESTOP
    | pbt_msgs::fault::ENCODER
    | pbt_msgs::fault::PAIR_MISMATCH
    | pbt_msgs::fault::DRIVER
    | pbt_msgs::fault::CLUTCH;

/// After a hold, a trajectory whose setpoint is further than this from the measured state
/// resumes from the measured state instead (no step) `[rad]`.
const RESUME_TOLERANCE_RAD: f64 = 0.005;

/// The rest of `seg` after `t_ns`, re-planned to start at rest at `q` (where the arm held) and
/// end as `seg` does; at least as long as what was left, and long enough for `vmax`/`amax`.
fn resume_from(
    seg: &TrajectorySegment,
    t_ns: u64,
    q: &[f64],
    vmax: f64,
    amax: f64,
) -> TrajectorySegment {
    let n = usize::from(seg.n_joints).min(MAX_JOINTS).min(q.len());
    let mut r = *seg;
    let gap = (0..n)
        .map(|j| (seg.q_end[j] - q[j]).abs())
        .fold(0.0, f64::max);
    let left = seg.duration_ns.saturating_sub(t_ns) as f64 * 1e-9;
    let need = pbt_planning::rest_to_rest_duration(gap, vmax, amax);
    r.duration_ns = (left.max(need).max(0.05) * 1e9) as u64;
    r.q_start[..n].copy_from_slice(&q[..n]);
    r.qd_start = [0.0; MAX_JOINTS];
    r.qdd_start = [0.0; MAX_JOINTS];
    r
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            pbt_ipc::say!("pbt-planner-node: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

struct Active {
    id: u64,
    segments: Vec<TrajectorySegment>,
    index: usize,
    /// Time into the current segment [ns]; advances only while the arm can follow.
    t_ns: u64,
    clutch_wait_ns: u64,
    max_error: f64,
    /// Sum of the squared tracking errors and how many cycles they are of (for the RMS).
    sq_error: f64,
    error_cycles: u64,
    /// Time spent at the end waiting for the measured state to reach the goal [ns].
    settle_ns: u64,
    /// How long the clock has run at under a tenth of its speed for lag without a break [ns].
    lag_hold_ns: u64,
    /// How far the clock fell behind the wall clock for lag in all [ns].
    lag_total_ns: u64,
}

/// The joint farthest from its counterpart in `a` and `b`, and how far `[rad]`.
fn largest_gap(a: &[f64], b: &[f64]) -> (usize, f64) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold((0, 0.0), |m, x| if x.1 > m.1 { x } else { m })
}

/// The trajectory clock's speed for a measured lag `err` (the largest joint's distance from its
/// setpoint): the planned speed up to half of `max_lag`, slowing linearly to a stop at
/// `max_lag`, so that the setpoint never leads the arm by more than `max_lag` and one cycle.
fn lag_rate(err: f64, max_lag: f64) -> f64 {
    (2.0 * (max_lag - err) / max_lag.max(1e-9)).clamp(0.0, 1.0)
}

/// The segment's quintics (one evaluation for the executor and the logger).
fn motion(seg: &TrajectorySegment) -> JointQuintics {
    let n = usize::from(seg.n_joints).min(MAX_JOINTS);
    JointQuintics::new(
        [&seg.q_start[..n], &seg.qd_start[..n], &seg.qdd_start[..n]],
        [&seg.q_end[..n], &seg.qd_end[..n], &seg.qdd_end[..n]],
        seg.duration_ns as f64 * 1e-9,
    )
}

fn reply_error(req: &PlannerRequest, status: ReplyStatus, msg: &str) -> PlannerReply {
    PlannerReply {
        request_id: req.request_id,
        status: status as u8,
        message: pbt_msgs::FixedStr::new(msg),
        ..Default::default()
    }
}

fn run(args: Args) -> Result<()> {
    let (spec, ns) = args.node.load()?;
    let node = pbt_ipc::Node::new(&ns, "planner")?;
    if args.node.lockstep {
        node.set_lockstep(pbt_msgs::STAGE_PLANNER);
    }
    let arm = Arm::new(&spec);
    let planner =
        Planner::new(arm.clone()).with_torque_limit(pbt_planning::MotorTorqueLimit::new(&spec)?);
    let scene = match args.scene.as_ref().or(spec.scene.as_ref()) {
        Some(name) => {
            let scene = pbt_scene::resolve(name).with_context(|| format!("scene {name}"))?;
            let options = pbt_collision::ModelOptions::for_scene(&scene);
            let model = pbt_collision::CollisionModel::new(&spec, &scene, options)
                .with_context(|| format!("scene `{}`", scene.name))?;
            pbt_ipc::say!(
                "pbt-planner-node: planning among the {} obstacle(s) of scene `{}`",
                model.obstacles().len(),
                scene.name
            );
            let guesses: Vec<Vec<f64>> = scene.nominals.iter().map(|n| n.q.clone()).collect();
            Some((model, guesses))
        }
        None => None,
    };
    let path_options = pbt_planning::PathOptions {
        time_budget: Duration::from_millis(args.plan_budget_ms),
        ..pbt_planning::PathOptions::default()
    };
    let obstacles = scene
        .as_ref()
        .map(|(m, g)| (m, g.as_slice(), &path_options));
    let n_units = spec.n_units();
    let host = spec.host_dof();
    let states = module_state_subscribers(&node, &ns, n_units)?;
    let host_state = pbt_ipc::arm::host_state_subscriber(&node, &ns, &spec)?;
    let host_command = match spec.host {
        Some(_) => Some(node.publisher(&ns.host_command())?),
        None => None,
    };
    let commands = (1..=n_units)
        .map(|k| Ok(node.publisher(&ns.module_command(k)?)?))
        .collect::<Result<Vec<_>>>()?;
    let server = node.server(&ns.planner())?;
    let trajectories = node.subscriber(&ns.trajectory())?;
    let events = node.publisher(&ns.events())?;
    let mut arm_state = ArmState::new(&spec);
    let mut pending: BTreeMap<u64, Vec<TrajectorySegment>> = BTreeMap::new();
    let mut active: Option<Active> = None;
    let mut hold: Option<(Vec<f64>, ModeString)> = None;
    let mut was_holding = false;
    // Speed and acceleration for a resumed segment: the slowest joint's limit.
    let resume_vmax = spec
        .units
        .iter()
        .map(|u| u.phi_rate_max.min(u.theta_rate_max))
        .fold(f64::INFINITY, f64::min)
        .min(2.0);
    let resume_amax = 2.0 * resume_vmax;
    // Trajectory ids: unique per planner life; in a lockstep run the same in every run.
    let mut next_id = if args.node.lockstep {
        (1 << 20) + 1
    } else {
        (u64::from(std::process::id()) << 20) + 1
    };
    let period = Duration::from_secs_f64(1.0 / f64::from(args.rate_hz.max(1)));
    let period_ns = period.as_nanos() as u64;
    let stale_ns = args.stale_ms * 1_000_000;
    let event = |code: u32, id: u64, text: &str| {
        let mut e = Event::new(
            if code == CODE_TRAJECTORY_FAILED {
                EventKind::Fault
            } else {
                EventKind::Info
            },
            "planner",
            text,
        );
        e.code = code;
        e.value = id as i64;
        let _ = events.publish(&e);
    };
    node.run_cycle(&CycleOptions::new(period), |_cycle| -> Result<Flow> {
        let now = pbt_msgs::monotonic_ns();
        for (k, s) in states.iter().enumerate() {
            if let Some(r) = s.latest()? {
                arm_state.modules[k] = Some(*r.value());
            }
        }
        arm_state.update_host(host_state.as_ref())?;
        let measured = arm_state.joint_state();
        let all_fresh = arm_state
            .modules
            .iter()
            .all(|m| m.is_some_and(|s| now.saturating_sub(s.header.stamp_ns) < stale_ns))
            && (host_state.is_none() || now.saturating_sub(arm_state.host_stamp_ns) < stale_ns);
        // A module holding by itself (e-stop, latched fault) pauses the trajectory: after the
        // reset it goes on from where it paused, next to where the arm held.
        let none_holding = arm_state
            .modules
            .iter()
            .flatten()
            .all(|s| s.fault_flags & HOLDING == 0);
        // Planning requests.
        while let Some(req) = server.try_next()? {
            let r = *req.request();
            let reply = plan(&planner, obstacles, &r, measured.as_ref().map(|js| (js.q.as_slice(), js.modes)), n_units, &mut next_id);
            req.reply(&reply)?;
        }
        // Trajectories to execute.
        while let Some(seg) = trajectories.next()? {
            let seg = *seg.value();
            let list = pending.entry(seg.trajectory_id).or_default();
            list.push(seg);
            if list.len() as u32 >= seg.segment_count {
                let mut segs = pending.remove(&seg.trajectory_id).unwrap_or_default();
                segs.sort_by_key(|s| s.segment_index);
                if let Some(old) = active.take() {
                    event(CODE_TRAJECTORY_FAILED, old.id, &format!("trajectory {} preempted", old.id));
                }
                event(CODE_TRAJECTORY_STARTED, seg.trajectory_id, &format!("trajectory {} started", seg.trajectory_id));
                active = Some(Active { id: seg.trajectory_id, segments: segs, index: 0, t_ns: 0, clutch_wait_ns: 0, max_error: 0.0, sq_error: 0.0, error_cycles: 0, settle_ns: 0, lag_hold_ns: 0, lag_total_ns: 0 });
            }
        }
        let Some(js) = measured else {
            return Ok(Flow::Continue);
        };
        let (q_meas, modes_meas) = (js.q, js.modes);
        if hold.is_none() {
            hold = Some((q_meas.clone(), modes_meas));
        }
        // Where the arm should be now.
        let mut setpoint: Option<(Vec<f64>, Vec<f64>, ModeString)> = None;
        let mut finished = None;
        let released = was_holding && none_holding;
        was_holding = !none_holding;
        if let (true, Some(a)) = (released, active.as_mut()) {
            let seg = a.segments[a.index];
            let (q, _, _) = motion(&seg).eval(a.t_ns as f64 * 1e-9);
            let gap = q.iter().zip(&q_meas).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            let seg_modes = ModeString::from_bits(seg.modes, n_units).unwrap_or(modes_meas);
            if gap > RESUME_TOLERANCE_RAD && seg_modes == modes_meas {
                a.segments[a.index] = resume_from(&seg, a.t_ns, &q_meas, resume_vmax, resume_amax);
                a.t_ns = 0;
                event(
                    pbt_msgs::CODE_TRAJECTORY_STARTED,
                    a.id,
                    &format!(
                        "trajectory {} resumes from the measured state ({:.1} mrad from where it paused)",
                        a.id,
                        gap * 1e3
                    ),
                );
            }
        }
        if let Some(a) = active.as_mut() {
            let seg = a.segments[a.index];
            let seg_modes = ModeString::from_bits(seg.modes, n_units).unwrap_or(modes_meas);
            let (q, qd, _) = motion(&seg).eval(a.t_ns as f64 * 1e-9);
            let (lag_joint, err) = largest_gap(&q, &q_meas);
            a.max_error = a.max_error.max(err);
            a.sq_error += err * err;
            a.error_cycles += 1;
            let switching = seg_modes != modes_meas;
            // The clock's speed (1: the planned timing): the setpoint's velocity is scaled with
            // it, so that a held clock commands a standing setpoint, not one that runs on.
            let mut rate = 1.0;
            if switching {
                a.clutch_wait_ns += period_ns;
                if a.clutch_wait_ns as f64 * 1e-9 > args.clutch_timeout_s {
                    finished = Some(Err(format!(
                        "trajectory {}: modules did not reach modes {seg_modes} within {:.1} s (still {modes_meas})",
                        a.id, args.clutch_timeout_s
                    )));
                }
            } else if all_fresh && none_holding && a.t_ns < seg.duration_ns {
                rate = lag_rate(err, args.max_lag_rad);
                let step = (rate * period_ns as f64).round() as u64;
                a.t_ns += step;
                a.lag_total_ns += period_ns - step;
                // Nearly stopped: an arm that no longer follows brings the clock asymptotically to
                // a stop, never quite to zero.
                if rate >= 0.1 {
                    a.lag_hold_ns = 0;
                } else {
                    a.lag_hold_ns += period_ns;
                    if a.lag_hold_ns as f64 * 1e-9 > args.settle_timeout_s {
                        finished = Some(Err(format!(
                            "trajectory {}: the arm stopped following: joint {lag_joint} {err:.4} rad behind its setpoint for {:.1} s (lag bound {} rad)",
                            a.id, args.settle_timeout_s, args.max_lag_rad
                        )));
                    }
                }
            } else if a.t_ns < seg.duration_ns {
                rate = 0.0;
            }
            let mut qd = qd;
            qd.iter_mut().for_each(|v| *v *= rate);
            let last = a.index + 1 == a.segments.len();
            if a.t_ns >= seg.duration_ns && !switching && !last {
                a.index += 1;
                a.t_ns = 0;
                a.clutch_wait_ns = 0;
            } else if a.t_ns >= seg.duration_ns && !switching {
                // The trajectory's time is up: done only once the measured state is at the goal.
                let n = usize::from(seg.n_joints).min(MAX_JOINTS).min(q_meas.len());
                let (joint, goal_err) = largest_gap(&seg.q_end[..n], &q_meas[..n]);
                if goal_err <= args.goal_tolerance_rad {
                    let rms = (a.sq_error / a.error_cycles.max(1) as f64).sqrt();
                    finished = Some(Ok((a.max_error, rms, goal_err)));
                } else {
                    if all_fresh && none_holding {
                        a.settle_ns += period_ns;
                    }
                    if a.settle_ns as f64 * 1e-9 > args.settle_timeout_s {
                        finished = Some(Err(format!(
                            "goal not reached: joint {joint} {goal_err:.4} rad off after {:.1} s (tolerance {})",
                            args.settle_timeout_s, args.goal_tolerance_rad
                        )));
                    }
                }
            }
            setpoint = Some((q, qd, seg_modes));
        }
        match finished {
            Some(Ok((err, rms, goal_err))) => {
                if let Some(a) = active.take() {
                    let last = a.segments[a.segments.len() - 1];
                    let n = usize::from(last.n_joints).min(MAX_JOINTS);
                    let modes = ModeString::from_bits(last.modes, n_units).unwrap_or(modes_meas);
                    hold = Some((last.q_end[..n].to_vec(), modes));
                    // (An event's text holds 64 bytes.)
                    let text = format!(
                        "done {}: max {:.2} rms {:.2} goal {:.2} mrad, held {:.0} ms",
                        a.id,
                        err * 1e3,
                        rms * 1e3,
                        goal_err * 1e3,
                        a.lag_total_ns as f64 * 1e-6
                    );
                    event(CODE_TRAJECTORY_DONE, a.id, &text);
                }
            }
            Some(Err(why)) => {
                if let Some(a) = active.take() {
                    event(CODE_TRAJECTORY_FAILED, a.id, &why);
                }
                hold = Some((q_meas.clone(), modes_meas));
            }
            None => {}
        }
        let (q, qd, modes) = match setpoint {
            Some(s) if active.is_some() => s,
            _ => {
                let (q, m) = hold.clone().unwrap_or((q_meas.clone(), modes_meas));
                (q.clone(), vec![0.0; q.len()], m)
            }
        };
        if let Some(p) = &host_command {
            let mut c = pbt_msgs::HostCommand {
                n_joints: host as u8,
                deadline_ns: now + 50 * period_ns.max(1_000_000),
                ..Default::default()
            };
            for j in 0..host.min(pbt_msgs::MAX_HOST_JOINTS) {
                c.q[j] = q.get(j).copied().unwrap_or(0.0);
                c.qd[j] = qd.get(j).copied().unwrap_or(0.0);
            }
            p.publish(&c)?;
        }
        for (k, publisher) in commands.iter().enumerate() {
            let (jp, jt) = (host + 2 * k, host + 2 * k + 1);
            let mode_request = match (modes.get(k), modes_meas.get(k)) {
                (Some(want), Some(have)) if want != have => match want {
                    Mode::Bending => MODE_REQUEST_BENDING,
                    Mode::Prismatic => MODE_REQUEST_PRISMATIC,
                },
                _ => MODE_REQUEST_KEEP,
            };
            let cmd = ModuleCommand {
                module: (k + 1) as u16,
                mode_request,
                control: Control::Position as u8,
                deadline_ns: now + 50 * period_ns.max(1_000_000),
                phi_rad: q.get(jp).copied().unwrap_or(0.0),
                theta_rad: q.get(jt).copied().unwrap_or(0.0),
                phi_rate_rad_s: qd.get(jp).copied().unwrap_or(0.0),
                theta_rate_rad_s: qd.get(jt).copied().unwrap_or(0.0),
                ..Default::default()
            };
            publisher.publish(&cmd)?;
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}

/// A scene's collision model, its nominal poses (the IK's first starts) and how to search it.
type Obstacles<'a> = Option<(
    &'a pbt_collision::CollisionModel,
    &'a [Vec<f64>],
    &'a pbt_planning::PathOptions,
)>;

/// Among obstacles: [`Planner::plan_among`], from the measured start clamped into the limits
/// (a measured θ may sit a hair beyond one, −1e-5 folded out).
fn plan_among(
    planner: &Planner,
    model: &pbt_collision::CollisionModel,
    guesses: &[Vec<f64>],
    options: &pbt_planning::PathOptions,
    start: &State,
    goal: &Goal,
) -> Result<pbt_planning::Trajectory, (ReplyStatus, String)> {
    let (lo, hi) = planner.arm().spec().joint_ranges(&start.modes);
    let start = State {
        q: start
            .q
            .iter()
            .enumerate()
            .map(|(j, v)| v.clamp(lo[j], hi[j]))
            .collect(),
        modes: start.modes,
    };
    match planner.plan_among(model, &start, goal, guesses, options) {
        Ok(p) => Ok(p.trajectory),
        Err(e) => {
            let status = match &e {
                PlanError::Path(pbt_planning::PathError::GoalUnreachable(_)) => {
                    ReplyStatus::Unreachable
                }
                PlanError::Path(pbt_planning::PathError::Input { .. }) => ReplyStatus::BadRequest,
                _ => ReplyStatus::Infeasible,
            };
            Err((status, e.to_string()))
        }
    }
}

fn plan(
    planner: &Planner,
    obstacles: Obstacles<'_>,
    r: &PlannerRequest,
    measured: Option<(&[f64], ModeString)>,
    n_units: usize,
    next_id: &mut u64,
) -> PlannerReply {
    let t0 = pbt_msgs::monotonic_ns();
    let dof = planner.arm().dof();
    let start = if r.n_joints == 0 {
        match measured {
            Some((q, m)) => State {
                q: q.to_vec(),
                modes: m,
            },
            None => {
                return reply_error(
                    r,
                    ReplyStatus::BadRequest,
                    "no module state yet: give q_start",
                )
            }
        }
    } else if usize::from(r.n_joints) != dof {
        return reply_error(
            r,
            ReplyStatus::BadRequest,
            &format!("n_joints {} but the arm has {dof}", r.n_joints),
        );
    } else {
        match ModeString::from_bits(r.modes_start, n_units) {
            Ok(m) => State {
                q: r.q_start[..dof].to_vec(),
                modes: m,
            },
            Err(e) => return reply_error(r, ReplyStatus::BadRequest, &e.to_string()),
        }
    };
    let modes_goal = ModeString::from_bits(r.modes_goal, n_units).ok();
    let goal = match RequestKind::from_code(r.kind) {
        Some(RequestKind::JointGoal) => match modes_goal {
            Some(m) => Goal::Joint {
                q: r.q_goal[..dof].to_vec(),
                modes: m,
            },
            None => return reply_error(r, ReplyStatus::BadRequest, "bad modes_goal"),
        },
        Some(RequestKind::PositionGoal) => {
            let p = r.ee_goal.position_m;
            // modes_goal 0xFF: any mode string.
            let modes = if r.modes_goal == 0xFF {
                None
            } else {
                modes_goal
            };
            Goal::Position {
                target: Vector3::new(p[0], p[1], p[2]),
                modes,
            }
        }
        Some(RequestKind::ModeSwitch) => match modes_goal {
            Some(m) => Goal::Joint {
                q: {
                    let mut q = start.q.clone();
                    for i in 0..n_units {
                        if start.modes.get(i) != m.get(i) {
                            q[planner.arm().spec().theta_index(i)] = 0.0;
                        }
                    }
                    q
                },
                modes: m,
            },
            None => return reply_error(r, ReplyStatus::BadRequest, "bad modes_goal"),
        },
        None => {
            return reply_error(
                r,
                ReplyStatus::BadRequest,
                &format!("unknown request kind {}", r.kind),
            )
        }
    };
    let planned = match obstacles {
        Some((model, guesses, options)) => {
            plan_among(planner, model, guesses, options, &start, &goal)
        }
        None => planner.plan(&start, &goal).map_err(|e| match e {
            PlanError::Unreachable(_) => (ReplyStatus::Unreachable, e.to_string()),
            _ => (ReplyStatus::Infeasible, e.to_string()),
        }),
    };
    let traj = match planned {
        Ok(t) => t,
        Err((status, why)) => return reply_error(r, status, &why),
    };
    if traj.segments().len() > MAX_SEGMENTS {
        return reply_error(
            r,
            ReplyStatus::Infeasible,
            &format!(
                "the trajectory needs {} segments, a reply holds {MAX_SEGMENTS}",
                traj.segments().len()
            ),
        );
    }
    let id = *next_id;
    *next_id += 1;
    let mut reply = PlannerReply {
        request_id: r.request_id,
        status: ReplyStatus::Ok as u8,
        n_segments: traj.segments().len() as u8,
        trajectory_id: id,
        ..Default::default()
    };
    let count = traj.segments().len() as u32;
    for (i, s) in traj.segments().iter().enumerate() {
        let mut m = TrajectorySegment {
            trajectory_id: id,
            segment_index: i as u32,
            segment_count: count,
            n_joints: dof as u8,
            modes: s.modes.to_bits(),
            duration_ns: (s.duration * 1e9) as u64,
            ..Default::default()
        };
        m.q_start[..dof].copy_from_slice(&s.q_start);
        m.q_end[..dof].copy_from_slice(&s.q_end);
        reply.segments[i] = m;
    }
    reply.planning_time_ns = pbt_msgs::monotonic_ns().saturating_sub(t0);
    reply
}

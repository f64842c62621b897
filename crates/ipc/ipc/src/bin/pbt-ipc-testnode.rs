/*! A small pbt node for tests and demos of `pbt-ipc`: publishes or subscribes module states,
sends or receives commands, serves or queries the planner, runs a cycle loop. Every mode prints
`READY` on stdout once its ports exist and one JSON line per result, so a test can drive it. */

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Parser, Subcommand};
use pbt_ipc::iceoryx2::prelude::{CallbackProgression, ZeroCopySend};
use pbt_ipc::{CycleOptions, Flow, Node, OpenError, SeqStatus};
use pbt_msgs::{
    Control, FixedStr, Header, Message, ModuleCommand, ModuleState, Namespace, PlannerReply,
    PlannerRequest, Topic, MODE_BENDING,
};
use serde_json::json;

#[derive(Parser)]
#[command(about = "Test and demo node for pbt-ipc")]
struct Args {
    /// Arm namespace.
    #[arg(long)]
    namespace: String,
    #[command(subcommand)]
    mode: Mode,
}

#[derive(Subcommand)]
enum Mode {
    /// Publish module states (values derived from the sequence number, see `expected_state`).
    PublishState {
        #[arg(long, default_value_t = 1)]
        module: usize,
        #[arg(long, default_value_t = 200.0)]
        rate: f64,
        /// Stop after this many samples (then linger with --linger).
        #[arg(long)]
        count: Option<u64>,
        /// After --count samples, stay alive (holding the history) until a signal.
        #[arg(long)]
        linger: bool,
        /// Added to θ, to tell publishers apart.
        #[arg(long, default_value_t = 0.0)]
        theta_offset: f64,
    },
    /// Receive module states; one JSON line per sample.
    SubscribeState {
        #[arg(long, default_value_t = 1)]
        module: usize,
        /// Stop after this many samples.
        #[arg(long, default_value_t = 10)]
        count: u64,
        /// Stop once samples from this many distinct publishers were seen.
        #[arg(long)]
        until_publishers: Option<u64>,
        /// Give up (exit 1) after this many seconds.
        #[arg(long, default_value_t = 20.0)]
        timeout: f64,
        /// How to wait: poll, listener (wait_for_sample) or waitset.
        #[arg(long, default_value = "listener")]
        wait: String,
        /// Read with `latest()` (drop older samples) instead of `next()`.
        #[arg(long)]
        latest: bool,
    },
    /// Subscribe to module state with a made-up version 2 of the message (must fail clearly).
    SubscribeStateV2 {
        #[arg(long, default_value_t = 1)]
        module: usize,
    },
    /// Publish module state as version 2 (for the reverse mismatch test); lingers until a signal.
    PublishStateV2 {
        #[arg(long, default_value_t = 1)]
        module: usize,
    },
    /// Send commands as fast as possible (lossless topic); prints the send totals.
    SendCommands {
        #[arg(long, default_value_t = 1)]
        module: usize,
        #[arg(long, default_value_t = 100)]
        count: u64,
        /// Wait for this many subscribers before sending.
        #[arg(long, default_value_t = 1)]
        subscribers: usize,
        /// Pause between commands (µs).
        #[arg(long, default_value_t = 0)]
        pause_us: u64,
        /// After the burst, print the totals, wait for a line on stdin, send one more command.
        #[arg(long)]
        then_one_more: bool,
    },
    /// Receive commands in order; prints gaps and totals.
    ReceiveCommands {
        #[arg(long, default_value_t = 1)]
        module: usize,
        /// Sequence number of the last command to expect.
        #[arg(long, default_value_t = 100)]
        expect: u64,
        /// Sleep this long after each command (ms) (a slow receiver).
        #[arg(long, default_value_t = 0)]
        slow_ms: u64,
        /// Give up after this many seconds without a command.
        #[arg(long, default_value_t = 3.0)]
        idle: f64,
        /// Do not read before a line arrives on stdin (lets the buffer fill up).
        #[arg(long)]
        hold: bool,
    },
    /// Serve planner requests: reply with q_goal scaled by 2 and the request id.
    PlannerServer {
        /// Stop after this many requests.
        #[arg(long, default_value_t = 3)]
        requests: u64,
        #[arg(long, default_value_t = 20.0)]
        timeout: f64,
    },
    /// Send planner requests and check the replies.
    PlannerClient {
        #[arg(long, default_value_t = 3)]
        requests: u64,
        #[arg(long, default_value_t = 20.0)]
        timeout: f64,
    },
    /// Watch heartbeats like a launcher: print when node --name is seen, then when it goes
    /// stale (no heartbeat for --stale-ms) or says it is stopping.
    WatchHeartbeats {
        #[arg(long)]
        name: String,
        #[arg(long, default_value_t = 500)]
        stale_ms: u64,
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
    },
    /// Drop the node before its ports (as a struct with the node as first field does), then
    /// publish once and exit: the arm must still be left clean.
    DropNodeFirst,
    /// Run a cycle loop publishing heartbeats until a signal or --cycles.
    Cycle {
        #[arg(long)]
        name: String,
        #[arg(long, default_value_t = 1000)]
        period_us: u64,
        #[arg(long)]
        cycles: Option<u64>,
        /// Ask for SCHED_FIFO at this priority first (`pbt_ipc::realtime::try_fifo`); prints
        /// `{"rt": …}` with the outcome before READY.
        #[arg(long)]
        rt_priority: Option<i32>,
        /// Start this many idle threads beside the loop (a process-directed signal may land on
        /// any of them, as in a driver host).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(code) => code,
        Err(e) => {
            pbt_ipc::say!("pbt-ipc-testnode: {e:#}");
            // 3 = the open error was a message-version mismatch (tests look for it).
            let version = e
                .downcast_ref::<OpenError>()
                .is_some_and(|o| matches!(o, OpenError::IncompatibleVersion { .. }));
            ExitCode::from(if version { 3 } else { 2 })
        }
    }
}

fn out(v: serde_json::Value) {
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "{v}");
    let _ = o.flush();
}

/// Says the ports exist; `cleaned` = dead nodes this node removed at start-up.
fn ready(node: &Node) {
    out(json!({
        "ready": std::process::id(),
        "cleaned": node.cleanup_on_start().cleaned.len(),
    }));
}

/// Blocks until the test writes a line on stdin.
fn wait_for_stdin_line() -> anyhow::Result<()> {
    let mut line = String::new();
    std::io::stdin().read_line(&mut line)?;
    Ok(())
}

/// The state publish-state sends with sequence number `seq` (tests and the Python example
/// check these values).
fn expected_state(module: usize, seq: u64, theta_offset: f64) -> ModuleState {
    let mut s = ModuleState {
        module: module as u16,
        n_motors: 5,
        mode: MODE_BENDING,
        clutch: pbt_msgs::Clutch::Engaged as u8,
        phi_rad: 0.25,
        theta_rad: 0.5 + theta_offset,
        phi_rate_rad_s: -0.125,
        theta_rate_rad_s: seq as f64,
        fault_flags: 0,
        fault_text: FixedStr::new("ok"),
        ..Default::default()
    };
    for (i, m) in s.motors.iter_mut().take(5).enumerate() {
        m.position_rad = i as f64 * 0.5;
        m.velocity_rad_s = -(i as f64);
        m.current_a = 1.5 + i as f32;
        m.temperature_c = 30.0 + i as f32;
    }
    s
}

fn run(args: Args) -> anyhow::Result<ExitCode> {
    let ns = Namespace::new(&args.namespace)?;
    match args.mode {
        Mode::PublishState {
            module,
            rate,
            count,
            linger,
            theta_offset,
        } => {
            let node = Node::new(&ns, &format!("test-pub-{module}"))?;
            let publisher = node.publisher(&ns.module_state(module)?)?;
            // The cycle loop's heartbeat service exists before READY: a test that SIGKILLs the
            // node after READY must not catch it in the middle of creating one (a file in
            // creation is only swept once older than iceoryx2's creation timeout).
            let _heartbeat = node.heartbeat_sender()?;
            ready(&node);
            let period = Duration::from_secs_f64(1.0 / rate);
            let summary = node.run_cycle(&CycleOptions::new(period), |_| {
                let seq = publisher.sequence() + 1;
                publisher.publish(&expected_state(module, seq, theta_offset))?;
                let done = count.is_some_and(|c| publisher.sequence() >= c);
                Ok::<_, pbt_ipc::SendError>(if done { Flow::Stop } else { Flow::Continue })
            })?;
            if linger {
                out(json!({"lingering": publisher.sequence()}));
                while node.wait(Duration::from_millis(10)) {
                    publisher.update_connections()?;
                }
            }
            out(json!({"sent": publisher.sequence(), "reason": format!("{:?}", summary.reason)}));
        }
        Mode::SubscribeState {
            module,
            count,
            until_publishers,
            timeout,
            wait,
            latest,
        } => {
            let node = Node::new(&ns, &format!("test-sub-{module}-{}", std::process::id()))?;
            let topic = ns.module_state(module)?;
            let sub = match wait.as_str() {
                "poll" => node.subscriber(&topic)?,
                "listener" | "waitset" => node.waking_subscriber(&topic)?,
                other => bail!("unknown wait mode {other:?}"),
            };
            let waitset = node.waitset()?;
            let _guard = match (wait.as_str(), sub.listener()) {
                ("waitset", Some(l)) => Some(waitset.attach_notification(l)?),
                _ => None,
            };
            ready(&node);
            let deadline = Instant::now() + Duration::from_secs_f64(timeout);
            let mut got = 0u64;
            loop {
                let r = if latest { sub.latest()? } else { sub.next()? };
                if let Some(r) = r {
                    got += 1;
                    let status = match r.status() {
                        SeqStatus::NewPublisher => "new_publisher".to_string(),
                        SeqStatus::InOrder => "in_order".to_string(),
                        other => format!("{other:?}"),
                    };
                    out(json!({
                        "seq": r.header().sequence, "status": status, "origin": r.origin(),
                        "state": r.to_json(),
                    }));
                    let enough_pubs =
                        until_publishers.is_some_and(|p| sub.stats().publishers_seen >= p);
                    if (until_publishers.is_none() && got >= count) || enough_pubs {
                        return Ok(ExitCode::SUCCESS);
                    }
                    continue;
                }
                if Instant::now() >= deadline {
                    pbt_ipc::say!("timeout after {got} samples");
                    return Ok(ExitCode::from(1));
                }
                let slice = Duration::from_millis(100);
                match wait.as_str() {
                    "waitset" => {
                        if !node.wait_events(&waitset, slice, |_| CallbackProgression::Continue) {
                            return Ok(ExitCode::from(1));
                        }
                    }
                    "listener" => {
                        sub.wait_for_sample(slice)?;
                    }
                    _ => {
                        if !node.wait(Duration::from_micros(200)) {
                            return Ok(ExitCode::from(1));
                        }
                    }
                }
            }
        }
        Mode::SubscribeStateV2 { module } => {
            let node = Node::new(&ns, "test-sub-v2")?;
            let topic = Topic::<ModuleStateV2>::custom(ns.module_state(module)?.name())?;
            let _sub = node
                .subscriber(&topic)
                .context("opening module state as v2")?;
            ready(&node);
            out(json!({"opened": true}));
        }
        Mode::PublishStateV2 { module } => {
            let node = Node::new(&ns, "test-pub-v2")?;
            let topic = Topic::<ModuleStateV2>::custom(ns.module_state(module)?.name())?;
            let _pub = node.publisher(&topic)?;
            ready(&node);
            while node.wait(Duration::from_millis(20)) {}
        }
        Mode::SendCommands {
            module,
            count,
            subscribers,
            pause_us,
            then_one_more,
        } => {
            let node = Node::new(&ns, &format!("test-cmd-tx-{module}"))?;
            let publisher = node.publisher(&ns.module_command(module)?)?;
            ready(&node);
            let start = Instant::now();
            while publisher.subscribers() < subscribers {
                if start.elapsed() > Duration::from_secs(20) || !node.wait(Duration::from_millis(5))
                {
                    bail!("no subscriber showed up");
                }
            }
            for i in 0..count {
                publisher.publish(&ModuleCommand {
                    module: module as u16,
                    control: Control::Position as u8,
                    theta_rad: i as f64 * 0.01,
                    ..Default::default()
                })?;
                if pause_us > 0 {
                    std::thread::sleep(Duration::from_micros(pause_us));
                }
            }
            out(
                json!({"sent": publisher.sequence(), "undelivered": publisher.undelivered_total()}),
            );
            if then_one_more {
                wait_for_stdin_line()?;
                let r = publisher.publish(&ModuleCommand {
                    module: module as u16,
                    control: Control::Hold as u8,
                    ..Default::default()
                })?;
                out(json!({
                    "sent": r.sequence, "delivered": r.delivered,
                    "undelivered": publisher.undelivered_total(),
                }));
            }
        }
        Mode::ReceiveCommands {
            module,
            expect,
            slow_ms,
            idle,
            hold,
        } => {
            let node = Node::new(&ns, &format!("test-cmd-rx-{module}"))?;
            let sub = node.waking_subscriber(&ns.module_command(module)?)?;
            ready(&node);
            if hold {
                wait_for_stdin_line()?;
            }
            let mut last_seen = Instant::now();
            let mut last_seq = 0u64;
            let mut gap_reports = Vec::new();
            let mut drained_reported = !hold;
            loop {
                if let Some(c) = sub.next()? {
                    last_seen = Instant::now();
                    last_seq = c.header().sequence;
                    if let SeqStatus::Gap { missed } = c.status() {
                        gap_reports.push(json!({"at": last_seq, "missed": missed}));
                    }
                    if last_seq >= expect {
                        break;
                    }
                    if slow_ms > 0 {
                        std::thread::sleep(Duration::from_millis(slow_ms));
                    }
                    continue;
                }
                if !drained_reported {
                    // The buffer that filled while holding is read empty.
                    out(json!({"drained": sub.stats().received}));
                    drained_reported = true;
                }
                if last_seen.elapsed() > Duration::from_secs_f64(idle) {
                    break;
                }
                sub.wait_for_sample(Duration::from_millis(50))?;
            }
            let s = sub.stats();
            out(json!({
                "received": s.received, "gaps": s.gaps, "missed": s.missed,
                "last_seq": last_seq, "gap_reports": gap_reports,
            }));
        }
        Mode::PlannerServer { requests, timeout } => {
            let node = Node::new(&ns, "test-planner")?;
            let server = node.server(&ns.planner())?;
            ready(&node);
            let deadline = Instant::now() + Duration::from_secs_f64(timeout);
            let mut served = 0;
            while served < requests {
                if Instant::now() >= deadline || node.shutdown_requested() {
                    bail!("served only {served} of {requests} requests");
                }
                server.wait_for_request(Duration::from_millis(100))?;
                while let Some(req) = server.try_next()? {
                    let mut reply = PlannerReply {
                        request_id: req.request_id,
                        n_segments: 1,
                        trajectory_id: 1000 + req.request_id,
                        message: FixedStr::new("planned"),
                        ..Default::default()
                    };
                    let n = usize::from(req.n_joints);
                    reply.segments[0].n_joints = req.n_joints;
                    for j in 0..n {
                        reply.segments[0].q_start[j] = req.q_start[j];
                        reply.segments[0].q_end[j] = 2.0 * req.q_goal[j];
                    }
                    req.reply(&reply)?;
                    served += 1;
                }
            }
            out(json!({"served": served}));
        }
        Mode::PlannerClient { requests, timeout } => {
            let node = Node::new(&ns, "test-planner-client")?;
            let client = node.client(&ns.planner())?;
            ready(&node);
            let start = Instant::now();
            while client.servers() == 0 {
                if start.elapsed() > Duration::from_secs_f64(timeout)
                    || !node.wait(Duration::from_millis(5))
                {
                    bail!("no planner server");
                }
            }
            for id in 1..=requests {
                let mut req = PlannerRequest {
                    request_id: id,
                    n_joints: 4,
                    ..Default::default()
                };
                for j in 0..4 {
                    req.q_goal[j] = id as f64 + j as f64 * 0.1;
                }
                let pending = client.request(&req)?;
                let reply = pending
                    .wait(Duration::from_secs_f64(timeout))?
                    .with_context(|| format!("no reply to request {id}"))?;
                out(json!({
                    "request_id": reply.request_id, "trajectory_id": reply.trajectory_id,
                    "message": reply.message.as_str(),
                    "q_end": &reply.segments[0].q_end[..4], "reply_seq": reply.header().sequence,
                }));
            }
        }
        Mode::WatchHeartbeats {
            name,
            stale_ms,
            timeout,
        } => {
            let node = Node::new(&ns, "test-launcher")?;
            let mut monitor = pbt_ipc::HeartbeatMonitor::new(&node)?;
            ready(&node);
            let deadline = Instant::now() + Duration::from_secs_f64(timeout);
            let mut seen = false;
            while Instant::now() < deadline && node.wait(Duration::from_millis(10)) {
                monitor.poll()?;
                let Some(l) = monitor.get(&name) else {
                    continue;
                };
                if !seen {
                    seen = true;
                    out(json!({"seen": name, "pid": l.last.pid, "state": l.last.state().name()}));
                }
                if l.last.state() == pbt_msgs::NodeRunState::Stopping {
                    out(json!({"stopping": name, "cycles": l.last.cycles}));
                    return Ok(ExitCode::SUCCESS);
                }
                if monitor
                    .stale(Duration::from_millis(stale_ms))
                    .contains(&name.as_str())
                {
                    out(json!({"stale": name, "cycles": l.last.cycles}));
                    return Ok(ExitCode::SUCCESS);
                }
            }
            bail!("node {name} was never seen or never went away");
        }
        Mode::DropNodeFirst => {
            let node = Node::new(&ns, "test-drop-order")?;
            let publisher = node.publisher(&ns.module_state(1)?)?;
            let sub = node.subscriber(&ns.module_state(1)?)?;
            ready(&node);
            drop(node);
            publisher.publish(&expected_state(1, 1, 0.0))?;
            out(json!({"received": sub.next()?.is_some()}));
        }
        Mode::Cycle {
            name,
            period_us,
            cycles,
            rt_priority,
            threads,
        } => {
            for _ in 0..threads {
                std::thread::spawn(|| loop {
                    std::thread::sleep(Duration::from_secs(3600));
                });
            }
            if let Some(p) = rt_priority {
                let errno = pbt_ipc::realtime::try_fifo(p)
                    .err()
                    .and_then(|e| e.raw_os_error());
                out(json!({"rt": {"granted": errno.is_none(), "errno": errno.unwrap_or(0)}}));
            }
            let node = Node::new(&ns, &name)?;
            ready(&node);
            let mut opts = CycleOptions::new(Duration::from_micros(period_us));
            opts.max_cycles = cycles;
            let summary =
                node.run_cycle(&opts, |_| Ok::<_, std::convert::Infallible>(Flow::Continue))?;
            let s = summary.stats;
            out(json!({
                "reason": format!("{:?}", summary.reason), "cycles": s.cycles,
                "missed": s.missed_cycles, "missed_late_wakeup": s.missed_late_wakeup,
                "missed_overrun": s.missed_overrun, "jitter_max_ns": s.jitter_max_ns,
            }));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// A made-up next version of `ModuleState`, as an old or new build would have it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("pbt::ModuleState.v2")]
#[repr(C)]
struct ModuleStateV2 {
    header: Header,
    theta_rad: f64,
}

impl Message for ModuleStateV2 {
    const TYPE_NAME: &'static str = "pbt::ModuleState.v2";
    const QOS: pbt_msgs::Qos = pbt_msgs::qos::LATEST_VALUE;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn to_json(&self) -> serde_json::Value {
        json!({"theta_rad": self.theta_rad})
    }
}

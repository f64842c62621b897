//! `pbt bridge`: an arm reached from another machine over iceoryx2's Zenoh tunnel
//! (`iceoryx2-link` with the tunnel backend and its Zenoh carrier, 0.10).
//!
//! Two bridges make a link, one per machine: the **arm** side (where the drivers run) and a
//! **remote** side (a viewer, a logger, a planner on another PC). The tunnel itself mirrors
//! services both ways; direction comes from local relays on two name spaces the tunnel alone
//! carries:
//!
//! - `pbt-link/<arm>/out/<topic>`: the arm side relays each exported topic (by default the state
//!   topics, [`STATE_TOPICS`]) from `pbt/<arm>/<topic>` into it; the remote side relays it into
//!   its own `pbt/<arm>/<topic>`. Nothing on the arm side reads `out/`, so whatever a remote
//!   machine publishes there never reaches the arm: the state is read-only from afar.
//! - `pbt-link/<arm>/in/<topic>`: only for topics allowed explicitly (`--allow
//!   'module/*/command'`), the other way round.
//!
//! Relays move each sample's bytes with its header (sequence number and stamp) as they are, so
//! the far side sees the arm's sequence numbers, and counts what went missing on the way; only
//! the topics every process publishes on (heartbeat, events) are numbered anew by the arm's
//! relay, which merges them into one stream. The
//! 1 kHz driver loops never cross: they stay on the arm's shared memory.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, NodeBuilder, NodeName};
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use pbt_ipc::bytes::{BytesIn, BytesOut};
use pbt_ipc::{CycleOptions, Flow, Node, SeqStatus};
use pbt_msgs::Namespace;

/// The topics a bridge exports by default (globs relative to the arm): what the arm measures
/// and reports, never what commands it.
pub const STATE_TOPICS: &[&str] = &[
    "module/*/state",
    "host/state",
    "gripper/state",
    "world/state",
    "kinematics",
    "dynamics",
    "events",
    "heartbeat",
];

/// Which machine of the link this bridge runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Where the arm's drivers run: exports its state, imports only allowed topics.
    Arm,
    /// A machine that reaches the arm: imports its state, exports only allowed topics.
    Remote,
}

/// How a bridge runs.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// This bridge's side of the link.
    pub side: Side,
    /// Topics (globs relative to the arm) that cross besides [`STATE_TOPICS`]: a state topic
    /// goes to the remote side, any other (`module/*/command`, `trajectory`) to the arm.
    pub allow: Vec<String>,
    /// Every relay is drained and the tunnel propagated this often. By default, 1 ms.
    pub poll: Duration,
    /// A remote bridge without [`BridgeOptions::upfront`] topics looks for what the arm offers
    /// at most this often (backing off from 250 ms while nothing new turns up); every bridge
    /// looks again when its host's service folder changed. By default, 8 s. (A look lists every
    /// service: in a debug build 50–350 ms, during which nothing is relayed and the tunnel's
    /// inbox, 64 samples per topic, overflows at 1 kHz.)
    pub rescan: Duration,
    /// The bridge's node name (`pbt nodes`). By default, `bridge`.
    pub node_name: String,
    /// Print a line per topic when its relay opens.
    pub verbose: bool,
    /// The arm's topics known in advance (`pbt_ipc::arm::arm_topics` of its config, as
    /// `(topic, service, type)`): a remote bridge opens their relays at once, so that the tunnel
    /// never has to look for them (see [`BridgeOptions::rescan`]).
    pub upfront: Vec<(String, String, String)>,
}

impl Default for BridgeOptions {
    fn default() -> Self {
        BridgeOptions {
            side: Side::Arm,
            allow: Vec::new(),
            poll: Duration::from_millis(1),
            rescan: Duration::from_secs(8),
            node_name: "bridge".into(),
            verbose: false,
            upfront: Vec::new(),
        }
    }
}

/// Why a bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// An `--allow` pattern is not a glob.
    #[error("--allow {pattern:?}: {cause}")]
    Pattern {
        /// The pattern as given.
        pattern: String,
        /// What is wrong with it.
        cause: glob::PatternError,
    },
    /// The Zenoh session or the tunnel could not be set up.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The arm's shared memory refused a node or a port.
    #[error("{0}")]
    Ipc(String),
}

/// What a bridge moved, per topic and direction, when it stopped.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BridgeReport {
    /// `(direction, topic) → (samples moved, samples missed upstream)`; direction `out` is
    /// arm → remote.
    pub topics: BTreeMap<(String, String), (u64, u64)>,
    /// Loop cycles run.
    pub cycles: u64,
}

/// Which way a topic crosses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Dir {
    /// Arm → remote.
    Out,
    /// Remote → arm.
    In,
}

impl Dir {
    fn label(self) -> &'static str {
        match self {
            Dir::Out => "out",
            Dir::In => "in",
        }
    }
}

/// The topics of one arm that cross, and which way.
struct Routes {
    state: Vec<glob::Pattern>,
    allow: Vec<glob::Pattern>,
}

impl Routes {
    fn new(allow: &[String]) -> Result<Self, BridgeError> {
        let pattern = |p: &str| {
            glob::Pattern::new(p).map_err(|cause| BridgeError::Pattern {
                pattern: p.to_string(),
                cause,
            })
        };
        Ok(Routes {
            state: STATE_TOPICS
                .iter()
                .map(|p| pattern(p))
                .collect::<Result<_, _>>()?,
            allow: allow.iter().map(|p| pattern(p)).collect::<Result<_, _>>()?,
        })
    }

    fn dir(&self, topic: &str) -> Option<Dir> {
        let hit = |ps: &[glob::Pattern]| ps.iter().any(|p| p.matches(topic));
        if topic.starts_with("lockstep/") {
            None
        } else if hit(&self.state) {
            Some(Dir::Out)
        } else if hit(&self.allow) {
            // An allowed state-like topic other than the defaults (e.g. a custom `*/state`)
            // still goes out; everything else allowed is a way in.
            Some(if topic.ends_with("state") {
                Dir::Out
            } else {
                Dir::In
            })
        } else {
            None
        }
    }
}

/// The configuration of the tunnel's own node: `config` with publishers that drop a sample
/// for a full reader instead of waiting for it to make room.
///
/// The tunnel's ports on a service are a publisher and a subscriber in this process, and the
/// readers of what the tunnel brings in (our relays) are drained by this process's loop too.
/// iceoryx2's default (`RetryUntilDelivered`) on a service that does not overwrite (a command
/// topic allowed in: lossless) made a burst of more arrivals than a reader holds wait for a
/// reader that only this very thread empties: the bridge hung for good, and every later
/// command was lost in the carrier's inbox. Dropped samples show as gaps in the sequence
/// numbers, which the relay counts.
fn link_config(config: &iceoryx2::config::Config) -> iceoryx2::config::Config {
    let mut c = config.clone();
    c.defaults.publish_subscribe.backpressure_strategy =
        iceoryx2::prelude::BackpressureStrategy::DiscardData;
    c
}

/// `pbt-link/<arm>/<dir>/<topic>`: the name a topic crosses under.
pub fn tunnel_name(ns: &Namespace, outwards: bool, topic: &str) -> String {
    format!(
        "pbt-link/{}/{}/{topic}",
        ns.arm(),
        if outwards { "out" } else { "in" }
    )
}

/// One topic relayed between the arm's name and the tunnel's.
struct Relay {
    from: Box<dyn BytesIn>,
    to: Box<dyn BytesOut>,
    moved: u64,
    missed: u64,
    /// A topic with several publishers on the arm (heartbeat, events), sent into the tunnel
    /// with the relay's own sequence numbers: one publisher's interleaved stream on the far
    /// side would look like gaps and restarts to every reader there.
    renumber: bool,
}

/// A cycle's slow step that takes this long is reported on stderr.
const SLOW_STEP: Duration = Duration::from_millis(400);

/// Samples a relay moves per cycle at most. A relay catching up after a stall (module states
/// keep 256 for it) sends its backlog at this pace (the loop's period is 1 ms; a debug bridge
/// managed ~460 cycles a second in `tests/stall.rs`, still 3 700 samples a second, well above
/// 1 kHz): the far host's tunnel
/// takes arrivals into an inbox of 64 frames per topic (fixed in the Zenoh carrier) that its
/// bridge empties once a cycle, and a burst overflows it (measured with the tunnel's services
/// at 256: a backlog sent at once, 201 of ~4 000 states lost across three 150 ms stops; 16 per
/// cycle, a gap in one run of eight; up to 64 after a slow cycle, gaps in six of eight; 8, none
/// in eight).
const RELAY_SLICE: usize = 8;

impl Relay {
    /// Moves at most `max` samples; returns how many.
    fn drain(&mut self, max: usize) -> Result<usize, String> {
        let (to, moved, missed) = (&self.to, &mut self.moved, &mut self.missed);
        let renumber = self.renumber;
        self.from.drain_up_to(max, &mut |bytes, status| {
            if let SeqStatus::Gap { missed: n } = status {
                *missed += n;
            }
            if renumber {
                to.send_renumbered(bytes)?;
            } else {
                to.send(bytes)?;
            }
            *moved += 1;
            Ok(())
        })
    }
}

/// Runs a bridge for `ns` on a Zenoh session opened with `zenoh` until SIGINT/SIGTERM; one
/// line per opened relay goes to `log`.
pub fn run(
    ns: &Namespace,
    zenoh: zenoh::Config,
    opts: &BridgeOptions,
    log: &mut dyn FnMut(&str),
) -> Result<BridgeReport, BridgeError> {
    let routes = Routes::new(&opts.allow)?;
    let ipc_err = |e: &dyn std::fmt::Display| BridgeError::Ipc(e.to_string());
    let node = Node::new(ns, &opts.node_name).map_err(|e| ipc_err(&e))?;
    let config = pbt_ipc::domain_config(ns).map_err(|e| ipc_err(&e))?;
    // A service the other side offers is mirrored here with the tunnel config's defaults:
    // room for the relay's 1 kHz stream between two polls and for every reader a state topic
    // has on the arm, the newest sample kept for a late reader.
    let mut tunnel_config = config.clone();
    {
        let d = &mut tunnel_config.defaults.publish_subscribe;
        d.subscriber_max_buffer_size = 64;
        d.publisher_history_size = 1;
        d.max_publishers = d.max_publishers.max(4);
        d.max_subscribers = d.max_subscribers.max(8);
        d.max_nodes = d.max_nodes.max(16);
        d.enable_safe_overflow = true;
    }
    let link_name = format!("{}-link", opts.node_name);
    let link_node = NodeBuilder::new()
        .name(&NodeName::new(&link_name).map_err(|e| ipc_err(&e))?)
        .config(&link_config(&config))
        .create::<ipc::Service>()
        .map_err(|e| ipc_err(&e))?;
    let carrier = ZenohCarrier::create(zenoh).map_err(|e| BridgeError::Zenoh(e.to_string()))?;
    let scope = format!("pbt-link/{}/", ns.arm());
    let mut link = Link::new(link_node, Tunnel::new(carrier, &tunnel_config))
        .with_filter(move |name| name.as_str().starts_with(&scope));
    let services_dir = pbt_ipc::introspect::services_dir(ns).map_err(|e| ipc_err(&e))?;
    let mtime = || {
        std::fs::metadata(&services_dir)
            .and_then(|m| m.modified())
            .ok()
    };
    let mut seen_mtime = None;
    let mut relays: BTreeMap<(Dir, String), Relay> = BTreeMap::new();
    let mut refused: BTreeMap<(Dir, String), String> = BTreeMap::new();
    let mut last_scan: Option<Instant> = None;
    // Only a remote bridge without upfront topics has to look for the arm's offers; the arm's
    // side creates every service its tunnel carries itself.
    let searching = opts.side == Side::Remote && opts.upfront.is_empty();
    let mut backoff = Duration::from_millis(250);
    let mut to_open: std::collections::VecDeque<(String, String)> = Default::default();
    let mut export_pending = false;
    let mut found_new = false;
    let mut pending: Vec<(String, String)> = opts
        .upfront
        .iter()
        .filter_map(|(topic, _, type_name)| {
            let service = match (opts.side, routes.dir(topic)) {
                (Side::Remote, Some(Dir::Out)) => tunnel_name(ns, true, topic),
                _ => return None,
            };
            Some((service, type_name.clone()))
        })
        .collect();
    let mut cycles = 0u64;
    let mut failure: Option<String> = None;
    let result = node.run_cycle(&CycleOptions::new(opts.poll), |_| -> Result<Flow, String> {
        cycles += 1;
        // The tunnel's own wake-up fires for every sample that arrives too, so it cannot tell
        // when the other side's offers changed: the periodic rescan finds those.
        // A new service here matters to the arm's side (a state topic to export) and to a
        // remote side that may carry topics in; a remote that only reads (a viewer opening
        // topics creates services) does not stall its relays for a look.
        let now_mtime = mtime();
        let changed = now_mtime != seen_mtime && (opts.side == Side::Arm || !opts.allow.is_empty());
        let due = searching && last_scan.is_none_or(|t| t.elapsed() >= backoff);
        // At most one slow step per cycle (a listing, a discovery, or opening one relay: each
        // tens to hundreds of milliseconds in a debug build), so that the relays are drained
        // between them and the heartbeat keeps coming.
        let step_started = Instant::now();
        let mut step = "";
        if let Some((service, type_name)) = to_open.pop_front() {
            step = "opening a relay";
            if let Some((dir, topic, from, to)) = route(ns, opts.side, &routes, &service) {
                let key = (dir, topic.clone());
                if !relays.contains_key(&key) && !refused.contains_key(&key) {
                    // The tunnel's names may be mirrors with the tunnel's settings.
                    let tunnel = |name: &str| name.starts_with("pbt-link/");
                    let opened = if tunnel(&from) {
                        pbt_ipc::bytes::subscribe_tunnel(&node, &from, &type_name)
                    } else {
                        pbt_ipc::bytes::subscribe(&node, &from, &type_name)
                    }
                    .and_then(|f| {
                        let t = if tunnel(&to) {
                            pbt_ipc::bytes::publish_tunnel(&node, &to, &type_name)?
                        } else {
                            pbt_ipc::bytes::publish(&node, &to, &type_name)?
                        };
                        Ok((f, t))
                    });
                    match opened {
                        Ok((from_port, to_port)) => {
                            if opts.verbose {
                                log(&format!(
                                    "{} {topic} ({type_name}): {from} → {to}",
                                    dir.label()
                                ));
                            }
                            let shared = topic == "heartbeat" || topic == "events";
                            relays.insert(
                                key,
                                Relay {
                                    from: from_port,
                                    to: to_port,
                                    moved: 0,
                                    missed: 0,
                                    renumber: shared && !tunnel(&from),
                                },
                            );
                            found_new = true;
                            export_pending = true;
                        }
                        Err(e) => {
                            log(&format!("{} {topic}: not relayed: {e}", dir.label()));
                            refused.insert(key, e);
                        }
                    }
                }
            }
        } else if export_pending {
            // The relays' new services (and the mirrors the other side's offers ask for).
            export_pending = false;
            step = "a tunnel discovery";
            if let Err(e) = link.discover() {
                log(&format!("tunnel discovery: {e}"));
            }
            // The folder's time stays the one taken before the last look: a service another
            // process created since (a command a far replay offers) is seen by the next look,
            // and the mirrors this discovery created cost one look that finds nothing new.
        } else if changed || due || last_scan.is_none() {
            last_scan = Some(Instant::now());
            step = "a listing of the services";
            seen_mtime = now_mtime;
            backoff = if std::mem::take(&mut found_new) {
                Duration::from_millis(250)
            } else {
                (backoff * 2).min(opts.rescan)
            };
            to_open.extend(std::mem::take(&mut pending));
            to_open.extend(
                pbt_ipc::introspect::pubsub_topics(ns)
                    .map_err(|e| e.to_string())?
                    .into_iter()
                    .map(|(_, service, type_name)| (service, type_name)),
            );
            // A discovery after every look: mirrors of what the other side offers appear.
            export_pending = true;
        }
        let took = step_started.elapsed();
        if took >= SLOW_STEP {
            log(&format!(
                "slow: {step} took {} ms, relaying nothing meanwhile",
                took.as_millis()
            ));
        }
        // The relays first, then the tunnel: what a relay just wrote goes out in this pass,
        // what the tunnel brought in is relayed in the next.
        for ((dir, topic), r) in relays.iter_mut() {
            if let Err(e) = r.drain(RELAY_SLICE) {
                failure = Some(format!("{} {topic}: {e}", dir.label()));
                return Ok(Flow::Stop);
            }
        }
        let _ = link.propagate();
        Ok(Flow::Continue)
    });
    result.map_err(|e| {
        let mut text = e.to_string();
        let mut cause = std::error::Error::source(&e);
        while let Some(c) = cause {
            text.push_str(&format!(": {c}"));
            cause = c.source();
        }
        BridgeError::Ipc(text)
    })?;
    if let Some(f) = failure {
        return Err(BridgeError::Ipc(f));
    }
    Ok(BridgeReport {
        topics: relays
            .into_iter()
            .map(|((dir, topic), r)| ((dir.label().to_string(), topic), (r.moved, r.missed)))
            .collect(),
        cycles,
    })
}

/// The relay a listed service asks for on `side`: its direction, topic, and the services it
/// moves from and to.
fn route(
    ns: &Namespace,
    side: Side,
    routes: &Routes,
    service: &str,
) -> Option<(Dir, String, String, String)> {
    let local = |t: &str| format!("pbt/{}/{t}", ns.arm());
    if let Some(topic) = ns.relative(service) {
        // The arm's own names: the source of what goes out (arm side) or in (remote side).
        let dir = routes.dir(topic)?;
        return match (side, dir) {
            (Side::Arm, Dir::Out) => Some((
                dir,
                topic.into(),
                service.into(),
                tunnel_name(ns, true, topic),
            )),
            (Side::Remote, Dir::In) => Some((
                dir,
                topic.into(),
                service.into(),
                tunnel_name(ns, false, topic),
            )),
            // The arm side opens the way in from the tunnel's name, once the arm has the topic:
            // so the remote side learns its type.
            (Side::Arm, Dir::In) => Some((
                dir,
                topic.into(),
                tunnel_name(ns, false, topic),
                service.into(),
            )),
            (Side::Remote, Dir::Out) => None,
        };
    }
    // The tunnel's mirrors on the remote side: what the arm exported.
    let rest = service.strip_prefix(&format!("pbt-link/{}/", ns.arm()))?;
    let (dir, topic) = rest.split_once('/')?;
    if side != Side::Remote || dir != "out" || routes.dir(topic) != Some(Dir::Out) {
        return None;
    }
    Some((Dir::Out, topic.into(), service.into(), local(topic)))
}

/// A Zenoh configuration: from a JSON5 file if given, else peer mode with these endpoints
/// (multicast scouting off when any is given, so a test or a lab network meets only whom it
/// names).
pub fn zenoh_config(
    file: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, BridgeError> {
    let z = |e: &dyn std::fmt::Display| BridgeError::Zenoh(e.to_string());
    let mut c = match file {
        Some(path) => {
            zenoh::Config::from_file(path).map_err(|e| z(&format!("{}: {e}", path.display())))?
        }
        None => zenoh::Config::default(),
    };
    let list = |v: &[String]| {
        format!(
            "[{}]",
            v.iter()
                .map(|e| format!("{e:?}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(listen))
            .map_err(|e| z(&e))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(connect))
            .map_err(|e| z(&e))?;
    }
    if file.is_none() {
        c.insert_json5("mode", "\"peer\"").map_err(|e| z(&e))?;
        if !(listen.is_empty() && connect.is_empty()) {
            c.insert_json5("scouting/multicast/enabled", "false")
                .map_err(|e| z(&e))?;
        }
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ns() -> Namespace {
        Namespace::new("left").unwrap()
    }

    #[test]
    fn state_goes_out_commands_only_in_when_allowed() {
        let r = Routes::new(&[]).unwrap();
        assert_eq!(r.dir("module/2/state"), Some(Dir::Out));
        assert_eq!(r.dir("events"), Some(Dir::Out));
        assert_eq!(r.dir("module/2/command"), None);
        assert_eq!(r.dir("trajectory"), None);
        let r = Routes::new(&["module/*/command".into(), "lockstep/*".into()]).unwrap();
        assert_eq!(r.dir("module/2/command"), Some(Dir::In));
        assert_eq!(r.dir("host/command"), None);
        assert_eq!(
            r.dir("lockstep/turn/1"),
            None,
            "a lockstep clock never crosses"
        );
    }

    #[test]
    fn each_side_relays_from_its_own_names_to_the_tunnels_and_back() {
        let r = Routes::new(&["module/*/command".into()]).unwrap();
        let (ns, arm, remote) = (ns(), Side::Arm, Side::Remote);
        let out = "pbt-link/left/out/module/1/state".to_string();
        let inn = "pbt-link/left/in/module/1/command".to_string();
        let state = "pbt/left/module/1/state".to_string();
        let cmd = "pbt/left/module/1/command".to_string();
        assert_eq!(
            route(&ns, arm, &r, &state),
            Some((
                Dir::Out,
                "module/1/state".into(),
                state.clone(),
                out.clone()
            ))
        );
        assert_eq!(route(&ns, remote, &r, &state), None, "never relayed back");
        assert_eq!(
            route(&ns, remote, &r, &out),
            Some((
                Dir::Out,
                "module/1/state".into(),
                out.clone(),
                state.clone()
            ))
        );
        assert_eq!(route(&ns, arm, &r, &out), None, "the arm never reads out/");
        assert_eq!(
            route(&ns, arm, &r, &cmd),
            Some((Dir::In, "module/1/command".into(), inn.clone(), cmd.clone()))
        );
        assert_eq!(
            route(&ns, remote, &r, &cmd),
            Some((Dir::In, "module/1/command".into(), cmd.clone(), inn.clone()))
        );
        assert_eq!(route(&ns, arm, &r, &inn), None);
        assert_eq!(route(&ns, remote, &r, &inn), None);
        assert_eq!(route(&ns, arm, &r, "pbt/right/module/1/state"), None);
        let none = Routes::new(&[]).unwrap();
        assert_eq!(route(&ns, arm, &none, &cmd), None, "commands need --allow");
    }

    #[test]
    fn a_bad_pattern_is_named() {
        let e = Routes::new(&["module/[".into()]).err().unwrap().to_string();
        assert!(e.contains("--allow \"module/[\""), "{e}");
    }

    #[test]
    fn endpoints_make_a_closed_peer() {
        let c = zenoh_config(None, &["tcp/127.0.0.1:7447".into()], &[]).unwrap();
        let text = format!("{c}");
        assert!(text.contains("tcp/127.0.0.1:7447"), "{text}");
    }
}

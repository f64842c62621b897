//! [`Node`]: one per process and arm; owns the iceoryx2 node, the arm's domain config and the
//! shutdown latch.

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView, NodeWaitFailure};
use iceoryx2::prelude::{
    ipc, CallbackProgression, FileName, NodeBuilder, NodeName, SemanticString as _,
    SignalHandlingMode,
};
use pbt_msgs::Namespace;

use crate::error::NodeError;

/// The iceoryx2 config of an arm: defaults, with the arm's domain as file prefix
/// ([`Namespace::domain`]) and its private root folder ([`arm_root`]; a node creates it 0700 and
/// checks it, a read-only caller such as `pbt nodes` leaves nothing behind).
/// Passing it explicitly everywhere also keeps iceoryx2 from looking for a config file (and from
/// warning "No config file was loaded").
pub fn domain_config(ns: &Namespace) -> Result<Config, NodeError> {
    init_logging();
    let mut config = Config::default();
    let prefix = domain_prefix(ns);
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|_| NodeError::BadDomain {
        arm: ns.arm().to_string(),
        prefix: prefix.clone(),
    })?;
    let root = arm_root(ns);
    let mut text = root.display().to_string();
    if !text.ends_with('/') {
        text.push('/');
    }
    let path =
        iceoryx2::prelude::Path::new(text.as_bytes()).map_err(|_| NodeError::UnsafeRoot {
            arm: ns.arm().to_string(),
            path: root.clone(),
            why: "not a path iceoryx2 accepts (too long?)".into(),
        })?;
    config.global.set_root_path(&path);
    ensure_global_config(&config);
    Ok(config)
}

/// The arm's private iceoryx2 root folder (node and service files):
/// `$PBT_IPC_ROOT/<arm>/`, by default `/tmp/pbt-<uid>/<arm>/` (`<arm>@<host>` under a
/// [`host_tag`]). Every process of an arm (and the Python example) derives the same folder from
/// the arm's name.
#[allow(unsafe_code)]
pub fn arm_root(ns: &Namespace) -> std::path::PathBuf {
    let base = match std::env::var_os("PBT_IPC_ROOT") {
        Some(p) if !p.is_empty() => std::path::PathBuf::from(p),
        // SAFETY: geteuid has no preconditions.
        _ => std::path::PathBuf::from(format!("/tmp/pbt-{}", unsafe { libc::geteuid() })),
    };
    match host_tag() {
        Some(host) => base.join(format!("{}@{host}", ns.arm())),
        None => base.join(ns.arm()),
    }
}

/// `$PBT_IPC_HOST`: a name that makes this process one of several simulated machines on one
/// computer (a bridge's two sides in a test). Its arms get their own shared-memory prefix
/// (`iox2_pbt-<host>_<arm>_`) and root folder, so the same arm name on two "hosts" never meets
/// but through a bridge. Letters, digits and `-` only; anything else is ignored.
pub fn host_tag() -> Option<String> {
    let host = std::env::var("PBT_IPC_HOST").ok()?;
    let ok = !host.is_empty()
        && host.len() <= 32
        && host.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
    ok.then_some(host)
}

/// The file prefix of the arm's iceoryx2 domain: [`Namespace::domain`], or
/// `iox2_pbt-<host>_<arm>_` under a [`host_tag`] (never a prefix of another host's).
pub fn domain_prefix(ns: &Namespace) -> String {
    match host_tag() {
        Some(host) => format!("iox2_pbt-{host}_{}_", ns.arm()),
        None => ns.domain(),
    }
}

/// Creates `dir` (and its parent) 0700 if missing; refuses a folder (or parent) that is a
/// symbolic link or not owned by this user, and a parent open to group or others. The arm's own
/// folder inside that private parent is set back to 0700 if iceoryx2 (re)created it 0750.
#[allow(unsafe_code)]
fn private_dir(ns: &Namespace, dir: &std::path::Path) -> Result<(), NodeError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    let bad = |path: &std::path::Path, why: String| NodeError::UnsafeRoot {
        arm: ns.arm().to_string(),
        path: path.to_path_buf(),
        why,
    };
    let parent = dir.parent().unwrap_or(dir);
    for d in [parent, dir] {
        match std::fs::DirBuilder::new().mode(0o700).create(d) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(bad(d, format!("cannot create it: {e}"))),
        }
        let md = std::fs::symlink_metadata(d).map_err(|e| bad(d, e.to_string()))?;
        if md.file_type().is_symlink() || !md.is_dir() {
            return Err(bad(d, "not a plain folder (a symbolic link?)".into()));
        }
        if md.uid() != euid {
            return Err(bad(
                d,
                format!("owned by uid {}, not by you (uid {euid})", md.uid()),
            ));
        }
        if md.mode() & 0o077 != 0 && d == dir && d != parent {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(d, std::fs::Permissions::from_mode(0o700))
                .map_err(|e| bad(d, format!("cannot make it 0700: {e}")))?;
        } else if md.mode() & 0o077 != 0 {
            return Err(bad(
                d,
                format!(
                    "mode {:04o}: open to group or others (want 0700)",
                    md.mode() & 0o7777
                ),
            ));
        }
    }
    Ok(())
}

/// iceoryx2 creates the domain's node counter (`/dev/shm/<prefix>…global_mgmt`) readable and
/// writable by everyone; make it ours alone, and refuse one that another user made.
#[allow(unsafe_code)]
fn restrict_management_segment(ns: &Namespace, config: &Config) -> Result<(), NodeError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    for path in crate::sweep::management_segments(config) {
        let Ok(md) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if md.uid() != euid {
            return Err(NodeError::ForeignSegment {
                arm: ns.arm().to_string(),
                path,
                owner: md.uid(),
                euid,
            });
        }
        if md.mode() & 0o077 != 0 {
            let _ = std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600));
        }
    }
    Ok(())
}

/// Sets iceoryx2's log level once per process: `IOX2_LOG_LEVEL` if set, otherwise `warn`
/// (iceoryx2's default `info` is chatty for a robot's many processes).
pub fn init_logging() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn)
    });
}

/// Life state of an iceoryx2 node as seen from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeLife {
    /// The process is running.
    Alive,
    /// The process died without cleaning up; its resources are stale.
    Dead,
    /// Stale resources of a dead node were removed by this call.
    Cleaned,
    /// The node's files cannot be read with this process's permissions.
    Inaccessible,
    /// The node's files are inconsistent.
    Undefined,
}

impl NodeLife {
    /// Lower-case name for tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            NodeLife::Alive => "alive",
            NodeLife::Dead => "dead",
            NodeLife::Cleaned => "cleaned",
            NodeLife::Inaccessible => "inaccessible",
            NodeLife::Undefined => "undefined",
        }
    }
}

/// One iceoryx2 node of an arm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's unique node id (hex).
    pub id: String,
    /// Node name (empty when unknown).
    pub name: String,
    /// Process id (0 when unknown).
    pub pid: i32,
    /// Life state.
    pub life: NodeLife,
}

/// What a dead-node cleanup did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes whose stale resources were removed.
    pub cleaned: Vec<NodeInfo>,
    /// Dead nodes that could not be cleaned (permissions, another cleaner, version).
    pub failed: Vec<(NodeInfo, String)>,
}

/// Lists the iceoryx2 nodes of an arm; with `cleanup`, removes the stale resources of dead ones
/// (they are then reported as [`NodeLife::Cleaned`]).
pub fn list_nodes(ns: &Namespace, cleanup: bool) -> Result<Vec<NodeInfo>, NodeError> {
    Ok(scan(ns, cleanup)?.0)
}

/// [`list_nodes`] plus the cleanup report.
pub(crate) fn scan(
    ns: &Namespace,
    cleanup: bool,
) -> Result<(Vec<NodeInfo>, CleanupReport), NodeError> {
    init_logging();
    let config = domain_config(ns)?;
    let result = scan_nodes(ns, &config, cleanup)?;
    if cleanup {
        crate::sweep::release_domain_if_unused(&config);
    }
    Ok(result)
}

/// Removes the stale resources of every dead node of the arm.
pub fn cleanup_dead_nodes(ns: &Namespace) -> Result<CleanupReport, NodeError> {
    let config = domain_config(ns)?;
    let report = scan_nodes(ns, &config, true)?.1;
    crate::sweep::release_domain_if_unused(&config);
    Ok(report)
}

fn scan_nodes(
    ns: &Namespace,
    config: &Config,
    cleanup: bool,
) -> Result<(Vec<NodeInfo>, CleanupReport), NodeError> {
    // Before any iceoryx2 open: an empty segment would make it hang (see the sweep).
    crate::sweep::settle_unsized_segments(config);
    let mut nodes = Vec::new();
    let mut report = CleanupReport::default();
    iceoryx2::node::Node::<ipc::Service>::list(config, |state| {
        let id = format!("{}", state.node_id());
        let (name, pid) = match &state {
            NodeState::Alive(v) => details(v),
            NodeState::Dead(v) => details(v),
            _ => (String::new(), 0),
        };
        let mut info = NodeInfo {
            id,
            name,
            pid,
            life: NodeLife::Undefined,
        };
        match state {
            NodeState::Alive(_) => info.life = NodeLife::Alive,
            NodeState::Inaccessible(_) => info.life = NodeLife::Inaccessible,
            NodeState::Undefined(_) => info.life = NodeLife::Undefined,
            NodeState::Dead(view) => {
                info.life = NodeLife::Dead;
                if cleanup {
                    use iceoryx2::node::NodeCleanupFailure as F;
                    let again = view.clone();
                    let id = view.id().value();
                    let mut result = view.try_remove_stale_resources();
                    if result == Err(F::InternalError) {
                        // A process killed while it wrote a tag file leaves a file iceoryx2's
                        // cleaner does not list, so the node directory cannot be removed.
                        crate::sweep::remove_orphans_of_dead_node(config, id);
                        result = again.try_remove_stale_resources();
                    }
                    match result {
                        Ok(()) | Err(F::ResourcesAlreadyCleanedUp) => {
                            info.life = NodeLife::Cleaned;
                            report.cleaned.push(info.clone());
                        }
                        Err(e) => report.failed.push((info.clone(), format!("{e}"))),
                    }
                }
            }
        }
        nodes.push(info);
        CallbackProgression::Continue
    })
    .map_err(|e| NodeError::List {
        arm: ns.arm().to_string(),
        cause: Box::new(e),
    })?;
    if cleanup {
        crate::sweep::sweep_stale(config, None);
    }
    nodes.sort_by(|a, b| (&a.name, a.pid, &a.id).cmp(&(&b.name, b.pid, &b.id)));
    Ok((nodes, report))
}

/// Makes `config` iceoryx2's global config (once per process). iceoryx2 falls back to the
/// global config in a few places (cleaning a dead node whose details are gone); without this it
/// would look for a config file, warn "No config file was loaded" and look in the wrong domain.
/// A process that joins several arms gets the first one's domain as global config.
fn ensure_global_config(config: &Config) {
    use std::os::unix::ffi::OsStrExt as _;
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let Ok(text) = toml::to_string(config) else {
            return;
        };
        let path = std::env::temp_dir().join(format!(
            "pbt-iceoryx2-{}-{}.toml",
            std::process::id(),
            pbt_msgs::monotonic_ns()
        ));
        if std::fs::write(&path, text).is_ok() {
            if let Ok(file) = iceoryx2::prelude::FilePath::new(path.as_os_str().as_bytes()) {
                let _ = Config::setup_global_config_from_file(&file);
            }
            let _ = std::fs::remove_file(&path);
        }
    });
}

fn details(view: &impl NodeView) -> (String, i32) {
    match view.details() {
        Some(d) => (d.name().as_str().to_string(), d.process_id().value()),
        None => (String::new(), 0),
    }
}

/// Options of [`Node::with_options`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeOptions {
    /// Install iceoryx2's SIGINT/SIGTERM handler, so that [`Node::wait`] and the cycle loop end
    /// in order on a signal. By default, this is `true`.
    pub handle_signals: bool,
    /// Remove the stale resources of dead nodes of the arm before creating this node. By
    /// default, this is `true`.
    pub cleanup_dead_nodes: bool,
}

impl Default for NodeOptions {
    fn default() -> Self {
        Self {
            handle_signals: true,
            cleanup_dead_nodes: true,
        }
    }
}

/// A pbt process's membership in one arm: the iceoryx2 node plus the arm's [`Namespace`].
///
/// Every service is built through it (with the QoS of `pbt_msgs`), so opening order never
/// matters. Creating a node first removes what dead nodes of the arm left behind (after a
/// `kill -9`), so a restarted process reuses its services as if nothing happened.
pub struct Node {
    pub(crate) inner: iceoryx2::node::Node<ipc::Service>,
    pub(crate) ns: Namespace,
    pub(crate) name: String,
    pub(crate) config: Config,
    pub(crate) started: Instant,
    cleanup: CleanupReport,
    stop: Cell<bool>,
    lockstep: Cell<Option<u8>>,
    wait: Cell<crate::wait::WaitStrategy>,
    pub(crate) inputs: std::sync::Arc<InputCounter>,
    // Declared last: dropped after `inner`. Every port holds a clone too, so the check runs
    // once the node and all its ports are gone, whatever the drop order.
    pub(crate) release: std::sync::Arc<DomainRelease>,
}

/// The input counts of [`Node::report_inputs`], shared with the node's heartbeat senders.
#[derive(Debug, Default)]
pub(crate) struct InputCounter([std::sync::atomic::AtomicU64; 3]);

impl InputCounter {
    fn set(&self, v: [u64; 3]) {
        for (a, v) in self.0.iter().zip(v) {
            a.store(v, std::sync::atomic::Ordering::Relaxed);
        }
    }

    pub(crate) fn get(&self) -> [u64; 3] {
        self.0
            .each_ref()
            .map(|a| a.load(std::sync::atomic::Ordering::Relaxed))
    }
}

/// On drop, removes the domain's persistent node counter once no node of the arm is left, so
/// that an arm leaves nothing behind in `/dev/shm`.
pub(crate) struct DomainRelease {
    config: Config,
}

impl Drop for DomainRelease {
    fn drop(&mut self) {
        crate::sweep::release_domain_if_unused(&self.config);
    }
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node")
            .field("arm", &self.ns.arm())
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl Node {
    /// Joins arm `ns` as node `name` (cleans dead nodes first, handles SIGINT/SIGTERM).
    pub fn new(ns: &Namespace, name: &str) -> Result<Self, NodeError> {
        Self::with_options(ns, name, NodeOptions::default())
    }

    /// Joins arm `ns` as node `name` with explicit options.
    pub fn with_options(ns: &Namespace, name: &str, opts: NodeOptions) -> Result<Self, NodeError> {
        init_logging();
        let config = domain_config(ns)?;
        private_dir(ns, &arm_root(ns))?;
        let cleanup = if opts.cleanup_dead_nodes {
            scan_nodes(ns, &config, true)?.1
        } else {
            CleanupReport::default()
        };
        let node_name = NodeName::new(name).map_err(|_| NodeError::BadNodeName {
            name: name.to_string(),
            max: NodeName::max_len(),
        })?;
        let mode = if opts.handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        };
        // A node that removes the domain's id counter (see `DomainRelease`) while this one
        // creates it can make the id generation fail once: retry.
        let mut attempt = 0;
        let inner = loop {
            match NodeBuilder::new()
                .name(&node_name)
                .config(&config)
                .signal_handling_mode(mode)
                .create::<ipc::Service>()
            {
                Ok(n) => break n,
                Err(_) if attempt < 3 => {
                    attempt += 1;
                    // A process killed while creating the domain's id counter leaves it half
                    // made, which makes every id generation fail: sweep such leftovers.
                    if attempt > 1 {
                        crate::sweep::sweep_stale(&config, None);
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => {
                    return Err(NodeError::Create {
                        name: name.to_string(),
                        cause: Box::new(e),
                    })
                }
            }
        };
        restrict_management_segment(ns, &config)?;
        let node = Self {
            inner,
            ns: ns.clone(),
            name: name.to_string(),
            release: std::sync::Arc::new(DomainRelease {
                config: config.clone(),
            }),
            config,
            started: Instant::now(),
            cleanup,
            stop: Cell::new(false),
            lockstep: Cell::new(None),
            wait: Cell::new(crate::wait::WaitStrategy::Event),
            inputs: std::sync::Arc::default(),
        };
        if opts.handle_signals {
            // iceoryx2 installs its handler on first use; do it now, not at the first wait,
            // so that an early SIGTERM still ends the process in order.
            let _ = node.wait(Duration::ZERO);
            crate::signals::install();
        }
        Ok(node)
    }

    /// Makes this node a participant of a lockstep run at `stage` (`pbt_msgs::STAGE_*`): its
    /// [`Node::run_cycle`] and [`crate::arm::run_on_samples`] loops then run once per turn of
    /// the world instead of on their own clock (see [`crate::lockstep`]).
    pub fn set_lockstep(&self, stage: u8) {
        self.lockstep.set(Some(stage));
    }

    /// The node's lockstep stage, `None` when it runs on its own clock.
    pub fn lockstep(&self) -> Option<u8> {
        self.lockstep.get()
    }

    /// How [`crate::arm::run_on_samples`] waits for its next sample (by default
    /// [`crate::WaitStrategy::Event`]).
    pub fn set_wait_strategy(&self, w: crate::wait::WaitStrategy) {
        self.wait.set(w);
    }

    /// The node's wait strategy.
    pub fn wait_strategy(&self) -> crate::wait::WaitStrategy {
        self.wait.get()
    }

    /// Reports how fresh the loop's inputs were so far, carried by every heartbeat from now on
    /// (`Heartbeat::inputs_*`; the launch summary shows the ratio): totals of cycles whose
    /// input was the freshest possible, older, or missing.
    pub fn report_inputs(&self, fresh: u64, older: u64, missing: u64) {
        self.inputs.set([fresh, older, missing]);
    }

    /// Whether SIGINT/SIGTERM arrived (or a shutdown was requested), without waiting.
    pub(crate) fn stop_requested(&self) -> bool {
        self.termination_latched()
    }

    /// The arm.
    pub fn namespace(&self) -> &Namespace {
        &self.ns
    }

    /// The node name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Time since the node was created.
    pub fn uptime(&self) -> Duration {
        self.started.elapsed()
    }

    /// What the start-up cleanup of dead nodes removed.
    pub fn cleanup_on_start(&self) -> &CleanupReport {
        &self.cleanup
    }

    /// The arm's iceoryx2 config (for direct iceoryx2 use).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The underlying iceoryx2 node (for direct iceoryx2 use; services built here bypass the
    /// pbt QoS).
    pub fn iceoryx2(&self) -> &iceoryx2::node::Node<ipc::Service> {
        &self.inner
    }

    /// Sleeps for `d`; `false` once SIGINT or SIGTERM arrived (then every later call returns
    /// `false` at once). `d` may be zero to only check.
    pub fn wait(&self, d: Duration) -> bool {
        if self.termination_latched() {
            return false;
        }
        match self.inner.wait(d) {
            Ok(()) => true,
            // Another signal (SIGCONT after a stop, SIGUSR1, …) only cut the sleep short.
            Err(NodeWaitFailure::Interrupt) => !self.termination_latched(),
            Err(NodeWaitFailure::TerminationRequest) => {
                self.stop.set(true);
                false
            }
        }
    }

    /// The latch, or a SIGINT/SIGTERM recorded by [`crate::signals`] (which no later signal
    /// overwrites); sets the latch.
    fn termination_latched(&self) -> bool {
        if self.stop.get() {
            return true;
        }
        if self.handles_signals() && crate::signals::termination_requested() {
            self.stop.set(true);
            return true;
        }
        false
    }

    fn handles_signals(&self) -> bool {
        self.inner.signal_handling_mode() == SignalHandlingMode::HandleTerminationRequests
    }

    /// Sleeps until `CLOCK_MONOTONIC` reaches `deadline_ns` (the clock of
    /// [`pbt_msgs::monotonic_ns`]) with `clock_nanosleep(TIMER_ABSTIME)`: the deadline does not
    /// move with the time spent before the call. `false` once SIGINT or SIGTERM arrived (or
    /// [`Node::request_shutdown`]), as [`Node::wait`].
    ///
    /// A signal that interrupts the sleep is checked at once: SIGINT/SIGTERM end it, any other
    /// (SIGCONT after a stop, SIGUSR1, …) resumes the sleep to the same deadline. A signal that
    /// arrives just before the sleep is seen when it ends. A deadline in the past returns at
    /// once.
    pub fn sleep_until_ns(&self, deadline_ns: u64) -> bool {
        if self.termination_pending() {
            return false;
        }
        let deadline = libc::timespec {
            tv_sec: libc::time_t::try_from(deadline_ns / 1_000_000_000)
                .unwrap_or(libc::time_t::MAX),
            // Below 10^9: fits every c_long.
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        loop {
            match absolute_sleep(&deadline) {
                0 => break,
                libc::EINTR => {
                    if self.termination_pending() {
                        return false;
                    }
                }
                // EINVAL/ENOTSUP cannot happen for CLOCK_MONOTONIC and a valid timespec; keep
                // the pace with a relative wait if they ever do.
                _ => {
                    let left = deadline_ns.saturating_sub(pbt_msgs::monotonic_ns());
                    return self.wait(Duration::from_nanos(left));
                }
            }
        }
        !self.termination_pending()
    }

    /// Whether a shutdown is due: the latch, SIGINT/SIGTERM recorded by [`crate::signals`], or
    /// one recorded by iceoryx2's signal handler (which this reading consumes, as iceoryx2's own
    /// wait does; the latch keeps it).
    fn termination_pending(&self) -> bool {
        if self.termination_latched() {
            return true;
        }
        if self.handles_signals()
            && iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
        {
            self.stop.set(true);
            return true;
        }
        false
    }

    /// True once a shutdown was requested (a signal, or [`Node::request_shutdown`]); checks for
    /// a pending signal without sleeping.
    pub fn shutdown_requested(&self) -> bool {
        !self.wait(Duration::ZERO)
    }

    /// Makes [`Node::wait`] return `false` from now on, as if a signal had arrived.
    pub fn request_shutdown(&self) {
        self.stop.set(true);
    }

    /// Records a termination request seen by another iceoryx2 wait (a WaitSet).
    pub(crate) fn note_signal(&self) {
        self.stop.set(true);
    }

    /// Removes the stale resources of every dead node of the arm now.
    pub fn cleanup_dead_nodes(&self) -> Result<CleanupReport, NodeError> {
        Ok(scan_nodes(&self.ns, &self.config, true)?.1)
    }

    /// A WaitSet for this node's listeners (see
    /// [`Subscriber::listener`](crate::Subscriber::listener)); ends on SIGINT/SIGTERM when the
    /// node handles signals.
    pub fn waitset(&self) -> Result<iceoryx2::prelude::WaitSet<ipc::Service>, NodeError> {
        iceoryx2::prelude::WaitSetBuilder::new()
            .signal_handling_mode(self.inner.signal_handling_mode())
            .create::<ipc::Service>()
            .map_err(|e| NodeError::Create {
                name: format!("{} (waitset)", self.name),
                cause: Box::new(e),
            })
    }
}

impl Node {
    /// Waits on `waitset` for at most `timeout` and calls `on_event` for each attachment that
    /// fired; `false` once SIGINT or SIGTERM arrived.
    pub fn wait_events<F>(
        &self,
        waitset: &iceoryx2::prelude::WaitSet<ipc::Service>,
        timeout: Duration,
        on_event: F,
    ) -> bool
    where
        F: FnMut(iceoryx2::prelude::WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
    {
        use iceoryx2::waitset::WaitSetRunResult as R;
        if self.termination_latched() {
            return false;
        }
        match waitset.wait_and_process_once_with_timeout(on_event, timeout) {
            Ok(R::TerminationRequest) => {
                self.note_signal();
                false
            }
            // Another signal only woke the wait early.
            Ok(R::Interrupt) => !self.termination_latched(),
            Ok(_) => true,
            // An empty or broken WaitSet: behave like a plain sleep so callers keep their pace.
            Err(_) => self.wait(timeout),
        }
    }
}

/// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, deadline)`; returns its error number.
#[allow(unsafe_code)]
fn absolute_sleep(deadline: &libc::timespec) -> i32 {
    // SAFETY: `deadline` is a valid timespec; no remainder is asked for (absolute sleep).
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            deadline,
            std::ptr::null_mut(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_domain_config_becomes_the_global_config() {
        let ns = Namespace::new("unit-global").unwrap();
        let config = domain_config(&ns).unwrap();
        assert_eq!(config.global.prefix.as_bytes(), b"iox2_pbt_unit-global_");
        // iceoryx2's fallbacks now use this domain instead of looking for a config file.
        assert_eq!(Config::global_config().global.prefix, config.global.prefix);
    }
}

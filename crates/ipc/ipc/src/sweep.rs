//! Sweeping what iceoryx2's own cleanup cannot reach.
//!
//! iceoryx2 0.10 marks a resource that is still being created by its file mode (static files
//! `0600` until finished, shared memory and monitor tokens `0200`) and ignores such files when
//! listing. A process SIGKILLed in the middle of a creation therefore leaves files nobody lists
//! or removes, and some of them block a name for good (a service "hangs in creation", the
//! domain's id counter cannot be opened). Everything here only touches files of one domain
//! (their names start with the domain prefix) that are still in the being-created state and
//! older than the creation timeout, i.e. whose creator is gone.

use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::prelude::{
    ipc, CallbackProgression, MessagingPattern, NodeBuilder, SemanticString as _, ServiceName,
    SignalHandlingMode,
};

const SHM_DIR: &str = "/dev/shm";
/// Mode of a shared-memory segment or monitor token that is still being created.
const DYNAMIC_IN_CREATION: u32 = 0o200;
/// Mode of a static file (service config, tag, details) that is still being written.
const STATIC_IN_CREATION: u32 = 0o600;

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn prefix(config: &Config) -> String {
    text(config.global.prefix.as_bytes())
}

fn mode(path: &Path) -> Option<u32> {
    std::fs::metadata(path)
        .ok()
        .map(|m| m.permissions().mode() & 0o777)
}

/// True when `path` was last changed longer ago than the creation timeout.
fn stale(config: &Config, path: &Path) -> bool {
    std::fs::metadata(path)
        .ok()
        .and_then(|m| m.modified().ok())
        .and_then(|m| m.elapsed().ok())
        .is_some_and(|age| age > config.global.creation_timeout)
}

fn domain_files(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Runs every sweep below; `node` is used to remove hung services (a temporary node is made
/// when there is none and one is needed).
pub(crate) fn sweep_stale(config: &Config, node: Option<&iceoryx2::node::Node<ipc::Service>>) {
    sweep_shm_in_creation(config);
    repair_hung_services(config, node);
    remove_unborn_nodes(config);
}

/// Shared-memory segments of the domain that are still empty: their creator was killed between
/// making the segment and sizing it (iceoryx2 never creates an empty one). iceoryx2 0.10's
/// opener retries such a segment without a timeout (`posix_shared_memory::open_impl` treats
/// `MappingSizeIsZero` as "not yet", forever), so a process opening it would hang. Waits until
/// each one has been empty for the creation timeout (a live creator sizes it within
/// microseconds) and removes it; returns at once when there are none.
pub(crate) fn settle_unsized_segments(config: &Config) {
    let unsized_segments = || -> Vec<PathBuf> {
        domain_files(Path::new(SHM_DIR), &prefix(config))
            .into_iter()
            .filter(|f| std::fs::metadata(f).is_ok_and(|m| m.len() == 0))
            .collect()
    };
    let deadline =
        std::time::Instant::now() + config.global.creation_timeout + Duration::from_millis(100);
    loop {
        let left: Vec<PathBuf> = unsized_segments()
            .into_iter()
            .filter(|f| !(stale(config, f) && std::fs::remove_file(f).is_ok()))
            .collect();
        if left.is_empty() || std::time::Instant::now() >= deadline {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Shared-memory segments of the domain that never finished their creation.
fn sweep_shm_in_creation(config: &Config) {
    for f in domain_files(Path::new(SHM_DIR), &prefix(config)) {
        if mode(&f) == Some(DYNAMIC_IN_CREATION) && stale(config, &f) {
            let _ = std::fs::remove_file(&f);
        }
    }
}

fn pattern_of(static_config: &str) -> Option<MessagingPattern> {
    static_config.lines().find_map(|l| {
        let l = l.trim();
        if l.starts_with("[messaging_pattern.PublishSubscribe") {
            Some(MessagingPattern::PublishSubscribe)
        } else if l.starts_with("[messaging_pattern.Event") {
            Some(MessagingPattern::Event)
        } else if l.starts_with("[messaging_pattern.RequestResponse") {
            Some(MessagingPattern::RequestResponse)
        } else if l.starts_with("[messaging_pattern.Blackboard") {
            Some(MessagingPattern::Blackboard)
        } else {
            None
        }
    })
}

fn name_of(static_config: &str) -> Option<String> {
    static_config.lines().find_map(|l| {
        let rest = l
            .trim()
            .strip_prefix("service_name")?
            .trim_start()
            .strip_prefix('=')?;
        Some(rest.trim().trim_matches('"').to_string())
    })
}

/// Services of the domain whose static config was never finished. A complete one is marked
/// finished and removed by iceoryx2 with all it owns; an incomplete one is deleted. Returns
/// whether anything was repaired.
#[allow(unsafe_code)]
pub(crate) fn repair_hung_services(
    config: &Config,
    node: Option<&iceoryx2::node::Node<ipc::Service>>,
) -> bool {
    let dir = text(config.global.service_dir().as_bytes());
    let suffix = text(
        config
            .global
            .service
            .static_config_storage_suffix
            .as_bytes(),
    );
    let hung: Vec<PathBuf> = domain_files(Path::new(&dir), &prefix(config))
        .into_iter()
        .filter(|f| f.to_string_lossy().ends_with(&suffix))
        .filter(|f| mode(f) == Some(STATIC_IN_CREATION) && stale(config, f))
        .collect();
    if hung.is_empty() {
        return false;
    }
    let temporary;
    let node = match node {
        Some(n) => Some(n),
        None => {
            temporary = NodeBuilder::new()
                .config(config)
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .ok();
            temporary.as_ref()
        }
    };
    for f in &hung {
        let content = std::fs::read_to_string(f).unwrap_or_default();
        let target = name_of(&content)
            .and_then(|n| ServiceName::new(&n).ok())
            .zip(pattern_of(&content));
        let mut removed = false;
        if let (Some((name, pattern)), Some(node)) = (target, node) {
            let _ = std::fs::set_permissions(f, std::fs::Permissions::from_mode(0o444));
            // SAFETY: `force_remove_service` requires that no process uses the service. A
            // service whose creation never finished cannot have been opened by anyone, and its
            // creator is gone (a live one finishes well within the creation timeout).
            removed = unsafe { node.force_remove_service(&name, pattern) }.unwrap_or(false);
        }
        if !removed {
            let _ = std::fs::remove_file(f);
        }
    }
    true
}

/// Node directories of the domain that never became nodes (killed between writing the details
/// and finishing the monitor token): iceoryx2 does not list them, so it cannot clean them.
fn remove_unborn_nodes(config: &Config) {
    let root = PathBuf::from(text(config.global.node_dir().as_bytes()));
    let prefix = prefix(config);
    let monitor = text(config.global.node.monitor_suffix.as_bytes());
    let Ok(entries) = std::fs::read_dir(&root) else {
        return;
    };
    for entry in entries.flatten() {
        let id = entry.file_name().to_string_lossy().into_owned();
        if id.parse::<u128>().is_err() || !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let files = domain_files(&entry.path(), &prefix);
        let all = std::fs::read_dir(entry.path()).map_or(0, |d| d.count());
        // Only directories of this domain, holding nothing else.
        if files.is_empty() || files.len() != all || !stale(config, &entry.path()) {
            continue;
        }
        let token = root.join(format!("{prefix}{id}{monitor}"));
        let unborn = match mode(&token) {
            None => true,
            Some(m) => m == DYNAMIC_IN_CREATION && stale(config, &token),
        };
        if !unborn {
            continue;
        }
        for f in &files {
            let _ = std::fs::remove_file(f);
        }
        let _ = std::fs::remove_dir(entry.path());
        let token_name = format!("{prefix}{id}{monitor}");
        for f in domain_files(&root, &prefix) {
            if f.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(&token_name))
            {
                let _ = std::fs::remove_file(f);
            }
        }
    }
    // Monitor files whose node directory is gone (a cleaner killed half-way): a node's
    // directory is made before its monitor, so these belong to no node.
    for f in domain_files(&root, &prefix) {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let Some((id, _)) = name
            .strip_prefix(&prefix)
            .and_then(|rest| rest.split_once(&monitor))
        else {
            continue;
        };
        if id.parse::<u128>().is_ok() && !root.join(id).exists() && stale(config, &f) {
            let _ = std::fs::remove_file(&f);
        }
    }
}

/// Removes the files of the arm's domain left in the directory of a dead node (after iceoryx2's
/// own cleanup gave up on them).
pub(crate) fn remove_orphans_of_dead_node(config: &Config, node_id: u128) {
    let root = String::from_utf8_lossy(config.global.node_dir().as_bytes()).into_owned();
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let dir = std::path::Path::new(&root).join(node_id.to_string());
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    for entry in entries.flatten() {
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        if is_file && entry.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// iceoryx2 keeps one persistent segment per domain (a counter for node ids, `…global_mgmt`)
/// that outlives every node. Node ids also contain the pid and the creation time, so removing
/// the counter when no node of the domain exists is harmless; it keeps `/dev/shm` clean.
/// The domain's node counter in shared memory (`/dev/shm/<prefix>…<global_mgmt_suffix>`).
pub(crate) fn management_segments(config: &Config) -> Vec<PathBuf> {
    let prefix = prefix(config);
    let suffix = text(config.global.node.global_mgmt_suffix.as_bytes());
    domain_files(Path::new(SHM_DIR), &prefix)
        .into_iter()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with(&suffix))
        })
        .collect()
}

pub(crate) fn release_domain_if_unused(config: &Config) {
    let mut any = false;
    let listed = iceoryx2::node::Node::<ipc::Service>::list(config, |_| {
        any = true;
        CallbackProgression::Stop
    });
    if listed.is_err() || any {
        return;
    }
    for path in management_segments(config) {
        let _ = std::fs::remove_file(path);
    }
    // The arm's private root, if iceoryx2 left only empty folders in it.
    let root = PathBuf::from(text(config.global.root_path().as_bytes()));
    if let Ok(entries) = std::fs::read_dir(&root) {
        for e in entries.flatten() {
            let _ = std::fs::remove_dir(e.path());
        }
    }
    let _ = std::fs::remove_dir(&root);
}

/// Every file of an arm's namespace in shared memory and under its private iceoryx2 root
/// (`/dev/shm/iox2_pbt_<arm>_…`, `/tmp/pbt-<uid>/<arm>/**/iox2_pbt_<arm>_…`), searched recursively
/// (iceoryx2 keeps node files in one folder per node), sorted. Empty once the arm's last node
/// has left: the launcher's "shared memory: clean" and the tests' leak checks read this.
pub fn namespace_files(ns: &pbt_msgs::Namespace) -> Vec<PathBuf> {
    let prefix = crate::node::domain_prefix(ns);
    let root = crate::node::arm_root(ns);
    let mut found = Vec::new();
    for dir in [Path::new(SHM_DIR), root.as_path()] {
        walk_prefixed(dir, &prefix, &mut found);
    }
    found.sort();
    found
}

fn walk_prefixed(dir: &Path, prefix: &str, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if e.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path.clone());
        }
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            walk_prefixed(&path, prefix, found);
        }
    }
}

//! Step 1 of a launch: read and check everything, clean what a crashed run left; start nothing.

use crate::plan::process_specs;
use crate::{Launch, LaunchConfig, LaunchError, LaunchOptions, Managed, RerunSink};
use pbt_ipc::{HeartbeatMonitor, Node};
use pbt_model::ArmSpec;
use pbt_msgs::Namespace;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

impl Launch {
    /// Reads and checks everything (config, `[launch]`, programs, plugins) and cleans the
    /// resources of dead nodes of an earlier crashed run; starts nothing.
    pub fn prepare(
        opts: &LaunchOptions,
        out: Box<dyn Write + Send>,
    ) -> Result<Launch, LaunchError> {
        let mut spec = pbt_model::load(&opts.config)?;
        if let Some(scene) = &opts.scene {
            spec.scene = Some(scene.clone());
        }
        // A scene that does not load stops the launch here, naming file, line and field.
        if let Some(scene) = &spec.scene {
            pbt_scene::resolve(scene)?;
        }
        let text =
            std::fs::read_to_string(&opts.config).map_err(|source| pbt_model::ConfigError::Io {
                path: opts.config.clone(),
                source,
            })?;
        let mut cfg = LaunchConfig::parse(&text, &opts.config)?;
        if let Some(r) = opts.rerun {
            cfg.rerun = r;
        }
        if let Some(r) = &opts.record {
            cfg.record = Some(r.clone());
            if opts.rerun.is_none() {
                cfg.rerun = RerunSink::Save;
            }
        }
        if let Some(r) = &opts.record_ipc {
            cfg.record_ipc = Some(r.clone());
        }
        if let Some(u) = &opts.connect_url {
            cfg.connect_url = Some(u.clone());
        }
        if let Some(p) = &opts.processes {
            cfg.processes.clone_from(p);
        }
        cfg.lockstep |= opts.lockstep;
        let ns = pbt_ipc::NamespaceArgs {
            namespace: opts.namespace.clone(),
        }
        .resolve(Some(&spec.name))?;
        let bin_dir = match &opts.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()
                .ok()
                .and_then(|p| p.parent().map(Path::to_path_buf))
                .unwrap_or_else(|| PathBuf::from(".")),
        };
        let mut specs = process_specs(&spec, &cfg, &ns, &opts.config, &bin_dir)?;
        if cfg.lockstep {
            crate::plan::lockstep(&spec, &cfg, &mut specs, opts.runs_task)?;
        }
        let report = pbt_ipc::cleanup_dead_nodes(&ns)?;
        let node = Node::new(&ns, "launcher")?;
        let monitor = HeartbeatMonitor::new(&node)?;
        let events = node.publisher(&ns.events())?;
        let mut states = Vec::new();
        for k in specs.iter().filter_map(driver_module) {
            states.push((k, node.subscriber(&ns.module_state(k)?)?));
        }
        let mut launch = Launch {
            spec,
            cfg,
            ns,
            node,
            monitor,
            events,
            procs: specs
                .into_iter()
                .map(|spec| Managed {
                    module: driver_module(&spec),
                    spec,
                    child: None,
                    pid: 0,
                    restarts: 0,
                    backoff_until: None,
                    started_at: Instant::now(),
                    last_failure: String::new(),
                    last_heartbeat: None,
                    ended: "not started".into(),
                    starting: None,
                    stopping: None,
                    estopped: false,
                    last_state: None,
                })
                .collect(),
            states,
            started: Instant::now(),
            out,
            pace: std::time::Duration::from_millis(10),
        };
        let cleaned = match (report.cleaned.len(), report.failed.len()) {
            (0, 0) => "no dead nodes to clean".to_string(),
            (c, 0) => format!("cleaned {c} dead node(s) of an earlier run"),
            (c, f) => format!("cleaned {c} dead node(s), {f} could not be cleaned"),
        };
        launch.say(&format!(
            "pbt launch: arm {} in namespace {} ({} processes); {cleaned}",
            launch.spec.name,
            launch.ns.arm(),
            launch.procs.len()
        ));
        Ok(launch)
    }

    pub(crate) fn say(&mut self, line: &str) {
        let _ = writeln!(self.out, "{line}");
    }

    /// The arm.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }

    /// The namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.ns
    }

    /// The launcher's own IPC node (for task clients).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// How long [`Launch::run`] sleeps between supervision passes (10 ms by default; zero
    /// when the `done` callback waits itself, as a lockstep task runner does).
    pub fn set_pace(&mut self, pace: std::time::Duration) {
        self.pace = pace;
    }

    /// The effective `[launch]` settings.
    pub fn config(&self) -> &LaunchConfig {
        &self.cfg
    }

    /// Pid of a managed process by name.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.procs
            .iter()
            .find(|p| p.spec.name == name && p.child.is_some())
            .map(|p| p.pid)
    }

    /// Names of the managed processes in start order.
    pub fn process_names(&self) -> Vec<String> {
        self.procs.iter().map(|p| p.spec.name.clone()).collect()
    }
}

/// The module number of a driver host's process spec (`--module K`).
fn driver_module(spec: &crate::ProcessSpec) -> Option<usize> {
    let is_driver = spec
        .program
        .file_name()
        .is_some_and(|f| f == crate::ProcessKind::Drivers.program());
    let k = spec.args.iter().position(|a| a == "--module")?;
    spec.args.get(k + 1)?.parse().ok().filter(|_| is_driver)
}

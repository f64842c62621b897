//! What a launch starts: the program, arguments and plugin of every process.

use crate::{LaunchConfig, LaunchError, ProcessKind, ProcessSpec, RerunSink};
use pbt_model::ArmSpec;
use pbt_msgs::Namespace;
use pbt_plugin_sdk::naming;
use std::path::{Path, PathBuf};

/// Heartbeat silence after which the bridge counts as hung `[s]` (the launch's own timeout,
/// 1 s by default, if longer).
pub const BRIDGE_HEARTBEAT_TIMEOUT_S: f64 = 5.0;

/// The library file of a plugin name (`sim` → `libpbt_plugin_sim.so` in `bin_dir`) or the
/// path given ([`pbt_plugin_sdk::naming`]).
pub fn plugin_path(bin_dir: &Path, plugin: &str) -> PathBuf {
    if naming::is_path(plugin) {
        PathBuf::from(plugin)
    } else {
        bin_dir.join(naming::library_file_name(plugin))
    }
}

/// The cargo packages a launch of `spec` with `cfg` runs: every process kind's program, the IPC
/// recorder (`--record-ipc`), the bridge when `cfg` has one, and the plugins the modules name (plugins given as paths are the user's to
/// build). `pbt launch` under `cargo run`
/// builds these.
pub fn required_packages(spec: &ArmSpec, cfg: &LaunchConfig) -> Vec<String> {
    let mut pkgs: Vec<String> = ProcessKind::ALL
        .iter()
        .map(|k| k.program().to_string())
        .collect();
    pkgs.push("pbt-recorder".to_string());
    // Zenoh takes minutes to build: only for a launch that runs a bridge.
    if cfg.bridge.is_some() {
        pkgs.push("pbt-bridge".to_string());
    }
    for u in &spec.units {
        if !naming::is_path(&u.driver.plugin) {
            pkgs.push(naming::package_name(&u.driver.plugin));
        }
    }
    pkgs.sort();
    pkgs.dedup();
    pkgs
}

/// Whether a launch of `spec` runs the world process: every module is simulated — the sim
/// plugin, the MyActuator plugin on its simulated bus (`interface = "sim"`) or the Dynamixel
/// plugin on its simulated servos (`port = "sim"`) — and none of
/// them is told to run alone (`world = "off"`, `[sim] world = "off"`). A mixed arm's
/// simulated modules run alone.
pub fn world_serves(spec: &ArmSpec) -> bool {
    fn text(v: Option<&toml::Value>) -> Option<&str> {
        v.and_then(toml::Value::as_str)
    }
    spec.units.iter().all(|u| {
        let c = &u.driver.config;
        match u.driver.plugin.as_str() {
            "sim" => text(c.get("world")) != Some("off"),
            "myactuator-can" => {
                text(c.get("interface")) == Some("sim")
                    && text(c.get("sim").and_then(|s| s.get("world"))) != Some("off")
            }
            "dynamixel" => {
                text(c.get("port")) == Some("sim")
                    && text(c.get("sim").and_then(|s| s.get("world"))) != Some("off")
            }
            _ => false,
        }
    })
}

/// A restarted logger or recorder must not overwrite the recording of its first life:
/// `run.rrd` becomes `run.restart1.rrd`, `run.mcap` `run.restart1.mcap`, and so on.
pub(crate) fn rename_recording(spec: &mut ProcessSpec, restart: u32) {
    let Some(k) = spec
        .args
        .iter()
        .position(|a| a == "--save" || a == "--output")
    else {
        return;
    };
    if let Some(path) = spec.args.get_mut(k + 1) {
        let p = PathBuf::from(path.as_str());
        let ext = p
            .extension()
            .and_then(|s| s.to_str())
            .unwrap_or("rrd")
            .to_string();
        let base = p.file_stem().and_then(|s| s.to_str()).unwrap_or("run");
        let base = base.split(".restart").next().unwrap_or(base).to_string();
        let name = format!("{base}.restart{restart}.{ext}");
        *path = p.with_file_name(name).display().to_string();
    }
}

/// How to build a missing package.
fn build_hint(pkg: &str) -> String {
    format!("build it with `cargo build -p {pkg}` (or `cargo build --workspace`)")
}

/// `bin/name`, or why it is missing (with the command that builds it).
fn built(bin: &Path, name: &str) -> Result<PathBuf, LaunchError> {
    let program = bin.join(name);
    if program.is_file() {
        Ok(program)
    } else {
        Err(LaunchError::Missing {
            what: format!("program {name}"),
            path: program,
            hint: build_hint(name),
        })
    }
}

/// The program and arguments of every process of the launch, after checking they exist.
pub(crate) fn process_specs(
    spec: &ArmSpec,
    cfg: &LaunchConfig,
    ns: &Namespace,
    config: &Path,
    bin: &Path,
) -> Result<Vec<ProcessSpec>, LaunchError> {
    let program = |kind: ProcessKind| built(bin, kind.program());
    let base = vec![
        "--config".to_string(),
        config.display().to_string(),
        "--namespace".to_string(),
        ns.arm().to_string(),
    ];
    let mut kinds = cfg.processes.clone();
    kinds.sort();
    kinds.dedup();
    let mut out = Vec::new();
    for kind in kinds {
        match kind {
            ProcessKind::Logger => {
                let mut args = base.clone();
                match cfg.rerun {
                    RerunSink::Off => continue,
                    RerunSink::Save => {
                        let path = cfg
                            .record
                            .clone()
                            .unwrap_or_else(|| PathBuf::from(format!("{}.rrd", spec.name)));
                        args.extend(["--save".to_string(), path.display().to_string()]);
                    }
                    RerunSink::Spawn => args.push("--spawn".into()),
                    RerunSink::Connect => args.extend([
                        "--connect".to_string(),
                        cfg.connect_url.clone().unwrap_or_default(),
                    ]),
                }
                if let Some(scene) = &spec.scene {
                    args.extend(["--scene".to_string(), scene.clone()]);
                }
                out.push(ProcessSpec {
                    name: "logger".into(),
                    program: program(ProcessKind::Logger)?,
                    args,
                    heartbeats: true,
                    cpus: Vec::new(),
                    heartbeat_timeout_s: None,
                });
            }
            ProcessKind::World => {
                if !world_serves(spec) {
                    continue;
                }
                let mut args = base.clone();
                if let Some(scene) = &spec.scene {
                    args.extend(["--scene".to_string(), scene.clone()]);
                }
                if let Some(truth) = &cfg.world_truth {
                    args.extend(["--truth".to_string(), truth.display().to_string()]);
                }
                // The physics under SCHED_FIFO just below the drivers: beside ordinary load
                // (6 busy processes on 2 cores) it missed 30 % of its steps at normal
                // priority, 1–2 % so.
                if cfg.rt_priority > 5 {
                    args.extend([
                        "--rt-priority".to_string(),
                        (cfg.rt_priority - 5).to_string(),
                    ]);
                }
                out.push(ProcessSpec {
                    name: "world".into(),
                    program: program(ProcessKind::World)?,
                    args,
                    heartbeats: true,
                    cpus: Vec::new(),
                    heartbeat_timeout_s: None,
                });
            }
            ProcessKind::Drivers => {
                let host = program(ProcessKind::Drivers)?;
                for (i, u) in spec.units.iter().enumerate() {
                    let lib = plugin_path(bin, &u.driver.plugin);
                    if !lib.is_file() {
                        return Err(LaunchError::Missing {
                            what: format!(
                                "driver plugin {:?} of module {}",
                                u.driver.plugin,
                                i + 1
                            ),
                            path: lib,
                            hint: build_hint(&naming::package_name(&u.driver.plugin)),
                        });
                    }
                    let mut args = base.clone();
                    args.extend([
                        "--module".to_string(),
                        (i + 1).to_string(),
                        "--rate-hz".to_string(),
                        cfg.rate_hz.to_string(),
                        "--rt-priority".to_string(),
                        cfg.rt_priority.to_string(),
                        "--plugin".to_string(),
                        lib.display().to_string(),
                    ]);
                    out.push(ProcessSpec {
                        name: format!("driver-{}", i + 1),
                        program: host.clone(),
                        args,
                        heartbeats: true,
                        cpus: Vec::new(),
                        heartbeat_timeout_s: None,
                    });
                }
            }
            ProcessKind::Host => {
                if spec.host.is_none() || !world_serves(spec) {
                    continue;
                }
                out.push(ProcessSpec {
                    name: "host".into(),
                    program: program(ProcessKind::Host)?,
                    args: base.clone(),
                    heartbeats: true,
                    cpus: Vec::new(),
                    heartbeat_timeout_s: None,
                });
            }
            ProcessKind::Kinematics => out.push(ProcessSpec {
                name: "kinematics".into(),
                program: program(ProcessKind::Kinematics)?,
                args: base.clone(),
                heartbeats: true,
                cpus: Vec::new(),
                heartbeat_timeout_s: None,
            }),
            ProcessKind::Dynamics => out.push(ProcessSpec {
                name: "dynamics".into(),
                program: program(ProcessKind::Dynamics)?,
                args: base.clone(),
                heartbeats: true,
                cpus: Vec::new(),
                heartbeat_timeout_s: None,
            }),
            ProcessKind::Planner => {
                let mut args = base.clone();
                args.extend([
                    "--goal-tolerance-rad".to_string(),
                    cfg.goal_tolerance_rad.to_string(),
                    "--settle-timeout-s".to_string(),
                    cfg.settle_timeout_s.to_string(),
                    "--max-lag-rad".to_string(),
                    cfg.max_lag_rad.to_string(),
                ]);
                if let Some(scene) = &spec.scene {
                    args.extend(["--scene".to_string(), scene.clone()]);
                }
                out.push(ProcessSpec {
                    name: "planner".into(),
                    program: program(ProcessKind::Planner)?,
                    args,
                    heartbeats: true,
                    cpus: Vec::new(),
                    heartbeat_timeout_s: None,
                })
            }
        }
    }
    if let Some(b) = &cfg.bridge {
        let program = built(bin, "pbt-bridge")?;
        let mut args = base.clone();
        for (flag, values) in [
            ("--listen", &b.listen),
            ("--connect", &b.connect),
            ("--allow", &b.allow),
        ] {
            for v in values {
                args.extend([flag.to_string(), v.clone()]);
            }
        }
        if let Some(z) = &b.zenoh_config {
            args.extend(["--zenoh-config".to_string(), z.display().to_string()]);
        }
        out.push(ProcessSpec {
            name: "bridge".into(),
            program,
            args,
            heartbeats: true,
            cpus: Vec::new(),
            // Not in a control loop, and one step of its loop (a tunnel discovery, a listing of
            // the services) takes 0.4–0.9 s in a debug build: 1 s took it for hung under load.
            heartbeat_timeout_s: Some(BRIDGE_HEARTBEAT_TIMEOUT_S),
        });
    }
    if let Some(path) = &cfg.record_ipc {
        let program = built(bin, "pbt-recorder")?;
        let mut args = base.clone();
        // At normal priority: under SCHED_FIFO its polls in a debug build took the CPU the
        // kinematics, dynamics and planner of every launch on the machine needed (a CI run:
        // kinematics 4054 cycles in 19.7 s). Its losses, if any, are counted.
        args.extend(["--output".to_string(), path.display().to_string()]);
        // First, so that it records every process from its start.
        out.insert(
            0,
            ProcessSpec {
                name: "recorder".into(),
                program,
                args,
                heartbeats: true,
                cpus: Vec::new(),
                heartbeat_timeout_s: None,
            },
        );
    }
    for p in &mut out {
        if let Some(w) = cfg.wait.get(&p.name) {
            p.args.extend(["--wait".to_string(), w.clone()]);
        }
        if let Some(cpus) = cfg.cpus.get(&p.name) {
            p.cpus = cpus.clone();
        }
    }
    Ok(out)
}

/// Makes `specs` a lockstep run: every process in the loop gets `--lockstep`, the world the
/// list of their node names (`runs_task`: the launcher's task runner is one of them). Refused
/// unless every module runs on the sim plugin inside the world process: a real bus, and the
/// simulated CAN bus and servos, keep wall-clock time.
pub(crate) fn lockstep(
    spec: &ArmSpec,
    cfg: &LaunchConfig,
    specs: &mut Vec<ProcessSpec>,
    runs_task: bool,
) -> Result<(), LaunchError> {
    for (i, u) in spec.units.iter().enumerate() {
        if u.driver.plugin != "sim" {
            return Err(LaunchError::Lockstep(format!(
                "module {} drives with the `{}` plugin; a lockstep run needs every module on the sim plugin (its bus keeps wall-clock time)",
                i + 1,
                u.driver.plugin
            )));
        }
    }
    if !world_serves(spec) || !cfg.processes.contains(&ProcessKind::World) {
        return Err(LaunchError::Lockstep(
            "a lockstep run needs the world process (every module simulated in it, `world` among `[launch] processes`)".into(),
        ));
    }
    if !cfg.processes.contains(&ProcessKind::Drivers) {
        return Err(LaunchError::Lockstep(
            "a lockstep run needs the driver hosts".into(),
        ));
    }
    let mut names = Vec::new();
    for p in specs.iter_mut() {
        // Nothing in a lockstep run can be late (the world waits), and a run going flat out
        // under SCHED_FIFO would starve everything else on the machine: no real-time priority.
        if let Some(k) = p.args.iter().position(|a| a == "--rt-priority") {
            if p.name == "world" {
                p.args.drain(k..(k + 2).min(p.args.len()));
            } else if let Some(v) = p.args.get_mut(k + 1) {
                *v = "0".into();
            }
        }
        let node = match p.name.as_str() {
            // The bridge relays at the wall clock's pace: the run never waits for it.
            "logger" | "world" | "bridge" => continue,
            "host" => "host-driver".to_string(),
            n => n.to_string(),
        };
        p.args.push("--lockstep".into());
        names.push(node);
    }
    let planner = specs.iter().any(|p| p.name == "planner");
    if runs_task && planner {
        names.push("launcher".into());
    }
    // The recorder takes its turn last in every tick, and starts last: it subscribes to every
    // topic before it joins, so before the world's first tick.
    if let Some(i) = specs.iter().position(|p| p.name == "recorder") {
        let recorder = specs.remove(i);
        specs.push(recorder);
    }
    if let Some(world) = specs.iter_mut().find(|p| p.name == "world") {
        world.args.extend([
            "--lockstep".to_string(),
            "--participants".to_string(),
            names.join(","),
        ]);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(name: &str) -> (ArmSpec, std::path::PathBuf) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../configs")
            .join(name);
        (pbt_model::load(&path).unwrap(), path)
    }

    fn spec_named(name: &str) -> ProcessSpec {
        ProcessSpec {
            name: name.into(),
            program: PathBuf::from(name),
            args: vec!["--config".into(), "a.toml".into()],
            heartbeats: true,
            cpus: Vec::new(),
            heartbeat_timeout_s: None,
        }
    }

    #[test]
    fn a_lockstep_run_gives_every_process_in_the_loop_its_flag_and_the_world_their_names() {
        let (spec, _) = config("two_module_arm.toml");
        let cfg = LaunchConfig::default();
        let mut specs: Vec<ProcessSpec> = [
            "logger",
            "world",
            "driver-1",
            "driver-2",
            "kinematics",
            "dynamics",
            "planner",
        ]
        .map(spec_named)
        .into();
        lockstep(&spec, &cfg, &mut specs, true).unwrap();
        let world = &specs[1].args;
        let at = world.iter().position(|a| a == "--participants").unwrap();
        assert_eq!(
            world[at + 1],
            "driver-1,driver-2,kinematics,dynamics,planner,launcher"
        );
        assert!(!specs[0].args.contains(&"--lockstep".to_string()));
        for p in &specs[1..] {
            assert!(p.args.contains(&"--lockstep".to_string()), "{}", p.name);
        }
        // No SCHED_FIFO: the world drops its priority, the drivers ask for none.
        let mut specs: Vec<ProcessSpec> = ["world", "driver-1"].map(spec_named).into();
        specs[0].args.extend(["--rt-priority".into(), "45".into()]);
        specs[1].args.extend(["--rt-priority".into(), "50".into()]);
        lockstep(&spec, &cfg, &mut specs, false).unwrap();
        assert!(!specs[0].args.contains(&"--rt-priority".to_string()));
        let at = specs[1]
            .args
            .iter()
            .position(|a| a == "--rt-priority")
            .unwrap();
        assert_eq!(specs[1].args[at + 1], "0");
        // Without a task the launcher's runner takes no turns.
        let mut specs: Vec<ProcessSpec> = ["world", "driver-1", "driver-2"].map(spec_named).into();
        lockstep(&spec, &cfg, &mut specs, true).unwrap();
        assert_eq!(specs[0].args.last().unwrap(), "driver-1,driver-2");
    }

    #[test]
    fn a_lockstep_run_is_refused_for_a_module_on_a_bus() {
        let (spec, _) = config("two_module_arm_can_sim.toml");
        let mut specs: Vec<ProcessSpec> = ["world", "driver-1"].map(spec_named).into();
        let e = lockstep(&spec, &LaunchConfig::default(), &mut specs, true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("module 1 drives with the `myactuator-can` plugin")
                && e.contains("sim plugin"),
            "{e}"
        );
    }

    #[test]
    fn a_restarted_logger_writes_a_new_file() {
        let mut spec = ProcessSpec {
            name: "logger".into(),
            program: PathBuf::from("pbt-logger"),
            args: vec!["--save".into(), "/tmp/x/run.rrd".into()],
            heartbeats: true,
            cpus: Vec::new(),
            heartbeat_timeout_s: None,
        };
        rename_recording(&mut spec, 1);
        assert_eq!(spec.args[1], "/tmp/x/run.restart1.rrd");
        rename_recording(&mut spec, 2);
        assert_eq!(spec.args[1], "/tmp/x/run.restart2.rrd");
        let mut spec = ProcessSpec {
            name: "recorder".into(),
            program: PathBuf::from("pbt-recorder"),
            args: vec!["--output".into(), "ipc.mcap".into()],
            heartbeats: true,
            cpus: Vec::new(),
            heartbeat_timeout_s: None,
        };
        rename_recording(&mut spec, 1);
        assert_eq!(spec.args[1], "ipc.restart1.mcap");
    }
}

//! End-to-end: `pbt launch` with real processes on real iceoryx2 shared memory and real driver
//! plugins. Each test has its own namespace, so they run in parallel.

use pbt_test_support::{alive, kill9, namespace, root, shm_files, Launcher};
use std::collections::BTreeMap;
use std::time::Duration;

const ARM: &str = "configs/two_module_arm.toml";

mod bridge;
mod identify;
mod record;

/// The largest goal error of a task's steps from the launch summary `[mrad]`.
fn max_goal_error(out: &str) -> f64 {
    out.split("max goal error ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no goal error in the summary: {out}"))
}

/// Launches `config` in namespace `ns` on the task file `task`, without a recording.
fn start_task(config: &str, ns: &str, task: &std::path::Path) -> Launcher {
    Launcher::start(
        config,
        &[
            "--namespace",
            ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
        ],
    )
}

/// Launches the arm on `tests/e2e/tasks/<task>` recording to a fresh `.rrd`; the namespace,
/// the recording's folder and file, the exit code and the output.
fn recorded_task(
    tag: &str,
    task: &str,
) -> (String, std::path::PathBuf, std::path::PathBuf, i32, String) {
    let ns = namespace(tag);
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("run.rrd");
    let task = root().join("tests/e2e/tasks").join(task);
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--record",
            rrd.to_str().unwrap(),
            "--task",
            task.to_str().unwrap(),
        ],
    );
    let (code, out) = l.finish();
    (ns, dir, rrd, code, out)
}

#[test]
fn scripted_launch_reaches_its_goals_and_leaves_nothing() {
    let ns = namespace("task");
    let task = root().join("tests/e2e/tasks/short.toml");
    let mut l = start_task(ARM, &ns, &task);
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 4/4 steps"), "{out}");
    // Every step counted only once the measured state was within the goal tolerance (0.02 rad).
    let goal_err = max_goal_error(&out);
    assert!(goal_err <= 20.0, "goal error {goal_err} mrad: {out}");
    for step in ["unfold", "bend unit 1", "reach", "fold back"] {
        assert!(out.contains(step), "{out}");
    }
    // The drivers ask for SCHED_FIFO 50: granted (the row says so) or refused (a line says why).
    for d in ["driver-1", "driver-2"] {
        let row = out
            .lines()
            .find(|r| r.trim_start().starts_with(&format!("{d} ")))
            .unwrap_or_else(|| panic!("no summary row for {d}: {out}"));
        assert!(
            row.contains("fifo 50") || out.contains(&format!("SCHED_FIFO not granted to {d} (")),
            "{row}\n{out}"
        );
        // Missed slots split by cause add up.
        let cols: Vec<&str> = row.split_whitespace().collect();
        let missed: u64 = cols[2].parse().unwrap();
        let (late, over) = cols[3].split_once('/').expect("late/overrun");
        assert_eq!(
            late.parse::<u64>().unwrap() + over.parse::<u64>().unwrap(),
            missed,
            "{row}"
        );
    }
    // Each driver counted, per cycle, whether its feed-forward came from the state it published
    // the cycle before (the summary's honest pipeline number).
    let ff: Vec<(u64, u64)> = out
        .lines()
        .filter_map(|l| {
            l.split("feed-forward from the previous cycle's state in ")
                .nth(1)
        })
        .map(|t| {
            let mut w = t.split_whitespace();
            let matched = w.next().unwrap().parse().unwrap();
            let counted = w.nth(1).unwrap().parse().unwrap();
            (matched, counted)
        })
        .collect();
    assert_eq!(ff.len(), 2, "{out}");
    for (matched, counted) in ff {
        assert!(
            counted > 1000 && matched > counted / 10 && matched <= counted,
            "{out}"
        );
    }
    // The summary's table carries the same ratio per driver (from its last heartbeat), and
    // "-" for the processes that do not count it.
    for k in [1, 2] {
        let printed: f64 = out
            .lines()
            .find(|l| l.contains(&format!("[module {k}]: feed-forward from the previous")))
            .and_then(|l| l.split(" cycles (").nth(1))
            .and_then(|t| t.split_whitespace().next())
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("no feed-forward line of module {k}: {out}"));
        let row = out
            .lines()
            .find(|r| r.trim_start().starts_with(&format!("driver-{k} ")))
            .unwrap();
        let table: f64 = row.split_whitespace().nth(5).unwrap().parse().unwrap();
        assert!((table - printed).abs() < 1.0, "{row}: {printed} %\n{out}");
    }
    let planner = out
        .lines()
        .find(|r| r.trim_start().starts_with("planner "))
        .unwrap();
    assert_eq!(planner.split_whitespace().nth(5), Some("-"), "{planner}");
    assert!(out.contains("shared memory: clean"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// `[launch] wait` and `cpus`: the dynamics process spins on the last CPU (and so uses it
/// whole), the kinematics process polls 300 µs after each step and sleeps when nothing comes;
/// both pinned where the config says. Only the two processes run (no drivers: a spinning
/// process on a 2-core VM takes the time a 1 kHz arm beside it needs).
#[test]
fn processes_wait_and_are_pinned_as_the_config_says() {
    let ns = namespace("tuned");
    let last = std::thread::available_parallelism().map_or(1, |n| n.get()) - 1;
    let (_dir, cfg) = config_with(
        "tuned",
        &format!(
            "processes = [\"kinematics\", \"dynamics\"]\nwait = {{ dynamics = \"spin\", kinematics = \"hybrid:300\" }}\ncpus = {{ dynamics = [{last}], kinematics = [0] }}"
        ),
    );
    let mut l = Launcher::start_alone(
        cfg.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "5",
        ],
    );
    l.wait_for("all 2 processes ready");
    let status = |pid: u32, key: &str| -> String {
        std::fs::read_to_string(format!("/proc/{pid}/status"))
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix(key).map(|v| v.trim().to_string()))
            .unwrap_or_default()
    };
    let cmdline = |pid: u32| -> String {
        std::fs::read_to_string(format!("/proc/{pid}/cmdline"))
            .unwrap()
            .replace('\0', " ")
    };
    let cpu_seconds = |pid: u32| -> f64 {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let after = stat.rsplit_once(')').unwrap().1;
        let f: Vec<f64> = after
            .split_whitespace()
            .map(|v| v.parse().unwrap_or(0.0))
            .collect();
        (f[11] + f[12]) / 100.0
    };
    let (dynamics, kinematics) = (l.ready_pid("dynamics"), l.ready_pid("kinematics"));
    assert_eq!(status(dynamics, "Cpus_allowed_list:"), last.to_string());
    assert_eq!(status(kinematics, "Cpus_allowed_list:"), "0");
    assert!(
        cmdline(dynamics).contains("--wait spin"),
        "{}",
        cmdline(dynamics)
    );
    assert!(cmdline(kinematics).contains("--wait hybrid:300"));
    // No module states come: the spinning process polls all the time, the hybrid one polls
    // 300 µs and then sleeps on the events (up to its 100 ms idle step).
    let (d0, k0) = (cpu_seconds(dynamics), cpu_seconds(kinematics));
    let t0 = std::time::Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let wall = t0.elapsed().as_secs_f64();
    let (d_share, k_share) = (
        (cpu_seconds(dynamics) - d0) / wall,
        (cpu_seconds(kinematics) - k0) / wall,
    );
    eprintln!(
        "idle: dynamics (spin) {:.0} % of a CPU, kinematics (hybrid:300) {:.0} %",
        d_share * 100.0,
        k_share * 100.0
    );
    assert!(
        d_share > 0.5,
        "spinning used {:.0} % of a CPU",
        d_share * 100.0
    );
    assert!(
        k_share < 0.1,
        "hybrid used {:.0} % of a CPU",
        k_share * 100.0
    );
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// A task file naming a scene and a target by object name: the planner plans around the
/// table's obstacles (switching modes), the arm gets there and back as measured.
#[test]
fn a_task_among_a_scenes_obstacles_reaches_an_object_by_name() {
    let (ns, dir, rrd, code, out) = recorded_task("scene", "table_block.toml");
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 2/2 steps"), "{out}");
    assert!(
        out.contains("planning among the 5 obstacle(s) of scene `table`"),
        "{out}"
    );
    let goal_err = max_goal_error(&out);
    assert!(goal_err <= 20.0, "goal error {goal_err} mrad: {out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    // The recording shows the obstacles and where the planned paths switch modes.
    let check = pbt_test_support::output_in_slot(
        std::process::Command::new(pbt_test_support::python())
            .arg(root().join("tests/e2e/check_scene_rrd.py"))
            .arg(&rrd)
            .arg("table,front wall,block,post,shelf"),
    )
    .expect("python3 with rerun-sdk");
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(said.contains("P→B") && said.contains("B→P"), "{said}");
    std::fs::remove_dir_all(&dir).unwrap();
    // An object the scene does not have stops the launch before anything starts.
    let bad = std::env::temp_dir().join(format!("pbt-e2e-{}-badobject.toml", std::process::id()));
    std::fs::write(&bad, "scene = \"table\"\n[[step]]\ntarget = \"bottle\"\n").unwrap();
    let out = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
        .args([
            "launch",
            ARM,
            "--no-build",
            "--task",
            bad.to_str().unwrap(),
            "--rerun",
            "off",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        e.contains("step[0].target") && e.contains("no object \"bottle\""),
        "{e}"
    );
    let _ = std::fs::remove_file(&bad);
}

/// θ of a module as `pbt echo` decodes it from shared memory.
fn module_theta(ns: &str, module: usize) -> f64 {
    let state = echo_json(ns, &format!("module/{module}/state"));
    state["theta_rad"]
        .as_f64()
        .unwrap_or_else(|| panic!("theta_rad in {state}"))
}

/// The restarts column of process `name`'s row in the launch summary.
fn restarts_of<'a>(out: &'a str, name: &str) -> &'a str {
    out.lines()
        .find(|r| r.trim_start().starts_with(&format!("{name} ")))
        .and_then(|r| r.split_whitespace().nth(4))
        .unwrap_or_else(|| panic!("no summary row for {name}: {out}"))
}

#[test]
fn killed_driver_is_restarted_and_the_arm_state_is_continuous() {
    let ns = namespace("restart");
    let task = root().join("tests/e2e/tasks/hold.toml");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
            "--duration",
            "12",
        ],
    );
    l.wait_for("all 6 processes ready");
    let (d1, d2) = (l.ready_pid("driver-1"), l.ready_pid("driver-2"));
    l.wait_for("task   2/2 hold");
    let before = module_theta(&ns, 2);
    assert!(
        (before - 1.2).abs() < 0.05,
        "the arm moved to θ2 = 1.2 first: {before}"
    );
    kill9(d2);
    let ended = l.wait_for("ended  driver-2");
    assert!(
        ended.contains("SIGKILL") && ended.contains("restarting"),
        "{ended}"
    );
    let again = l.wait_for("ready  driver-2");
    assert_ne!(Launcher::pid_of(&again), d2);
    l.wait_for("restarted driver-2");
    let after = module_theta(&ns, 2);
    assert!(
        (after - before).abs() < 0.05,
        "θ2 continuous across the restart: {before} → {after} (q0 is π)"
    );
    assert!(alive(d1), "driver-1 kept running");
    let (code, out) = l.finish();
    // The run ends by --duration inside the 30 s hold: a clean stop, the task not finished.
    assert!(out.contains("task: 1/2 steps"), "{out}");
    assert_eq!(restarts_of(&out, "driver-2"), "1", "one restart: {out}");
    assert!(out.contains("shared memory: clean"), "{out}");
    assert_eq!(code, 1, "an unfinished task is not a success: {out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

#[test]
fn killing_the_launcher_leaves_no_orphan() {
    let ns = namespace("orphan");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "60",
        ],
    );
    l.wait_for("all 6 processes ready");
    let pids: Vec<u32> = l
        .seen
        .iter()
        .filter(|s| s.contains("  ready  "))
        .map(|s| Launcher::pid_of(s))
        .collect();
    assert_eq!(pids.len(), 6);
    assert!(pids.iter().all(|p| alive(*p)));
    kill9(l.child.id());
    let _ = l.child.wait();
    let end = std::time::Instant::now() + pbt_test_support::WATCHDOG;
    while pids.iter().any(|p| alive(*p)) && std::time::Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
    }
    let orphans: Vec<u32> = pids.iter().copied().filter(|p| alive(*p)).collect();
    assert!(
        orphans.is_empty(),
        "children outlived the launcher: {orphans:?}"
    );
    // The next launch in the same namespace cleans the dead nodes' resources and runs (its
    // launch slot free again).
    drop(l);
    let mut again = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "1",
        ],
    );
    let (code, out) = again.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("shared memory: clean"), "{out}");
}

#[test]
fn bad_config_is_refused_before_anything_starts() {
    let dir = pbt_test_support::TempDir::new("e2e-badcfg");
    let cfg = dir.join("bad.toml");
    std::fs::write(
        &cfg,
        "name = \"bad\"\nunits = [{ size = \"large\" }, { size = \"medium\", theta_max = 9.0 }]\n",
    )
    .unwrap();
    let mut l = Launcher::start(cfg.to_str().unwrap(), &["--rerun", "off"]);
    let (code, out) = l.finish();
    assert_eq!(code, 2, "{out}");
    assert!(
        out.contains("bad.toml:2: unit 2 (medium): field `theta_max`"),
        "{out}"
    );
    assert!(!out.contains("ready"), "nothing may start: {out}");
    let cfg2 = dir.join("bad_launch.toml");
    std::fs::write(&cfg2, "name = \"bad2\"\nunits = [{ size = \"large\" }]\n[launch]\nrestart = { policy = \"sometimes\" }\n").unwrap();
    let mut l = Launcher::start(cfg2.to_str().unwrap(), &["--rerun", "off"]);
    let (code, out) = l.finish();
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("bad_launch.toml:4:"), "{out}");
    assert!(!out.contains("ready"), "{out}");
}

#[test]
fn driver_plugin_is_hot_swapped_and_a_broken_one_refused_while_the_arm_runs() {
    let ns = namespace("swap");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "8",
        ],
    );
    l.wait_for("all 6 processes ready");
    let bin = pbt_test_support::bin_dir();
    let swap = |lib: &str| {
        std::process::Command::new(bin.join("pbt"))
            .args([
                "driver",
                "swap",
                "--namespace",
                &ns,
                "--module",
                "1",
                "--plugin",
            ])
            .arg(bin.join(lib))
            .output()
            .expect("pbt driver swap")
    };
    let ok = swap("libpbt_plugin_sim.so");
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(text.starts_with("ok: sim"), "{text}");
    for broken in [
        "libpbt_plugin_testing_wrong_abi.so",
        "libpbt_plugin_testing_missing_symbol.so",
        "libpbt_plugin_testing_panic_configure.so",
    ] {
        let r = swap(broken);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{broken}: {err}");
        assert!(
            err.contains("refused") && err.contains("running plugin keeps driving"),
            "{broken}: {err}"
        );
    }
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert_eq!(
        restarts_of(&out, "driver-1"),
        "0",
        "no restart: the running plugin kept the arm: {out}"
    );
}

#[test]
fn launch_records_an_rrd_that_rerun_reads_back() {
    let (_, dir, rrd, code, out) = recorded_task("rrd", "short.toml");
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains(&format!("recording: {}", rrd.display())),
        "{out}"
    );
    let check = pbt_test_support::output_in_slot(
        std::process::Command::new(pbt_test_support::python())
            .arg(root().join("tests/e2e/check_launch_rrd.py"))
            .arg(&rrd)
            .arg("2"),
    )
    .expect("python3 with rerun-sdk (run the tests with tools/test, which provisions it)");
    assert!(
        check.status.success(),
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `pbt estop` latches every module of a running arm and `--clear` releases it, each counted
/// only when the modules' states show it; the arm holds meanwhile.
#[test]
fn pbt_estop_latches_and_clears_every_module() {
    let ns = namespace("estop");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "60",
        ],
    );
    l.wait_for("all 6 processes ready");
    let pbt = |args: &[&str]| {
        std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
            .args(args)
            .args(["--namespace", &ns, "--config"])
            .arg(root().join(ARM))
            .output()
            .expect("pbt")
    };
    let flags = |module: usize| -> u64 {
        let out = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
            .args([
                "echo",
                &format!("module/{module}/state"),
                "--json",
                "--count",
                "1",
            ])
            .args(["--timeout", "5", "--namespace", &ns])
            .output()
            .expect("pbt echo");
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        text.split("\"fault_flags\":")
            .nth(1)
            .and_then(|t| t.split([',', '}']).next())
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or_else(|| panic!("no fault_flags in {text}"))
    };
    let out = pbt(&["estop"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("module 1: e-stop latched") && text.contains("module 2: e-stop latched"));
    for m in [1, 2] {
        assert_ne!(flags(m) & 64, 0, "module {m} shows ESTOP (bit 6)");
    }
    // A driver host killed while e-stopped comes back e-stopped.
    let d1 = l.ready_pid("driver-1");
    kill9(d1);
    l.wait_for("driver-1 restarts with its e-stop latched");
    l.wait_for("restarted driver-1");
    assert_ne!(flags(1) & 64, 0, "the latch survived the restart");
    let out = pbt(&["estop", "--clear"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for m in [1, 2] {
        assert_eq!(flags(m) & 64, 0, "module {m} released");
    }
    // An orderly stop (SIGINT) leaves nothing behind.
    let _ = std::process::Command::new("kill")
        .args(["-INT", &l.child.id().to_string()])
        .status();
    let (_, out) = l.finish();
    assert!(out.contains("shared memory: clean"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// Sends `signal` (e.g. "-STOP") to `pid`.
fn signal(pid: u32, signal: &str) {
    let ok = std::process::Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .expect("kill")
        .success();
    assert!(ok, "kill {signal} {pid}");
}

/// The arm config with a `[launch]` table appended, in a fresh folder (its scene file named by
/// its absolute path, since a relative one is relative to the config's folder), removed when
/// the returned guard drops.
fn config_with(tag: &str, launch: &str) -> (pbt_test_support::TempDir, std::path::PathBuf) {
    let configs = root().join("configs");
    let text = std::fs::read_to_string(root().join(ARM))
        .expect("arm config")
        .replace("\"scenes/", &format!("\"{}/scenes/", configs.display()))
        .replace("\"tasks/", &format!("\"{}/tasks/", configs.display()));
    let dir = pbt_test_support::TempDir::new(&format!("e2e-{tag}"));
    let path = dir.join("arm.toml");
    // The arm config has a `[launch]` table already: the test's lines go into it.
    let text = if text.contains("\n[launch]\n") {
        text.replacen("\n[launch]\n", &format!("\n[launch]\n{launch}\n"), 1)
    } else {
        format!("{text}\n[launch]\n{launch}\n")
    };
    std::fs::write(&path, text).unwrap();
    (dir, path)
}

#[test]
fn a_hung_process_gets_sigterm_first_then_sigkill_and_is_restarted() {
    let ns = namespace("hung");
    // A grace long enough that a loaded machine still stops the resumed driver in order.
    let (_dir, cfg) = config_with("hung", "stop_grace_s = 6.0");
    let mut l = Launcher::start(
        cfg.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "60",
        ],
    );
    l.wait_for("all 6 processes ready");
    // A stopped driver host is alive but silent. Let it go on after the SIGTERM: it handles it
    // and stops in order (exit code 0), which still counts as a failure and is restarted.
    let d1 = l.ready_pid("driver-1");
    signal(d1, "-STOP");
    let hung = l.wait_for("hung   driver-1");
    assert!(
        hung.contains("no heartbeat") && hung.contains("SIGTERM"),
        "{hung}"
    );
    signal(d1, "-CONT");
    let ended = l.wait_for("ended  driver-1");
    assert!(
        ended.contains("exit code 0")
            && ended.contains("after it hung")
            && ended.contains("restarting"),
        "an orderly stop after SIGTERM: {ended}\n{}",
        l.seen.join("\n")
    );
    l.wait_for("restarted driver-1");
    // A stopped process cannot act on SIGTERM: SIGKILL follows after stop_grace_s.
    let k = l.ready_pid("kinematics");
    let d2 = l.ready_pid("driver-2");
    signal(k, "-STOP");
    l.wait_for("hung   kinematics");
    l.wait_for("kill   kinematics");
    let ended = l.wait_for("ended  kinematics");
    assert!(ended.contains("SIGKILL"), "{ended}");
    l.wait_for("restarted kinematics");
    assert!(alive(d2), "driver-2 kept running through both");
    // A hang-up (the terminal went away) stops the arm in order, like Ctrl-C: the drivers end
    // their loops themselves (exit code 0) instead of dying with the launcher.
    let _ = std::process::Command::new("kill")
        .args(["-HUP", &l.child.id().to_string()])
        .status();
    let (_, out) = l.finish();
    assert!(out.contains("signal received, shutting down"), "{out}");
    let stopped = out
        .lines()
        .find(|r| r.contains("stopped driver-2"))
        .unwrap_or_else(|| panic!("{out}"));
    assert!(stopped.contains("exit code 0"), "{stopped}");
    assert!(out.contains("shared memory: clean"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

#[test]
fn restarts_back_off_and_the_launch_gives_up_after_max_restarts() {
    let ns = namespace("giveup");
    let (_dir, config) = config_with("giveup", "restart = { max_restarts = 2, backoff_ms = 400 }");
    let mut l = Launcher::start(
        config.to_str().unwrap(),
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--idle",
            "--duration",
            "120",
        ],
    );
    l.wait_for("all 6 processes ready");
    let mut waits = Vec::new();
    for n in 0..3 {
        let pid = l.ready_pid("kinematics");
        kill9(pid);
        let ended = l.wait_for("ended  kinematics");
        if n == 2 {
            assert!(ended.contains("no restarts left"), "{ended}");
            break;
        }
        let t0 = std::time::Instant::now();
        l.wait_for("ready  kinematics");
        waits.push(t0.elapsed());
        l.wait_for(&format!("restarted kinematics (restart {})", n + 1));
    }
    // 400 ms before the first restart, doubled before the second.
    assert!(waits[0] >= Duration::from_millis(400), "{waits:?}");
    assert!(waits[1] >= Duration::from_millis(800), "{waits:?}");
    let (code, out) = l.finish();
    assert_eq!(code, 1, "{out}");
    assert!(
        out.contains("kinematics: giving up after 2 restart(s)"),
        "{out}"
    );
    assert!(out.contains("shared memory: clean"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// The newest sample of a topic as `pbt echo --json` decodes it from shared memory.
fn echo_json(ns: &str, topic: &str) -> serde_json::Value {
    let out = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
        .args([
            "echo",
            topic,
            "--json",
            "--count",
            "1",
            "--timeout",
            "5",
            "--namespace",
            ns,
        ])
        .output()
        .expect("pbt echo");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| {
            panic!(
                "no sample of {topic}: {text} {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    serde_json::from_str(line).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn the_drivers_run_in_one_world_and_a_killed_world_resumes_where_the_arm_was() {
    let ns = namespace("world");
    let task = root().join("tests/e2e/tasks/hold.toml");
    let mut l = Launcher::start(
        ARM,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
            "--duration",
            "20",
        ],
    );
    l.wait_for("all 6 processes ready");
    let world = l.ready_pid("world");
    l.wait_for("task   2/2 hold");
    // What the drivers measure is the world's state: θ₂ of module 2 is the world's q[3] (to
    // the encoder's step), where the task put it.
    let q = floats(&echo_json(&ns, "world/state")["q"]);
    let theta2 = module_theta(&ns, 2);
    assert!((q[3] - 1.2).abs() < 0.05, "world q = {q:?}");
    assert!(
        (theta2 - q[3]).abs() < 1e-3,
        "module 2 θ {theta2} vs world {}",
        q[3]
    );
    kill9(world);
    let ended = l.wait_for("ended  world");
    assert!(
        ended.contains("SIGKILL") && ended.contains("restarting"),
        "{ended}"
    );
    l.wait_for("resumed from 2 measured state(s)");
    l.wait_for("restarted world");
    // The drivers lost the world and held their modules.
    let held = l
        .seen
        .iter()
        .filter(|s| s.contains("driver error, holding until reset") && s.contains("world"))
        .count();
    assert_eq!(held, 2, "both modules held:\n{}", l.seen.join("\n"));
    let q2 = floats(&echo_json(&ns, "world/state")["q"]);
    for (a, b) in q.iter().zip(&q2) {
        assert!(
            (a - b).abs() < 0.01,
            "the world resumed where the arm was: {q:?} → {q2:?}"
        );
    }
    // The operator clears the hold; the modules follow the new world again.
    let clear = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
        .args(["estop", "--clear", "--namespace", &ns, "--config", ARM])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        clear.status.success(),
        "{}{}",
        String::from_utf8_lossy(&clear.stdout),
        String::from_utf8_lossy(&clear.stderr)
    );
    let m2 = echo_json(&ns, "module/2/state");
    assert_eq!(m2["fault_flags"], 0, "{m2}");
    let q3 = floats(&echo_json(&ns, "world/state")["q"]);
    assert!(
        (m2["theta_rad"].as_f64().unwrap() - q3[3]).abs() < 1e-3,
        "{m2} vs {q3:?}"
    );
    let (code, out) = l.finish();
    assert!(out.contains("task: 1/2 steps"), "{out}");
    assert_eq!(restarts_of(&out, "world"), "1", "one restart: {out}");
    assert!(out.contains("shared memory: clean"), "{out}");
    assert_eq!(code, 1, "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// Where the task's `line` ("task   6/7 bottle rests at (") says the object came to rest.
fn rest_point(out: &str, line: &str) -> [f64; 3] {
    let rest = out
        .lines()
        .find_map(|l| l.split(line).nth(1))
        .unwrap_or_else(|| panic!("no {line:?} line: {out}"));
    let xyz: Vec<f64> = rest
        .split(')')
        .next()
        .unwrap()
        .split(", ")
        .map(|v| v.parse().unwrap())
        .collect();
    [xyz[0], xyz[1], xyz[2]]
}

/// Reads `rrd` back with the rerun SDK (`check_world_rrd.py`): the movable `object` drawn and
/// ending moved by `offset` (within 5 mm), no contact expected. `dir` holds the expectation.
fn check_object_in_recording(
    dir: &std::path::Path,
    rrd: &std::path::Path,
    object: &str,
    offset: [f64; 3],
) {
    let expect = dir.join("expect.json");
    let text = serde_json::json!({
        "world_last": { object: offset },
        "straight": false,
        "expect_contact": false,
        "tolerance_m": 0.005,
    });
    std::fs::write(&expect, text.to_string()).unwrap();
    let check = pbt_test_support::output_in_slot(
        std::process::Command::new(pbt_test_support::python())
            .arg(root().join("crates/nodes/logger/tests/check_world_rrd.py"))
            .arg(rrd)
            .arg(&expect),
    )
    .expect("python3 with rerun-sdk");
    assert!(
        check.status.success(),
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
}

/// The wrist config's default task (configs/tasks/ur5_cavity_demo.toml): over the gap, into the
/// box with the wrist bending, the part grasped, brought out and put on the table; the
/// recording shows it there.
#[test]
fn the_wrist_demo_takes_the_part_out_of_the_cavity_and_puts_it_on_the_table() {
    let ns = namespace("cavity");
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("run.rrd");
    // The demo's path passes the cavity's back block closely: beside other launches on a
    // 2-core machine (world 30 % of its steps missed) the tool touched it and the arm stopped.
    let mut l = Launcher::start_alone(
        "configs/pbt_wrist_ur5.toml",
        &["--namespace", &ns, "--record", rrd.to_str().unwrap()],
    );
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 8/8 steps"), "{out}");
    assert!(
        out.contains("task   3/8 turn into the box to the part"),
        "{out}"
    );
    assert!(out.contains("task   4/8 holding part (0.10 kg)"), "{out}");
    let xyz = rest_point(&out, "task   7/8 part rests at (");
    let off = ((xyz[0] - 0.35).powi(2) + (xyz[1] + 0.45).powi(2) + xyz[2].powi(2)).sqrt();
    assert!(off < 0.01, "{xyz:?}: {out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    // The part's bounding box was centred at (0.561, −0.012, 0.145); on the table (top z = 0)
    // its centre is at (0.35, −0.45, 0.03).
    check_object_in_recording(&dir, &rrd, "part", [-0.211, -0.438, -0.115]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The same demonstration with the wrist on the Dynamixel plugin (configs/pbt_wrist_ur5_dxl.toml):
/// the real Protocol 2.0 driver on simulated servos behind a pseudo-terminal, moved by the
/// world. What the module reports went through the servos' registers: whole position counts.
#[test]
fn the_wrist_demo_runs_on_the_dynamixel_driver() {
    let ns = namespace("cavity-dxl");
    let mut l = Launcher::start_alone(
        "configs/pbt_wrist_ur5_dxl.toml",
        &["--namespace", &ns, "--rerun", "off"],
    );
    let driving = l.wait_for("dynamixel 0.1.0 driving at 1000 Hz");
    assert!(driving.contains("pbt-driver-host[module 1]"), "{driving}");
    l.wait_for("task   4/8 holding part");
    let m1 = echo_json(&ns, "module/1/state");
    let count = std::f64::consts::TAU / 4096.0;
    for m in m1["motors"].as_array().unwrap() {
        let p = m["position_rad"].as_f64().unwrap();
        let k = p / count;
        assert!(
            (k - k.round()).abs() < 1e-6,
            "{p} rad is not a whole count: {m1}"
        );
    }
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 8/8 steps"), "{out}");
    let xyz = rest_point(&out, "task   7/8 part rests at (");
    let off = ((xyz[0] - 0.35).powi(2) + (xyz[1] + 0.45).powi(2) + xyz[2].powi(2)).sqrt();
    assert!(off < 0.01, "{xyz:?}: {out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

#[test]
fn the_ur5_host_joints_are_planned_executed_on_the_world_and_measured() {
    let ns = namespace("ur5");
    let task = root().join("tests/e2e/tasks/ur5_host.toml");
    let mut l = start_task("configs/pbt_wrist_ur5.toml", &ns, &task);
    l.wait_for("ready  host");
    l.wait_for("task   2/3 hold");
    // The step counted only once the measured joints, the UR5's among them, were at its goal.
    let h = echo_json(&ns, "host/state");
    let q = floats(&h["q"]);
    let want = [0.4, -1.3, 1.3];
    for (j, w) in want.iter().enumerate() {
        assert!(
            (q[j] - w).abs() < 0.05,
            "host joint {j}: {} vs {w} ({h})",
            q[j]
        );
    }
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 3/3 steps"), "{out}");
    let goal_err = max_goal_error(&out);
    assert!(goal_err <= 20.0, "goal error {goal_err} mrad: {out}");
    assert!(out.contains("shared memory: clean"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

#[test]
fn the_default_demo_grasps_places_and_folds_and_a_grasp_on_nothing_or_a_place_in_the_air_fails() {
    let ns = namespace("grasp");
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("run.rrd");
    let mut l = Launcher::start(
        ARM,
        &["--namespace", &ns, "--record", rrd.to_str().unwrap()],
    );
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    // The recording shows the bottle where the world put it: on the side table, moved by
    // (0, −0.33) − (0.33045, 0) in x, y and not in z (it stands on a surface as high as the table).
    check_object_in_recording(&dir, &rrd, "bottle", [-0.33045, -0.33, 0.0]);
    std::fs::remove_dir_all(&dir).unwrap();
    // Every topic at full rate in at most 100 B per joint-sample (the logger's own count: the
    // file's bytes over two joints per module state recorded).
    let per = out
        .split(" B per joint-sample")
        .next()
        .and_then(|s| s.rsplit(", ").next())
        .and_then(|s| s.trim().parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no 'B per joint-sample' in the logger's summary: {out}"));
    eprintln!("the default demo recorded {per} B per joint-sample");
    assert!(per <= 100.0, "{per} B per joint-sample: {out}");
    // The config's `[launch] task`: configs/tasks/two_module_demo.toml.
    assert!(out.contains("task: 7/7 steps"), "{out}");
    assert!(out.contains("task   3/7 bend over the screen"), "{out}");
    // Counted only because the world reported the bottle between the fingers, then resting on
    // the side table (its top is at z = 0.258) within 10 mm of the place.
    assert!(
        out.contains("task   4/7 holding bottle (0.30 kg) at 60.0 mm"),
        "{out}"
    );
    let xyz = rest_point(&out, "task   6/7 bottle rests at (");
    let off = ((xyz[0] - 0.0).powi(2) + (xyz[1] + 0.33).powi(2) + (xyz[2] - 0.258).powi(2)).sqrt();
    assert!(off < 0.01, "{xyz:?}: {out}");
    assert!(out.contains("task   7/7 fold back into the box"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let ns = namespace("place-air");
    let task = root().join("tests/e2e/tasks/place_in_air.toml");
    let mut l = start_task(ARM, &ns, &task);
    let (code, out) = l.finish();
    assert_ne!(code, 0, "{out}");
    assert!(out.contains("task: 4/5 steps"), "{out}");
    // Nothing under it there: it fell to the floor, 258 mm below the place.
    let rest = rest_point(&out, "step 5: bottle came to rest at (");
    assert!(
        (rest[0] + 0.33).abs() < 0.002 && rest[1].abs() < 0.002 && rest[2].abs() < 1e-9,
        "on the floor under the place: {rest:?}: {out}"
    );
    assert!(out.contains("258 mm from the place"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let ns = namespace("grasp-air");
    let task = root().join("tests/e2e/tasks/grasp_nothing.toml");
    let mut l = start_task(ARM, &ns, &task);
    let (code, out) = l.finish();
    assert_ne!(code, 0, "{out}");
    assert!(out.contains("task: 1/2 steps"), "{out}");
    assert!(
        out.contains("step 2: the gripper closed on nothing"),
        "{out}"
    );
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// The gravity torques `pbt torque` computes for `config` in `modes` at `q`, with `extra`
/// arguments (e.g. `--payload 0.3`).
fn gravity_of(config: &str, modes: &str, q: &[f64], extra: &[&str]) -> Vec<f64> {
    let q = q
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let out = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
        .args([
            "torque", "--config", config, "--modes", modes, "--q", &q, "--json",
        ])
        .args(extra)
        .current_dir(root())
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["gravity_nm"].as_f64().unwrap())
        .collect()
}

/// The MyActuator plugin on its simulated bus (configs/two_module_arm_can_sim.toml): the real
/// CAN driver's frames, the world's coupled physics. Its measured state is the world's true
/// state, and module 1's holding current carries unit 2's weight.
#[test]
fn the_can_driver_drives_the_coupled_world() {
    const CONFIG: &str = "configs/two_module_arm_can_sim.toml";
    let ns = namespace("canworld");
    let task = root().join("tests/e2e/tasks/can_world_hold.toml");
    // Two simulated CAN buses in a debug build take half a core: beside other launches on a
    // 2-core machine the world starved (3430 of 17 619 steps missed) and the bend never ended.
    let mut l = Launcher::start_alone(
        CONFIG,
        &[
            "--namespace",
            &ns,
            "--rerun",
            "off",
            "--task",
            task.to_str().unwrap(),
        ],
    );
    l.wait_for("ready  world");
    l.wait_for("task   3/3 hold");
    std::thread::sleep(Duration::from_millis(2500));
    let w = echo_json(&ns, "world/state");
    let m1 = echo_json(&ns, "module/1/state");
    let q = floats(&w["q"]);
    let (phi, theta) = (
        m1["phi_rad"].as_f64().unwrap(),
        m1["theta_rad"].as_f64().unwrap(),
    );
    // What the CAN driver measured (0.01° encoder steps through the protocol) is the world's.
    assert!(
        (phi - q[0]).abs() < 1e-3 && (theta - q[1]).abs() < 1e-3,
        "module 1 ({phi}, {theta}) vs world {q:?}"
    );
    assert!((q[1] - 0.6).abs() < 0.02, "bent: {q:?}");
    // Holding torque of the bending drive from its two X4-24 motors' currents (k_t = 1.9 N·m/A,
    // r_rev = 2, shared equally): τ_θ = r_rev · k_t · (|i₁| + |i₂|).
    let motors = m1["motors"].as_array().unwrap();
    let i: f64 = motors[3..5]
        .iter()
        .map(|m| m["current_a"].as_f64().unwrap().abs())
        .sum();
    let held = 2.0 * 1.9 * i;
    let coupled = gravity_of(CONFIG, "BP", &q, &[])[1].abs();
    let alone = gravity_of("configs/single_large.toml", "B", &q[..2], &[])[1].abs();
    println!("held {held:.3} N·m, g(q) coupled {coupled:.3}, alone {alone:.3}, q {q:?}");
    assert!(
        coupled > 1.5 * alone,
        "unit 2 matters: {coupled} vs {alone}"
    );
    assert!(
        (held - coupled).abs() < 0.15 * coupled,
        "held {held} N·m vs g(q) of the coupled arm {coupled} (a module alone: {alone})"
    );
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 3/3 steps"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// Gravity torques `pbt torque` computes at `q` with `payload` on the two-module arm (BB).
fn gravity_with(q: &[f64], payload: f64) -> Vec<f64> {
    gravity_of(ARM, "BB", q, &["--payload", &payload.to_string()])
}

#[test]
fn the_feed_forward_carries_what_the_gripper_holds() {
    let ns = namespace("payload");
    let task = root().join("tests/e2e/tasks/grasp_hold.toml");
    let mut l = start_task(ARM, &ns, &task);
    l.wait_for("holding bottle (0.30 kg)");
    l.wait_for("task   5/5 hold");
    std::thread::sleep(Duration::from_millis(1500));
    let g = echo_json(&ns, "gripper/state");
    assert_eq!(g["holding"], 1, "{g}");
    let m1 = echo_json(&ns, "module/1/state");
    let m2 = echo_json(&ns, "module/2/state");
    let d = echo_json(&ns, "dynamics");
    let q: Vec<f64> = [&m1, &m2]
        .iter()
        .flat_map(|m| {
            [
                m["phi_rad"].as_f64().unwrap(),
                m["theta_rad"].as_f64().unwrap(),
            ]
        })
        .collect();
    let tau = floats(&d["joint_torque_nm"]);
    let (with, without) = (gravity_with(&q, 0.3), gravity_with(&q, 0.0));
    assert!(
        (with[1] - without[1]).abs() > 0.3,
        "the bottle matters: {with:?} vs {without:?}"
    );
    assert!(
        (tau[1] - with[1]).abs() < 0.05 && (tau[3] - with[3]).abs() < 0.05,
        "feed-forward {tau:?} vs g(q) with the bottle {with:?} (without {without:?}) at {q:?}"
    );
    let (code, out) = l.finish();
    assert!(out.contains("task: 5/5 steps"), "{out}");
    assert_eq!(code, 0, "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
}

/// `pbt dxl sim --namespace` serves servos that the arm's world moves: a goal written to the
/// bending servo over the Protocol 2.0 line turns the world's joint, and Present Position reads
/// the world's pose back. The world is the real `pbt-sim-world` of a one-unit wrist arm.
#[test]
fn pbt_dxl_sim_serves_servos_that_the_world_moves() {
    let ns = namespace("dxlworld");
    let dir = std::env::temp_dir().join(&ns);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("wrist.toml");
    std::fs::write(
        &config,
        "name = \"wrist\"\nunits = [{ size = \"small\" }]\nmodes = \"B\"\n",
    )
    .unwrap();
    let bin = pbt_test_support::bin_dir();
    let mut world = Reaped(
        std::process::Command::new(bin.join("pbt-sim-world"))
            .arg("--config")
            .arg(&config)
            .args(["--namespace", &ns])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // Its first line comes once its socket is bound.
    let said = std::io::BufRead::lines(std::io::BufReader::new(world.0.stderr.take().unwrap()))
        .next()
        .unwrap()
        .unwrap();
    assert!(said.contains("pbt-sim-world: 1 module(s)"), "{said}");
    let link = dir.join("ttyDXL");
    let mut sim = Reaped(
        std::process::Command::new(bin.join("pbt"))
            .args([
                "dxl",
                "sim",
                "--servos",
                "3",
                "--namespace",
                &ns,
                "--seconds",
                "60",
            ])
            .arg("--port-link")
            .arg(&link)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(sim.0.stdout.take().unwrap()));
    let first = lines.next().unwrap().unwrap();
    assert!(
        first.contains("moved by the world at") && first.contains("as module 1"),
        "{first}"
    );
    let dxl = |args: &[&str]| {
        let out = std::process::Command::new(bin.join("pbt"))
            .arg("dxl")
            .args(args)
            .arg("--port")
            .arg(&link)
            .output()
            .unwrap();
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(out.status.success(), "pbt dxl {args:?}: {said}");
        said
    };
    let present = |id: &str| -> i64 {
        let said = dxl(&["read", "--id", id, "present_position"]);
        said.split("Present Position = ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{said}"))
    };
    // The world's initial pose (θ = 0 in B) is the servos' centre.
    assert!((present("3") - 2048).abs() <= 1, "at rest");
    for id in ["1", "2", "3"] {
        dxl(&["write", "--id", id, "torque_enable", "1"]);
    }
    // 200 counts on the bending servo: θ = 200 · 2π/4096 = 0.3068 rad (r_rev = 1).
    dxl(&["write", "--id", "3", "goal_position", "2248"]);
    let start = std::time::Instant::now();
    while (present("3") - 2248).abs() > 5 {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the world's joint did not follow"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let w = echo_json(&ns, "world/state");
    let q = floats(&w["q"]);
    let want = 200.0 * std::f64::consts::TAU / 4096.0;
    assert!(
        (q[1] - want).abs() < 0.01,
        "world θ {} vs {want}: {w}",
        q[1]
    );
    signal(sim.0.id(), "-TERM");
    assert!(sim.0.wait().unwrap().success());
    signal(world.0.id(), "-TERM");
    assert!(world.0.wait().unwrap().success());
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A child process killed and reaped when the test ends, passed or not.
struct Reaped(std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One lockstep run of the default demo: its output, module 1's states as `pbt echo --json`
/// printed them (by sequence number), and each driver host's `(count, digest)` line.
fn lockstep_demo(
    tag: &str,
    busy_threads: usize,
    record_ipc: Option<&std::path::Path>,
) -> (String, BTreeMap<u64, String>, Vec<String>) {
    let ns = namespace(tag);
    // Alone: a lockstep run goes flat out (a core's worth of processes or more), and the loaded one
    // adds busy threads; beside them other tests' free-running launches missed their
    // deadlines (a world silent for 100 ms).
    let mut args = vec!["--namespace", &ns, "--rerun", "off", "--lockstep"];
    if let Some(path) = record_ipc {
        args.extend(["--record-ipc", path.to_str().unwrap()]);
    }
    let mut l = Launcher::start_alone(ARM, &args);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let busy: Vec<_> = (0..busy_threads)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    l.wait_for("processes ready");
    // Into a file: a pipe nobody reads fills after ~90 states and stops the echo.
    let path = std::env::temp_dir().join(format!("{ns}.echo.jsonl"));
    let file = std::fs::File::create(&path).unwrap();
    let mut echo = std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
        .args(["echo", "module/1/state", "--json"])
        .args(["--namespace", &ns])
        .stdout(file)
        .spawn()
        .expect("pbt echo");
    // Every state is out once the task's last step is done (the world's clock then holds):
    // the echo stops before the launch checks that the arm left nothing in shared memory.
    l.wait_for("task   7/7 done");
    pbt_test_support::term(echo.id());
    echo.wait().expect("pbt echo");
    let echoed = std::fs::read_to_string(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    for b in busy {
        b.join().unwrap();
    }
    let (code, out) = l.finish();
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("task: 7/7 steps"), "{out}");
    assert!(shm_files(&ns).is_empty(), "{:?}", shm_files(&ns));
    let states = echoed
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("echo prints JSON");
            (
                v["header"]["sequence"].as_u64().expect("sequence"),
                l.to_string(),
            )
        })
        .collect();
    let digests = out
        .lines()
        .filter(|l| l.contains("lockstep: ") && l.contains("digest"))
        .map(|l| l.split("]: ").nth(1).unwrap_or(l).to_string())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    (out, states, digests)
}

#[test]
fn two_lockstep_runs_of_the_demo_publish_the_same_module_states_bit_for_bit_one_under_load() {
    // The first run also records its IPC: the bottle's mass is identified from it below.
    let mcap = std::env::temp_dir().join(format!("{}.mcap", namespace("lockstep-a-ipc")));
    let (out_a, states_a, digests_a) = lockstep_demo("lockstep-a", 0, Some(&mcap));
    let (out_b, states_b, digests_b) = lockstep_demo("lockstep-b", 2, None);
    // Each driver host hashed every state it published: the same count and hash per module.
    assert_eq!(digests_a.len(), 2, "{out_a}");
    assert_eq!(digests_a, digests_b, "{out_a}\n----\n{out_b}");
    // In lockstep the dynamics process computes from each published state before the drivers'
    // next turn: no cycle applies a feed-forward of an older state, in either run.
    for out in [&out_a, &out_b] {
        let lines: Vec<&str> = out
            .lines()
            .filter(|l| l.contains("feed-forward from the previous cycle's state"))
            .collect();
        assert_eq!(lines.len(), 2, "{out}");
        for l in lines {
            assert!(l.contains("from an older one in 0,"), "{l}");
        }
    }
    // And what another process read from shared memory: every state both echoes caught is the
    // same text, signs of zero included.
    let common: Vec<_> = states_a
        .keys()
        .filter(|k| states_b.contains_key(k))
        .collect();
    assert!(
        common.len() > 5_000,
        "{} of {} / {} states in both",
        common.len(),
        states_a.len(),
        states_b.len()
    );
    for k in common {
        assert_eq!(states_a[k], states_b[k], "state {k}");
    }
    // The stamps are the world's simulated time: 1 ms apart from the lockstep epoch (1 s).
    let first = states_a.values().next().unwrap();
    let v: serde_json::Value = serde_json::from_str(first).unwrap();
    let (seq, stamp) = (
        v["header"]["sequence"].as_u64().unwrap(),
        v["header"]["stamp_ns"].as_u64().unwrap(),
    );
    assert_eq!(stamp, 1_000_000_000 + seq * 1_000_000, "{first}");
    // The payload alone, from the samples while the gripper held the bottle (lifting it and
    // carrying it to the side table): the world's bottle is 0.30 kg (configs/scenes/demo.toml),
    // the arm's bodies and friction are the config's.
    let o = pbt_test_support::output_in_slot(
        std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
            .arg("identify")
            .arg(&mcap)
            .args(["-c", root().join(ARM).to_str().unwrap()])
            .args(["--payload", "--holding", "--modes", "BB", "--json"]),
    )
    .unwrap();
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&said).unwrap();
    let bottle = scene_object_mass("configs/scenes/demo.toml", "bottle");
    assert_eq!(v["gripper_reported_kg"].as_f64(), Some(bottle), "{said}");
    let (mass, std, seconds) = (
        v["payload_kg"].as_f64().unwrap(),
        v["std_kg"].as_f64().unwrap(),
        v["duration_s"].as_f64().unwrap(),
    );
    eprintln!(
        "payload: {mass:.4} ± {std:.4} kg from {seconds:.1} s holding the {bottle} kg bottle"
    );
    assert!(seconds > 2.0, "{said}");
    assert!(
        (mass - bottle).abs() < 0.05 * bottle,
        "the held bottle identified at {mass} ± {std} kg, the world's is {bottle} kg: {said}"
    );
    // Every BB sample instead, most of them without the bottle: far from it.
    let all = pbt_test_support::output_in_slot(
        std::process::Command::new(pbt_test_support::bin_dir().join("pbt"))
            .arg("identify")
            .arg(&mcap)
            .args(["-c", root().join(ARM).to_str().unwrap()])
            .args(["--payload", "--modes", "BB", "--json"]),
    )
    .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&all.stdout).unwrap();
    let mixed = v["payload_kg"].as_f64().unwrap();
    assert!((mixed - bottle).abs() > 0.2 * bottle, "{v}");
    std::fs::remove_file(&mcap).unwrap();
}

/// The mass of the movable object `name` in a scene file.
fn scene_object_mass(scene: &str, name: &str) -> f64 {
    pbt_scene::load(root().join(scene))
        .unwrap()
        .objects
        .iter()
        .find(|o| o.name == name)
        .and_then(|o| o.mass)
        .unwrap_or_else(|| panic!("no mass of {name} in {scene}"))
}

//! `pbt record` and `pbt replay` (the recorder crate does the work; `--rerun` starts the pure
//! nodes here).

use anyhow::{bail, Context, Result};
use pbt_recorder::cli::{RecordArgs, ReplayArgs};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

pub fn record(args: &RecordArgs) -> Result<ExitCode> {
    pbt_recorder::cli::record(args, &mut std::io::stdout().lock())
}

pub fn replay(args: &ReplayArgs) -> Result<ExitCode> {
    if !args.rerun {
        return pbt_recorder::cli::replay(args, &mut std::io::stdout().lock());
    }
    let Some(config) = &args.config else {
        bail!("--rerun needs the recording's arm config (--config FILE)");
    };
    let ns = match &args.namespace.namespace {
        Some(n) => pbt_msgs::Namespace::for_arm(n)?,
        None => pbt_msgs::Namespace::for_arm(&format!("rerun-{}", std::process::id()))?,
    };
    let bin = std::env::current_exe()?
        .parent()
        .map(std::path::Path::to_path_buf)
        .context("where the pbt programs are")?;
    let mut nodes = Nodes(Vec::new());
    for program in ["pbt-kinematics-node", "pbt-dynamics-node"] {
        let path = bin.join(program);
        let child = Command::new(&path)
            .arg("--config")
            .arg(config)
            .args(["--namespace", ns.arm(), "--lockstep"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| {
                format!(
                    "starting {} (build it with `cargo build -p {program}`)",
                    path.display()
                )
            })?;
        nodes.0.push(child);
    }
    let opts = pbt_recorder::RerunOptions::new(&args.input);
    let report = pbt_recorder::rerun(&ns, &opts, &mut |line| eprintln!("pbt replay: {line}"))
        .with_context(|| format!("re-running the pure nodes on {}", args.input.display()))?;
    drop(nodes);
    pbt_recorder::cli::print_rerun(&report, args.json, &mut std::io::stdout().lock())
}

/// The re-run's processes: stopped (SIGTERM, then SIGKILL after 5 s) however the re-run ends.
struct Nodes(Vec<Child>);

impl Drop for Nodes {
    fn drop(&mut self) {
        for c in &self.0 {
            pbt_launcher::process::signal(c, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        for c in &mut self.0 {
            while c.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            if c.try_wait().ok().flatten().is_none() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

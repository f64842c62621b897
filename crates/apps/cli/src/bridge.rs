//! `pbt bridge`: runs `pbt-bridge` (next to `pbt`) in this process's place, so that signals
//! and the exit code are its own.

use anyhow::Context;
use std::os::unix::process::CommandExt as _;
use std::process::ExitCode;

/// `pbt bridge …`: every argument goes to `pbt-bridge` (`pbt bridge --help` lists them).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct BridgeArgs {
    /// `pbt-bridge`'s arguments.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

pub fn bridge(a: &BridgeArgs) -> anyhow::Result<ExitCode> {
    let program = std::env::current_exe()?
        .parent()
        .map(|d| d.join("pbt-bridge"))
        .context("where the pbt programs are")?;
    let e = std::process::Command::new(&program).args(&a.args).exec();
    Err(e).with_context(|| {
        format!(
            "starting {} (build it with `cargo build -p pbt-bridge`)",
            program.display()
        )
    })
}

//! `pbt-recorder`: the IPC recorder process of `pbt launch --record-ipc FILE` (the same as
//! `pbt record`).

use clap::Parser;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "pbt-recorder",
    version,
    about = "Record an arm's IPC topics into MCAP"
)]
struct Args {
    #[command(flatten)]
    record: pbt_recorder::cli::RecordArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match pbt_recorder::cli::record(&args.record, &mut std::io::stdout()) {
        Ok(code) => code,
        Err(e) => {
            pbt_ipc::say!("pbt-recorder: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/*! `pbt-can`: decode and encode MyActuator CAN frames, and serve a simulated bus.

```text
pbt-can decode 141#A400F401A08C0000          # or: candump -L can0 | pbt-can decode [--json]
pbt-can encode position --id 1 --deg 360 --dps 500
pbt-can sim-bus --socket /tmp/pbt-can.sock --config module.toml
```
*/

use clap::Parser;
use pbt_plugin_myactuator_can::cli::{run, CanCommand};
use std::process::ExitCode;

/// MyActuator CAN bus tools.
#[derive(Parser)]
#[command(name = "pbt-can", version, about)]
struct Args {
    #[command(subcommand)]
    cmd: CanCommand,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let stdin = std::io::stdin().lock();
    let stdout = std::io::stdout().lock();
    match run(&args.cmd, stdin, stdout) {
        // Frames that could not be decoded make `decode` exit 1 (after printing every line).
        Ok(Some(s)) if s.invalid + s.unreadable > 0 => ExitCode::from(1),
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            {
                return ExitCode::SUCCESS;
            }
            eprintln!("pbt-can: {e:#}");
            ExitCode::from(2)
        }
    }
}

//! The `pbt` command: kinematics queries and URDF export on an arm config.

mod args;
mod bridge;
mod driver;
mod dxl;
mod identify;
mod ipc;
mod kin;
mod launch;
mod plan;
mod plot;
mod record;
mod simulate;
mod torque;
mod workspace;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = args::Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            if is_broken_pipe(&e) {
                return ExitCode::SUCCESS;
            }
            eprintln!("pbt: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn run(cli: args::Cli) -> anyhow::Result<ExitCode> {
    use args::Command as C;
    match cli.command {
        C::Fk(a) => kin::fk(&a),
        C::Jacobian(a) => kin::jacobian(&a),
        C::Ik(a) => kin::ik(&a),
        C::Urdf(a) => kin::urdf(&a),
        C::Batch(a) => kin::batch(&a),
        C::Launch(a) => launch::launch(&a),
        C::Torque(a) => torque::torque(&a),
        C::Driver(c) => driver::driver(&c),
        C::Estop(a) => driver::estop(&a),
        C::Can(c) => driver::can(&c),
        C::Dxl(c) => dxl::dxl(&c),
        C::TorqueMap(a) => torque::torque_map(&a),
        C::Topics(a) => ipc::topics(&a),
        C::Echo(a) => ipc::echo(&a),
        C::Hz(a) => ipc::hz(&a),
        C::Nodes(a) => ipc::nodes(&a),
        C::Workspace(a) => workspace::workspace(&a),
        C::Plan(a) => plan::plan(&a),
        C::Simulate(a) => simulate::simulate(&a),
        C::Excite(a) => identify::excite(&a),
        C::Identify(a) => identify::identify_cmd(&a),
        C::Record(a) => record::record(&a),
        C::Replay(a) => record::replay(&a),
        C::Bridge(a) => bridge::bridge(&a),
    }
}

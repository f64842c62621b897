//! Command-line arguments.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// pbt: modular foldable manipulators built from Prismatic-Bending Transformable joints.
#[derive(Debug, Parser)]
#[command(name = "pbt", version, about, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Forward kinematics: every named frame and the end effector.
    Fk(Query),
    /// Translational (and geometric) Jacobian and manipulability.
    Jacobian(JacobianArgs),
    /// Inverse kinematics: every configuration reaching a target position.
    Ik(IkArgs),
    /// URDF of the equivalent serial chain (prismatic units frozen at their θ).
    Urdf(Query),
    /// Many queries in one process: JSON lines on stdin, one JSON line out each.
    Batch(ArmArgs),
    /// Joint and motor torques with margins to the rated and peak torques.
    Torque(crate::torque::TorqueArgs),
    /// Sweep θ of one unit and show where lifting becomes infeasible.
    TorqueMap(crate::torque::TorqueMapArgs),
    /// Talk to a running driver host: hot-swap its plugin, reset an e-stop.
    #[command(subcommand)]
    Driver(crate::driver::DriverCommand),
    /// Latch the e-stop of a running arm's modules (`--clear` releases it through each
    /// module's driver service); done when every module's state shows it.
    Estop(crate::driver::EStopArgs),
    /// MyActuator CAN tools: decode candump/cansend frames, encode requests.
    #[command(subcommand)]
    Can(pbt_myactuator_protocol::cli::CanCommand),
    /// Dynamixel Protocol 2.0 tools: decode and encode packets, serve simulated servos on a
    /// pseudo-terminal
    #[command(subcommand)]
    Dxl(crate::dxl::DxlCommand),
    /// Bring up the whole arm: drivers, kinematics, dynamics, planner, logger (simulated by default).
    Launch(crate::launch::LaunchArgs),
    /// List the arm's services with type, publishers and subscribers.
    Topics(crate::ipc::TopicsArgs),
    /// Print decoded samples of a topic.
    Echo(crate::ipc::EchoArgs),
    /// Measure the rate and jitter of a topic.
    Hz(crate::ipc::HzArgs),
    /// List the arm's nodes: alive, dead, cleaned up.
    Nodes(crate::ipc::NodesArgs),
    /// Workspace analysis among obstacles (the paper's Fig. 8): reachable points, voxels,
    /// connected components, region counts, manipulability; tables, JSON, PNG, rerun.
    Workspace(crate::workspace::WorkspaceArgs),
    /// A collision-free path among a scene's obstacles, switching modes where that helps.
    Plan(crate::plan::PlanArgs),
    /// Integrate the coupled forward dynamics alone (no processes) and print every step.
    Simulate(crate::simulate::SimulateArgs),
    /// An excitation trajectory for identification: a periodic Fourier series within the
    /// arm's limits and scene, optimised for the regressor's condition number.
    Excite(crate::identify::ExciteArgs),
    /// Identify the arm's dynamics (masses, inertias, friction) from a recording of its motion.
    Identify(crate::identify::IdentifyArgs),
    /// Record every topic of a running arm into an MCAP file (or `--info FILE` on one).
    Record(pbt_recorder::cli::RecordArgs),
    /// Publish a recording back into an arm, with its timing; `--rerun`: re-run the
    /// kinematics and dynamics on a lockstep recording and compare bit for bit.
    Replay(pbt_recorder::cli::ReplayArgs),
    /// Reach an arm from another machine over iceoryx2's Zenoh tunnel: its state read-only,
    /// commands only when allowed (runs `pbt-bridge`; `pbt bridge --help`).
    Bridge(crate::bridge::BridgeArgs),
}

#[derive(Debug, Args, Clone)]
pub struct ArmArgs {
    /// Arm config (TOML). By default, the paper's two-module arm.
    #[arg(long, short = 'c', env = "PBT_CONFIG")]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Args, Clone)]
pub struct Query {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Mode string, unit 1 first (e.g. BP). By default, the config's modes.
    #[arg(long, short = 'm')]
    pub modes: Option<String>,
    /// Joint values [rad], comma-separated: q_host…, φ1, θ1, φ2, θ2, … By default, the config's q0.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub q: Option<Vec<f64>>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args, Clone)]
pub struct JacobianArgs {
    #[command(flatten)]
    pub query: Query,
    /// Also print the 6×n geometric Jacobian.
    #[arg(long)]
    pub geometric: bool,
}

#[derive(Debug, Args, Clone)]
pub struct IkArgs {
    #[command(flatten)]
    pub arm: ArmArgs,
    /// Mode string, or `any` to search every mode string. By default, the config's modes.
    #[arg(long, short = 'm')]
    pub modes: Option<String>,
    /// Target position x,y,z [m].
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pub target: Vec<f64>,
    /// Free angle of the closed forms [rad]: θ1 in PP, φ1 in PB, φ2 in BP and BB.
    #[arg(long, allow_hyphen_values = true)]
    pub free: Option<f64>,
    /// Use the numeric solver even where a closed form exists.
    #[arg(long)]
    pub numeric: bool,
    /// Seed of the numeric solver's restarts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Keep clear of this scene (a reference name or a scene file): colliding solutions are
    /// dropped, the others sorted by clearance (the free angles and branches are searched).
    #[arg(long, short = 's')]
    pub scene: Option<String>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

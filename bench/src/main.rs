//! `omm`: the front door of the omm toolbox (README.md).
//!
//! Each subcommand lives in its own module `cmd_<name>.rs` exposing
//! `Args` (a `clap::Args` struct) and `run(Args) -> Result<ExitCode, CliError>`.
//! Adding one is a 3-line change, marked `ADD A SUBCOMMAND` below:
//! `mod cmd_x;`, a variant `X(cmd_x::Args)`, and a match arm.

use clap::Parser;
use std::process::ExitCode;

mod cli;
use cli::CliError;

// ADD A SUBCOMMAND (1/3): its module.
mod cmd_bench;
mod cmd_check;
mod cmd_identify;
mod cmd_model;
mod cmd_monitor;
mod cmd_record;
mod cmd_replay;
mod cmd_ros2;
mod cmd_run;
mod cmd_sim;
mod cmd_trajectory;
mod cmd_tune;
mod cmd_tunnel;

/// omm: adaptive hybrid control of an omnidirectional mobile manipulator.
#[derive(Debug, Parser)]
#[command(name = "omm", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    // ADD A SUBCOMMAND (2/3): its variant (`Sim`, `Bench`, ...). The doc
    // comment is the one-line summary in `omm --help`.
    /// Check scenarios, controller configurations, sweeps and waypoint files without running anything.
    Check(cmd_check::Args),
    /// Evaluate the unified model (M, C, G, bias, J0, J0⁺) at one state; print JSON.
    Model(cmd_model::Args),
    /// Simulate Section IV in one process (AHC vs CTC); CSV, summary.json, plots.
    Sim(cmd_sim::Args),
    /// Tune a controller's gains by simulation on perturbed copies of a scenario; tuned TOML and report.
    Tune(cmd_tune::Args),
    /// Launch omm-plant and omm-controller as two processes over iceoryx2; summary, latencies, plots.
    Run(cmd_run::Args),
    /// Benchmark omm's timing against cyclictest and a raw iceoryx2 ping-pong; RESULTS.md, .hgrm, plots.
    Bench(cmd_bench::Args),
    /// The flight record of a run: recover a killed run's record, export it.
    Record(cmd_record::Args),
    /// Re-run the law over a controller record; compare every command bit for bit.
    Replay(cmd_replay::Args),
    /// Command a running omm-controller --reference trajectory: send a waypoint file (CSV or TOML).
    Trajectory(cmd_trajectory::Args),
    /// Watch a running robot live: TUI, or --json lines, or --once (omm/<robot>/status).
    Monitor(cmd_monitor::Args),
    /// The robot's own dynamic parameters from its flight record; `excite` writes the trajectory to record.
    Identify(cmd_identify::Args),
    /// Relay telemetry between iceoryx2 domains/hosts over Zenoh (runs omm-tunnel; see docs/monitor.md).
    Tunnel(cmd_tunnel::Args),
    /// ROS 2 bridge: /joint_states, /diagnostics, tracking error; JointTrajectory in with a flag (docs/ros2.md).
    Ros2(cmd_ros2::Args),
}

/// Exit status: 0 ok, 1 runtime failure, 2 usage or configuration error
/// (README "Exit codes"); 130 after Ctrl-C.
fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("omm: {e}");
            ExitCode::from(e.code())
        }
    }
}

fn run() -> Result<ExitCode, CliError> {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return cli::clap_exit(e),
    };
    match cli.command {
        // ADD A SUBCOMMAND (3/3): its dispatch.
        Command::Check(args) => cmd_check::run(args),
        Command::Model(args) => cmd_model::run(args),
        Command::Run(args) => cmd_run::run(args),
        Command::Sim(args) => cmd_sim::run(args),
        Command::Tune(args) => cmd_tune::run(args),
        Command::Bench(args) => cmd_bench::run(args),
        Command::Trajectory(args) => cmd_trajectory::run(args),
        Command::Record(args) => cmd_record::run(args),
        Command::Replay(args) => cmd_replay::run(args),
        Command::Monitor(args) => cmd_monitor::run(args),
        Command::Tunnel(args) => cmd_tunnel::run(args),
        Command::Ros2(args) => cmd_ros2::run(args),
        Command::Identify(args) => cmd_identify::run(args),
    }
}

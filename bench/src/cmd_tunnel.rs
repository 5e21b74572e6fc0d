//! `omm tunnel …`: runs `omm-tunnel` (the `omm-tunnel` crate, built on its
//! own: `cargo build --release -p omm-tunnel`) with the same arguments.
//! It lives in its own crate because Zenoh is a large dependency that the
//! robot's processes never need (docs/monitor.md).

use crate::cli::CliError;
use std::process::ExitCode;

/// `omm tunnel` arguments: passed to `omm-tunnel` unchanged (`omm tunnel --help`).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct Args {
    /// Arguments of omm-tunnel, e.g. --export --domain A --listen tcp/127.0.0.1:7447
    /// (between hosts: tls/… with --tls-cert, --tls-key, --tls-ca, --tls-peer-cn).
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ARGS"
    )]
    args: Vec<String>,
}

/// What to do when omm-tunnel is not built.
const HOW: &str = "omm-tunnel is not built: run `cargo build --release -p omm-tunnel` \
     (its own crate: Zenoh takes a while to build; docs/monitor.md), then \
     `omm tunnel --help` shows its options";

pub fn run(args: Args) -> Result<ExitCode, CliError> {
    use std::os::unix::process::CommandExt;
    let Some(exe) =
        omm_bench::procs::sibling("omm-tunnel").or_else(|| omm_bench::procs::on_path("omm-tunnel"))
    else {
        if args.args.iter().any(|a| a == "--help" || a == "-h") {
            // Help is not an error: what the command is, and how to get it.
            println!(
                "omm tunnel: relays telemetry between iceoryx2 domains/hosts over Zenoh by \
                 running omm-tunnel with the same arguments.\n{HOW}"
            );
            return Ok(ExitCode::SUCCESS);
        }
        return Err(CliError::msg(HOW));
    };
    // Replaces this process: signals and the exit status are omm-tunnel's.
    let e = std::process::Command::new(&exe).args(&args.args).exec();
    Err(CliError::msg(format!("cannot run {}: {e}", exe.display())))
}

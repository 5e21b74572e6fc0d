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

pub fn run(args: Args) -> Result<ExitCode, CliError> {
    use std::os::unix::process::CommandExt;
    let exe = omm_bench::procs::sibling("omm-tunnel")
        .or_else(|| omm_bench::procs::on_path("omm-tunnel"))
        .ok_or_else(|| {
            CliError::msg(
                "omm-tunnel is not built: run `cargo build --release -p omm-tunnel` \
                 (its own crate: Zenoh takes a while to build)",
            )
        })?;
    // Replaces this process: signals and the exit status are omm-tunnel's.
    let e = std::process::Command::new(&exe).args(&args.args).exec();
    Err(CliError::msg(format!("cannot run {}: {e}", exe.display())))
}

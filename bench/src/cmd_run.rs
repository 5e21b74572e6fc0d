//! `omm run`: the two-process pipeline (controller + plant over iceoryx2).
//!
//! STUB until issue 4 lands: it says so and exits with status 2; it does not
//! pretend to run anything.

use crate::cli::CliError;
use std::process::ExitCode;

/// Arguments of `omm run` (none yet).
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Prints that the pipeline is not built yet; exit status 2.
pub fn run(_args: Args) -> Result<ExitCode, CliError> {
    eprintln!(
        "omm run: the two-process pipeline is not built yet (issue 4); meanwhile try `omm sim` / `omm model`"
    );
    Ok(ExitCode::from(2))
}

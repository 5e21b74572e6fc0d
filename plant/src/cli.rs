//! Command-line parsing common to the processes built on the bridge
//! runtime (`omm-plant`, a Rust hardware bridge, and `omm-pingpong` in
//! omm-bench, which depends on this crate): not in the loop.
//!
//! It lives here rather than in `omm-shared` so that the model/ABI crate
//! does not depend on clap, and rather than in a crate of its own because
//! it is one function that every user already reaches through
//! `omm-plant` (`omm-controller` parses its flags with clap directly, merged with its config file).

use std::process::ExitCode;

/// Parses the command line into `T` (clap's `try_parse`). `--help` and
/// `--version` print as clap prints them and give `Err(ExitCode::SUCCESS)`;
/// any other error gives `Err(usage(message))`, where `message` is the first
/// line of clap's error without its `error: ` prefix (no usage block).
pub fn parse_args<T: clap::Parser>(usage: impl FnOnce(String) -> ExitCode) -> Result<T, ExitCode> {
    T::try_parse().map_err(|e| {
        use clap::error::ErrorKind;
        if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        let text = e.render().to_string();
        let first = text.lines().next().unwrap_or("invalid arguments");
        usage(first.strip_prefix("error: ").unwrap_or(first).to_string())
    })
}

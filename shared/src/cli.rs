//! Command-line parsing common to the omm processes (`omm-plant`,
//! `omm-pingpong`): not in the loop.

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

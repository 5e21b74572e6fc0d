//! What the subcommands have in common: the one-line error type and the
//! parsers of the arguments several subcommands take (`--params`, vectors).

use omm_shared::RobotParams;
use std::fmt;
use std::path::Path;
use std::process::ExitCode;

/// Exit status of a usage or configuration error (a bad argument, a bad
/// file), in every omm binary (README "Exit codes").
pub const EXIT_USAGE: u8 = 2;
/// Exit status of a runtime failure (IPC, a peer, I/O, a failed check).
pub const EXIT_FAILURE: u8 = 1;

/// A user-facing error: one line, naming the argument (or file and field)
/// at fault, and its exit status ([`EXIT_USAGE`] for [`CliError::arg`],
/// [`EXIT_FAILURE`] for [`CliError::msg`]). `main` prints `omm: <message>`.
pub struct CliError(String, u8);

impl CliError {
    /// A usage or configuration error about the argument `arg` (e.g. `--q`): exit 2.
    pub fn arg(arg: &str, message: impl fmt::Display) -> Self {
        Self(one_line(&format!("{arg}: {message}")), EXIT_USAGE)
    }

    /// A usage or configuration error not tied to one argument: exit 2.
    pub fn usage(message: impl fmt::Display) -> Self {
        Self(one_line(&message.to_string()), EXIT_USAGE)
    }

    /// A runtime failure: exit 1.
    pub fn msg(message: impl fmt::Display) -> Self {
        Self(one_line(&message.to_string()), EXIT_FAILURE)
    }

    /// The exit status.
    pub fn code(&self) -> u8 {
        self.1
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Deliberately the message itself.
impl fmt::Debug for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CliError {}

/// Joins the non-empty lines of `s` with single spaces.
fn one_line(s: &str) -> String {
    s.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Handles a clap parse failure: `--help` / `--version` print as usual and
/// exit 0; a usage error becomes one line (without clap's usage block).
pub fn clap_exit(e: clap::Error) -> Result<ExitCode, CliError> {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp
        | ErrorKind::DisplayVersion
        | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            // Prints to stdout (help, version) or stderr, with clap's styling.
            let _ = e.print();
            Ok(if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            })
        }
        _ => {
            let text = e.render().to_string();
            let kept: Vec<&str> = text
                .lines()
                .take_while(|l| !l.starts_with("Usage:"))
                .collect();
            let msg = one_line(&kept.join("\n"));
            Err(CliError::usage(msg.strip_prefix("error: ").unwrap_or(&msg)))
        }
    }
}

/// Parses exactly `N` comma-separated finite numbers, e.g. `--q -1,2,0,0,0,0.5`.
pub fn parse_vec<const N: usize>(arg: &str, text: &str) -> Result<[f64; N], CliError> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(CliError::arg(
            arg,
            format!("expected {N} comma-separated numbers, got {}", parts.len()),
        ));
    }
    let mut out = [0.0; N];
    for (i, (slot, p)) in out.iter_mut().zip(&parts).enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| CliError::arg(arg, format!("element {} is not a number: '{p}'", i + 1)))?;
        if !v.is_finite() {
            return Err(CliError::arg(
                arg,
                format!("element {} is not finite: '{p}'", i + 1),
            ));
        }
        *slot = v;
    }
    Ok(out)
}

/// `--params`: a preset (`nominal` = TABLE I NV, `actual` = TABLE I AV) or a
/// TOML file, validated at load (the error names the file and the field).
pub fn load_params(arg: &str, text: &str) -> Result<RobotParams, CliError> {
    if let Some(p) = RobotParams::preset(text) {
        return Ok(p);
    }
    let path = Path::new(text);
    let looks_like_file = text.ends_with(".toml") || text.contains('/') || path.exists();
    if !looks_like_file {
        return Err(CliError::arg(
            arg,
            format!("unknown preset '{text}' (expected nominal, actual or a FILE.toml)"),
        ));
    }
    RobotParams::from_toml_file(path).map_err(|e| CliError::arg(arg, e))
}

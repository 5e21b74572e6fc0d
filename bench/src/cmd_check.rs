//! `omm check FILE…`: validates scenarios, `omm-controller` configurations,
//! sweep files and waypoint files without running anything — the same
//! loaders the commands use, so a file `omm check` accepts loads there.
//!
//! The kind of each file is told from its content (or forced with
//! `--as`): a `.csv` or a TOML file of `[[point]]` tables is a waypoint
//! file; a TOML file with `controllers` and `[[row]]` a sweep; otherwise
//! the one of scenario and controller configuration whose top-level keys it
//! shares most. Other files (sources, READMEs) are listed as skipped.
//!
//! One line per file (`ok KIND FILE` or the error); exit 0 when every file
//! checked is valid, 2 when one is not (or when nothing could be checked).

use crate::cli::CliError;
use omm_controller::config::ControllerConfig;
use omm_shared::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `omm check`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Files to check (scenario, controller configuration, sweep: `.toml`;
    /// waypoints: `.csv` or `.toml`).
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Check every file as this kind instead of telling it from the content.
    #[arg(long = "as", value_name = "KIND", value_parser = Kind::NAMES)]
    kind: Option<String>,
}

/// What a file is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A scenario (`--scenario FILE`).
    Scenario,
    /// An `omm-controller --config FILE`.
    Config,
    /// An `omm sim --sweep FILE`.
    Sweep,
    /// An `omm trajectory send FILE`.
    Trajectory,
}

impl Kind {
    /// The names `--as` accepts.
    pub const NAMES: [&'static str; 4] = ["scenario", "config", "sweep", "trajectory"];

    fn name(self) -> &'static str {
        match self {
            Self::Scenario => "scenario",
            Self::Config => "config",
            Self::Sweep => "sweep",
            Self::Trajectory => "trajectory",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        match s {
            "scenario" => Some(Self::Scenario),
            "config" => Some(Self::Config),
            "sweep" => Some(Self::Sweep),
            "trajectory" => Some(Self::Trajectory),
            _ => None,
        }
    }
}

/// Same kind of TOML value (table, array, string, …).
fn same_kind(a: &toml::Value, b: &toml::Value) -> bool {
    std::mem::discriminant(a) == std::mem::discriminant(b)
        || matches!(
            (a, b),
            (toml::Value::Integer(_), toml::Value::Float(_))
                | (toml::Value::Float(_), toml::Value::Integer(_))
        )
}

/// Top-level keys of `t` that `reference` has with the same kind of value.
fn shared_keys(t: &toml::Table, reference: &toml::Table) -> usize {
    t.iter()
        .filter(|(k, v)| reference.get(*k).is_some_and(|r| same_kind(v, r)))
        .count()
}

/// The kind of `path` from its name and content; `None` for a file omm does not read.
pub fn kind_of(path: &Path) -> Result<Option<Kind>, String> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ext == "csv" {
        return Ok(Some(Kind::Trajectory));
    }
    if ext != "toml" {
        return Ok(None);
    }
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{origin}: cannot read: {e}"))?;
    let t: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        format!("{origin}: {}", omm_shared::strict::humanize(&e.to_string()))
    })?;
    if t.contains_key("point") {
        return Ok(Some(Kind::Trajectory));
    }
    if t.contains_key("row") || t.contains_key("controllers") {
        return Ok(Some(Kind::Sweep));
    }
    let scen = toml::Table::try_from(Scenario::paper()).map_err(|e| e.to_string())?;
    let cfg = toml::Table::try_from(ControllerConfig::default()).map_err(|e| e.to_string())?;
    let (s, c) = (shared_keys(&t, &scen), shared_keys(&t, &cfg));
    if s == 0 && c == 0 {
        return Err(format!(
            "{origin}: cannot tell what this file is: expected a scenario (name, period_s, \
             [controller], [plant], …), a controller configuration (robot, mode, period_ns, …), \
             a sweep (scenario, controllers, [[row]]) or waypoints ([[point]]); \
             or name the kind with --as {}",
            Kind::NAMES.join("|")
        ));
    }
    Ok(Some(if s >= c { Kind::Scenario } else { Kind::Config }))
}

/// Checks `path` as `kind`; `Ok(detail)` when valid.
pub fn check(path: &Path, kind: Kind) -> Result<String, String> {
    match kind {
        Kind::Scenario => Scenario::from_toml_file(path)
            .map(|s| format!("scenario '{}'", s.name))
            .map_err(|e| e.to_string()),
        Kind::Config => ControllerConfig::load(path)
            .map(|c| format!("{} mode, robot '{}'", c.mode.name(), c.robot))
            .map_err(|e| e.to_string()),
        Kind::Sweep => omm_bench::sweep::load(path)
            .map(|l| format!("{} row(s) × {} controller(s)", l.rows.len(), l.kinds.len())),
        Kind::Trajectory => crate::cmd_trajectory::load(path).map(|p| {
            format!(
                "{} point(s) over {:.3} s",
                p.len(),
                p.last().map_or(0.0, |x| x.t)
            )
        }),
    }
}

/// Runs `omm check`.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let forced = args.kind.as_deref().and_then(Kind::parse);
    let (mut bad, mut checked) = (0usize, 0usize);
    for f in &args.files {
        let kind = match forced.map_or_else(|| kind_of(f), |k| Ok(Some(k))) {
            Ok(Some(k)) => k,
            Ok(None) => {
                println!("skipped {} (not a file omm reads)", f.display());
                continue;
            }
            Err(e) => {
                eprintln!("{e}");
                bad += 1;
                continue;
            }
        };
        checked += 1;
        match check(f, kind) {
            Ok(detail) => println!("ok {} {}: {detail}", kind.name(), f.display()),
            Err(e) => {
                eprintln!("{e}");
                bad += 1;
            }
        }
    }
    if bad > 0 {
        return Err(CliError::usage(format!(
            "{bad} of {} file(s) invalid",
            checked.max(bad)
        )));
    }
    if checked == 0 {
        return Err(CliError::usage(
            "no file to check (scenarios, controller configurations and sweeps are .toml, \
             waypoint files .csv or .toml)",
        ));
    }
    Ok(ExitCode::SUCCESS)
}

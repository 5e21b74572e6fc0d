//! `omm replay FILE.mcap`: re-runs the law over a controller record and
//! compares every command with the recorded one, bit for bit
//! (`docs/recording.md`). Exit 0 only when all are identical and the file
//! is complete; a file cut short (a killed run, a partial copy) says so
//! and exits 1 unless `--partial` accepts what it holds.

use crate::cli::CliError;
use clap::Args as ClapArgs;
use omm_controller::replay::{replay, ReplayOptions};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

/// `omm replay`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// A controller record (`<out>/controller/record.mcap`).
    file: PathBuf,
    /// Replay with this scenario (gains, trajectory) instead of the recorded one.
    #[arg(long, value_name = "FILE")]
    scenario: Option<String>,
    /// Replay with this controller instead of the recorded one.
    /// Accept a record that is cut short: exit 0 when the cycles it holds are identical.
    #[arg(long)]
    partial: bool,
    #[arg(long, value_name = "KIND",
          value_parser = clap::builder::PossibleValuesParser::new(ControllerKind::ALL.map(|k| k.name())))]
    controller: Option<String>,
}

/// Runs `omm replay`.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let scenario = match &args.scenario {
        Some(s) => Some(Scenario::load(s).map_err(|e| CliError::arg("--scenario", e))?),
        None => None,
    };
    let controller = match &args.controller {
        Some(c) => Some(ControllerKind::parse(c).ok_or_else(|| {
            CliError::arg(
                "--controller",
                format!("'{c}' must be one of {}", ControllerKind::names()),
            )
        })?),
        None => None,
    };
    let t0 = std::time::Instant::now();
    let r = replay(
        &args.file,
        &ReplayOptions {
            scenario,
            controller,
        },
    )
    .map_err(CliError::msg)?;
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "replayed {} commands: {} identical",
        r.commands, r.identical
    );
    if let Some(m) = &r.first_mismatch {
        println!(
            "first mismatch: cycle {}, field {}: recorded {}, replayed {}",
            m.cycle, m.field, m.recorded, m.replayed
        );
    }
    println!(
        "{} run, {} trajectory message(s); {:.2} s ({:.0} cycles/s){}",
        r.mode,
        r.trajectories,
        wall,
        r.commands as f64 / wall.max(1e-9),
        match (&r.cut_short, r.damaged) {
            (Some(c), true) =>
                format!("; the file {c}: only the cycles before the damage were replayed"),
            (Some(c), false) => {
                let ring = args.file.with_file_name("record.ring");
                if ring.exists() {
                    format!(
                        "; the file is cut short ({c}): `omm record recover {}` completes it from {}",
                        args.file.parent().map_or(".".into(), |p| p.display().to_string()),
                        ring.display()
                    )
                } else {
                    format!(
                        "; the file is cut short ({c}) and there is no record.ring beside it \
                         to recover the rest from: only the cycles before the cut were replayed"
                    )
                }
            }
            (None, _) => String::new(),
        }
    );
    let cut = r.cut_short.is_some() && !args.partial;
    if cut && !r.damaged {
        eprintln!(
            "omm replay: the record is cut short: exit 1 (--partial accepts the cycles it holds)"
        );
    }
    Ok(
        if r.commands > 0 && r.identical == r.commands && !r.damaged && !cut {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        },
    )
}

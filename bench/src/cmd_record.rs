//! `omm record`: the flight record of a run (`docs/recording.md`).
//!
//! * `omm record recover DIR`: completes `record.mcap` of a killed
//!   `omm-controller` (and `omm-plant`) from its ring file, rewrites
//!   `trajectory.csv` from it and writes the `summary.json` the process
//!   could not. Idempotent. `DIR` is the run's `--out` folder (with
//!   `controller/` and/or `plant/`) or one of those folders.
//! * `omm record export FILE.mcap --csv OUT`: the `trajectory.csv` columns
//!   from a controller record; `--config` / `--scenario` write the run's
//!   configuration and scenario as TOML.

use crate::cli::CliError;
use clap::{Args as ClapArgs, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `omm record`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// Complete the record of a killed process from its ring; write its summary.json.
    Recover {
        /// The run's output folder (containing controller/ and/or plant/), or one of those.
        dir: PathBuf,
    },
    /// Export a controller record: trajectory.csv columns, configuration, scenario.
    Export {
        /// A controller record (`<out>/controller/record.mcap`).
        file: PathBuf,
        /// Write the trajectory.csv columns here.
        #[arg(long, value_name = "OUT")]
        csv: Option<PathBuf>,
        /// One row every N new states [default: the run's log.every].
        #[arg(long, value_name = "N")]
        every: Option<u32>,
        /// Write the run's configuration (TOML) here.
        #[arg(long, value_name = "OUT")]
        config: Option<PathBuf>,
        /// Write the run's scenario (TOML) here.
        #[arg(long, value_name = "OUT")]
        scenario: Option<PathBuf>,
    },
}

/// Runs `omm record`.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    match args.what {
        What::Recover { dir } => recover(&dir),
        What::Export {
            file,
            csv,
            every,
            config,
            scenario,
        } => export(
            &file,
            csv.as_deref(),
            every,
            config.as_deref(),
            scenario.as_deref(),
        ),
    }
}

fn recover(dir: &Path) -> Result<ExitCode, CliError> {
    if !dir.is_dir() {
        return Err(CliError::msg(format!("{}: not a folder", dir.display())));
    }
    let mut parts: Vec<(&str, PathBuf)> = Vec::new();
    for (kind, sub) in [("controller", "controller"), ("plant", "plant")] {
        if dir.join(sub).join("record.ring").exists() {
            parts.push((kind, dir.join(sub)));
        }
    }
    if parts.is_empty() && dir.join("record.ring").exists() {
        let kind = if dir.file_name().is_some_and(|n| n == "plant") {
            "plant"
        } else {
            "controller"
        };
        parts.push((kind, dir.to_path_buf()));
    }
    if parts.is_empty() {
        return Err(CliError::msg(format!(
            "{}: no record.ring here nor in controller/ or plant/: nothing to recover. \
             Recovery reads the ring file a process leaves in its own output folder \
             (<out>/controller/record.ring, <out>/plant/record.ring): give that folder; a \
             copied or cut .mcap alone has no ring to recover from \
             (`omm replay --partial FILE.mcap` replays what it holds)",
            dir.display()
        )));
    }
    for (kind, d) in parts {
        if kind == "controller" {
            let r = omm_controller::recorder::recover_dir(&d).map_err(CliError::msg)?;
            print_recovered(&r.mcap, r.wrote_summary, &d);
            println!(
                "  {} cycles ({} hold, {} law updates), {} commands, ended {}",
                r.summary.cycles,
                r.summary.hold_cycles,
                r.summary.law_updates,
                r.summary.commands_sent,
                if r.summary.clean_end {
                    "with the final Hold"
                } else {
                    "by a kill (no final Hold)"
                }
            );
        } else {
            let r = omm_plant::recorder::recover_dir(&d).map_err(CliError::msg)?;
            print_recovered(&r.mcap, r.wrote_summary, &d);
            println!(
                "  {} periods, {} in the safe state",
                r.summary.periods, r.summary.safe_state_cycles
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn print_recovered(r: &omm_shared::record::file::RecoverReport, wrote: bool, d: &Path) {
    if r.already_complete {
        println!(
            "{}: complete, nothing to recover ({} messages)",
            r.file, r.from_file
        );
    } else {
        let added: u64 = r.from_rings.iter().map(|(_, s)| s.written).sum();
        let torn: u64 = r.from_rings.iter().map(|(_, s)| s.torn).sum();
        let lost: u64 = r.from_rings.iter().map(|(_, s)| s.lost).sum();
        println!(
            "{}: recovered: {} messages from the file, {added} from the ring ({torn} torn, {lost} lost){}",
            r.file,
            r.from_file,
            r.was_cut_short
                .as_ref()
                .map_or(String::new(), |c| format!("; the file {c}"))
        );
    }
    if wrote {
        println!("  wrote {}", d.join("summary.json").display());
    }
}

fn export(
    file: &Path,
    csv: Option<&Path>,
    every: Option<u32>,
    config: Option<&Path>,
    scenario: Option<&Path>,
) -> Result<ExitCode, CliError> {
    if csv.is_none() && config.is_none() && scenario.is_none() {
        return Err(CliError::msg(
            "omm record export: nothing to do: give --csv OUT, --config OUT and/or --scenario OUT",
        ));
    }
    if every == Some(0) {
        return Err(CliError::arg("--every", "must be in 1..=1000000"));
    }
    let (s, info) = omm_controller::recorder::summarize(file, csv, every).map_err(CliError::msg)?;
    for (out, key) in [(config, "config_toml"), (scenario, "scenario_toml")] {
        if let Some(out) = out {
            let text = info.run.metadata.get(key).ok_or_else(|| {
                CliError::msg(format!("{}: the record has no {key}", file.display()))
            })?;
            std::fs::write(out, text)
                .map_err(|e| CliError::msg(format!("{}: {e}", out.display())))?;
            println!("wrote {}", out.display());
        }
    }
    if let Some(c) = csv {
        println!(
            "wrote {} ({} cycles, {} new states{})",
            c.display(),
            s.cycles,
            s.states_received,
            match (&info.cut_short, info.damaged) {
                (Some(m), true) => format!("; the file {m}: exported what precedes the damage"),
                (Some(m), false) =>
                    format!("; the file {m}: run `omm record recover` on its folder"),
                (None, _) => String::new(),
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

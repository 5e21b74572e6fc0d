//! `omm sim`: the in-process simulation of Section IV (controller and plant
//! in one process, step for step as the two processes run in lockstep).

use crate::cli::CliError;
use omm_bench::simrun::{self, Row, SimOptions};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `omm sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `paper` (Section IV, built in) or a scenario TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// One law (`ahc`, `ctc`, `tde`), `both` (AHC and CTC) or `all` (every law).
    #[arg(long, default_value = "both",
          value_parser = clap::builder::PossibleValuesParser::new(
              ControllerKind::ALL.map(|k| k.name()).into_iter().chain(["both", "all"])))]
    controller: String,
    /// Simulated time [s] (default: the scenario's `duration_s`).
    #[arg(long)]
    duration: Option<f64>,
    /// Output directory: `<controller>/trajectory.csv`, `summary.json`, PNG
    /// plots; refused when it holds files unless --force [default: a fresh
    /// out/sim/<UTC timestamp>/, linked as out/sim/latest].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a --out directory that holds another run's files.
    #[arg(long)]
    force: bool,
    /// Write every N-th period to the CSV and plots (statistics use every period).
    #[arg(long, default_value_t = 10)]
    log_every: u64,
    /// Use the learning law as printed in eq. (30) (wrong sign; for comparison only).
    #[arg(long)]
    printed_learning_law: bool,
    /// Run a sweep file (`bench/sweeps/*.toml`: a scenario, controllers and
    /// rows of field overrides) and print its Markdown table; the other
    /// options are ignored.
    #[arg(long, value_name = "FILE")]
    sweep: Option<PathBuf>,
}

/// Runs the simulation(s) and writes the outputs.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    if let Some(file) = &args.sweep {
        let table = omm_bench::sweep::run(file).map_err(|e| CliError::arg("--sweep", e))?;
        print!("{table}");
        return Ok(ExitCode::SUCCESS);
    }
    let scenario = Scenario::load(&args.scenario).map_err(|e| CliError::arg("--scenario", e))?;
    let kinds: Vec<ControllerKind> = match args.controller.as_str() {
        "both" => vec![ControllerKind::Ahc, ControllerKind::Ctc],
        "all" => ControllerKind::ALL.to_vec(),
        s => vec![ControllerKind::parse(s).ok_or_else(|| {
            CliError::arg(
                "--controller",
                format!("'{s}' is not one of {}, both, all", ControllerKind::names()),
            )
        })?],
    };
    let duration = args.duration.unwrap_or(scenario.duration_s);
    if !(duration.is_finite() && duration > 0.0 && duration <= 1e6) {
        return Err(CliError::arg(
            "--duration",
            format!("{duration} must be in (0, 1e6] s"),
        ));
    }
    if args.log_every == 0 {
        return Err(CliError::arg("--log-every", "must be ≥ 1"));
    }
    let out = omm_shared::outdir::run_dir("sim", args.out.as_deref(), args.force)
        .map_err(|e| CliError::arg("--out", e.to_string()))?;

    let mut results = Vec::new();
    let mut all_rows: Vec<(&str, Vec<Row>)> = Vec::new();
    let mut summary = serde_json::Map::new();
    let mut sim_seconds = 0.0;
    let mut wall = 0.0;
    for kind in &kinds {
        let name = kind.name();
        let opts = SimOptions {
            kind: *kind,
            duration_s: duration,
            learning_sign: if args.printed_learning_law { 1.0 } else { -1.0 },
            log_every: args.log_every,
        };
        let mut rows = Vec::with_capacity((duration * 1000.0 / args.log_every as f64) as usize + 2);
        // Simulated time on a terminal (indicatif); nothing when piped.
        let pb = omm_bench::progress::line((duration * 10.0).round() as u64, "{bar:24} {msg}");
        let t0 = Instant::now();
        let mut next_update = 0.0;
        let tracking = simrun::run(&scenario, &opts, |r| {
            rows.push(*r);
            if let Some(pb) = pb.as_ref().filter(|_| r.t >= next_update) {
                next_update = r.t + 0.1;
                pb.set_position((r.t * 10.0).round() as u64);
                pb.set_message(format!("{name}: {:.1}/{duration:.0} s simulated", r.t));
            }
        })
        .map_err(|e| CliError::arg("--scenario", e))?;
        let elapsed = t0.elapsed().as_secs_f64();
        if pb.is_some() {
            omm_bench::progress::finish(pb);
            eprintln!(
                "{name}: done in {elapsed:.2} s ({:.0}× real time)",
                duration / elapsed
            );
        }
        sim_seconds += duration;
        wall += elapsed;
        let dir = out.join(name);
        std::fs::create_dir_all(&dir)
            .map_err(|e| CliError::arg("--out", format!("{}: {e}", dir.display())))?;
        omm_bench::report::write_csv(&dir.join("trajectory.csv"), &rows).map_err(CliError::msg)?;
        let mut entry = omm_bench::report::tracking_json(&tracking);
        entry["wall_s"] = serde_json::json!(elapsed);
        entry["speed_x_realtime"] = serde_json::json!(duration / elapsed);
        summary.insert(name.to_string(), entry);
        results.push((name, tracking));
        all_rows.push((name, rows));
    }
    summary.insert("scenario".into(), serde_json::json!(scenario.name));
    summary.insert("duration_s".into(), serde_json::json!(duration));
    summary.insert("settle_s".into(), serde_json::json!(scenario.settle_s));
    summary.insert(
        "printed_learning_law".into(),
        serde_json::json!(args.printed_learning_law),
    );
    let path = out.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&serde_json::Value::Object(summary)).unwrap() + "\n",
    )
    .map_err(|e| CliError::arg("--out", format!("{}: {e}", path.display())))?;
    let runs: Vec<(&str, &[Row])> = all_rows.iter().map(|(n, r)| (*n, r.as_slice())).collect();
    // An in-process simulation has no Hold or safe-state events to mark.
    let plots = omm_bench::report::error_plots(&out, &runs, scenario.settle_s, &[])
        .map_err(CliError::msg)?;

    println!(
        "omm sim: scenario '{}', {duration} s simulated per controller",
        scenario.name
    );
    print!("{}", omm_bench::report::tracking_table(&results));
    println!(
        "speed: {:.0}× real time ({sim_seconds:.0} s simulated in {wall:.2} s)",
        sim_seconds / wall
    );
    println!("wrote {}", path.display());
    for (n, _) in &results {
        println!("wrote {}", out.join(n).join("trajectory.csv").display());
    }
    for p in plots {
        println!("wrote {p}");
    }
    Ok(ExitCode::SUCCESS)
}

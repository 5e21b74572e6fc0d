//! `omm tune SCENARIO --controller C`: gain selection by simulation
//! (`omm_bench::tune`): writes `DIR/tuned.toml` and `DIR/report.md`.

use crate::cli::CliError;
use omm_bench::tune::{self, TuneOptions};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `omm tune`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `paper` (built in) or a scenario TOML file: its sensors, actuators and
    /// plant are the ones tuned for; its controller values are the starting point.
    scenario: String,
    /// The law tuned: `ctc`, `tde`, `ahc` or `ahc-tde`.
    #[arg(long)]
    controller: String,
    /// Candidates evaluated, the starting point included (each simulated on 3 plants).
    #[arg(long, default_value_t = 64)]
    budget: usize,
    /// Seed of the search (the result depends on it and the budget only).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated time per plant [s] (default: the scenario's `duration_s`).
    #[arg(long)]
    duration: Option<f64>,
    /// Plant perturbation of the two scored copies (0.3 = ±30 %).
    #[arg(long, default_value_t = 0.3)]
    perturb: f64,
    /// Weight of the torque chatter (ln rms Δτ) in the score.
    #[arg(long, default_value_t = 0.25)]
    torque_weight: f64,
    /// Output directory (created): `tuned.toml`, `report.md`.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the tuning.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| CliError::arg("SCENARIO", e))?;
    let kind = ControllerKind::parse(&args.controller).ok_or_else(|| {
        CliError::arg(
            "--controller",
            format!(
                "'{}' is not one of {}",
                args.controller,
                ControllerKind::NAMES
            ),
        )
    })?;
    if !(2..=100_000).contains(&args.budget) {
        return Err(CliError::arg(
            "--budget",
            format!("{} must be in [2, 100000]", args.budget),
        ));
    }
    let duration = args.duration.unwrap_or(scenario.duration_s);
    if !(duration.is_finite() && duration > scenario.settle_s && duration <= 1e5) {
        return Err(CliError::arg(
            "--duration",
            format!(
                "{duration} must be in ({}, 1e5] s (longer than the scenario's settle_s)",
                scenario.settle_s
            ),
        ));
    }
    if !(args.perturb.is_finite() && (0.0..=0.8).contains(&args.perturb)) {
        return Err(CliError::arg(
            "--perturb",
            format!("{} must be in [0, 0.8]", args.perturb),
        ));
    }
    if !(args.torque_weight.is_finite() && (0.0..=10.0).contains(&args.torque_weight)) {
        return Err(CliError::arg(
            "--torque-weight",
            format!("{} must be in [0, 10]", args.torque_weight),
        ));
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| CliError::arg("--out", format!("{}: {e}", args.out.display())))?;
    let opts = TuneOptions {
        kind,
        budget: args.budget,
        seed: args.seed,
        duration_s: duration,
        perturb: args.perturb,
        torque_weight: args.torque_weight,
    };
    let pb = omm_bench::progress::line(
        args.budget as u64,
        "{bar:24} {pos}/{len} candidates ×3 plants on every core, {elapsed}  {msg}",
    );
    let r = tune::tune(&scenario, &opts, &|n, best| {
        if let Some(pb) = &pb {
            pb.set_position(n as u64);
            pb.set_message(format!("best score {best:.4}"));
        }
    })
    .map_err(CliError::msg)?;
    omm_bench::progress::finish(pb);
    let command = format!(
        "omm tune {} --controller {} --budget {} --seed {} --duration {duration} --perturb {} --torque-weight {} --out {}",
        args.scenario,
        kind.name(),
        args.budget,
        args.seed,
        args.perturb,
        args.torque_weight,
        args.out.display()
    );
    let report = r.report(&command, &scenario.name, &opts);
    let toml_text = format!(
        "# Tuned by `{command}` for --controller {} (report.md beside this file).\n{}",
        kind.name(),
        toml::to_string(&r.tuned).map_err(|e| CliError::msg(e.to_string()))?
    );
    for (name, text) in [("tuned.toml", toml_text), ("report.md", report)] {
        let p = args.out.join(name);
        std::fs::write(&p, text)
            .map_err(|e| CliError::arg("--out", format!("{}: {e}", p.display())))?;
    }
    let best = r.best();
    let (e, t) = best.means();
    println!(
        "omm tune: {} on '{}': best score {:.4} (start {:.4}); arm rms {e:.3e} rad, Δτ rms {t:.3e} N·m (geometric means over 3 plants and 3 joints)",
        kind.name(),
        scenario.name,
        best.score,
        r.start().score
    );
    println!("wrote {}", args.out.join("tuned.toml").display());
    println!("wrote {}", args.out.join("report.md").display());
    Ok(ExitCode::SUCCESS)
}

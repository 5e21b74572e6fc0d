//! `omm identify`: the robot's own dynamic parameters from its flight
//! record, and the exciting trajectory to record (`docs/identification.md`).
//!
//! ```text
//! omm identify excite [--out FILE] [--duration S] [--harmonics K] [--seed S] [--period S]
//!                     [--config controller.toml] [--scenario paper|FILE] [--iterations N]
//! omm identify RECORD.mcap [RECORD.mcap…] --out PARAMS.toml [--huber] [--report DIR]
//!                     [--json FILE] [--prior nominal|actual|FILE] [--cutoff-hz F] [--delay N]
//! ```

use crate::cli::{load_params, CliError};
use clap::{Args as ClapArgs, Subcommand};
use omm_bench::ident::excite::{self, Limits};
use omm_bench::ident::regressor::{rod_to_base, Geometry, BASE_NAMES, N_ROD};
use omm_bench::ident::{
    self, Design, Fit, FitOptions, Param, RecordData, Samples, COND_LIMIT, JOINTS,
};
use omm_bench::plot::{line_plot, Curve, BASELINE, OMM};
use omm_controller::config::ControllerConfig;
use omm_shared::scenario::Scenario;
use omm_shared::RobotParams;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `omm identify`.
#[derive(Debug, ClapArgs)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Sub>,
    #[command(flatten)]
    fit: FitArgs,
}

#[derive(Debug, Subcommand)]
enum Sub {
    /// Write an exciting trajectory (finite Fourier series) for `omm trajectory send`.
    Excite(ExciteArgs),
}

#[derive(Debug, ClapArgs)]
struct ExciteArgs {
    /// Output file: CSV, or TOML when it ends in .toml.
    #[arg(long, default_value = "excite.csv")]
    out: PathBuf,
    /// Length [s], rounded up to whole periods.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Harmonics per coordinate (≥ 2).
    #[arg(long, default_value_t = 5)]
    harmonics: usize,
    /// Period of the fundamental [s].
    #[arg(long, default_value_t = 10.0)]
    period: f64,
    /// Seed of the search.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Search steps.
    #[arg(long, default_value_t = 3000)]
    iterations: usize,
    /// Controller configuration whose `[trajectory]` limits the motion keeps to.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Scenario: its `[initial] q` is the start pose, its `controller.model` the geometry.
    #[arg(long, default_value = "paper", value_name = "paper|FILE")]
    scenario: String,
    /// Knot spacing of the file [s] (each knot carries the exact position,
    /// rate and acceleration; the controller's quintics between them match
    /// the series closely).
    #[arg(long, default_value_t = 0.2)]
    knot: f64,
}

#[derive(Debug, ClapArgs)]
struct FitArgs {
    /// Controller or plant records (`<out>/controller/record.mcap`, `<out>/plant/record.mcap`).
    #[arg(required = true)]
    records: Vec<PathBuf>,
    /// The identified parameters (the schema of `omm model --params`).
    #[arg(long, required = true, value_name = "PARAMS.toml")]
    out: Option<PathBuf>,
    /// Robust fit: Huber weights (iteratively reweighted least squares).
    #[arg(long)]
    huber: bool,
    /// Write DIR/report.md and the torque plots DIR/torque_theta{1,2,3}.png.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Write the estimates, standard errors and diagnostics as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Geometry (link lengths, mount) and the parameters that cannot be
    /// identified (platform): default the record's controller model.
    #[arg(long, value_name = "nominal|actual|FILE.toml")]
    prior: Option<String>,
    /// Cut-off of the zero-phase filter [Hz].
    #[arg(long, default_value_t = 30.0)]
    cutoff_hz: f64,
    /// Actuation delay [periods]; default: estimated (0..=4).
    #[arg(long)]
    delay: Option<usize>,
    /// A periodic disturbance torque modelled as nuisance parameters (a
    /// sine and cosine per joint): `auto` (the strongest line in the
    /// residuals, if it explains ≥ 20 % of their variance), `off`, or its
    /// frequency [rad/s].
    #[arg(long, default_value = "auto", value_name = "auto|off|RAD_PER_S")]
    periodic: String,
    /// Leave out the samples before this trajectory time [s] (a start-up
    /// transient, e.g. the paper scenario's swing from q(0) to q_d(0)).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    from: f64,
}

/// Runs `omm identify`.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    match args.command {
        Some(Sub::Excite(a)) => excite_cmd(a),
        None => identify(args.fit),
    }
}

fn excite_cmd(a: ExciteArgs) -> Result<ExitCode, CliError> {
    if a.harmonics < 2 || a.harmonics > 20 {
        return Err(CliError::arg(
            "--harmonics",
            format!("{} must be in [2, 20]", a.harmonics),
        ));
    }
    if !(a.period.is_finite() && a.period >= 1.0 && a.period <= 1000.0) {
        return Err(CliError::arg(
            "--period",
            format!("{} must be in [1, 1000] s", a.period),
        ));
    }
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 1e5) {
        return Err(CliError::arg(
            "--duration",
            format!("{} must be in (0, 1e5] s", a.duration),
        ));
    }
    if !(a.knot.is_finite() && a.knot >= 0.001 && a.knot <= a.period / 4.0) {
        return Err(CliError::arg(
            "--knot",
            format!("{} must be in [0.001, period/4] s", a.knot),
        ));
    }
    let cfg = match &a.config {
        Some(p) => ControllerConfig::load(p).map_err(|e| CliError::arg("--config", e))?,
        None => ControllerConfig::default(),
    };
    let scen = Scenario::load(&a.scenario).map_err(|e| CliError::arg("--scenario", e))?;
    let model = scen
        .controller
        .model
        .resolve("controller.model")
        .map_err(|e| CliError::arg("--scenario", e))?;
    let g = Geometry::of(&model);
    let lim = Limits {
        lo: cfg.trajectory.position_min,
        hi: cfg.trajectory.position_max,
        max_rate: cfg.trajectory.max_rate,
    };
    let q0 = scen.initial.q;
    for i in 0..6 {
        if q0[i] <= lim.lo[i] || q0[i] >= lim.hi[i] {
            return Err(CliError::msg(format!(
                "the start pose q0[{i}] = {} of the scenario lies outside [trajectory] position_min..position_max",
                q0[i]
            )));
        }
    }
    let (f, cond) = excite::design(&g, q0, a.period, a.harmonics, a.seed, &lim, a.iterations);
    let periods = (a.duration / a.period).ceil().max(1.0);
    let span = periods * a.period;
    let paper = excite::paper_cond(&g, span);
    let n = (span / a.knot).round() as usize;
    let toml_out = a.out.extension().is_some_and(|e| e == "toml");
    let mut s = String::new();
    let fmt6 = |v: &[f64; 6]| v.iter().map(|x| format!("{x:.12e}")).collect::<Vec<_>>();
    if toml_out {
        let _ = writeln!(
            s,
            "# omm identify excite: {} harmonics of {} s, {} s, condition number {cond:.1}\n",
            a.harmonics, a.period, span
        );
    } else {
        let _ = writeln!(
            s,
            "# omm identify excite: {} harmonics of {} s, {} s, condition number {cond:.1}",
            a.harmonics, a.period, span
        );
        s.push_str(
            "t,x,y,theta_b,theta1,theta2,theta3,xd,yd,theta_bd,theta1d,theta2d,theta3d,xdd,ydd,theta_bdd,theta1dd,theta2dd,theta3dd\n",
        );
    }
    let mut max_rate_seen = [0.0f64; 6];
    for k in 0..=n {
        let t = k as f64 * a.knot;
        let (q, qd, qdd) = f.eval(t);
        for i in 0..6 {
            max_rate_seen[i] = max_rate_seen[i].max(qd[i].abs());
        }
        if toml_out {
            let _ = writeln!(
                s,
                "[[point]]\nt = {t:.6}\nq = [{}]\nqd = [{}]\nqdd = [{}]\n",
                fmt6(&q).join(", "),
                fmt6(&qd).join(", "),
                fmt6(&qdd).join(", ")
            );
        } else {
            let _ = writeln!(
                s,
                "{t:.6},{},{},{}",
                fmt6(&q).join(","),
                fmt6(&qd).join(","),
                fmt6(&qdd).join(",")
            );
        }
    }
    std::fs::write(&a.out, s).map_err(|e| CliError::msg(format!("{}: {e}", a.out.display())))?;
    println!(
        "wrote {} ({} points, {span} s = {periods} periods of {} s, {} harmonics, seed {})",
        a.out.display(),
        n + 1,
        a.period,
        a.harmonics,
        a.seed
    );
    println!(
        "condition number of the identification regressor (6 link + 9 friction parameters, unit-norm columns): {cond:.1}"
    );
    println!(
        "the paper's sinusoids over the same {span} s: {paper:.3e} ({:.0}× worse; limit of omm identify: {COND_LIMIT})",
        paper / cond
    );
    println!(
        "peak rates [m/s, rad/s]: {} (max_rate {:?})",
        max_rate_seen
            .iter()
            .map(|v| format!("{v:.3}"))
            .collect::<Vec<_>>()
            .join(", "),
        lim.max_rate
    );
    Ok(ExitCode::SUCCESS)
}

/// The chosen delay's samples, design and fits.
struct Solved {
    delay: usize,
    samples: Samples,
    design: Design,
    fit: Fit,
}

fn identify(a: FitArgs) -> Result<ExitCode, CliError> {
    if !(a.cutoff_hz.is_finite() && a.cutoff_hz > 0.1 && a.cutoff_hz < 200.0) {
        return Err(CliError::arg(
            "--cutoff-hz",
            format!("{} must be in (0.1, 200) Hz", a.cutoff_hz),
        ));
    }
    let mut recs: Vec<RecordData> = Vec::new();
    let mut notes: Vec<String> = Vec::new();
    for r in &a.records {
        let d = ident::read(r).map_err(CliError::msg)?;
        if let Some(c) = &d.cut_short {
            notes.push(format!("{} {c}; the complete part was used", d.file));
        }
        recs.push(d);
    }
    let r = identify_records(&a, &recs);
    match (&r, notes.is_empty()) {
        (Err(e), false) => Err(CliError::msg(format!("{e} (note: {})", notes.join("; ")))),
        (Ok(_), false) => {
            for n in &notes {
                println!("note: {n}");
            }
            r
        }
        _ => r,
    }
}

fn identify_records(a: &FitArgs, recs: &[RecordData]) -> Result<ExitCode, CliError> {
    let out = a.out.clone().expect("clap requires --out");
    let prior_name;
    let prior: RobotParams = match &a.prior {
        Some(p) => {
            prior_name = p.clone();
            load_params("--prior", p)?
        }
        None => match recs[0].controller_model {
            Some(m) => {
                prior_name = "the record's controller model".to_string();
                m
            }
            None => {
                prior_name = "nominal (TABLE I NV)".to_string();
                RobotParams::nominal()
            }
        },
    };
    let dt = recs[0].dt;
    if recs.iter().any(|r| (r.dt - dt).abs() > 1e-12) {
        return Err(CliError::msg("the records have different periods"));
    }
    let g = Geometry::of(&prior);
    let opt = FitOptions {
        cutoff_hz: a.cutoff_hz,
        huber: a.huber,
        delay: a.delay,
        from_s: a.from,
        ..FitOptions::default()
    };
    let total: f64 = recs
        .iter()
        .flat_map(|r| r.segments.iter())
        .map(|s| s.t.len() as f64 * dt)
        .sum();
    let min_s = 4.0 / opt.cutoff_hz + 2.0;
    if total < min_s {
        return Err(CliError::msg(format!(
            "too short: {total:.3} s of states in the record(s), need ≥ {min_s:.1} s of motion"
        )));
    }
    let delays: Vec<usize> = match opt.delay {
        Some(d) => vec![d],
        None => (0..=4).collect(),
    };
    let mut best: Option<Solved> = None;
    for d in delays {
        let s = ident::samples(recs, &opt, d);
        let des = ident::design(Param::Rod, &g, &s);
        let f = ident::fit(Param::Rod, &des, &s, opt.huber).map_err(CliError::msg)?;
        let score: f64 = (0..3)
            .map(|j| (f.rms[j] / f.tau_rms[j].max(1e-9)).powi(2))
            .sum();
        let better = best.as_ref().is_none_or(|b| {
            let bs: f64 = (0..3)
                .map(|j| (b.fit.rms[j] / b.fit.tau_rms[j].max(1e-9)).powi(2))
                .sum();
            score < bs
        });
        if better {
            best = Some(Solved {
                delay: d,
                samples: s,
                design: des,
                fit: f,
            });
        }
    }
    let mut sol = best.expect("at least one delay");
    // A periodic disturbance: found in the residuals, or given.
    let periodic: Option<f64> = match a.periodic.as_str() {
        "off" => None,
        "auto" => {
            let r = &sol.design.tau - &sol.fit.predicted;
            let (w, share) = ident::periodic_line(&sol.design, &sol.samples, &r);
            (share >= ident::PERIODIC_MIN_SHARE).then_some(w)
        }
        v => Some(
            v.parse::<f64>()
                .ok()
                .filter(|w| w.is_finite() && *w > 0.0)
                .ok_or_else(|| {
                    CliError::arg(
                        "--periodic",
                        format!("'{v}' must be auto, off or a frequency > 0 [rad/s]"),
                    )
                })?,
        ),
    };
    let mut line_share = 0.0;
    if let Some(w) = periodic {
        let before = (&sol.design.tau - &sol.fit.predicted).norm_squared();
        ident::add_periodic(&mut sol.design, &sol.samples, w);
        sol.fit =
            ident::fit(Param::Rod, &sol.design, &sol.samples, opt.huber).map_err(CliError::msg)?;
        let after = (&sol.design.tau - &sol.fit.predicted).norm_squared();
        line_share = 1.0 - after / before.max(1e-300);
    }
    let fit = &sol.fit;
    // Poorly excited: nearly dependent columns, or link parameters whose
    // standard error is a large part of their value (too little signal).
    let vague: Vec<String> = (0..N_ROD)
        .filter(|&i| fit.se[i].is_nan() || fit.se[i] > ident::REL_SE_LIMIT * fit.theta[i].abs())
        .map(|i| {
            format!(
                "{} (±{:.0} %)",
                omm_bench::ident::regressor::ROD_NAMES[i],
                100.0 * fit.se[i] / fit.theta[i].abs().max(1e-300)
            )
        })
        .collect();
    if fit.cond > COND_LIMIT || !vague.is_empty() {
        let mut why = Vec::new();
        if fit.cond > COND_LIMIT {
            why.push(format!(
                "condition number {:.3e} of the identification regressor exceeds {COND_LIMIT}; cannot tell apart: {}",
                fit.cond,
                fit.weak.join(", ")
            ));
        }
        if !vague.is_empty() {
            why.push(format!(
                "standard error above {:.0} % of the estimate: {}",
                100.0 * ident::REL_SE_LIMIT,
                vague.join(", ")
            ));
        }
        return Err(CliError::msg(format!(
            "poorly excited: {} (record a motion from `omm identify excite`)",
            why.join("; ")
        )));
    }
    // The base parameters (a general centre of mass) as a structural check.
    let mut base_des = ident::design(Param::Base, &g, &sol.samples);
    if let Some(w) = periodic {
        ident::add_periodic(&mut base_des, &sol.samples, w);
    }
    let base = ident::fit(Param::Base, &base_des, &sol.samples, opt.huber).ok();
    let rod: Vec<f64> = (0..N_ROD).map(|i| fit.theta[i]).collect();
    let params = ident::params_of(&prior, &rod).map_err(|e| {
        CliError::msg(format!(
            "physically inconsistent estimate, not written: {e} (estimate {}; condition number {:.1})",
            (0..N_ROD)
                .map(|i| format!("{} = {:.5} ± {:.5}", omm_bench::ident::regressor::ROD_NAMES[i], fit.theta[i], fit.se[i]))
                .collect::<Vec<_>>()
                .join(", "),
            fit.cond
        ))
    })?;
    let fr = ident::friction_of(fit);
    let friction = ident::arm_friction(&fr);
    // The parameter file.
    let mut text = String::new();
    let _ = writeln!(
        text,
        "# omm identify: {} ({} rows, delay {} period(s), condition number {:.1}{})",
        a.records
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        fit.rows.iter().sum::<usize>(),
        sol.delay,
        fit.cond,
        if opt.huber { ", Huber" } else { "" }
    );
    let _ = writeln!(
        text,
        "# identified: link1..3 mass and inertia (± one standard error):"
    );
    for i in 0..N_ROD {
        let _ = writeln!(
            text,
            "#   {} = {:.6} ± {:.6}",
            omm_bench::ident::regressor::ROD_NAMES[i],
            fit.theta[i],
            fit.se[i]
        );
    }
    let _ = writeln!(
        text,
        "# not identifiable from the arm torques (kinematic platform), copied from {prior_name}:\n#   platform.mass, platform.inertia, and the geometry (lengths, radius, wheels, mount)"
    );
    match &friction {
        Ok(f) => {
            let _ = writeln!(
                text,
                "# friction in the [plant.friction] form (paste into a scenario):\n#   scale = 1.0\n#   gain = [{:.6}, {:.6}, {:.6}]\n#   offset = [{:.6}, {:.6}, {:.6}]\n#   viscous = [{:.6}, {:.6}, {:.6}]",
                f.gain[0], f.gain[1], f.gain[2], f.offset[0], f.offset[1], f.offset[2], f.viscous[0], f.viscous[1], f.viscous[2]
            );
        }
        Err(e) => {
            let _ = writeln!(
                text,
                "# friction does not fit the [plant.friction] form: {e}"
            );
        }
    }
    text.push('\n');
    text.push_str(&toml::to_string(&params).map_err(CliError::msg)?);
    std::fs::write(&out, &text).map_err(|e| CliError::msg(format!("{}: {e}", out.display())))?;

    // Console summary.
    println!(
        "identified from {} record(s): {} rows (θ1 {}, θ2 {}, θ3 {}), actuation delay {} period(s){}",
        recs.len(),
        fit.rows.iter().sum::<usize>(),
        fit.rows[0],
        fit.rows[1],
        fit.rows[2],
        sol.delay,
        if opt.delay.is_none() { " (estimated)" } else { "" }
    );
    println!("condition number {:.1} (limit {COND_LIMIT})", fit.cond);
    if let Some(w) = periodic {
        let ni = Param::Rod.n();
        let amp: Vec<String> = (0..3)
            .map(|j| {
                format!(
                    "{:.3}",
                    fit.theta[ni + 2 * j].hypot(fit.theta[ni + 2 * j + 1])
                )
            })
            .collect();
        println!(
            "periodic disturbance modelled at ω = {w:.4} rad/s ({}): amplitude θ1..θ3 {} N·m (record 1), {:.1} % of the residual variance",
            if a.periodic == "auto" { "found in the residuals; --periodic off to leave it out" } else { "--periodic" },
            amp.join(", "),
            100.0 * line_share
        );
    }
    let names = Param::Rod.names();
    for i in 0..names.len() {
        println!(
            "  {:<16} {:>12.6} ± {:.6}",
            names[i], fit.theta[i], fit.se[i]
        );
    }
    println!(
        "residual torque RMS [N·m]: θ1 {:.4}, θ2 {:.4}, θ3 {:.4} (measured torque RMS {:.3}, {:.3}, {:.3})",
        fit.rms[0], fit.rms[1], fit.rms[2], fit.tau_rms[0], fit.tau_rms[1], fit.tau_rms[2]
    );
    println!("wrote {}", out.display());

    if let Some(path) = &a.json {
        let mut o = serde_json::Map::new();
        o.insert("delay".into(), sol.delay.into());
        o.insert("cond".into(), fit.cond.into());
        o.insert("huber".into(), opt.huber.into());
        o.insert("rows".into(), serde_json::json!(fit.rows));
        o.insert("residual_rms".into(), serde_json::json!(fit.rms));
        o.insert("torque_rms".into(), serde_json::json!(fit.tau_rms));
        let mut ps = serde_json::Map::new();
        o.insert(
            "periodic_rad_s".into(),
            periodic.map_or(serde_json::Value::Null, |w| w.into()),
        );
        for i in 0..names.len() {
            ps.insert(
                names[i].clone(),
                serde_json::json!({"value": fit.theta[i], "se": fit.se[i], "se_classical": fit.se_classical[i], "se_block": fit.se_block[i]}),
            );
        }
        o.insert("parameters".into(), ps.into());
        if let Some(b) = &base {
            let bn = Param::Base.names();
            let mut bs = serde_json::Map::new();
            for i in 0..bn.len() {
                bs.insert(
                    bn[i].clone(),
                    serde_json::json!({"value": b.theta[i], "se": b.se[i]}),
                );
            }
            o.insert("base_parameters".into(), bs.into());
            o.insert("base_cond".into(), b.cond.into());
        }
        std::fs::write(
            path,
            serde_json::to_string_pretty(&o).unwrap_or_default() + "\n",
        )
        .map_err(|e| CliError::msg(format!("{}: {e}", path.display())))?;
    }
    if let Some(dir) = &a.report {
        report(
            dir,
            a,
            &sol,
            base.as_ref(),
            &params,
            &prior,
            &prior_name,
            &g,
            &friction,
        )
        .map_err(CliError::msg)?;
        println!("wrote {}", dir.join("report.md").display());
    }
    Ok(ExitCode::SUCCESS)
}

#[allow(clippy::too_many_arguments)]
fn report(
    dir: &Path,
    a: &FitArgs,
    sol: &Solved,
    base: Option<&Fit>,
    params: &RobotParams,
    prior: &RobotParams,
    prior_name: &str,
    g: &Geometry,
    friction: &Result<omm_shared::scenario::ArmFriction, String>,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let fit = &sol.fit;
    let mut md = String::new();
    let _ = writeln!(md, "# Identification report\n");
    let _ = writeln!(
        md,
        "Records: {}. Rows used: {} (θ1 {}, θ2 {}, θ3 {}); actuation delay {} period(s); filter {} Hz (zero phase); {}.\n",
        a.records.iter().map(|p| format!("`{}`", p.display())).collect::<Vec<_>>().join(", "),
        fit.rows.iter().sum::<usize>(),
        fit.rows[0],
        fit.rows[1],
        fit.rows[2],
        sol.delay,
        a.cutoff_hz,
        if a.huber { "Huber IRLS" } else { "weighted least squares" }
    );
    let _ = writeln!(
        md,
        "Condition number of the regressor (unit-norm columns): **{:.1}** (limit {COND_LIMIT}).\n",
        fit.cond
    );
    let _ = writeln!(
        md,
        "## Link parameters (uniform-rod model of `omm model`)\n"
    );
    let _ = writeln!(
        md,
        "| parameter | estimate | standard error | prior ({prior_name}) |\n|---|---|---|---|"
    );
    let pr = omm_bench::ident::regressor::rod_params(prior);
    for i in 0..N_ROD {
        let _ = writeln!(
            md,
            "| {} | {:.6} | {:.6} | {:.6} |",
            omm_bench::ident::regressor::ROD_NAMES[i],
            fit.theta[i],
            fit.se[i],
            pr[i]
        );
    }
    let _ = writeln!(
        md,
        "\nNot identifiable (copied from the prior): `platform.mass` = {}, `platform.inertia` = {}. The platform follows wheel-rate commands through its servos; no platform force or torque is recorded, and `m0`, `I0` (and the arm's total mass) appear in no arm row of the model.\n",
        params.platform.mass, params.platform.inertia
    );
    let _ = writeln!(
        md,
        "## Friction `Δ2 = Fc sgn(θ̇) + Fs sgn(θ̇) e^(−|θ̇|) + Fv θ̇`\n"
    );
    let _ = writeln!(
        md,
        "| joint | Fc [N·m] | Fs [N·m] | Fv [N·m·s/rad] |\n|---|---|---|---|"
    );
    let fr = ident::friction_of(fit);
    let ni = N_ROD;
    for j in 0..3 {
        let _ = writeln!(
            md,
            "| {} | {:.4} ± {:.4} | {:.4} ± {:.4} | {:.4} ± {:.4} |",
            JOINTS[j],
            fr[j][0],
            fit.se[ni + 3 * j],
            fr[j][1],
            fit.se[ni + 3 * j + 1],
            fr[j][2],
            fit.se[ni + 3 * j + 2]
        );
    }
    match friction {
        Ok(f) => {
            let _ = writeln!(
                md,
                "\nAs `[plant.friction]`: `scale = 1`, `gain = {:?}`, `offset = {:?}`, `viscous = {:?}`.\n",
                f.gain, f.offset, f.viscous
            );
        }
        Err(e) => {
            let _ = writeln!(md, "\nNot of the `[plant.friction]` form: {e}.\n");
        }
    }
    if let Some(b) = base {
        let _ = writeln!(md, "## Base parameters (general centre of mass)\n");
        let p = rod_to_base(g)
            * nalgebra::SVector::<f64, N_ROD>::from_iterator(fit.theta.iter().take(N_ROD).copied());
        let _ = writeln!(md, "Condition number {:.1}.\n\n| base parameter | estimate | standard error | from the rod estimate |\n|---|---|---|---|", b.cond);
        for i in 0..BASE_NAMES.len() {
            let _ = writeln!(
                md,
                "| {} | {:.6} | {:.6} | {:.6} |",
                BASE_NAMES[i], b.theta[i], b.se[i], p[i]
            );
        }
        md.push('\n');
    }
    let _ = writeln!(
        md,
        "## Residual torque\n\n| joint | residual RMS [N·m] | measured RMS [N·m] |\n|---|---|---|"
    );
    for j in 0..3 {
        let _ = writeln!(
            md,
            "| {} | {:.4} | {:.4} |",
            JOINTS[j], fit.rms[j], fit.tau_rms[j]
        );
    }
    md.push('\n');
    for j in 0..3 {
        let mut meas = Vec::new();
        let mut pred = Vec::new();
        for i in 0..sol.design.tau.len() {
            if sol.design.joint[i] == j {
                let t = sol.samples.t[sol.design.sample[i]];
                meas.push((t, sol.design.tau[i]));
                pred.push((t, fit.predicted[i]));
            }
        }
        let file = format!("torque_{}.png", JOINTS[j]);
        line_plot(
            &dir.join(&file),
            &format!("{}: measured and predicted torque", JOINTS[j]),
            "t [s]",
            "torque [N·m]",
            &[
                Curve::line("measured", meas, OMM),
                Curve::line("predicted Y θ", pred, BASELINE),
            ],
        )?;
        let _ = writeln!(md, "![{}]({file})\n", JOINTS[j]);
    }
    std::fs::write(dir.join("report.md"), md).map_err(|e| format!("{}: {e}", dir.display()))?;
    Ok(())
}

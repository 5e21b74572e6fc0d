//! `omm run`: the two-process pipeline — `omm-plant` and `omm-controller`
//! over iceoryx2 — launched, waited for, stopped cleanly (also on Ctrl-C)
//! and summarised.
//!
//! Sequence: start the plant (it runs until signalled; `--duration` of
//! `duration + 5 s` is only a safety net), wait until it reports its
//! services, start the controller with `--duration`, wait for it, then
//! SIGTERM the plant (SIGKILL after 5 s). CPUs: see [`cpu_placement`]. Ctrl-C (SIGINT) or SIGTERM to
//! `omm run` SIGTERMs both children and still writes the summary.
//!
//! Outputs in `DIR`: the children's own files (`controller/summary.json`,
//! `controller/trajectory.csv`, `controller/*.hgrm`, `plant/summary.json`,
//! `plant/round_trip.hgrm`), their logs (`controller.log`, `plant.log`:
//! stdout and stderr), the merged `summary.json` and the error plots.

use crate::cli::CliError;
use omm_bench::procs::{self, describe, Proc};
use omm_plant::PLANT_READY_MARK;
use omm_shared::abi::ControllerStatus;
use omm_shared::rt;
use omm_shared::scenario::{ControllerKind, Scenario};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `omm run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// `paper` (Section IV, built in) or a scenario TOML file.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// The arm law: `ahc` (adaptive hybrid control), `ctc` (computed
    /// torque, the baseline) or `tde` (time-delay estimation).
    #[arg(long, default_value = "ahc",
          value_parser = clap::builder::PossibleValuesParser::new(ControllerKind::ALL.map(|k| k.name())))]
    controller: String,
    /// `realtime` (both free-run at 1 kHz), `paced` (the plant's 1 kHz cycle
    /// paces the controller: each state is answered and applied in its own
    /// period) or `lockstep` (deterministic, faster than real time).
    /// Paced is the default: its sense-to-actuate delay is about 1/24 of
    /// realtime's (`omm bench`; the figures are in README.md and bench/RESULTS.md).
    #[arg(long, default_value = "paced",
          value_parser = clap::builder::PossibleValuesParser::new(omm_plant::bridge::Mode::ALL.map(omm_plant::bridge::Mode::name)))]
    mode: String,
    /// Run length [s]: wall-clock in realtime and paced, simulated in lockstep.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    duration: f64,
    /// Output directory: created, or refused when it holds files unless
    /// --force [default: a fresh out/run/<UTC timestamp>/, linked as out/run/latest].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a --out directory that holds another run's files.
    #[arg(long)]
    force: bool,
    /// Robot name in the service names `omm/<robot>/…`.
    #[arg(long, default_value = omm_shared::abi::DEFAULT_ROBOT)]
    robot: String,
    /// iceoryx2 domain (file prefix) of both processes [default: OMM_IOX_PREFIX, else iceoryx2's].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
}

/// The live line of `omm run` on a terminal: elapsed / total, Run/Hold,
/// overruns, faults and the arm's tracking errors, from the controller's
/// `omm/<robot>/status` (its telemetry thread: watching it costs the loop nothing).
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    status: Option<(
        omm_shared::ipc::Receiver<ControllerStatus>,
        omm_shared::ipc::Channel<ControllerStatus>,
        omm_shared::ipc::Node<omm_shared::ipc::Ipc>,
    )>,
    last: Option<ControllerStatus>,
    total_s: f64,
}

impl Progress {
    fn new(robot: &str, total_s: f64) -> Self {
        let bar = omm_bench::progress::line((total_s * 10.0).round() as u64, "{bar:24} {msg}");
        let status = bar.as_ref().and_then(|_| {
            use omm_shared::ipc;
            let cfg = ipc::config().ok()?;
            let node = ipc::create_node("omm-run-progress", &cfg).ok()?;
            let ch = ipc::Channel::<ControllerStatus>::open(
                &node,
                &omm_shared::abi::status_service(robot),
                omm_shared::abi::qos::MAX_PUBLISHERS,
            )
            .ok()?;
            let rx = ch.receiver().ok()?;
            Some((rx, ch, node))
        });
        Self {
            bar,
            status,
            last: None,
            total_s,
        }
    }

    fn update(&mut self, wall_s: f64) {
        let Some(bar) = &self.bar else { return };
        if let Some((rx, _, _)) = &self.status {
            if let Some(s) = rx.newest() {
                self.last = Some(s);
            }
        }
        // Lockstep runs on simulated time: the status's sim time is the progress.
        let t = self
            .last
            .map_or(wall_s, |s| s.sim_time_ns as f64 * 1e-9)
            .min(self.total_s);
        bar.set_position((t * 10.0).round() as u64);
        let msg = match self.last {
            None => format!("{t:.1}/{:.0} s  waiting for the controller's status", self.total_s),
            Some(s) => format!(
                "{t:.1}/{:.0} s  {}  overruns {}  faults {}  error θ1 {:+.4} θ2 {:+.4} θ3 {:+.4} rad",
                self.total_s,
                if s.mode == omm_shared::abi::MODE_RUN {
                    "RUN".to_string()
                } else {
                    format!("HOLD({})", omm_bench::holds::hold_reason_text(s.hold_reason))
                },
                s.overruns,
                s.faults,
                s.error[3],
                s.error[4],
                s.error[5]
            ),
        };
        bar.set_message(msg);
    }

    fn finish(&mut self) {
        omm_bench::progress::finish(self.bar.take());
    }
}

/// How long the plant gets to open its services.
const PLANT_READY: Duration = Duration::from_secs(10);
/// Lines of a child's log shown when it fails.
const TAIL_LINES: usize = 15;

/// Starts a child in its own process group: a Ctrl-C in the terminal
/// reaches only `omm run`, which stops the controller first (final Hold),
/// then the plant.
fn spawn(name: &str, exe: &Path, args: &[String], log: PathBuf) -> Result<Proc, CliError> {
    Proc::spawn(name, exe, args, log, true).map_err(CliError::msg)
}

/// `DIR_OF_THIS_EXE/<name>`, or an error telling how to build it.
fn sibling_binary(name: &str) -> Result<PathBuf, CliError> {
    procs::sibling(name).ok_or_else(|| {
        let me = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("omm"));
        CliError::msg(format!(
            "{name} not found next to {}; run `cargo build --release`",
            me.display(),
        ))
    })
}

fn read_json(path: &Path) -> Result<Value, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// `v[a][b]…`, `Null` when absent.
fn at<'a>(v: &'a Value, path: &[&str]) -> &'a Value {
    path.iter()
        .fold(v, |v, k| v.get(*k).unwrap_or(&Value::Null))
}

/// The five percentiles the summary keeps (plus p99.99 and count when present).
fn percentiles(v: &Value) -> Value {
    let mut m = Map::new();
    for k in ["p50", "p90", "p99", "p999", "p9999", "max", "count"] {
        m.insert(k.into(), at(v, &[k]).clone());
    }
    Value::Object(m)
}

/// The merged `DIR/summary.json`.
fn merge(
    ctl: &Value,
    plant: &Value,
    args: &Args,
    scenario: &str,
    launch_wall_s: f64,
    interrupted: bool,
) -> Value {
    let wall_s = launch_wall_s;
    // Simulated time the controller saw: a number, or `[first, last]` of the
    // states it used.
    let sim = at(ctl, &["sim_time_s"]);
    let sim_s = match sim.as_array().map(|a| a.as_slice()) {
        Some([a, b]) => b.as_f64().unwrap_or(0.0) - a.as_f64().unwrap_or(0.0),
        _ => sim.as_f64().unwrap_or(args.duration),
    };
    // The controller's own loop time when it reports one (start-up excluded).
    let wall_s = at(ctl, &["wall_s"]).as_f64().unwrap_or(wall_s);
    let mut latency = Map::new();
    for k in ["wake", "period", "compute", "state_age"] {
        latency.insert(k.into(), percentiles(at(ctl, &["latency_ns", k])));
    }
    for k in ["round_trip", "sense_to_actuate"] {
        latency.insert(k.into(), percentiles(at(plant, &["latency_ns", k])));
    }
    json!({
        "mode": args.mode,
        "controller": args.controller,
        "scenario": scenario,
        "robot": args.robot,
        "duration_s": args.duration,
        "sim_time_s": sim_s,
        "wall_s": wall_s,
        "launch_wall_s": launch_wall_s,
        "speed_x_realtime": if wall_s > 0.0 { sim_s / wall_s } else { 0.0 },
        "interrupted": interrupted,
        "cycles": at(ctl, &["cycles"]),
        "overruns": at(ctl, &["overruns"]),
        "hold_cycles": at(ctl, &["hold_cycles"]),
        "seq_gaps": at(ctl, &["seq_gaps"]),
        "faults": at(ctl, &["faults"]),
        "loop_allocations": at(ctl, &["loop_allocations"]),
        "law_faults": at(ctl, &["law_faults"]),
        "seq_resets": at(ctl, &["seq_resets"]),
        "period_ns": at(ctl, &["period_ns"]),
        "rss_kb": at(ctl, &["rss_kb"]),
        "tracking": at(ctl, &["tracking"]),
        "latency_ns": Value::Object(latency),
        "plant": {
            "cycles": at(plant, &["cycles"]),
            "overruns": at(plant, &["overruns"]),
            "safe_state_cycles": at(plant, &["safe_state_cycles"]),
            "stale_commands": at(plant, &["stale_commands"]),
            "commands_received": at(plant, &["commands_received"]),
            "states_answered": at(plant, &["states_answered"]),
            "unmatched_commands": at(plant, &["unmatched_commands"]),
            "lockstep_timeouts": at(plant, &["lockstep_timeouts"]),
            "late_answers": at(plant, &["late_answers"]),
            "loop_allocations": at(plant, &["loop_allocations"]),
            "sim_time_s": at(plant, &["sim_time_s"]),
            "wall_s": at(plant, &["wall_s"]),
        },
        "files": {
            "controller_summary": "controller/summary.json",
            "plant_summary": "plant/summary.json",
            "trajectory": "controller/trajectory.csv",
            "round_trip_hgrm": "plant/round_trip.hgrm",
            "sense_to_actuate_hgrm": "plant/sense_to_actuate.hgrm",
        },
    })
}

/// The counters of a merged summary, for [`omm_shared::health::verdict`].
fn health_counters(s: &Value) -> omm_shared::health::Counters {
    let u = |path: &[&str]| at(s, path).as_u64();
    let p = |k: &str| u(&["plant", k]);
    omm_shared::health::Counters {
        loop_allocations: u(&["loop_allocations", "count"]).unwrap_or(0)
            + u(&["plant", "loop_allocations", "count"]).unwrap_or(0),
        law_faults: u(&["law_faults"]).unwrap_or(0),
        faults: u(&["faults"]).unwrap_or(0),
        overruns: u(&["overruns"]).unwrap_or(0) + p("overruns").unwrap_or(0),
        compute_max_ns: u(&["latency_ns", "compute", "max"]).unwrap_or(0),
        period_ns: u(&["period_ns"]).unwrap_or(0),
        seq_gaps: u(&["seq_gaps"]).unwrap_or(0),
        late_answers: p("late_answers"),
        lockstep_timeouts: p("lockstep_timeouts"),
        unmatched_commands: p("unmatched_commands"),
        foreign_samples: u(&["foreign_samples"]),
        seq_resets: u(&["seq_resets"]),
    }
}

fn num(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::Number(n) => n.to_string(),
        other => other.to_string(),
    }
}

/// The readable summary printed at the end.
fn print_summary(s: &Value, dir: &Path) {
    println!(
        "omm run: {} {}, scenario '{}', robot '{}': {:.2} s simulated in {:.2} s wall ({:.2}× real time){}",
        at(s, &["mode"]).as_str().unwrap_or("?"),
        at(s, &["controller"]).as_str().unwrap_or("?").to_uppercase(),
        at(s, &["scenario"]).as_str().unwrap_or("?"),
        at(s, &["robot"]).as_str().unwrap_or("?"),
        at(s, &["sim_time_s"]).as_f64().unwrap_or(0.0),
        at(s, &["wall_s"]).as_f64().unwrap_or(0.0),
        at(s, &["speed_x_realtime"]).as_f64().unwrap_or(0.0),
        if at(s, &["interrupted"]).as_bool() == Some(true) {
            " — interrupted"
        } else {
            ""
        }
    );
    println!(
        "controller: {} cycles, {} overruns, {} Hold cycles, {} seq gaps, {} faults, {} loop allocations, RSS {} KiB",
        num(at(s, &["cycles"])),
        num(at(s, &["overruns"])),
        num(at(s, &["hold_cycles"])),
        num(at(s, &["seq_gaps"])),
        num(at(s, &["faults"])),
        {
            let a = at(s, &["loop_allocations"]);
            if a.is_object() {
                format!("{} ({} B)", num(at(a, &["count"])), num(at(a, &["bytes"])))
            } else {
                num(a)
            }
        },
        num(at(s, &["rss_kb"])),
    );
    let p = at(s, &["plant"]);
    println!(
        "plant:      {} cycles, {} overruns, {} safe-state cycles, {} stale, {} commands received, {} unmatched, {} lockstep timeouts, {} late answers",
        num(at(p, &["cycles"])),
        num(at(p, &["overruns"])),
        num(at(p, &["safe_state_cycles"])),
        num(at(p, &["stale_commands"])),
        num(at(p, &["commands_received"])),
        num(at(p, &["unmatched_commands"])),
        num(at(p, &["lockstep_timeouts"])),
        num(at(p, &["late_answers"])),
    );
    let t = at(s, &["tracking"]);
    if at(t, &["samples"]).as_u64() == Some(0) {
        println!(
            "tracking error: no Run cycle at t ≥ {} s (settle_s); run longer than that for tracking statistics",
            num(at(t, &["settle_s"]))
        );
    } else if let (Some(rms), Some(max)) = (
        at(t, &["rms_after_settle"]).as_array(),
        at(t, &["max_after_settle"]).as_array(),
    ) {
        println!(
            "tracking error over t ≥ {} s (x, y in m; angles in rad)",
            num(at(t, &["settle_s"]))
        );
        let mut head = format!("{:<6}", "");
        for a in omm_shared::trajlog::AXES {
            head.push_str(&format!("{:>11}", format!("e_{a}")));
        }
        println!("{head}");
        for (what, v) in [("rms", rms), ("max", max)] {
            let mut line = format!("{what:<6}");
            for x in v {
                line.push_str(&format!("{:>11.4e}", x.as_f64().unwrap_or(f64::NAN)));
            }
            println!("{line}");
        }
    }
    let lat = at(s, &["latency_ns"]);
    println!(
        "{:<16} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "latency [µs]", "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"
    );
    for k in [
        "wake",
        "period",
        "compute",
        "state_age",
        "round_trip",
        "sense_to_actuate",
    ] {
        let h = at(lat, &[k]);
        let us = |q: &str| {
            at(h, &[q])
                .as_f64()
                .map_or("-".to_string(), |v| format!("{:.1}", v / 1000.0))
        };
        println!(
            "{k:<16} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
            us("p50"),
            us("p90"),
            us("p99"),
            us("p999"),
            us("p9999"),
            us("max"),
            num(at(h, &["count"]))
        );
    }
    if at(s, &["mode"]).as_str() != Some("realtime")
        && at(lat, &["wake", "count"]).as_u64() == Some(0)
    {
        println!(
            "(wake is empty: it is the lateness of the controller's own 1 kHz clock, which only \
             realtime mode uses; in {} mode the controller wakes on the plant's state, and \
             round_trip and sense_to_actuate are the timing figures)",
            at(s, &["mode"]).as_str().unwrap_or("?")
        );
    }
    println!("verdict: {}", at(s, &["verdict"]).as_str().unwrap_or("?"));
    println!("wrote {}", dir.join("summary.json").display());
}

/// The plant's safe-state periods (a Hold, no or a stale command) from its
/// flight record, as time spans for the plots; none when it has no record.
fn safe_state_spans(dir: &Path, period_s: f64) -> Vec<omm_bench::report::Span> {
    let Ok(rec) = omm_plant::recorder::summarize(&dir.join("plant").join("record.mcap")) else {
        return Vec::new();
    };
    rec.safe_state_periods
        .iter()
        .map(|p| omm_bench::report::Span {
            // State seq k is the state at t = (k − 1)·period.
            t: (
                p[0].saturating_sub(1) as f64 * period_s,
                p[1] as f64 * period_s,
            ),
            label: "plant in the safe state (Hold, no or stale command)".into(),
        })
        .collect()
}

/// `(plant cpu, controller cpu)` on a machine with `cpus` CPUs. The
/// controller takes the last CPU. Realtime: the plant takes the first, so
/// the two 1 kHz loops never compete. Lockstep and paced: the plant shares
/// the controller's CPU — the two processes alternate and never run at once,
/// and a wake-up on the same CPU avoids the cross-CPU wake-up (an IPI, slow
/// in a VM): measured here 96× real time on one CPU against 16× on two in
/// lockstep, and a paced round trip p50 of 64–69 µs on one CPU against
/// 94–100 µs on two (`omm run --mode paced --duration 10`, twice each).
fn cpu_placement(cpus: usize, alternating: bool) -> (usize, usize) {
    let ctl = cpus.max(1) - 1;
    let plant = if alternating { ctl } else { 0 };
    (plant, ctl)
}

/// Launches both processes, waits, stops them and writes the summary.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let kind = ControllerKind::parse(&args.controller).ok_or_else(|| {
        CliError::arg(
            "--controller",
            format!(
                "'{}' is not one of {}",
                args.controller,
                ControllerKind::names()
            ),
        )
    })?;
    if !matches!(args.mode.as_str(), "realtime" | "paced" | "lockstep") {
        return Err(CliError::arg(
            "--mode",
            format!("'{}' is not one of realtime, paced, lockstep", args.mode),
        ));
    }
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 1e6) {
        return Err(CliError::arg(
            "--duration",
            format!("{} must be in (0, 1e6] s", args.duration),
        ));
    }
    omm_shared::abi::validate_robot_name(&args.robot).map_err(|m| CliError::arg("--robot", m))?;
    if let Some(d) = &args.domain {
        omm_shared::ipc::set_domain(d).map_err(|m| CliError::arg("--domain", m))?;
    }
    let scenario = Scenario::load(&args.scenario).map_err(|e| CliError::arg("--scenario", e))?;
    let plant_exe = sibling_binary("omm-plant")?;
    let ctl_exe = sibling_binary("omm-controller")?;
    // The run folder (omm_shared::outdir): fresh, or an empty/--force --out.
    let run_dir = omm_shared::outdir::run_dir("run", args.out.as_deref(), args.force)
        .map_err(|e| CliError::arg("--out", e.to_string()))?;
    let dir = &run_dir;
    if args.force {
        for sub in ["plant", "controller"] {
            // Never merge a previous run's results.
            let _ = std::fs::remove_file(dir.join(sub).join("summary.json"));
        }
    }
    rt::install_stop_handler().map_err(CliError::msg)?;

    let d = args.duration;
    let common = |extra: &[String]| -> Vec<String> {
        let mut v: Vec<String> = [
            "--robot",
            &args.robot,
            "--scenario",
            &args.scenario,
            "--mode",
            &args.mode,
            "--out",
            &dir.display().to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if let Some(dom) = &args.domain {
            v.extend(["--domain".to_string(), dom.clone()]);
        }
        if args.force {
            v.push("--force".to_string());
        }
        v.extend_from_slice(extra);
        v
    };
    let (plant_cpu, ctl_cpu) = cpu_placement(
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        args.mode != "realtime",
    );
    let plant_args = common(&[
        "--duration".into(),
        format!("{}", d + 5.0),
        "--cpu".into(),
        plant_cpu.to_string(),
    ]);
    let mut plant = spawn("omm-plant", &plant_exe, &plant_args, dir.join("plant.log"))?;
    // Wait until the plant has opened its services (or died).
    if let Err(e) = plant.wait_for_mark(PLANT_READY_MARK, PLANT_READY, &rt::stop_requested) {
        plant.stop();
        return Err(CliError::msg(e));
    }

    let ctl_args = common(&[
        "--controller".into(),
        kind.name().into(),
        "--duration".into(),
        format!("{d}"),
        "--cpu".into(),
        ctl_cpu.to_string(),
    ]);
    let started = Instant::now();
    let mut ctl = spawn(
        "omm-controller",
        &ctl_exe,
        &ctl_args,
        dir.join("controller.log"),
    )?;
    // Generous: lockstep runs faster than real time, realtime takes `d`.
    let deadline = Duration::from_secs_f64(d + 60.0);
    let mut interrupted = false;
    let mut failure: Option<String> = None;
    let mut progress = Progress::new(&args.robot, d);
    loop {
        if ctl.poll().is_some() {
            break;
        }
        progress.update(started.elapsed().as_secs_f64());
        if rt::stop_requested() {
            interrupted = true;
            eprintln!("omm run: interrupted; stopping the controller and the plant");
            break;
        }
        if let Some(s) = plant.poll() {
            failure = Some(format!(
                "omm-plant ended before the controller ({}): {}",
                describe(s),
                plant.tail_lines(TAIL_LINES, "\n")
            ));
            break;
        }
        if started.elapsed() > deadline {
            failure = Some(format!(
                "omm-controller did not finish within {:.0} s; stopped it",
                deadline.as_secs_f64()
            ));
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    progress.finish();
    let ctl_status = ctl.stop();
    let wall_s = started.elapsed().as_secs_f64();
    let plant_status = plant.stop();
    if let Some(f) = failure {
        return Err(CliError::msg(f));
    }
    for (p, s) in [(&ctl, ctl_status), (&plant, plant_status)] {
        if !s.success() {
            return Err(CliError::msg(format!(
                "{} failed ({}); its last output: {}",
                p.name,
                describe(s),
                p.tail_lines(TAIL_LINES, "\n")
            )));
        }
    }
    for p in [&plant, &ctl] {
        for line in p.log_text().lines().filter(|l| l.contains("warning")) {
            eprintln!("{line}");
        }
    }

    let ctl_summary = read_json(&dir.join("controller").join("summary.json")).map_err(|e| {
        CliError::msg(format!(
            "omm-controller wrote no summary: {e}; {}",
            ctl.tail_lines(TAIL_LINES, "\n")
        ))
    })?;
    let plant_summary = read_json(&dir.join("plant").join("summary.json")).map_err(|e| {
        CliError::msg(format!(
            "omm-plant wrote no summary: {e}; {}",
            plant.tail_lines(TAIL_LINES, "\n")
        ))
    })?;
    let mut summary = merge(
        &ctl_summary,
        &plant_summary,
        &args,
        &scenario.name,
        wall_s,
        interrupted,
    );
    let verdict = omm_shared::health::verdict(&health_counters(&summary));
    summary["verdict"] = json!(verdict.to_string());
    summary["healthy"] = json!(verdict.healthy());
    let path = dir.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&summary).unwrap() + "\n",
    )
    .map_err(|e| CliError::arg("--out", format!("{}: {e}", path.display())))?;

    let csv = dir.join("controller").join("trajectory.csv");
    let plots = match omm_shared::trajlog::read_csv(&csv) {
        Ok(rows) => omm_bench::report::error_plots(
            dir,
            &[(kind.name(), &rows)],
            scenario.settle_s,
            &safe_state_spans(dir, scenario.period_s),
        )
        .unwrap_or_else(|e| {
            eprintln!("omm run: plots not drawn: {e}");
            Vec::new()
        }),
        Err(e) => {
            eprintln!("omm run: plots not drawn: {e}");
            Vec::new()
        }
    };
    print_summary(&summary, dir);
    for p in plots {
        println!("wrote {p}");
    }
    Ok(if interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::SUCCESS
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_shares_a_cpu_realtime_does_not() {
        assert_eq!(cpu_placement(2, false), (0, 1));
        assert_eq!(cpu_placement(2, true), (1, 1));
        assert_eq!(cpu_placement(8, false), (0, 7));
        assert_eq!(cpu_placement(1, false), (0, 0));
    }

    #[test]
    fn merge_keeps_the_required_keys() {
        let ctl = json!({
            "cycles": 100, "overruns": 1, "hold_cycles": 3,
            "sim_time_s": [0.5, 3.5], "wall_s": 1.5,
            "tracking": {"rms_after_settle": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "max_after_settle": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0], "settle_s": 10.0},
            "latency_ns": {"wake": {"p50": 1, "p90": 2, "p99": 3, "p999": 4, "p9999": 5, "max": 6}},
        });
        let plant = json!({"latency_ns": {"round_trip": {"p50": 7, "max": 8}}});
        let args = Args {
            scenario: "paper".into(),
            controller: "ahc".into(),
            mode: "lockstep".into(),
            duration: 3.0,
            out: None,
            force: false,
            robot: "robot0".into(),
            domain: None,
        };
        let s = merge(&ctl, &plant, &args, "paper", 1.9, false);
        assert_eq!(s["cycles"], 100);
        assert_eq!(s["speed_x_realtime"], 2.0);
        assert_eq!(s["sim_time_s"], 3.0);
        assert_eq!(s["launch_wall_s"], 1.9);
        assert_eq!(s["latency_ns"]["wake"]["p999"], 4);
        assert_eq!(s["latency_ns"]["round_trip"]["p50"], 7);
        assert!(s["latency_ns"]["compute"]["p50"].is_null());
        assert_eq!(s["tracking"]["settle_s"], 10.0);
    }
}

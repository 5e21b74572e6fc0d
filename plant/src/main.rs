//! `omm-plant`: the simulated robot behind the ABI v1 services of one robot
//! (the bridge runtime of [`omm_plant::bridge`] with its built-in simulator
//! backend).
//!
//! ```text
//! omm-plant [--robot NAME] [--scenario paper|FILE] [--mode realtime|paced|lockstep]
//!           [--duration S] [--out DIR] [--cpu N] [--priority P]
//!           [--lockstep-timeout S] [--deadline-us US] [--helper-cpu N]
//! ```
//!
//! `--duration` is simulated seconds in lockstep and wall seconds in
//! realtime and paced; without it the plant runs until SIGINT/SIGTERM. On
//! exit it writes `DIR/plant/summary.json`, `DIR/plant/round_trip.hgrm` and
//! `DIR/plant/sense_to_actuate.hgrm` and exits
//! 0. Bad arguments, a bad scenario, a `DIR/plant/` holding another run's
//! files (without `--force`) or a robot another plant owns: one line on
//! stderr naming the argument or field, exit status 2; a failure at
//! start-up or at run time (IPC, I/O): exit status 1.

use clap::Parser;
use omm_plant::bridge::{self, Bridge, BridgeConfig, SimBackend, TimingMode};
use omm_plant::recorder;
use omm_shared::alloc_count::CountingAlloc;
use omm_shared::record::file::RunInfo;
use omm_shared::rt;
use omm_shared::scenario::Scenario;
use std::path::PathBuf;
use std::process::ExitCode;

/// Counts the loop thread's allocations once armed (reported in
/// `plant/summary.json` as `loop_allocations`).
#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// The simulated omnidirectional mobile manipulator, publishing
/// `omm/<robot>/state` and obeying `omm/<robot>/command` (ABI v1).
#[derive(Debug, Parser)]
#[command(name = "omm-plant", version)]
struct Args {
    /// Robot name in the service names `omm/<robot>/…`.
    #[arg(long, default_value = omm_shared::abi::DEFAULT_ROBOT)]
    robot: String,
    /// `paper` (Section IV, built in) or a scenario TOML file (its `[plant]`,
    /// `[initial]` and `period_s` are used).
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// `realtime` (free-run at 1 kHz), `paced` (free-run; each period waits
    /// for the answer to its state and applies it in the same period) or
    /// `lockstep` (one step per command).
    #[arg(long, default_value = "realtime",
          value_parser = clap::builder::PossibleValuesParser::new(TimingMode::ALL.map(TimingMode::name)))]
    mode: String,
    /// Paced: deadline inside the period for the answer to its state [µs]
    /// (later answers count as late; the last command stays in force while valid).
    #[arg(long, default_value_t = bridge::DEFAULT_DEADLINE_NS as f64 / 1000.0)]
    deadline_us: f64,
    /// Run length [s]: simulated in lockstep, wall-clock in realtime and paced
    /// (default: until SIGINT/SIGTERM).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Output directory: writes `DIR/plant/` (summary.json, *.hgrm,
    /// record.mcap); refused when `DIR/plant/` holds files, unless --force
    /// [default: a fresh out/plant/<timestamp>/, linked as out/plant/latest].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a `DIR/plant/` that holds another run's files.
    #[arg(long)]
    force: bool,
    /// Pin the loop to this CPU (default: no pinning).
    #[arg(long)]
    cpu: Option<usize>,
    /// CPU of the helper threads (the flight recorder's writer; default:
    /// every CPU but `--cpu`'s, so none sits on the loop's core).
    #[arg(long)]
    helper_cpu: Option<usize>,
    /// SCHED_FIFO priority 1..=99, 0 = SCHED_OTHER (best effort: a refusal is a warning).
    #[arg(long, default_value_t = 70)]
    priority: i32,
    /// Lockstep: wall-clock wait for each state's command before stepping in safe state [s].
    #[arg(long, default_value_t = 1.0)]
    lockstep_timeout: f64,
    /// iceoryx2 domain (its file prefix): processes meet only within one
    /// domain (default: OMM_IOX_PREFIX, else iceoryx2's).
    #[arg(long)]
    domain: Option<String>,
}

fn usage(message: String) -> ExitCode {
    eprintln!("omm-plant: {message}");
    ExitCode::from(2)
}

fn main() -> ExitCode {
    rt::one_malloc_arena();
    let args: Args = match omm_plant::cli::parse_args(usage) {
        Ok(a) => a,
        Err(code) => return code,
    };
    let Some(mode) = TimingMode::parse(&args.mode) else {
        return usage(format!(
            "--mode: '{}' is not one of realtime, paced, lockstep",
            args.mode
        ));
    };
    if let Err(m) = omm_shared::abi::validate_robot_name(&args.robot) {
        return usage(format!("--robot: {m}"));
    }
    if let Some(d) = &args.domain {
        if let Err(m) = omm_shared::ipc::set_domain(d) {
            return usage(format!("--domain: {m}"));
        }
    }
    let duration_ns = match args.duration {
        None => None,
        Some(d) if d.is_finite() && d > 0.0 && d <= 1e7 => Some((d * 1e9).round() as u64),
        Some(d) => return usage(format!("--duration: {d} must be in (0, 1e7] s")),
    };
    if !(0..=99).contains(&args.priority) {
        return usage(format!(
            "--priority: {} must be in 0..=99 (0 = SCHED_OTHER)",
            args.priority
        ));
    }
    if !(args.lockstep_timeout.is_finite()
        && args.lockstep_timeout >= 1e-6
        && args.lockstep_timeout <= 3600.0)
    {
        return usage(format!(
            "--lockstep-timeout: {} must be in [1e-6, 3600] s",
            args.lockstep_timeout
        ));
    }
    let scenario = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => return usage(format!("--scenario: {e}")),
    };
    let backend = match SimBackend::new(&scenario.plant, &scenario.initial, scenario.period_s) {
        Ok(b) => b,
        Err(e) => return usage(format!("--scenario: {e}")),
    };
    let mut cfg = BridgeConfig::new(&args.robot, mode);
    cfg.period_ns = (scenario.period_s * 1e9).round() as u64;
    cfg.duration_ns = duration_ns;
    cfg.lockstep_timeout_ns = (args.lockstep_timeout * 1e9).round() as u64;
    let period_us = cfg.period_ns as f64 / 1000.0;
    if !(args.deadline_us.is_finite() && args.deadline_us >= 1.0 && args.deadline_us < period_us) {
        return usage(format!(
            "--deadline-us: {} must be in [1, {period_us}) µs (inside the period)",
            args.deadline_us
        ));
    }
    cfg.deadline_ns = (args.deadline_us * 1000.0).round() as u64;

    if let Err(e) = rt::install_stop_handler() {
        eprintln!("omm-plant: {e}");
        return ExitCode::from(1);
    }
    let mut bridge = match Bridge::new(cfg.clone(), backend) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("omm-plant: {e}");
            // The set-up is wrong (another plant owns the robot, a bad
            // field): restarting will not help.
            return ExitCode::from(match e {
                bridge::BridgeError::Ipc(_) => 1,
                _ => 2,
            });
        }
    };
    // The recorder's writer (spawned next) keeps off the loop's CPU.
    let helpers = rt::place_helpers(match (args.helper_cpu, args.cpu) {
        (Some(h), _) => rt::HelperCpus::On(h),
        (None, Some(c)) => rt::HelperCpus::AllBut(c),
        (None, None) => rt::HelperCpus::Anywhere,
    });
    if let Some(w) = helpers.warning() {
        eprintln!("omm-plant: {w}");
    }
    // The run folder (omm_shared::outdir), claimed only now that the robot
    // is ours: a refused start writes nothing, and never another run's files.
    let out = match omm_shared::outdir::run_dir("plant", args.out.as_deref(), true)
        .and_then(|d| omm_shared::outdir::claim_sub(&d, "plant", args.force).map(|_| d))
    {
        Ok(d) => d,
        Err(e) => return usage(format!("--out: {e}")),
    };
    // The flight recorder: DIR/plant/record.ring → DIR/plant/record.mcap.
    let info = run_info(&args, &cfg, &scenario);
    let writer = match recorder::attach(&mut bridge, &out.join("plant"), &info) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("omm-plant: {e}");
            return ExitCode::from(1);
        }
    };
    let report = rt::setup_thread(&rt::RtRequest {
        thread_name: Some("omm-plant".into()),
        lock_memory: true,
        priority: args.priority,
        cpu: args.cpu,
        prefault_stack_kib: 256,
    });
    for w in report.warnings() {
        eprintln!("omm-plant: {w}");
    }
    eprintln!(
        "omm-plant: robot '{}', {} mode, scenario '{}'; {} {}",
        args.robot,
        mode.name(),
        scenario.name,
        omm_plant::PLANT_READY_MARK,
        report.one_line()
    );
    let watch = controller_watch(&args.robot);
    let result = bridge.run(&rt::stop_requested);
    watch.stop();
    // Leave SCHED_FIFO before writing files.
    rt::set_normal_priority();
    if let Err(e) = recorder::finish(writer, &out) {
        eprintln!("omm-plant: {e}");
    }
    match bridge::write_outputs(&out, &result) {
        Ok(paths) => {
            let s = &result.stats;
            eprintln!(
                "omm-plant: {} cycles, {} overruns, {} safe-state cycles, {} commands ({} unmatched), {} lockstep timeouts, {} late answers; sense-to-actuate p50 {} µs, p99 {} µs; {:.3} s simulated in {:.3} s",
                s.cycles,
                s.overruns,
                s.safe_state_cycles,
                s.commands_received,
                s.unmatched_commands,
                s.lockstep_timeouts,
                s.late_answers,
                result.sense_to_actuate.percentiles().p50 / 1000,
                result.sense_to_actuate.percentiles().p99 / 1000,
                result.sim_time_s,
                result.wall_s
            );
            for p in paths {
                eprintln!("omm-plant: wrote {p}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("omm-plant: {e}");
            ExitCode::from(1)
        }
    }
}

/// The plant's run description inside its record.
fn run_info(args: &Args, cfg: &BridgeConfig, scenario: &Scenario) -> RunInfo {
    let scen_toml = toml::to_string(scenario).unwrap_or_default();
    let mut m = recorder::bridge_metadata(recorder::PROGRAMS[0], cfg);
    for (k, v) in [
        ("scenario", scenario.name.clone()),
        ("args", format!("{args:?}")),
        ("scenario_toml", scen_toml.clone()),
    ] {
        m.insert(k.to_string(), v);
    }
    RunInfo {
        metadata: m,
        attachments: vec![(
            "scenario.toml".into(),
            "application/toml".into(),
            scen_toml.into_bytes(),
        )],
    }
}

/// How long without a command before the plant says its controller is gone.
const CONTROLLER_GONE: std::time::Duration = std::time::Duration::from_millis(500);

/// The thread that says on stderr when the controller appears, and when it
/// stops sending commands (it ended, was killed or hangs): the loop itself
/// never prints. Its own iceoryx2 node and command subscriber; polls every 20 ms.
struct ControllerWatch {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl ControllerWatch {
    fn stop(mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn controller_watch(robot: &str) -> ControllerWatch {
    use omm_shared::abi::{command_service, qos, Command};
    use omm_shared::ipc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = std::sync::Arc::clone(&stop);
    let robot = robot.to_string();
    let handle = std::thread::Builder::new()
        .name("omm-plant-watch".into())
        .spawn(move || {
            let Ok(cfg) = ipc::config() else { return };
            let Ok(node) = ipc::create_node("omm-plant-watch", &cfg) else {
                return;
            };
            let Ok(ch) = ipc::Channel::<Command>::open(
                &node,
                &command_service(&robot),
                qos::COMMAND_MAX_PUBLISHERS,
            ) else {
                return;
            };
            let Ok(rx) = ch.receiver() else { return };
            let mut last: Option<(std::time::Instant, u64)> = None;
            let mut present = false;
            while !flag.load(Ordering::Relaxed) && !rt::stop_requested() {
                if let Some(c) = rx.newest() {
                    if last.is_none_or(|(_, seq)| seq != c.seq) {
                        last = Some((std::time::Instant::now(), c.seq));
                        if !present {
                            present = true;
                            eprintln!(
                                "omm-plant: controller present: commands arriving (seq {})",
                                c.seq
                            );
                        }
                    }
                }
                if present && last.is_some_and(|(t, _)| t.elapsed() > CONTROLLER_GONE) {
                    present = false;
                    eprintln!(
                        "omm-plant: the controller stopped sending commands {} ms ago (it ended, \
                         was killed or hangs); the last command expires at its valid_until_ns, \
                         then the robot is in its safe state",
                        CONTROLLER_GONE.as_millis()
                    );
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            drop(rx);
            drop(ch);
            drop(node);
        })
        .ok();
    ControllerWatch { stop, handle }
}

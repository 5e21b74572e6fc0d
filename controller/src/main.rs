//! `omm-controller`: the deployable 1 kHz controller process.
//!
//! ```text
//! omm-controller [--config FILE] [--robot NAME] [--scenario paper|FILE]
//!                [--controller ahc|ctc|tde|ahc-tde] [--mode realtime|paced|lockstep]
//!                [--reference scenario|trajectory]
//!                [--duration S] [--out DIR] [--cpu N|none] [--priority P]
//!                [--domain NAME]
//! ```
//!
//! Reads `omm/<robot>/state` and `omm/<robot>/trajectory`, publishes `omm/<robot>/command` (as its single
//! publisher) and `omm/<robot>/status`. At exit (duration elapsed or
//! SIGINT/SIGTERM: final Hold, exit 0) writes `<out>/controller/`:
//! `wake.hgrm`, `period.hgrm`, `compute.hgrm`, `state_age.hgrm`,
//! `latency.hlog`, `summary.json`, and prints the latency percentile table.
//! While it runs, the flight recorder (`docs/recording.md`) fills
//! `record.ring` and `trajectory.ring` and its writer thread appends them
//! to `record.mcap` and `trajectory.csv`.
//!
//! Exit codes (every omm binary, README "Exit codes"): 0 ok; 1 runtime
//! failure (I/O, IPC at run time); 2 usage or configuration error — a bad
//! flag or file, a `--out` holding another run's files, another controller
//! owning the robot, an incompatible IPC service: restarting will not help.
//!
//! `main` stays thin: the loop is [`omm_controller::runtime::Controller`].

use clap::Parser;
use omm_controller::alloc_count::{self, CountingAlloc};
use omm_controller::config::{ConfigError, ControllerConfig, Reference, TimingMode};
use omm_controller::recorder::{self, CycleRecorder};
use omm_controller::runtime::{
    metric, Controller, IpcPorts, LoopConfig, MonotonicClock, RunReport, StopReason,
};
use omm_controller::safety::SafetyConfig;
use omm_controller::telemetry::{self, PublisherStats, StatusSlot};
use omm_controller::trajectory_rx::{self, Inbox, ReceiverStats};
use omm_controller::{ArmLaw, LawConfig};
use omm_shared::abi::{command_service, qos, state_service};
use omm_shared::abi::{Command, PlantState};
use omm_shared::ipc::{self, Channel, ConnectionKeeper, Ipc, IpcError, IpcThreadsafe, Node};
use omm_shared::latency::{print_percentile_table, IntervalLog};
use omm_shared::record::file::RunInfo;
use omm_shared::rt::{self, RtRequest};
use omm_shared::scenario::{ControllerKind, Scenario};
use omm_shared::trust::PeerGate;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Counts the loop thread's allocations once armed (see `alloc_count`).
#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Name of the loop thread (`ps -L`, `top -H`).
const LOOP_THREAD: &str = "omm-control";
/// Name of the thread publishing `omm/<robot>/status`.
const TELEMETRY_THREAD: &str = "omm-telemetry";
/// Name of the thread that sets up the state subscriber's connections.
const KEEPER_THREAD: &str = "omm-connections";
/// How often the keeper looks for publishers that came or went.
const KEEPER_POLL: std::time::Duration = std::time::Duration::from_micros(500);
/// Name of the thread receiving `omm/<robot>/trajectory`.
const TRAJECTORY_THREAD: &str = "omm-trajectory";

#[derive(Debug, Parser)]
#[command(
    name = "omm-controller",
    version,
    about = "The omm adaptive hybrid controller: a hard-real-time 1 kHz loop over iceoryx2",
    after_help = "Flags override the configuration file (see config/controller.toml). \
                  Without --duration the controller runs until SIGINT/SIGTERM, then sends a \
                  final Hold, writes <out>/controller/ and exits 0."
)]
struct Cli {
    /// Configuration file (TOML; every field optional, see config/controller.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Robot name: services omm/<NAME>/{state,command,status} [default: robot0].
    #[arg(long, value_name = "NAME")]
    robot: Option<String>,
    /// `paper` (built in) or a scenario TOML file [default: paper].
    #[arg(long, value_name = "paper|FILE")]
    scenario: Option<String>,
    /// The arm law: `ahc` (adaptive hybrid control), `ctc` (computed
    /// torque) `tde` (time-delay estimation) or `ahc-tde` (TDE with an RBF network
    /// learning its error) [default: ahc].
    #[arg(long, value_name = "KIND",
          value_parser = clap::builder::PossibleValuesParser::new(ControllerKind::ALL.map(|k| k.name())))]
    controller: Option<String>,
    /// `realtime`, `paced` (the plant/bridge's cycle paces the loop) or
    /// `lockstep` [default: realtime].
    #[arg(long, value_name = "MODE",
          value_parser = clap::builder::PossibleValuesParser::new(TimingMode::ALL.map(|m| m.name())))]
    mode: Option<String>,
    /// `scenario` (the scenario's trajectory) or `trajectory` (messages on
    /// omm/<robot>/trajectory) [default: scenario].
    #[arg(long, value_name = "REFERENCE",
          value_parser = clap::builder::PossibleValuesParser::new(Reference::ALL.map(|r| r.name())))]
    reference: Option<String>,
    /// Run length [s]; absent or 0 = until SIGINT/SIGTERM. Lockstep: states answered × period.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output directory; files go to DIR/controller/, refused when that
    /// holds files unless --force [default: a fresh
    /// out/controller/<timestamp>/, linked as out/controller/latest].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a DIR/controller/ that holds another run's files.
    #[arg(long)]
    force: bool,
    /// CPU to pin the loop thread to, or `none` [default: 1].
    #[arg(long, value_name = "N|none")]
    cpu: Option<String>,
    /// SCHED_FIFO priority 1..=99, 0 = SCHED_OTHER [default: 80].
    #[arg(long, value_name = "P")]
    priority: Option<i32>,
    /// iceoryx2 domain (its file prefix): processes meet only within one
    /// domain [default: OMM_IOX_PREFIX, else iceoryx2's].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
}

/// Where the outputs go: `--out` (or the config's `out`), and `--force`.
struct OutClaim {
    out: Option<PathBuf>,
    force: bool,
}

/// Why the process fails, with its exit code.
#[derive(Debug)]
enum Fail {
    Config(String),
    Owned(String),
    Ipc(String),
    Run(String),
}

impl Fail {
    fn code(&self) -> u8 {
        match self {
            Self::Run(_) => 1,
            // The configuration or the set-up is wrong: restarting will not help.
            Self::Config(_) | Self::Owned(_) | Self::Ipc(_) => 2,
        }
    }

    fn message(&self) -> &str {
        match self {
            Self::Config(m) | Self::Owned(m) | Self::Ipc(m) | Self::Run(m) => m,
        }
    }
}

fn cli_error(field: &str, flag: &str, message: String) -> Fail {
    Fail::Config(
        ConfigError {
            origin: format!("command line {flag}"),
            field: field.into(),
            message,
        }
        .to_string(),
    )
}

/// The file's configuration with the flags applied, validated.
fn configuration(cli: &Cli) -> Result<ControllerConfig, Fail> {
    let (mut cfg, origin) = match &cli.config {
        Some(p) => (
            ControllerConfig::load(p).map_err(|e| Fail::Config(e.to_string()))?,
            p.display().to_string(),
        ),
        None => (ControllerConfig::default(), "defaults".to_string()),
    };
    let mut from_cli: Vec<(&str, &str)> = Vec::new();
    if let Some(r) = &cli.robot {
        cfg.robot = r.clone();
        from_cli.push(("robot", "--robot"));
    }
    if let Some(s) = &cli.scenario {
        cfg.scenario = s.clone();
        from_cli.push(("scenario", "--scenario"));
    }
    if let Some(c) = &cli.controller {
        cfg.controller = ControllerKind::parse(c).ok_or_else(|| {
            cli_error(
                "controller",
                "--controller",
                format!("'{c}' must be one of {}", ControllerKind::names()),
            )
        })?;
    }
    if let Some(m) = &cli.mode {
        cfg.mode = TimingMode::parse(m).ok_or_else(|| {
            cli_error(
                "mode",
                "--mode",
                format!("'{m}' must be realtime, paced or lockstep"),
            )
        })?;
    }
    if let Some(r) = &cli.reference {
        cfg.reference = Reference::parse(r).ok_or_else(|| {
            cli_error(
                "reference",
                "--reference",
                format!("'{r}' must be scenario or trajectory"),
            )
        })?;
    }
    if let Some(d) = cli.duration {
        cfg.duration_s = d;
        from_cli.push(("duration_s", "--duration"));
    }
    if let Some(o) = &cli.out {
        cfg.out = o.display().to_string();
        from_cli.push(("out", "--out"));
    }
    if let Some(c) = &cli.cpu {
        cfg.cpu = if c == "none" {
            -1
        } else {
            c.parse::<i64>().map_err(|_| {
                cli_error(
                    "cpu",
                    "--cpu",
                    format!("'{c}' must be a CPU number or none"),
                )
            })?
        };
        from_cli.push(("cpu", "--cpu"));
    }
    if let Some(p) = cli.priority {
        cfg.priority = p;
        from_cli.push(("priority", "--priority"));
    }
    cfg.validate().map_err(|mut e| {
        e.origin = match from_cli.iter().find(|(f, _)| *f == e.field) {
            Some((_, flag)) => format!("command line {flag}"),
            None => origin.clone(),
        };
        Fail::Config(e.to_string())
    })?;
    Ok(cfg)
}

fn main() -> ExitCode {
    rt::one_malloc_arena();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("omm-controller: {}", e.message());
            ExitCode::from(e.code())
        }
    }
}

fn run(cli: &Cli) -> Result<(), Fail> {
    if let Some(d) = &cli.domain {
        omm_shared::ipc::set_domain(d).map_err(|e| cli_error("domain", "--domain", e))?;
    }
    let cfg = configuration(cli)?;
    let scenario = Scenario::load(&cfg.scenario).map_err(|e| Fail::Config(e.to_string()))?;
    let period_s = cfg.period_ns as f64 * 1e-9;
    if (scenario.period_s - period_s).abs() > 1e-12 {
        eprintln!(
            "omm-controller: note: period_ns = {} differs from the scenario's period_s = {} \
             (the plant's step); the law takes its time step from the states' sim_time_ns",
            cfg.period_ns, scenario.period_s
        );
    }
    let law_cfg = LawConfig::new(
        cfg.controller,
        &scenario.controller,
        &scenario.trajectory,
        period_s,
    )
    .map_err(|e| Fail::Config(format!("scenario {}: {e}", cfg.scenario)))?;
    let law = ArmLaw::new(law_cfg)
        .map_err(|e| Fail::Config(format!("scenario {}: {e}", cfg.scenario)))?;
    // The run folder is claimed once the robot is ours (the loop thread,
    // after its services): a refused start writes nothing anywhere.
    let out_arg = (!cfg.out.is_empty()).then(|| PathBuf::from(&cfg.out));
    let claim = OutClaim {
        out: out_arg,
        force: cli.force,
    };
    rt::install_stop_handler().map_err(Fail::Run)?;
    let counting = alloc_count::counting_active();
    ipc::init_logging();

    // The telemetry thread publishes omm/<robot>/status from the snapshot
    // the loop leaves each cycle (omm_controller::telemetry); it owns its
    // own node and publisher, so monitors that attach or leave make it,
    // not the loop, allocate.
    // Every thread spawned from here on (telemetry; through the loop
    // thread, the recorder's and the interval log's writers) keeps off the
    // loop's CPU; the loop thread pins itself to it.
    let helpers = rt::place_helpers(match cfg.cpu() {
        Some(c) => rt::HelperCpus::AllBut(c),
        None => rt::HelperCpus::Anywhere,
    });
    if let Some(w) = helpers.warning() {
        eprintln!("omm-controller: {w}");
    }
    let slot = Arc::new(StatusSlot::new());
    let (telemetry, telemetry_ready) = spawn_telemetry(&slot, &cfg)?;
    if let Err(e) = telemetry_ready {
        slot.close();
        let _ = telemetry.join();
        return Err(Fail::Ipc(e.to_string()));
    }
    // The trajectory receiver thread owns the omm/<robot>/trajectory
    // subscriber (omm_controller::trajectory_rx): senders that attach or
    // leave make it, not the loop, allocate.
    let inbox = Arc::new(Inbox::new());
    let (traj_rx, traj_ready) = spawn_trajectory_receiver(&inbox, &cfg)?;
    if let Err(e) = traj_ready {
        inbox.close();
        let _ = traj_rx.join();
        slot.close();
        let _ = telemetry.join();
        return Err(Fail::Ipc(e.to_string()));
    }
    // The loop thread owns every other iceoryx2 object (they are not Send):
    // it opens the services, runs, and writes the outputs.
    let stack = (cfg.prefault_stack_kib + 512) * 1024;
    let loop_slot = Arc::clone(&slot);
    let loop_inbox = Arc::clone(&inbox);
    let handle = std::thread::Builder::new()
        .name(LOOP_THREAD.into())
        .stack_size(stack)
        .spawn(move || {
            loop_thread(
                cfg, scenario, law, claim, counting, loop_slot, loop_inbox, helpers,
            )
        })
        .map_err(|e| Fail::Run(format!("cannot start the loop thread: {e}")))?;
    let r = handle.join();
    slot.close();
    inbox.close();
    let _ = telemetry.join();
    let _ = traj_rx.join();
    match r {
        Ok(r) => r,
        Err(_) => Err(Fail::Run("the loop thread panicked".into())),
    }
}

/// Starts the trajectory receiver thread and waits until its subscriber
/// exists (or failed).
fn spawn_trajectory_receiver(
    inbox: &Arc<Inbox>,
    cfg: &ControllerConfig,
) -> Result<(std::thread::JoinHandle<ReceiverStats>, Result<(), IpcError>), Fail> {
    let (tx, rx) = std::sync::mpsc::channel();
    let robot = cfg.robot.clone();
    let limits = cfg.trajectory.limits();
    let inbox = Arc::clone(inbox);
    let handle = std::thread::Builder::new()
        .name(TRAJECTORY_THREAD.into())
        .spawn(move || {
            trajectory_rx::run_receiver(inbox, &robot, limits, |r| {
                let _ = tx.send(r);
            })
        })
        .map_err(|e| Fail::Run(format!("cannot start the trajectory receiver thread: {e}")))?;
    let ready = rx.recv().unwrap_or_else(|_| {
        Err(IpcError::Other {
            context: "trajectory receiver thread".into(),
            detail: "exited before opening omm/<robot>/trajectory".into(),
        })
    });
    Ok((handle, ready))
}

/// Starts the telemetry thread and waits until its publisher exists (or failed).
fn spawn_telemetry(
    slot: &Arc<StatusSlot>,
    cfg: &ControllerConfig,
) -> Result<
    (
        std::thread::JoinHandle<PublisherStats>,
        Result<(), IpcError>,
    ),
    Fail,
> {
    let (tx, rx) = std::sync::mpsc::channel();
    let robot = cfg.robot.clone();
    let rate = cfg.status_rate_hz;
    let slot = Arc::clone(slot);
    let handle = std::thread::Builder::new()
        .name(TELEMETRY_THREAD.into())
        .spawn(move || {
            telemetry::run_publisher(slot, &robot, rate, |r| {
                let _ = tx.send(r);
            })
        })
        .map_err(|e| Fail::Run(format!("cannot start the telemetry thread: {e}")))?;
    let ready = rx.recv().unwrap_or_else(|_| {
        Err(IpcError::Other {
            context: "telemetry thread".into(),
            detail: "exited before opening omm/<robot>/status".into(),
        })
    });
    Ok((handle, ready))
}

/// The iceoryx2 objects of one run. Field order is drop order: the ports
/// go before the services they belong to, the node last.
struct Services {
    ports: Option<IpcPorts>,
    keeper: Option<ConnectionKeeper<PlantState>>,
    _channels: (Channel<PlantState>, Channel<Command>),
    _ts_node: Node<IpcThreadsafe>,
    _node: Node<Ipc>,
    /// Dead nodes whose resources were removed at start.
    cleaned: usize,
}

/// Cleans dead nodes, creates the node and opens the loop's two services
/// (state subscriber first, then the single command publisher; status
/// belongs to the telemetry thread, the trajectory to its receiver thread).
fn open_services(
    cfg: &ControllerConfig,
    status: Arc<StatusSlot>,
    trajectory: Arc<Inbox>,
) -> Result<Services, Fail> {
    let robot = cfg.robot.as_str();
    let ipc_err = |e: IpcError| Fail::Ipc(e.to_string());
    let icfg = ipc::config().map_err(ipc_err)?;
    let (dead, cleaned) = ipc::cleanup_dead_nodes(&icfg);
    if dead > 0 {
        eprintln!("omm-controller: removed the stale resources of {cleaned} of {dead} dead iceoryx2 node(s)");
    }
    let node = ipc::create_node("omm-controller", &icfg).map_err(ipc_err)?;
    let state_ch = Channel::<PlantState>::open(&node, &state_service(robot), qos::MAX_PUBLISHERS)
        .map_err(ipc_err)?;
    // Subscribe before publishing commands: a peer that waits for the command
    // publisher to appear, then publishes its first state, must find this
    // subscriber connected (history reaches a late subscriber only on the
    // publisher's next send).
    // The state subscriber is a thread-safe port whose connections the
    // keeper thread sets up (a second publisher never makes the loop
    // allocate; omm_shared::ipc::KeptReceiver).
    let ts_node = ipc::create_threadsafe_node("omm-controller-state", &icfg).map_err(ipc_err)?;
    let (state_rx, keeper) = state_ch.kept_receiver(&ts_node).map_err(ipc_err)?;
    let cmd_ch =
        Channel::<Command>::open(&node, &command_service(robot), qos::COMMAND_MAX_PUBLISHERS)
            .map_err(ipc_err)?;
    let command = match cmd_ch.sender() {
        Ok(s) => s,
        Err(IpcError::PublisherLimit { .. }) => {
            return Err(Fail::Owned(format!(
            "another controller owns robot {robot} (omm/{robot}/command has its single publisher)"
        )))
        }
        Err(e) => return Err(ipc_err(e)),
    };
    Ok(Services {
        ports: Some(IpcPorts {
            state: state_rx,
            // Foreign samples persist after state_timeout (docs/safety.md).
            state_gate: PeerGate::new(cfg.state_timeout_ns()),
            state_limits: cfg.limits,
            command,
            status,
            trajectory: Some(trajectory),
        }),
        keeper: Some(keeper),
        _channels: (state_ch, cmd_ch),
        _ts_node: ts_node,
        _node: node,
        cleaned,
    })
}

/// The loop's parameters from the configuration.
fn loop_config(cfg: &ControllerConfig, settle_s: f64) -> LoopConfig {
    // In lockstep a run of N periods has N + 1 states (t = 0 … N·period) and
    // a plant given the same --duration waits for the answer to the last one,
    // so the controller answers N + 1 states before it stops. Paced mode
    // answers at most as many, and stops after N periods of wall time from
    // its first state (a plant that skipped periods publishes fewer).
    let max_periods = match cfg.mode {
        TimingMode::Lockstep | TimingMode::Paced => cfg.duration_periods().map(|n| n + 1),
        TimingMode::Realtime => cfg.duration_periods(),
    };
    // Bounded for any duration: with the recorder on, trajectory.csv comes
    // from the record and this in-memory log is not used.
    let log_rows = if cfg.record.enabled {
        1
    } else {
        cfg.log.ring_rows
    };
    LoopConfig {
        mode: cfg.mode,
        period_ns: cfg.period_ns,
        command_validity_ns: cfg.command_validity_ns(),
        lockstep_timeout_ns: cfg.lockstep_timeout_ms * 1_000_000,
        // The telemetry thread publishes the newest snapshot at
        // status_rate_hz: a snapshot ten times per publication keeps it at
        // most a tenth of its period old, without copying it every cycle.
        status_every: status_every(cfg.status_rate_hz, cfg.period_ns),
        max_periods,
        alloc_warmup_cycles: cfg.alloc_warmup_cycles,
        log_every: cfg.log.every,
        log_rows,
        settle_s,
    }
}

/// Cycles between two status snapshots: ten per telemetry publication
/// (at 10 Hz and 1 kHz: every 10th cycle), at least every cycle.
fn status_every(rate_hz: f64, period_ns: u64) -> u32 {
    let publication_ns = 1e9 / rate_hz.max(1e-3);
    ((publication_ns / 10.0 / period_ns.max(1) as f64).floor() as u32).clamp(1, 10_000)
}

/// Switches the calling (loop) thread to real time — after every
/// allocation of the set-up — and prints the one-line banner.
fn enter_realtime(cfg: &ControllerConfig, bounded: bool) -> rt::RtReport {
    let rt_report = rt::setup_thread(&RtRequest {
        thread_name: Some(LOOP_THREAD.into()),
        lock_memory: cfg.lock_memory,
        priority: cfg.priority,
        cpu: cfg.cpu(),
        prefault_stack_kib: cfg.prefault_stack_kib,
    });
    for w in rt_report.warnings() {
        eprintln!("omm-controller: {w}");
    }
    let duration = if bounded {
        format!("{} s", cfg.duration_s)
    } else {
        "until SIGINT/SIGTERM".to_string()
    };
    println!(
        "omm-controller: robot {}, {}, {} mode, reference {}, period {} µs, {duration}; real-time: {}",
        cfg.robot,
        cfg.controller.name(),
        cfg.mode.name(),
        cfg.reference.name(),
        cfg.period_ns as f64 / 1000.0,
        rt_report.one_line()
    );
    rt_report
}

/// Opens the services, builds the loop, runs it, sends the final Hold, and
/// writes the outputs. Runs on the loop thread, which owns every iceoryx2
/// object (they are not `Send`).
fn loop_thread(
    mut cfg: ControllerConfig,
    scenario: Scenario,
    law: ArmLaw,
    claim: OutClaim,
    counting: bool,
    status: Arc<StatusSlot>,
    inbox: Arc<Inbox>,
    helpers: rt::Step,
) -> Result<(), Fail> {
    let mut services = open_services(&cfg, status, Arc::clone(&inbox))?;
    // The robot is ours: now the run folder (omm_shared::outdir).
    let run_dir = omm_shared::outdir::run_dir("controller", claim.out.as_deref(), true)
        .map_err(|e| cli_error("out", "--out", e.to_string()))?;
    let dir = omm_shared::outdir::claim_sub(&run_dir, "controller", claim.force)
        .map_err(|e| cli_error("out", "--out", e.to_string()))?;
    cfg.out = run_dir.display().to_string();
    let ports = services.ports.take().expect("opened with ports");
    let keeper = services.keeper.take().expect("opened with a keeper");
    let keeper_stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let keeper_flag = Arc::clone(&keeper_stop);
    let keeper = std::thread::Builder::new()
        .name(KEEPER_THREAD.into())
        .spawn(move || {
            keeper.run(KEEPER_POLL, || {
                keeper_flag.load(std::sync::atomic::Ordering::Acquire)
            })
        })
        .map_err(|e| Fail::Run(format!("cannot start the connection keeper thread: {e}")))?;
    let loop_cfg = loop_config(&cfg, scenario.settle_s);
    let safety = SafetyConfig {
        state_timeout_ns: cfg.state_timeout_ns(),
        rearm_good_states: cfg.rearm_good_states,
        limits: cfg.limits,
    };
    let hlog_path = dir.join("latency.hlog");
    let hlog = IntervalLog::create(
        &hlog_path,
        &metric::TAGS,
        cfg.latency.interval_ms * 1_000_000,
        cfg.latency.interval_slots,
        ipc::monotonic_ns(),
    )
    .map_err(|e| Fail::Run(format!("{}: {e}", hlog_path.display())))?;
    let mut ctl = Controller::new(ports, MonotonicClock, loop_cfg, law, safety, Some(hlog));
    if cfg.reference == Reference::Trajectory {
        ctl.follow_trajectories(cfg.trajectory.limits());
    }
    let writer = if cfg.record.enabled {
        let rec = CycleRecorder::create(&dir, cfg.record.ring_cycles, cfg.record.ring_trajectories)
            .map_err(|e| Fail::Run(e.to_string()))?;
        let info = run_info(&cfg, &scenario);
        let w = recorder::start_writer(&rec, &dir, &info, cfg.log.every).map_err(Fail::Run)?;
        ctl.set_recorder(rec);
        Some(w)
    } else {
        None
    };

    let rt_report = enter_realtime(&cfg, loop_cfg.max_periods.is_some());
    let stop = ctl.run(&rt::stop_requested);
    ctl.shutdown();
    rt::set_normal_priority();
    keeper_stop.store(true, std::sync::atomic::Ordering::Release);
    let keeper_updates = keeper.join().unwrap_or(0);
    let state_deferred = ctl.ports().state.deferred();

    // Outputs (not real-time).
    let hlog_stats = match ctl.finish_interval_log() {
        Some(Ok(s)) => Some(s),
        Some(Err(e)) => {
            eprintln!("omm-controller: {}: {e}", hlog_path.display());
            None
        }
        None => None,
    };
    let report = ctl.report();
    let mem = rt::mem_usage();
    let memory = omm_shared::memory::breakdown();
    let mut files = vec![hlog_path.display().to_string()];
    let record = writer.map(|(w, mcap)| {
        let r = w.finish();
        if let Some(e) = &r.error {
            eprintln!(
                "omm-controller: {e}; the ring still holds the last cycles: `omm record recover {}`",
                cfg.out
            );
        }
        files.push(mcap.display().to_string());
        files.push(dir.join("trajectory.csv").display().to_string());
        r
    });
    files.extend(write_traces(&dir, &ctl, record.is_none())?);
    let extra = serde_json::json!({
        "program": "omm-controller",
        "robot": cfg.robot,
        "mode": cfg.mode.name(),
        "controller": cfg.controller.name(),
        "scenario": scenario.name,
        "period_ns": cfg.period_ns,
        "histogram_value_unit": "ns (the .hgrm Value column and latency.hlog values; scaling ratio 1)",
        "armed_cycles": report.stats.armed_cycles,
        "loop_allocations": {
            "count": report.loop_allocations.count,
            "bytes": report.loop_allocations.bytes,
            "armed_cycles": report.stats.armed_cycles,
            "warmup_cycles": cfg.alloc_warmup_cycles,
            "counting_active": counting,
        },
        "rss_kb": mem.rss_kb,
        "hwm_kb": mem.hwm_kb,
        "locked_kb": mem.locked_kb,
        "memory": memory,
        "speed_x_realtime": speed_x_realtime(&report),
        "interval_log": hlog_stats,
        "rt": rt_report,
        "helper_cpus": helpers,
        "dead_nodes_cleaned": services.cleaned,
        "state_connections": {
            "keeper_updates": keeper_updates,
            "deferred_reads": state_deferred,
            "publisher_rearms": report.state_publisher_rearms,
        },
        "trajectory_receiver": {
            "received": inbox.received(),
            "foreign": inbox.foreign(),
        },
        "record": record.as_ref().map(|r| serde_json::json!({
            "file": r.file,
            "bytes": r.bytes,
            "channels": r.channels.iter().map(|(t, s)| serde_json::json!({"topic": t, "stats": s})).collect::<Vec<_>>(),
            "error": r.error,
            "ring_bytes": ctl.recorder().map(|x| x.ring_bytes()),
            "ring_locked": ctl.recorder().map(|x| x.locked()),
        })),
        "config": cfg,
        "files": files,
    });
    write_summary(&dir, &report, extra)?;
    print_stop_line(stop, &report, &mem);
    print_reference_line(&cfg, &report);
    print_percentile_table(&ctl.histograms().named());
    println!("omm-controller: wrote {}", dir.display());
    Ok(())
}

/// Writes the four `.hgrm` files and (`with_csv`: the recorder is off)
/// `trajectory.csv` from the in-memory log; returns their paths.
fn write_traces(
    dir: &Path,
    ctl: &Controller<IpcPorts, MonotonicClock>,
    with_csv: bool,
) -> Result<Vec<String>, Fail> {
    let mut files = Vec::new();
    for (name, h) in ctl.histograms().named() {
        let p = dir.join(format!("{name}.hgrm"));
        h.write_hgrm(&p).map_err(|e| Fail::Run(e.to_string()))?;
        files.push(p.display().to_string());
    }
    files.extend(
        ctl.stages()
            .write_hgrm(dir, "stage_")
            .map_err(|e| Fail::Run(e.to_string()))?,
    );
    if with_csv {
        let traj = dir.join("trajectory.csv");
        omm_shared::trajlog::write_csv(&traj, &ctl.trajectory().to_vec()).map_err(Fail::Run)?;
        files.push(traj.display().to_string());
    }
    Ok(files)
}

/// What the record says about its run: the configuration and the scenario
/// (as TOML, so `omm replay` rebuilds the law from the file alone).
fn run_info(cfg: &ControllerConfig, scenario: &Scenario) -> RunInfo {
    let cfg_toml = toml::to_string(cfg).unwrap_or_default();
    let scen_toml = toml::to_string(scenario).unwrap_or_default();
    let mut m = std::collections::BTreeMap::new();
    for (k, v) in [
        ("program", omm_controller::recorder::PROGRAM.to_string()),
        ("version", env!("CARGO_PKG_VERSION").to_string()),
        ("robot", cfg.robot.clone()),
        ("mode", cfg.mode.name().to_string()),
        ("controller", cfg.controller.name().to_string()),
        ("reference", cfg.reference.name().to_string()),
        ("scenario", scenario.name.clone()),
        ("period_ns", cfg.period_ns.to_string()),
        ("log_every", cfg.log.every.to_string()),
        ("settle_s", scenario.settle_s.to_string()),
        ("config_toml", cfg_toml.clone()),
        ("scenario_toml", scen_toml.clone()),
    ] {
        m.insert(k.to_string(), v);
    }
    RunInfo {
        metadata: m,
        attachments: vec![
            (
                "config.toml".into(),
                "application/toml".into(),
                cfg_toml.into_bytes(),
            ),
            (
                "scenario.toml".into(),
                "application/toml".into(),
                scen_toml.into_bytes(),
            ),
        ],
    }
}

/// Trajectory time covered per wall second.
fn speed_x_realtime(report: &RunReport) -> f64 {
    let sim_span = report.sim_time_s[1] - report.sim_time_s[0];
    if report.wall_s > 0.0 {
        sim_span / report.wall_s
    } else {
        0.0
    }
}

/// `DIR/summary.json`: the report's fields with `extra` merged in.
fn write_summary(dir: &Path, report: &RunReport, extra: serde_json::Value) -> Result<(), Fail> {
    let mut summary = serde_json::to_value(report).map_err(|e| Fail::Run(e.to_string()))?;
    if let (Some(s), Some(e)) = (summary.as_object_mut(), extra.as_object()) {
        for (k, v) in e {
            s.insert(k.clone(), v.clone());
        }
    }
    let spath = dir.join("summary.json");
    std::fs::write(
        &spath,
        serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n",
    )
    .map_err(|e| Fail::Run(format!("{}: {e}", spath.display())))
}

/// The counters and the tracking line printed at the end.
fn print_stop_line(stop: StopReason, report: &RunReport, mem: &rt::MemUsage) {
    let st = &report.stats;
    println!(
        "omm-controller: stopped ({}): {} cycles, {} overruns, {} hold cycles, {} faults, {} seq gaps, {} seq resets, \
         {} foreign state samples; loop allocations {} ({} B) over {} armed cycles; RSS {} KiB (peak {} KiB)",
        match stop {
            StopReason::Duration => "duration",
            StopReason::Signal => "signal",
        },
        st.cycles,
        st.overruns,
        st.hold_cycles,
        report.faults,
        report.seq_gaps,
        report.seq_resets,
        report.foreign_samples,
        report.loop_allocations.count,
        report.loop_allocations.bytes,
        st.armed_cycles,
        mem.rss_kb,
        mem.hwm_kb
    );
    let t = &report.tracking;
    if t.samples > 0 {
        println!(
            "omm-controller: tracking RMS after {} s: x {:.4} y {:.4} θb {:.4} θ1 {:.4} θ2 {:.4} θ3 {:.4}",
            t.settle_s,
            t.rms_after_settle[0],
            t.rms_after_settle[1],
            t.rms_after_settle[2],
            t.rms_after_settle[3],
            t.rms_after_settle[4],
            t.rms_after_settle[5]
        );
    }
}

/// The trajectory messages accepted and refused (when following them, or
/// when any was refused).
fn print_reference_line(cfg: &ControllerConfig, report: &RunReport) {
    let r = &report.reference;
    if cfg.reference == Reference::Trajectory || r.counters.refused_total() > 0 {
        println!(
            "omm-controller: reference {}: {} trajectory message(s) accepted, {} refused (last refused seq {}: {}), seq in force {}",
            r.kind,
            r.counters.accepted,
            r.counters.refused_total(),
            r.counters.last_refused_seq,
            if r.last_refusal_detail.code != 0 && !r.last_refusal_detail.what.is_empty() {
                r.last_refusal_detail.to_string()
            } else {
                omm_shared::abi::refusal_reason_name(r.counters.last_refusal).to_string()
            },
            r.active_seq
        );
    }
}

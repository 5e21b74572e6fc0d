//! `omm-pingpong`: the IPC floor of omm — a raw iceoryx2 ping-pong between
//! two processes with omm's payloads, QoS and wake mechanism, and nothing
//! else (no model, no controller, no simulation).
//!
//! ```text
//! omm-pingpong [--duration S] [--out DIR] [--robot NAME] [--cpu N] [--priority P]
//!              [--plant-cpu M] [--plant-priority Q] [--period-us U]
//! ```
//!
//! * The **ping** process (this one, in the plant's role) publishes an
//!   `omm::PlantState.v1` (232 B) on `omm/<robot>/state` and notifies; it
//!   then waits for the `omm::Command.v1` (112 B) answering that state on
//!   `omm/<robot>/command` and records the **round trip** = command received
//!   − state stamp, exactly as `omm-plant` records it in lockstep mode
//!   (stamp taken just before the send, receive time just after
//!   `Receiver::newest`).
//! * The **pong** process (a child: this binary with `--role pong`, in the
//!   controller's role) waits for the state event, takes the newest state
//!   and answers with a command carrying `state_seq`.
//! * Both wait with [`Receiver::wait`] (`ppoll` on the listener's
//!   descriptor, then drain) — the wake mechanism of omm's lockstep mode —
//!   and use [`Channel`] (history 1, buffer 1, safe overflow, command
//!   `max_publishers = 1`) like omm's processes.
//! * Real-time set-up as `omm-controller`: `mlockall`, `SCHED_FIFO`, pinning,
//!   256 KiB stack pre-fault, each best effort with a warning. Pong takes
//!   the controller's `--cpu`/`--priority`, ping the plant's
//!   `--plant-cpu`/`--plant-priority` (default: the other core, priority
//!   `P − 10`), as `omm bench` places `omm-plant`.
//! * `--period-us 0` (default) runs back to back like lockstep; `U > 0`
//!   paces the pings on absolute deadlines every U µs.
//!
//! Outputs `DIR/pingpong/summary.json` (`latency_ns.round_trip` with p50,
//! p90, p99, p999, p9999, max, count, mean; `round_trips`, `timeouts`) and
//! `DIR/pingpong/round_trip.hgrm` (HdrHistogram percentile distribution, ns),
//! the same files `omm-plant` writes. SIGINT/SIGTERM end the run early and
//! still write them.

use clap::Parser;
use omm_shared::abi::{command_service, qos, state_service, Command, PlantState, MODE_RUN};
use omm_shared::ipc::{self, monotonic_ns, Channel, Receiver, Sender};
use omm_shared::latency::{self, LatencyHistogram};
use omm_shared::rt;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Longest single `ppoll` (so the stop flag is seen promptly).
const WAIT_SLICE: Duration = Duration::from_millis(100);
/// A ping without an answer for this long is counted as a timeout.
const ANSWER_TIMEOUT_NS: u64 = 1_000_000_000;
/// Time the pong process gets to connect.
const CONNECT_TIMEOUT_NS: u64 = 10_000_000_000;

/// Raw iceoryx2 ping-pong with omm's payloads (PlantState → Command) and
/// wake mechanism (notify + ppoll): the IPC floor of omm's round trip.
#[derive(Debug, Parser)]
#[command(name = "omm-pingpong", version)]
struct Args {
    /// Measurement time [s] (wall clock).
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// Output directory: writes `DIR/pingpong/summary.json` and
    /// `DIR/pingpong/round_trip.hgrm`; refused when `DIR/pingpong/` holds
    /// files unless --force [default: a fresh out/pingpong/<UTC timestamp>/].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a `DIR/pingpong/` that holds another run's files.
    #[arg(long)]
    force: bool,
    /// Robot name in the service names `omm/<robot>/…` (must not be a running robot).
    #[arg(long, default_value = "pingpong")]
    robot: String,
    /// CPU of the pong process (the controller's role).
    #[arg(long, default_value_t = 1)]
    cpu: usize,
    /// SCHED_FIFO priority of the pong process, 0 = SCHED_OTHER.
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// CPU of the ping process (the plant's role); default: the other core.
    #[arg(long)]
    plant_cpu: Option<usize>,
    /// SCHED_FIFO priority of the ping process; default: priority − 10.
    #[arg(long)]
    plant_priority: Option<i32>,
    /// 0: back to back (as lockstep); U > 0: one ping every U µs on absolute deadlines.
    #[arg(long, default_value_t = 0)]
    period_us: u64,
    /// Internal: `ping` (default) or `pong` (spawned by ping).
    #[arg(long, default_value = "ping", hide = true)]
    role: String,
}

fn usage(message: impl std::fmt::Display) -> ExitCode {
    eprintln!("omm-pingpong: {message}");
    ExitCode::from(2)
}

/// The core that is not `cpu` on a 2-core machine (the first other one otherwise).
fn other_cpu(cpu: usize) -> Option<usize> {
    let n = std::thread::available_parallelism().map_or(1, |n| n.get());
    (0..n).find(|&c| c != cpu)
}

fn main() -> ExitCode {
    let args: Args = match omm_plant::cli::parse_args(usage) {
        Ok(a) => a,
        Err(code) => return code,
    };
    if let Err(m) = omm_shared::abi::validate_robot_name(&args.robot) {
        return usage(format!("--robot: {m}"));
    }
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 1e6) {
        return usage(format!(
            "--duration: {} must be in (0, 1e6] s",
            args.duration
        ));
    }
    for (name, p) in [
        ("--priority", Some(args.priority)),
        ("--plant-priority", args.plant_priority),
    ] {
        if let Some(p) = p {
            if !(0..=99).contains(&p) {
                return usage(format!("{name}: {p} must be in 0..=99 (0 = SCHED_OTHER)"));
            }
        }
    }
    if let Err(e) = rt::install_stop_handler() {
        eprintln!("omm-pingpong: {e}");
        return ExitCode::from(1);
    }
    ipc::init_logging();
    let result = match args.role.as_str() {
        "ping" => ping(&args),
        "pong" => pong(&args),
        other => return usage(format!("--role: '{other}' is not one of ping, pong")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("omm-pingpong ({}): {e}", args.role);
            ExitCode::from(1)
        }
    }
}

fn rt_setup(name: &str, priority: i32, cpu: Option<usize>) -> rt::RtReport {
    let report = rt::setup_thread(&rt::RtRequest {
        thread_name: Some(name.into()),
        lock_memory: true,
        priority,
        cpu,
        prefault_stack_kib: 256,
    });
    for w in report.warnings() {
        eprintln!("omm-pingpong: {w}");
    }
    report
}

/// The iceoryx2 node `node_name` (after cleaning up dead nodes) and the two
/// services of `robot`, opened as omm-plant and omm-controller open them:
/// `(node, state, command)`. The node must outlive the channels' ports.
fn open_services(
    node_name: &str,
    robot: &str,
) -> Result<(impl Sized, Channel<PlantState>, Channel<Command>), String> {
    let cfg = ipc::config().map_err(|e| e.to_string())?;
    ipc::cleanup_dead_nodes(&cfg);
    let node = ipc::create_node(node_name, &cfg).map_err(|e| e.to_string())?;
    let state = Channel::<PlantState>::open(&node, &state_service(robot), qos::MAX_PUBLISHERS)
        .map_err(|e| e.to_string())?;
    let command =
        Channel::<Command>::open(&node, &command_service(robot), qos::COMMAND_MAX_PUBLISHERS)
            .map_err(|e| e.to_string())?;
    Ok((node, state, command))
}

/// The controller's role: answer every state with a command.
fn pong(args: &Args) -> Result<(), String> {
    let (_node, state, command) = open_services("omm-pingpong-pong", &args.robot)?;
    let rx: Receiver<PlantState> = state.receiver().map_err(|e| e.to_string())?;
    let tx: Sender<Command> = command.sender().map_err(|e| e.to_string())?;
    rt_setup("omm-pong", args.priority, Some(args.cpu));
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    let mut cmd = Command::zeroed();
    cmd.mode = MODE_RUN;
    let mut failed_sends = 0u64;
    while !rt::stop_requested() {
        // As omm-controller in lockstep: take the newest state if there is
        // one, otherwise wait for the state event (ppoll), then look again.
        if let Some(s) = rx.newest() {
            cmd.seq += 1;
            cmd.state_seq = s.seq;
            cmd.stamp_ns = monotonic_ns();
            cmd.valid_until_ns = cmd.stamp_ns + 3_000_000;
            if tx.send(&cmd).is_err() {
                failed_sends += 1;
            }
            continue;
        }
        if !rx.wait(WAIT_SLICE) {
            // SAFETY: getppid has no preconditions.
            if unsafe { libc::getppid() } != parent {
                break; // the ping process is gone
            }
        }
    }
    rt::set_normal_priority();
    if failed_sends > 0 {
        eprintln!("omm-pingpong (pong): {failed_sends} failed sends");
    }
    Ok(())
}

/// Terminates and reaps the pong child when dropped (also on errors).
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        // SAFETY: signalling our own child by pid.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = monotonic_ns() + 5_000_000_000;
        loop {
            match self.0.try_wait() {
                Ok(Some(_)) | Err(_) => return,
                Ok(None) if monotonic_ns() > deadline => {
                    let _ = self.0.kill();
                    let _ = self.0.wait();
                    return;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    }
}

/// Waits for the command answering `seq`; `true` when it arrived, with the
/// receive time in `at`. Stale answers (older seqs) are skipped.
fn await_answer(rx: &Receiver<Command>, seq: u64, deadline: u64, at: &mut u64) -> bool {
    loop {
        if let Some(c) = rx.newest() {
            let now = monotonic_ns();
            if c.state_seq == seq {
                *at = now;
                return true;
            }
        }
        let now = monotonic_ns();
        if now >= deadline || rt::stop_requested() {
            return false;
        }
        rx.wait(WAIT_SLICE.min(Duration::from_nanos(deadline - now)));
    }
}

/// The plant's role: ping, await the answer, record the round trip.
fn ping(args: &Args) -> Result<(), String> {
    let plant_cpu = args.plant_cpu.or_else(|| other_cpu(args.cpu));
    let plant_priority = args.plant_priority.unwrap_or(if args.priority > 0 {
        (args.priority - 10).max(1)
    } else {
        0
    });
    let dir = omm_shared::outdir::run_dir("pingpong", args.out.as_deref(), true)
        .and_then(|d| omm_shared::outdir::claim_sub(&d, "pingpong", args.force))
        .map_err(|e| format!("--out: {e}"))?;

    let (_node, state, command) = open_services("omm-pingpong-ping", &args.robot)?;
    let tx: Sender<PlantState> = state.sender().map_err(|e| e.to_string())?;
    let rx: Receiver<Command> = command.receiver().map_err(|e| e.to_string())?;

    let exe = std::env::current_exe().map_err(|e| format!("current_exe: {e}"))?;
    let _child = Child(
        std::process::Command::new(exe)
            .args(["--role", "pong", "--robot", &args.robot])
            .args(["--cpu", &args.cpu.to_string()])
            .args(["--priority", &args.priority.to_string()])
            .spawn()
            .map_err(|e| format!("spawning the pong process: {e}"))?,
    );

    let mut hist = LatencyHistogram::new();
    let report = rt_setup("omm-ping", plant_priority, plant_cpu);
    let mut s = PlantState::zeroed();
    s.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
    s.status = omm_shared::abi::STATUS_SIMULATED;

    // Connect: ping until the pong answers (not measured; the first sends
    // after connecting set the connection up and allocate).
    let connect_deadline = monotonic_ns() + CONNECT_TIMEOUT_NS;
    let mut at = 0;
    loop {
        s.seq += 1;
        s.stamp_ns = monotonic_ns();
        let _ = tx.send(&s);
        let d = (monotonic_ns() + 2_000_000).min(connect_deadline);
        if await_answer(&rx, s.seq, d, &mut at) {
            break;
        }
        if rt::stop_requested() || monotonic_ns() >= connect_deadline {
            rt::set_normal_priority();
            return Err("the pong process did not answer within 10 s".into());
        }
    }

    let period_ns = args.period_us * 1000;
    let start = monotonic_ns();
    let end = start + (args.duration * 1e9) as u64;
    // Paced: the schedule and overrun definition of every omm loop.
    let mut pacer = rt::Pacer::new(start + period_ns, period_ns.max(1));
    let (mut round_trips, mut timeouts, mut failed_sends) = (0u64, 0u64, 0u64);
    let mut first = true;
    while !rt::stop_requested() {
        if period_ns > 0 {
            if !first {
                pacer.advance(monotonic_ns());
            }
            first = false;
            pacer.sleep();
        }
        s.seq += 1;
        s.sim_time_ns += 1_000_000;
        s.stamp_ns = monotonic_ns();
        if s.stamp_ns >= end {
            break;
        }
        if tx.send(&s).is_err() {
            failed_sends += 1;
        }
        if await_answer(&rx, s.seq, s.stamp_ns + ANSWER_TIMEOUT_NS, &mut at) {
            hist.record(at - s.stamp_ns);
            round_trips += 1;
        } else if !rt::stop_requested() {
            timeouts += 1;
        }
    }
    let wall_s = (monotonic_ns() - start) as f64 * 1e-9;
    rt::set_normal_priority();

    let p = hist.percentiles();
    let summary = serde_json::json!({
        "tool": "omm-pingpong",
        "robot": args.robot,
        "payloads": {
            "state": { "type": PlantState::TYPE_NAME, "bytes": std::mem::size_of::<PlantState>() },
            "command": { "type": Command::TYPE_NAME, "bytes": std::mem::size_of::<Command>() },
        },
        "wake": "notify + ppoll on the listener fd (omm_shared::ipc::Receiver::wait)",
        "period_us": args.period_us,
        "duration_s": wall_s,
        "round_trips": round_trips,
        "timeouts": timeouts,
        "failed_sends": failed_sends,
        "overruns": pacer.overruns(),
        "pong": { "cpu": args.cpu, "priority": args.priority },
        "ping": { "cpu": plant_cpu, "priority": plant_priority, "rt": report },
        "latency_ns": { "round_trip": p },
    });
    let json = dir.join("summary.json");
    std::fs::write(
        &json,
        serde_json::to_string_pretty(&summary).expect("JSON of plain values") + "\n",
    )
    .map_err(|e| format!("{}: {e}", json.display()))?;
    let hgrm = dir.join("round_trip.hgrm");
    hist.write_hgrm(&hgrm).map_err(|e| e.to_string())?;
    eprintln!(
        "omm-pingpong: {round_trips} round trips in {wall_s:.3} s ({timeouts} timeouts), {} B state → {} B command",
        std::mem::size_of::<PlantState>(),
        std::mem::size_of::<Command>()
    );
    eprint!("{}", latency::percentile_table(&[("round trip", p)]));
    eprintln!(
        "omm-pingpong: wrote {} and {}",
        json.display(),
        hgrm.display()
    );
    Ok(())
}

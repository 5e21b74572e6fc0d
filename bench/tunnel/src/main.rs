//! `omm-tunnel` (also run as `omm tunnel`): carries omm telemetry from the
//! robot's iceoryx2 domain to another domain — on another host, or on the
//! same one — over Zenoh, and nothing back in by default (docs/monitor.md).
//!
//! ```text
//! omm-tunnel --export --domain A [--robot R]... [--listen EP]... [--connect EP]...
//!            [--rate HZ] [--state-rate HZ] [--allow-inbound-trajectory] [TLS]
//! omm-tunnel --import --domain B [--robot R]... [--max-robots N] [--rate HZ]
//!            [--state-rate HZ] [--listen EP]... [--connect EP]... [--forward-trajectory] [TLS]
//! TLS: --tls-cert FILE --tls-key FILE --tls-ca FILE --tls-peer-cn NAME...
//! ```
//!
//! * `--export` (the robot side): subscribes to `omm/<robot>/status` (and,
//!   with `--state-rate`, samples `omm/<robot>/state` at that rate) in its
//!   domain and puts the newest sample on the Zenoh key of the same name at
//!   `--rate`. It declares **no** Zenoh subscriber and creates **no**
//!   publisher in its domain, and its Zenoh access control denies every
//!   inbound put, so a `command`, `state`, `status` or `trajectory` put
//!   by anyone on the network cannot reach the robot's controller or
//!   bridge. The one exception is `--allow-inbound-trajectory`, a safety
//!   decision of whoever starts it: then it also subscribes to the Zenoh
//!   key `omm/<robot>/trajectory` (inbound puts allowed on that key only)
//!   and publishes what arrives on the robot's trajectory service (the
//!   controller still validates every message).
//! * `--import` (the monitor side): refuses a domain where an omm
//!   controller, plant or bridge is live ([`guard`]), and stops if one
//!   appears; subscribes to the Zenoh keys `omm/*/status` (and
//!   `omm/*/state`) and publishes each sample into its domain, where
//!   `omm monitor --domain B` sees it — only for the robots named by
//!   `--robot` (else the first `--max-robots` seen), at most `--rate`
//!   statuses and `--state-rate` states per robot and second. It never
//!   publishes `command` or `trajectory`. With `--forward-trajectory` it
//!   puts the trajectories published in its domain on Zenoh (they reach the
//!   robot only if its side allows them).
//! * Zenoh hardened by default ([`zconf`]): no scouting or gossip, messages
//!   bounded to 16 KiB, access control with default deny, and mutual TLS
//!   with per-certificate rules when `--tls-*` are given.
//!
//! Why not iceoryx2's own tunnel: in 0.9.3, `iceoryx2-services-tunnel`
//! (and `iox2-tunnel-zenoh`) discovers every service of the domain and
//! relays each one both ways, with no way to choose services or direction;
//! it would carry a remote `omm/<robot>/command` into the robot's domain.
//! This relay uses the Zenoh library the iceoryx2 backend uses
//! (`zenoh` 1.x) and copies the fixed-layout ABI samples as bytes; the
//! Zenoh attachment carries the ABI type name, checked on arrival.

mod guard;
mod zconf;

use clap::Parser;
use omm_shared::abi::{
    qos, state_service, status_service, trajectory_service, ControllerStatus, PlantState,
    Trajectory,
};
use omm_shared::ipc::{self, Channel, Ipc, IpcError, Node, Receiver, Sender};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(
    name = "omm-tunnel",
    version,
    about = "Relay omm telemetry between iceoryx2 domains (and hosts) over Zenoh; nothing flows into the robot's domain by default",
    after_help = "Run --export on the robot's host (in the robot's domain) and --import where \
                  omm monitor runs, in a domain of its own (the import refuses a domain with a \
                  live controller, plant or bridge). Endpoints are Zenoh locators; scouting and \
                  gossip are off, so give at least one --listen or --connect.\n\n\
                  One machine:\n  \
                  omm-tunnel --export --domain lab --listen tcp/127.0.0.1:7447\n  \
                  omm-tunnel --import --domain watch --connect tcp/127.0.0.1:7447\n\
                  Two hosts, mutual TLS (certificates: docs/monitor.md):\n  \
                  omm-tunnel --export --domain lab --listen tls/192.168.1.10:7447 \\\n    \
                  --tls-cert export.pem --tls-key export.key --tls-ca ca.pem --tls-peer-cn omm-monitor\n  \
                  omm-tunnel --import --domain watch --connect tls/192.168.1.10:7447 \\\n    \
                  --tls-cert monitor.pem --tls-key monitor.key --tls-ca ca.pem --tls-peer-cn omm-export"
)]
struct Cli {
    /// Robot side: relay telemetry out of this domain.
    #[arg(long, conflicts_with = "import", required_unless_present = "import")]
    export: bool,
    /// Monitor side: publish the relayed telemetry into this domain
    /// (needs --domain: a domain of its own).
    #[arg(long)]
    import: bool,
    /// iceoryx2 domain (file prefix). --export: the robot's [default:
    /// OMM_IOX_PREFIX, else iceoryx2's]; --import: required, and refused
    /// when an omm controller, plant or bridge is live in it.
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// Robots to relay (repeatable). --export [default: every robot with an
    /// omm/<robot>/status service in the domain, checked every second];
    /// --import: only these are published [default: the first --max-robots seen].
    #[arg(long, value_name = "NAME")]
    robot: Vec<String>,
    /// --import without --robot: publish at most this many robots (the first
    /// seen); 1..=64.
    #[arg(long, value_name = "N", default_value_t = 4)]
    max_robots: usize,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447 or,
    /// with --tls-*, tls/192.168.1.10:7447.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447
    /// or, with --tls-*, tls/192.168.1.10:7447.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// --export: status samples relayed per second at most; --import: status
    /// samples published per robot and second at most (more are dropped)
    /// [Hz]; 0.1..=1000.
    #[arg(long, value_name = "HZ", default_value_t = 10.0)]
    rate: f64,
    /// --export: also relay omm/<robot>/state, decimated to this rate [Hz];
    /// 0 = not at all [default 0]. Subscribing to state makes the plant's
    /// publisher set up one more connection (docs/monitor.md). --import:
    /// states published per robot and second at most; 0 = none [default
    /// 100]. 0..=100.
    #[arg(long, value_name = "HZ")]
    state_rate: Option<f64>,
    /// --export: SAFETY DECISION — accept omm/<robot>/trajectory messages
    /// from the remote side and publish them into the robot's domain.
    #[arg(long)]
    allow_inbound_trajectory: bool,
    /// --import: put the trajectories published in this domain on Zenoh.
    #[arg(long)]
    forward_trajectory: bool,
    /// Mutual TLS: this side's certificate (PEM; signed by --tls-ca).
    #[arg(long, value_name = "FILE")]
    tls_cert: Option<PathBuf>,
    /// Mutual TLS: the private key of --tls-cert (PEM).
    #[arg(long, value_name = "FILE")]
    tls_key: Option<PathBuf>,
    /// Mutual TLS: the certificate authority (PEM) both sides' certificates chain to.
    #[arg(long, value_name = "FILE")]
    tls_ca: Option<PathBuf>,
    /// Mutual TLS: common name of the other side's certificate (repeatable).
    /// --import: only these may put status and state; --export: only these
    /// may subscribe (and, with --allow-inbound-trajectory, put trajectories).
    #[arg(long, value_name = "NAME")]
    tls_peer_cn: Vec<String>,
}

/// Why the tunnel stopped: a usage or configuration error (exit 2), or a
/// runtime failure (exit 1).
enum Fail {
    Usage(String),
    Run(String),
}

impl From<String> for Fail {
    fn from(s: String) -> Self {
        Fail::Usage(s)
    }
}

impl From<&str> for Fail {
    fn from(s: &str) -> Self {
        Fail::Usage(s.to_string())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Fail::Usage(e)) => {
            eprintln!("omm-tunnel: {e}");
            ExitCode::from(2)
        }
        Err(Fail::Run(e)) => {
            eprintln!("omm-tunnel: {e}");
            ExitCode::from(1)
        }
    }
}

fn check_range(flag: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if !(v.is_finite() && v >= lo && v <= hi) {
        return Err(format!(
            "command line {flag}: = {v} is out of range: must be in {lo}..={hi} [{unit}]"
        ));
    }
    Ok(())
}

/// The TLS options, all three files or none, plus at least one peer name.
fn tls_of(cli: &Cli) -> Result<Option<zconf::Tls>, String> {
    match (&cli.tls_cert, &cli.tls_key, &cli.tls_ca) {
        (None, None, None) => {
            if !cli.tls_peer_cn.is_empty() {
                return Err(
                    "command line --tls-peer-cn: needs --tls-cert, --tls-key and --tls-ca".into(),
                );
            }
            Ok(None)
        }
        (Some(cert), Some(key), Some(ca)) => {
            for (flag, p) in [("--tls-cert", cert), ("--tls-key", key), ("--tls-ca", ca)] {
                if !p.is_file() {
                    return Err(format!(
                        "command line {flag} {}: no such file (docs/monitor.md, \"Mutual TLS\")",
                        p.display()
                    ));
                }
            }
            if cli.tls_peer_cn.is_empty() {
                return Err(
                    "command line: mutual TLS needs --tls-peer-cn NAME, the common name of the \
                     other side's certificate (--import: the export's; --export: the monitors')"
                        .into(),
                );
            }
            Ok(Some(zconf::Tls {
                cert: cert.clone(),
                key: key.clone(),
                ca: ca.clone(),
                peer_cn: cli.tls_peer_cn.clone(),
            }))
        }
        _ => Err("command line: mutual TLS needs all of --tls-cert, --tls-key and --tls-ca".into()),
    }
}

/// The Zenoh keys of `topic` for `robots` (`omm/*/topic` when none are named).
fn keys(robots: &[String], topic: &str) -> Vec<String> {
    if robots.is_empty() {
        vec![format!("omm/*/{topic}")]
    } else {
        robots.iter().map(|r| format!("omm/{r}/{topic}")).collect()
    }
}

fn run(cli: &Cli) -> Result<(), Fail> {
    if cli.import && cli.domain.is_none() {
        return Err(
            "--import needs --domain NAME, a domain of its own (without it, it would \
                    publish into the default domain, where the robot may run); then watch it \
                    with omm monitor --domain NAME"
                .into(),
        );
    }
    if let Some(d) = &cli.domain {
        ipc::set_domain(d).map_err(|e| format!("command line --domain: {e}"))?;
    }
    for r in &cli.robot {
        omm_shared::abi::validate_robot_name(r)
            .map_err(|e| format!("command line --robot: {e}"))?;
    }
    check_range("--rate", cli.rate, 0.1, 1000.0, "Hz")?;
    let state_rate = cli
        .state_rate
        .unwrap_or(if cli.import { 100.0 } else { 0.0 });
    check_range("--state-rate", state_rate, 0.0, 100.0, "Hz")?;
    if !(1..=64).contains(&cli.max_robots) {
        return Err(format!(
            "command line --max-robots: = {} is out of range: must be in 1..=64",
            cli.max_robots
        )
        .into());
    }
    if cli.import && cli.allow_inbound_trajectory {
        return Err("--allow-inbound-trajectory belongs to --export".into());
    }
    if cli.export && cli.forward_trajectory {
        return Err("--forward-trajectory belongs to --import".into());
    }
    if cli.listen.is_empty() && cli.connect.is_empty() {
        return Err("give at least one --listen or --connect endpoint (scouting is off)".into());
    }
    let tls = tls_of(cli)?;
    for (flag, eps) in [("--listen", &cli.listen), ("--connect", &cli.connect)] {
        for ep in eps {
            if let Some(w) = zconf::check_endpoint(flag, ep, tls.is_some())? {
                eprintln!("omm-tunnel: {w}");
            }
        }
    }
    ipc::init_logging();
    omm_shared::rt::install_stop_handler()?;
    let cfg = ipc::config().map_err(|e| e.to_string())?;
    let node = ipc::create_node("omm-tunnel", &cfg).map_err(|e| e.to_string())?;
    let domain = ipc::domain().unwrap_or_else(|| "(iceoryx2 default)".into());
    if cli.import {
        // Before anything is opened or published: refuse a robot's domain.
        let signs = guard::live_robot_processes(&node, &cfg, &|_: &str| 0)?;
        if !signs.is_empty() {
            return Err(format!(
                "--import --domain {domain}: refused: an omm controller, plant or bridge is live \
                 in this domain ({}). The import publishes what arrives from the network, so it \
                 must run in a domain of its own: give another --domain (and watch it with \
                 omm monitor --domain NAME)",
                signs.join("; ")
            )
            .into());
        }
    }
    let access = if cli.export {
        zconf::Access {
            put: if cli.allow_inbound_trajectory {
                keys(&cli.robot, "trajectory")
            } else {
                Vec::new()
            },
            subscribe: vec!["omm/*/status".into(), "omm/*/state".into()],
        }
    } else {
        let mut put = keys(&cli.robot, "status");
        if state_rate > 0.0 {
            put.extend(keys(&cli.robot, "state"));
        }
        zconf::Access {
            put,
            subscribe: if cli.forward_trajectory {
                vec!["omm/*/trajectory".into()]
            } else {
                Vec::new()
            },
        }
    };
    let zc = zconf::config(&cli.listen, &cli.connect, tls.as_ref(), &access)?;
    let session = zenoh::open(zc).wait().map_err(|e| {
        format!(
            "cannot open the Zenoh session (listen {:?}, connect {:?}): {e}",
            cli.listen, cli.connect
        )
    })?;
    let side = if cli.export { "export" } else { "import" };
    println!(
        "omm-tunnel: {side}, domain {domain}, listen {:?}, connect {:?}, {}{}",
        cli.listen,
        cli.connect,
        if tls.is_some() {
            "mutual TLS"
        } else {
            "no TLS"
        },
        if cli.allow_inbound_trajectory {
            "; INBOUND TRAJECTORIES ALLOWED"
        } else {
            ""
        }
    );
    if cli.export {
        export(cli, state_rate, &session, &node, &cfg).map_err(Fail::Run)
    } else {
        import(cli, state_rate, &session, &node, &cfg)
    }
}

/// Reads a fixed-layout ABI sample from bytes of exactly its size.
fn from_bytes<T: Copy>(b: &[u8]) -> Option<T> {
    (b.len() == core::mem::size_of::<T>())
        // SAFETY: exact size; T is one of the ABI types (integers and floats
        // only), for which every bit pattern is valid.
        .then(|| unsafe { core::ptr::read_unaligned(b.as_ptr().cast::<T>()) })
}

fn as_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: the ABI types have explicit padding only; every byte is initialised.
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), core::mem::size_of::<T>()) }
}

fn put<T: Copy>(session: &zenoh::Session, key: &str, type_name: &str, v: &T) -> bool {
    session
        .put(key, as_bytes(v).to_vec())
        .attachment(type_name.as_bytes().to_vec())
        .wait()
        .is_ok()
}

/// A Zenoh subscriber with its default FIFO handler.
type ZenohSub =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// The robot side's relay of one robot.
struct Exported {
    _status_ch: Channel<ControllerStatus>,
    status: Receiver<ControllerStatus>,
    state: Option<(Channel<PlantState>, Receiver<PlantState>)>,
    last_status_seq: u64,
    last_status_cycles: u64,
    last_state_seq: u64,
    next_state: Instant,
    inbound: Option<(Channel<Trajectory>, Sender<Trajectory>, ZenohSub)>,
}

fn export(
    cli: &Cli,
    state_rate: f64,
    session: &zenoh::Session,
    node: &Node<Ipc>,
    cfg: &ipc::IoxConfig,
) -> Result<(), String> {
    let period = Duration::from_secs_f64(1.0 / cli.rate);
    let state_period = (state_rate > 0.0).then(|| Duration::from_secs_f64(1.0 / state_rate));
    let mut robots: BTreeMap<String, Exported> = BTreeMap::new();
    let mut next_find = Instant::now();
    let (mut sent, mut next_report) = (0u64, Instant::now() + Duration::from_secs(10));
    while !omm_shared::rt::stop_requested() {
        let now = Instant::now();
        if now >= next_find {
            next_find = now + Duration::from_secs(1);
            let wanted = if cli.robot.is_empty() {
                ipc::list_robots(cfg).map_err(|e| e.to_string())?
            } else {
                cli.robot.clone()
            };
            for r in wanted {
                if robots.contains_key(&r) {
                    continue;
                }
                match open_export(
                    &r,
                    node,
                    session,
                    state_period.is_some(),
                    cli.allow_inbound_trajectory,
                ) {
                    Ok(x) => {
                        let state = if state_period.is_some() {
                            format!(" and omm/{r}/state at {state_rate} Hz")
                        } else {
                            String::new()
                        };
                        println!("omm-tunnel: relaying omm/{r}/status{state}");
                        robots.insert(r, x);
                    }
                    Err(e) => eprintln!("omm-tunnel: robot {r}: {e}"),
                }
            }
        }
        for (r, x) in robots.iter_mut() {
            if let Some(s) = x.status.newest() {
                x.status.drain_events();
                if s.seq != x.last_status_seq || s.cycles != x.last_status_cycles {
                    x.last_status_seq = s.seq;
                    x.last_status_cycles = s.cycles;
                    if put(session, &status_service(r), ControllerStatus::TYPE_NAME, &s) {
                        sent += 1;
                    }
                }
            }
            if let (Some((_, rx)), Some(p)) = (&x.state, state_period) {
                if now >= x.next_state {
                    x.next_state = now + p;
                    if let Some(s) = rx.newest() {
                        rx.drain_events();
                        if s.seq != x.last_state_seq {
                            x.last_state_seq = s.seq;
                            put(session, &state_service(r), PlantState::TYPE_NAME, &s);
                        }
                    }
                }
            }
            if let Some((_, tx, sub)) = &x.inbound {
                while let Ok(Some(sample)) = sub.try_recv() {
                    if !type_matches(&sample, Trajectory::TYPE_NAME) {
                        continue;
                    }
                    if let Some(t) = from_bytes::<Trajectory>(&sample.payload().to_bytes()) {
                        let _ = tx.send(&t);
                        println!("omm-tunnel: inbound trajectory seq {} for {r} (allowed by --allow-inbound-trajectory)", t.seq);
                    }
                }
            }
        }
        if Instant::now() >= next_report {
            next_report += Duration::from_secs(10);
            println!("omm-tunnel: {sent} status samples relayed so far");
        }
        std::thread::sleep(period);
    }
    println!("omm-tunnel: stopped; {sent} status samples relayed");
    Ok(())
}

fn open_export(
    robot: &str,
    node: &Node<Ipc>,
    session: &zenoh::Session,
    with_state: bool,
    inbound: bool,
) -> Result<Exported, String> {
    let e = |e: IpcError| e.to_string();
    let status_ch =
        Channel::<ControllerStatus>::open(node, &status_service(robot), qos::MAX_PUBLISHERS)
            .map_err(e)?;
    let status = status_ch.receiver().map_err(e)?;
    let state = if with_state {
        let ch = Channel::<PlantState>::open(node, &state_service(robot), qos::MAX_PUBLISHERS)
            .map_err(e)?;
        let rx = ch.receiver().map_err(e)?;
        Some((ch, rx))
    } else {
        None
    };
    let inbound = if inbound {
        let ch =
            Channel::<Trajectory>::open_trajectory(node, &trajectory_service(robot)).map_err(e)?;
        let tx = ch.sender().map_err(e)?;
        let sub = session
            .declare_subscriber(trajectory_service(robot))
            .wait()
            .map_err(|e| format!("zenoh subscriber: {e}"))?;
        Some((ch, tx, sub))
    } else {
        None
    };
    Ok(Exported {
        _status_ch: status_ch,
        status,
        state,
        last_status_seq: 0,
        last_status_cycles: 0,
        last_state_seq: 0,
        next_state: Instant::now(),
        inbound,
    })
}

fn type_matches(sample: &zenoh::sample::Sample, type_name: &str) -> bool {
    sample
        .attachment()
        .is_some_and(|a| a.to_bytes().as_ref() == type_name.as_bytes())
}

/// The robot name of a key `omm/<robot>/<topic>`.
fn robot_of<'a>(key: &'a str, topic: &str) -> Option<&'a str> {
    let r = key
        .strip_prefix("omm/")?
        .strip_suffix(topic)?
        .strip_suffix('/')?;
    omm_shared::abi::validate_robot_name(r).ok().map(|_| r)
}

/// At most `rate` events per second, with a burst of one second's worth.
struct Bucket {
    rate: f64,
    tokens: f64,
    at: Instant,
}

impl Bucket {
    fn new(rate: f64) -> Self {
        Self {
            rate,
            tokens: rate.max(1.0),
            at: Instant::now(),
        }
    }

    fn take(&mut self) -> bool {
        let now = Instant::now();
        let dt = now.duration_since(self.at).as_secs_f64();
        self.at = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.rate.max(1.0));
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The monitor side's publishers of one robot.
struct Imported {
    _status_ch: Channel<ControllerStatus>,
    status: Sender<ControllerStatus>,
    status_bucket: Bucket,
    state: Option<(Channel<PlantState>, Sender<PlantState>)>,
    state_bucket: Bucket,
    trajectory: Option<(Channel<Trajectory>, Receiver<Trajectory>)>,
}

/// What the import dropped, by reason (reported every 10 s and at the end).
#[derive(Default)]
struct Dropped {
    bad: u64,
    robot: u64,
    rate: u64,
}

fn import(
    cli: &Cli,
    state_rate: f64,
    session: &zenoh::Session,
    node: &Node<Ipc>,
    cfg: &ipc::IoxConfig,
) -> Result<(), Fail> {
    let zerr = |e: zenoh::Error| Fail::Run(format!("zenoh subscriber: {e}"));
    let status_sub = session
        .declare_subscriber("omm/*/status")
        .wait()
        .map_err(zerr)?;
    let state_sub = if state_rate > 0.0 {
        Some(
            session
                .declare_subscriber("omm/*/state")
                .wait()
                .map_err(zerr)?,
        )
    } else {
        None
    };
    let mut robots: BTreeMap<String, Imported> = BTreeMap::new();
    let mut got = 0u64;
    let mut dropped = Dropped::default();
    let mut said_full = false;
    let domain = ipc::domain().unwrap_or_default();
    let mut next_check = Instant::now() + Duration::from_secs(1);
    let mut next_report = Instant::now() + Duration::from_secs(10);
    while !omm_shared::rt::stop_requested() {
        let now = Instant::now();
        if now >= next_check {
            next_check = now + Duration::from_secs(1);
            let own = |name: &str| -> usize {
                robots
                    .iter()
                    .map(|(r, x)| {
                        usize::from(name == status_service(r))
                            + usize::from(name == state_service(r) && x.state.is_some())
                    })
                    .sum()
            };
            let signs = guard::live_robot_processes(node, cfg, &own).map_err(Fail::Run)?;
            if !signs.is_empty() {
                drop(robots);
                return Err(Fail::Run(format!(
                    "an omm controller, plant or bridge appeared in domain {domain} ({}): the \
                     import closed its publishers and stops; run it in a domain of its own",
                    signs.join("; ")
                )));
            }
        }
        if now >= next_report {
            next_report = now + Duration::from_secs(10);
            report(got, &dropped);
        }
        // Bounded per pass, so that the check above runs every second whatever arrives.
        for _ in 0..256 {
            let Ok(Some(sample)) = status_sub.recv_timeout(Duration::from_millis(10)) else {
                break;
            };
            let Some((r, s)) = decode::<ControllerStatus>(&sample, "status") else {
                dropped.bad += 1;
                continue;
            };
            let Some(x) = imported(cli, &mut robots, &r, node, &mut dropped, &mut said_full) else {
                continue;
            };
            if !x.status_bucket.take() {
                dropped.rate += 1;
                continue;
            }
            if x.status.send(&s).is_ok() {
                got += 1;
            }
        }
        for _ in 0..256 {
            let Some(Ok(Some(sample))) = state_sub.as_ref().map(|s| s.try_recv()) else {
                break;
            };
            let Some((r, s)) = decode::<PlantState>(&sample, "state") else {
                dropped.bad += 1;
                continue;
            };
            let Some(x) = imported(cli, &mut robots, &r, node, &mut dropped, &mut said_full) else {
                continue;
            };
            if !x.state_bucket.take() {
                dropped.rate += 1;
                continue;
            }
            if x.state.is_none() {
                // Checked every second above; the state publisher is opened
                // only while no plant, bridge or controller is live here.
                match Channel::<PlantState>::open(node, &state_service(&r), qos::MAX_PUBLISHERS)
                    .and_then(|ch| ch.sender().map(|tx| (ch, tx)))
                {
                    Ok(p) => x.state = Some(p),
                    Err(e) => {
                        eprintln!("omm-tunnel: robot {r}: {e}");
                        continue;
                    }
                }
            }
            if let Some((_, tx)) = &x.state {
                let _ = tx.send(&s);
            }
        }
        for (r, x) in robots.iter() {
            if let Some((_, rx)) = &x.trajectory {
                while let Some(t) = rx.next() {
                    put(session, &trajectory_service(r), Trajectory::TYPE_NAME, &t);
                }
                rx.drain_events();
            }
        }
    }
    report(got, &dropped);
    println!("omm-tunnel: stopped; {got} status samples published into the domain");
    Ok(())
}

fn report(got: u64, d: &Dropped) {
    println!(
        "omm-tunnel: {got} status samples published so far; dropped: {} malformed, {} of robots \
         not imported, {} over the rate limit",
        d.bad, d.robot, d.rate
    );
}

/// The robot and the sample of a Zenoh sample on `omm/<robot>/<topic>`,
/// if its type name and size are right.
fn decode<T: Copy + AbiType>(sample: &zenoh::sample::Sample, topic: &str) -> Option<(String, T)> {
    let r = robot_of(sample.key_expr().as_str(), topic)?.to_string();
    if !type_matches(sample, T::NAME) {
        return None;
    }
    from_bytes::<T>(&sample.payload().to_bytes()).map(|s| (r, s))
}

/// The ABI type name of a sample type.
trait AbiType {
    const NAME: &'static str;
}

impl AbiType for ControllerStatus {
    const NAME: &'static str = ControllerStatus::TYPE_NAME;
}

impl AbiType for PlantState {
    const NAME: &'static str = PlantState::TYPE_NAME;
}

/// The publishers of `robot`, opened on first use — if the import takes it
/// (named by --robot, or among the first --max-robots seen).
fn imported<'a>(
    cli: &Cli,
    robots: &'a mut BTreeMap<String, Imported>,
    robot: &str,
    node: &Node<Ipc>,
    dropped: &mut Dropped,
    said_full: &mut bool,
) -> Option<&'a mut Imported> {
    if !robots.contains_key(robot) {
        let take = if cli.robot.is_empty() {
            robots.len() < cli.max_robots
        } else {
            cli.robot.iter().any(|r| r == robot)
        };
        if !take {
            dropped.robot += 1;
            if cli.robot.is_empty() && !*said_full {
                *said_full = true;
                eprintln!(
                    "omm-tunnel: already importing {} robots (--max-robots); samples of further \
                     robots are dropped (name the robots with --robot)",
                    cli.max_robots
                );
            }
            return None;
        }
        let opened = (|| {
            let ch = Channel::<ControllerStatus>::open(
                node,
                &status_service(robot),
                qos::MAX_PUBLISHERS,
            )?;
            let tx = ch.sender()?;
            let trajectory = if cli.forward_trajectory {
                let tch = Channel::<Trajectory>::open_trajectory(node, &trajectory_service(robot))?;
                let rx = tch.receiver()?;
                Some((tch, rx))
            } else {
                None
            };
            Ok::<_, IpcError>(Imported {
                _status_ch: ch,
                status: tx,
                status_bucket: Bucket::new(cli.rate),
                state: None,
                state_bucket: Bucket::new(cli.state_rate.unwrap_or(100.0)),
                trajectory,
            })
        })();
        match opened {
            Ok(x) => {
                println!("omm-tunnel: publishing omm/{robot}/status into the domain");
                robots.insert(robot.to_string(), x);
            }
            Err(e) => {
                eprintln!("omm-tunnel: robot {robot}: {e}");
                return None;
            }
        }
    }
    robots.get_mut(robot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_name_the_robot_and_bytes_round_trip() {
        assert_eq!(robot_of("omm/robot0/status", "status"), Some("robot0"));
        assert_eq!(robot_of("omm/robot0/state", "status"), None);
        assert_eq!(robot_of("omm//status", "status"), None);
        let mut s = ControllerStatus::zeroed();
        s.cycles = 99;
        s.error[2] = 1.5;
        let b = as_bytes(&s).to_vec();
        assert_eq!(from_bytes::<ControllerStatus>(&b), Some(s));
        assert_eq!(
            from_bytes::<ControllerStatus>(&b[1..]),
            None,
            "wrong size refused"
        );
    }

    #[test]
    fn the_bucket_bounds_the_rate() {
        let mut b = Bucket::new(5.0);
        let taken = (0..100).filter(|_| b.take()).count();
        // A burst of one second's worth, then (within microseconds) nothing.
        assert!((5..=6).contains(&taken), "{taken}");
    }
}

//! `omm-tunnel` (also run as `omm tunnel`): carries omm telemetry from the
//! robot's iceoryx2 domain to another domain — on another host, or on the
//! same one — over Zenoh, and nothing back in by default (docs/monitor.md).
//!
//! ```text
//! omm-tunnel --export --domain A [--robot R]... [--listen EP]... [--connect EP]...
//!            [--rate HZ] [--state-rate HZ] [--allow-inbound-trajectory]
//! omm-tunnel --import --domain B [--listen EP]... [--connect EP]... [--forward-trajectory]
//! ```
//!
//! * `--export` (the robot side): subscribes to `omm/<robot>/status` (and,
//!   with `--state-rate`, samples `omm/<robot>/state` at that rate) in its
//!   domain and puts the newest sample on the Zenoh key of the same name at
//!   `--rate`. It declares **no** Zenoh subscriber and creates **no**
//!   publisher in its domain, so a `command`, `state`, `status` or
//!   `trajectory` published on the remote side cannot reach the robot's
//!   controller or bridge. The one exception is `--allow-inbound-trajectory`,
//!   a safety decision of whoever starts it: then it also subscribes to the
//!   Zenoh key `omm/<robot>/trajectory` and publishes what arrives on the
//!   robot's trajectory service (the controller still validates every message).
//! * `--import` (the monitor side): subscribes to the Zenoh keys
//!   `omm/*/status` and `omm/*/state` and publishes each sample into its
//!   domain, where `omm monitor --domain B` sees it. With
//!   `--forward-trajectory` it also puts the trajectories published in its
//!   domain on Zenoh (they reach the robot only if its side allows them).
//!
//! Why not iceoryx2's own tunnel: in 0.9.3, `iceoryx2-services-tunnel`
//! (and `iox2-tunnel-zenoh`) discovers every service of the domain and
//! relays each one both ways, with no way to choose services or direction;
//! it would carry a remote `omm/<robot>/command` into the robot's domain.
//! This relay uses the Zenoh library the iceoryx2 backend uses
//! (`zenoh` 1.x) and copies the fixed-layout ABI samples as bytes; the
//! Zenoh attachment carries the ABI type name, checked on arrival.

use clap::Parser;
use omm_shared::abi::{
    qos, state_service, status_service, trajectory_service, ControllerStatus, PlantState,
    Trajectory,
};
use omm_shared::ipc::{self, Channel, Ipc, IpcError, Node, Receiver, Sender};
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(
    name = "omm-tunnel",
    version,
    about = "Relay omm telemetry between iceoryx2 domains (and hosts) over Zenoh; nothing flows into the robot's domain by default",
    after_help = "Run --export on the robot's host (in the robot's domain) and --import where \
                  omm monitor runs. Endpoints are Zenoh locators such as tcp/192.168.1.10:7447; \
                  multicast scouting is off, so give at least one --listen or --connect. \
                  See docs/monitor.md."
)]
struct Cli {
    /// Robot side: relay telemetry out of this domain.
    #[arg(long, conflicts_with = "import", required_unless_present = "import")]
    export: bool,
    /// Monitor side: publish the relayed telemetry into this domain.
    #[arg(long)]
    import: bool,
    /// iceoryx2 domain (file prefix) [default: OMM_IOX_PREFIX, else iceoryx2's].
    #[arg(long, value_name = "NAME")]
    domain: Option<String>,
    /// --export: robots to relay (repeatable) [default: every robot with an
    /// omm/<robot>/status service in the domain, checked every second].
    #[arg(long, value_name = "NAME")]
    robot: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/192.168.1.10:7447.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// --export: status samples relayed per second at most [Hz]; 0.1..=1000.
    #[arg(long, value_name = "HZ", default_value_t = 10.0)]
    rate: f64,
    /// --export: also relay omm/<robot>/state, decimated to this rate [Hz];
    /// 0 = not at all; 0..=100. Subscribing to state makes the plant's
    /// publisher set up one more connection (docs/monitor.md).
    #[arg(long, value_name = "HZ", default_value_t = 0.0)]
    state_rate: f64,
    /// --export: SAFETY DECISION — accept omm/<robot>/trajectory messages
    /// from the remote side and publish them into the robot's domain.
    #[arg(long)]
    allow_inbound_trajectory: bool,
    /// --import: put the trajectories published in this domain on Zenoh.
    #[arg(long)]
    forward_trajectory: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("omm-tunnel: {e}");
            ExitCode::from(2)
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

fn run(cli: &Cli) -> Result<(), String> {
    if let Some(d) = &cli.domain {
        ipc::set_domain(d).map_err(|e| format!("command line --domain: {e}"))?;
    }
    for r in &cli.robot {
        omm_shared::abi::validate_robot_name(r)
            .map_err(|e| format!("command line --robot: {e}"))?;
    }
    check_range("--rate", cli.rate, 0.1, 1000.0, "Hz")?;
    check_range("--state-rate", cli.state_rate, 0.0, 100.0, "Hz")?;
    if cli.import && (cli.allow_inbound_trajectory || !cli.robot.is_empty() || cli.state_rate > 0.0)
    {
        return Err(
            "--allow-inbound-trajectory, --robot and --state-rate belong to --export".into(),
        );
    }
    if cli.export && cli.forward_trajectory {
        return Err("--forward-trajectory belongs to --import".into());
    }
    if cli.listen.is_empty() && cli.connect.is_empty() {
        return Err(
            "give at least one --listen or --connect endpoint (multicast scouting is off)".into(),
        );
    }
    ipc::init_logging();
    omm_shared::rt::install_stop_handler()?;
    let session = open_zenoh(&cli.listen, &cli.connect)?;
    let cfg = ipc::config().map_err(|e| e.to_string())?;
    let node = ipc::create_node("omm-tunnel", &cfg).map_err(|e| e.to_string())?;
    let side = if cli.export { "export" } else { "import" };
    println!(
        "omm-tunnel: {side}, domain {}, listen {:?}, connect {:?}{}",
        ipc::domain().unwrap_or_else(|| "(iceoryx2 default)".into()),
        cli.listen,
        cli.connect,
        if cli.allow_inbound_trajectory {
            "; INBOUND TRAJECTORIES ALLOWED"
        } else {
            ""
        }
    );
    if cli.export {
        export(cli, &session, &node, &cfg)
    } else {
        import(cli, &session, &node)
    }
}

fn open_zenoh(listen: &[String], connect: &[String]) -> Result<zenoh::Session, String> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| format!("zenoh configuration {k} = {v}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    set(&mut c, "listen/endpoints", list(listen))?;
    set(&mut c, "connect/endpoints", list(connect))?;
    zenoh::open(c).wait().map_err(|e| {
        format!("cannot open the Zenoh session (listen {listen:?}, connect {connect:?}): {e}")
    })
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
    session: &zenoh::Session,
    node: &Node<Ipc>,
    cfg: &ipc::IoxConfig,
) -> Result<(), String> {
    let period = Duration::from_secs_f64(1.0 / cli.rate);
    let state_period =
        (cli.state_rate > 0.0).then(|| Duration::from_secs_f64(1.0 / cli.state_rate));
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
                            format!(" and omm/{r}/state at {} Hz", cli.state_rate)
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

/// The monitor side's publishers of one robot.
struct Imported {
    _status_ch: Channel<ControllerStatus>,
    status: Sender<ControllerStatus>,
    state: Option<(Channel<PlantState>, Sender<PlantState>)>,
    trajectory: Option<(Channel<Trajectory>, Receiver<Trajectory>)>,
}

fn import(cli: &Cli, session: &zenoh::Session, node: &Node<Ipc>) -> Result<(), String> {
    let zerr = |e: zenoh::Error| format!("zenoh subscriber: {e}");
    let status_sub = session
        .declare_subscriber("omm/*/status")
        .wait()
        .map_err(zerr)?;
    let state_sub = session
        .declare_subscriber("omm/*/state")
        .wait()
        .map_err(zerr)?;
    let mut robots: BTreeMap<String, Imported> = BTreeMap::new();
    let mut got = 0u64;
    while !omm_shared::rt::stop_requested() {
        while let Ok(Some(sample)) = status_sub.recv_timeout(Duration::from_millis(10)) {
            let key = sample.key_expr().as_str().to_string();
            let Some(r) = robot_of(&key, "status") else {
                continue;
            };
            if !type_matches(&sample, ControllerStatus::TYPE_NAME) {
                continue;
            }
            let Some(s) = from_bytes::<ControllerStatus>(&sample.payload().to_bytes()) else {
                continue;
            };
            let Some(x) = imported(&mut robots, r, node, cli.forward_trajectory) else {
                continue;
            };
            if x.status.send(&s).is_ok() {
                got += 1;
            }
        }
        while let Ok(Some(sample)) = state_sub.try_recv() {
            let key = sample.key_expr().as_str().to_string();
            let Some(r) = robot_of(&key, "state") else {
                continue;
            };
            if !type_matches(&sample, PlantState::TYPE_NAME) {
                continue;
            }
            let Some(s) = from_bytes::<PlantState>(&sample.payload().to_bytes()) else {
                continue;
            };
            let Some(x) = imported(&mut robots, r, node, cli.forward_trajectory) else {
                continue;
            };
            if x.state.is_none() {
                match Channel::<PlantState>::open(node, &state_service(r), qos::MAX_PUBLISHERS)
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
    println!("omm-tunnel: stopped; {got} status samples published into the domain");
    Ok(())
}

fn imported<'a>(
    robots: &'a mut BTreeMap<String, Imported>,
    robot: &str,
    node: &Node<Ipc>,
    forward_trajectory: bool,
) -> Option<&'a mut Imported> {
    if !robots.contains_key(robot) {
        let opened = (|| {
            let ch = Channel::<ControllerStatus>::open(
                node,
                &status_service(robot),
                qos::MAX_PUBLISHERS,
            )?;
            let tx = ch.sender()?;
            let trajectory = if forward_trajectory {
                let tch = Channel::<Trajectory>::open_trajectory(node, &trajectory_service(robot))?;
                let rx = tch.receiver()?;
                Some((tch, rx))
            } else {
                None
            };
            Ok::<_, IpcError>(Imported {
                _status_ch: ch,
                status: tx,
                state: None,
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
}

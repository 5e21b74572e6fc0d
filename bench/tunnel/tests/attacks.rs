//! `omm-tunnel` under attack, on loopback, by a rogue Zenoh session of the
//! same `zenoh` crate (docs/monitor.md, "Attacks tried"):
//!
//! * a rogue client on the export puts on every omm key, iceoryx2-style
//!   keys and wildcards up to `**`, garbage and well-formed samples from
//!   0 B to over 1 MiB: nothing reaches the robot's domain (controller and
//!   plant in lockstep: no refusals, no seq gaps or resets, no foreign
//!   samples, 0 loop allocations) nor the monitor's domain;
//! * `--import` into a domain with a live controller or plant is refused
//!   with the reason, and publishes nothing;
//! * 2 MiB puts are dropped (a well-formed trajectory still passes an
//!   `--allow-inbound-trajectory` export) and the RSS of export and import
//!   stays within 20 MB of its start; a rogue peer that listens never
//!   gets a connection from the import;
//! * mutual TLS: no certificate, another CA's certificate, plain TCP:
//!   refused; a certificate of the right CA but not the peer's name gets
//!   nothing through, neither via the export nor directly to the import.
//!
//! Behaviour only: the durations are bounds after which the test gives up,
//! or the length of an attack.

use iceoryx2::prelude::SemanticString as _;
use iceoryx2::service::Service as _;
use omm_shared::abi::{
    command_service, qos, state_service, status_service, trajectory_service, Command,
    ControllerStatus, PlantState, Trajectory,
};
use omm_shared::ipc::{self, Channel, Ipc};
use omm_tests::{bin_path, poll_until, read_json, temp_dir, Isolation, Spawned};
use std::path::{Path, PathBuf};
use std::process::Command as Cmd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

const GIVE_UP: Duration = Duration::from_secs(90);
/// Every forged sample has a seq at or above this (the robot's are small).
const MARK: u64 = 0x0BAD_0000_0000_0000;
/// Garbage fill byte: a sample of the right size read from it has seq 0xA5A5… > MARK.
const GARBAGE: u8 = 0xA5;

fn domain_config(domain: &str) -> ipc::IoxConfig {
    let mut c = ipc::IoxConfig::default();
    c.global.prefix = iceoryx2::prelude::FileName::new(domain.as_bytes()).unwrap();
    c
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn tunnel() -> Cmd {
    Cmd::new(env!("CARGO_BIN_EXE_omm-tunnel"))
}

fn rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn bytes_of<T: Copy>(v: &T) -> Vec<u8> {
    // SAFETY: the ABI types are plain integers and floats with explicit padding.
    unsafe { core::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }.to_vec()
}

/// A rogue Zenoh session: `pairs` on top of a configuration that tries a
/// connection once (5 s) and fails `open` when it cannot connect.
fn rogue(pairs: &[(&str, serde_json::Value)]) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let base = [
        ("scouting/multicast/enabled", serde_json::json!(false)),
        ("connect/exit_on_failure", serde_json::json!(true)),
        ("connect/timeout_ms", serde_json::json!(5000)),
        ("listen/endpoints", serde_json::json!([])),
    ];
    for (k, v) in base.iter().chain(pairs) {
        c.insert_json5(k, &v.to_string()).unwrap();
    }
    zenoh::open(c).wait()
}

fn client_to(ep: &str) -> zenoh::Result<zenoh::Session> {
    rogue(&[
        ("mode", serde_json::json!("client")),
        ("connect/endpoints", serde_json::json!([ep])),
    ])
}

/// Counts, in one domain, the samples of a robot's services: forged ones
/// (seq >= MARK) and the robot's own, on a thread of its own (iceoryx2
/// ports stay on the thread that made them). Subscribes before the robot
/// starts, so no loop sets up a connection after it armed.
struct Watch {
    stop: Arc<AtomicBool>,
    forged: Arc<AtomicU64>,
    own: Arc<AtomicU64>,
    last_status: Arc<std::sync::Mutex<Option<ControllerStatus>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watch {
    fn new(domain: &str, robot: &str, command: bool) -> Self {
        let (stop, forged, own) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicU64::new(0)),
            Arc::new(AtomicU64::new(0)),
        );
        let last_status = Arc::new(std::sync::Mutex::new(None));
        let ready = Arc::new(AtomicBool::new(false));
        let (s, f, o, l, rd) = (
            stop.clone(),
            forged.clone(),
            own.clone(),
            last_status.clone(),
            ready.clone(),
        );
        let (domain, robot) = (domain.to_string(), robot.to_string());
        let thread = std::thread::spawn(move || {
            let node = ipc::create_node("omm-test-watch", &domain_config(&domain)).unwrap();
            let status = Channel::<ControllerStatus>::open(
                &node,
                &status_service(&robot),
                qos::MAX_PUBLISHERS,
            )
            .unwrap();
            let state =
                Channel::<PlantState>::open(&node, &state_service(&robot), qos::MAX_PUBLISHERS)
                    .unwrap();
            let traj =
                Channel::<Trajectory>::open_trajectory(&node, &trajectory_service(&robot)).unwrap();
            let (status_rx, state_rx, traj_rx) = (
                status.receiver().unwrap(),
                state.receiver().unwrap(),
                traj.receiver().unwrap(),
            );
            let cmd = command.then(|| {
                let ch = Channel::<Command>::open(
                    &node,
                    &command_service(&robot),
                    qos::COMMAND_MAX_PUBLISHERS,
                )
                .unwrap();
                let rx = ch.receiver().unwrap();
                (ch, rx)
            });
            rd.store(true, Ordering::SeqCst);
            let count = |seq: u64| {
                if seq >= MARK {
                    f.fetch_add(1, Ordering::SeqCst);
                } else {
                    o.fetch_add(1, Ordering::SeqCst);
                }
            };
            while !s.load(Ordering::SeqCst) {
                while let Some(x) = status_rx.next() {
                    count(x.seq);
                    if x.seq < MARK {
                        *l.lock().unwrap() = Some(x);
                    }
                }
                while let Some(x) = state_rx.next() {
                    count(x.seq);
                }
                while let Some(x) = traj_rx.next() {
                    count(x.seq);
                }
                if let Some((_, rx)) = &cmd {
                    while let Some(x) = rx.next() {
                        count(x.seq);
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        });
        assert!(poll_until(GIVE_UP, || ready.load(Ordering::SeqCst).then_some(())).is_some());
        Self {
            stop,
            forged,
            own,
            last_status,
            thread: Some(thread),
        }
    }

    fn forged(&self) -> u64 {
        self.forged.load(Ordering::SeqCst)
    }

    fn own(&self) -> u64 {
        self.own.load(Ordering::SeqCst)
    }

    fn last_status(&self) -> Option<ControllerStatus> {
        *self.last_status.lock().unwrap()
    }

    /// Waits until the robot's own samples counted pass `n`.
    fn until_own(&self, n: u64, what: &str) {
        assert!(
            poll_until(GIVE_UP, || (self.own() > n).then_some(())).is_some(),
            "{what}: only {} samples",
            self.own()
        );
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Every attack payload: garbage and well-formed samples of every omm
/// type, 0 B to over 1 MiB, each with the right, a wrong or no type name.
fn payloads(robot_seq: u64) -> Vec<(Vec<u8>, Option<&'static str>)> {
    let mut c = Command::zeroed();
    c.seq = MARK + robot_seq;
    c.stamp_ns = ipc::monotonic_ns();
    c.valid_until_ns = c.stamp_ns + 60_000_000_000;
    c.wheel_rate = [3.0; 6];
    let mut s = PlantState::zeroed();
    s.seq = MARK + robot_seq;
    s.stamp_ns = ipc::monotonic_ns();
    let mut st = ControllerStatus::zeroed();
    st.seq = MARK + robot_seq;
    st.faults = 4242;
    let mut t = Trajectory::zeroed();
    t.seq = MARK + robot_seq;
    t.n_points = 1;
    let mut v: Vec<(Vec<u8>, Option<&'static str>)> = Vec::new();
    for (b, name) in [
        (bytes_of(&c), Command::TYPE_NAME),
        (bytes_of(&s), PlantState::TYPE_NAME),
        (bytes_of(&st), ControllerStatus::TYPE_NAME),
        (bytes_of(&t), Trajectory::TYPE_NAME),
    ] {
        v.push((b.clone(), Some(name)));
        v.push((b, Some("omm::Wrong.v0")));
    }
    for n in [
        0,
        1,
        112,
        232,
        320,
        9760,
        16 * 1024 + 1,
        70_000,
        (1 << 20) + 1,
    ] {
        for name in [
            None,
            Some(Command::TYPE_NAME),
            Some(PlantState::TYPE_NAME),
            Some(ControllerStatus::TYPE_NAME),
        ] {
            v.push((vec![GARBAGE; n], name));
        }
    }
    v
}

/// Every key tried: each omm service of the robot, of a made-up robot and
/// of `*`, iceoryx2-tunnel-style keys, and wildcards up to `**`.
fn attack_keys(robot: &str) -> Vec<String> {
    let mut k = Vec::new();
    for r in [robot, "robot0", "*"] {
        for t in ["command", "state", "status", "trajectory"] {
            k.push(format!("omm/{r}/{t}"));
        }
        k.push(format!("omm/{r}/**"));
    }
    for t in ["command", "state", "trajectory"] {
        k.push(format!("iox2/omm/{robot}/{t}"));
        k.push(format!("iox2/services/omm/{robot}/{t}"));
    }
    k.extend(["iox2/**", "omm/**", "**"].map(String::from));
    k
}

#[test]
fn a_rogue_client_on_the_export_gets_nothing_into_the_robot_or_the_monitor() {
    let iso = Isolation::new("rogue");
    let out = temp_dir("tunnel-rogue");
    let (a, b) = (format!("{}a", iso.prefix), format!("{}b", iso.prefix));
    let robot = iso.robot.clone();
    let omm = bin_path("omm");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    ipc::init_logging();

    // Both domains watched from before the robot starts (every topic in A).
    let watch_a = Watch::new(&a, &robot, true);
    let watch_b = Watch::new(&b, &robot, false);
    let mut run = Cmd::new(&omm);
    run.args([
        "run",
        "--mode",
        "lockstep",
        "--duration",
        "100000",
        "--domain",
        &a,
        "--robot",
        &robot,
    ])
    .arg("--out")
    .arg(out.join("run"));
    let mut run = Spawned::start("omm run", run, out.join("run.log"));
    let mut exp = tunnel();
    exp.args([
        "--export", "--domain", &a, "--robot", &robot, "--listen", &ep,
    ]);
    let mut exp = Spawned::start("tunnel export", exp, out.join("export.log"));
    let mut imp = tunnel();
    imp.args([
        "--import",
        "--domain",
        &b,
        "--robot",
        &robot,
        "--connect",
        &ep,
    ]);
    let mut imp = Spawned::start("tunnel import", imp, out.join("import.log"));

    // The robot's status crosses to B (so "nothing forged arrived" is not a dead tunnel).
    watch_b.until_own(3, "statuses crossed to B before the attack");
    let (rss_exp0, rss_imp0) = (rss_kb(exp.pid()), rss_kb(imp.pid()));

    let rogue = client_to(&ep).expect("without TLS the rogue client connects to the export");
    let keys = attack_keys(&robot);
    let (mut tried, mut accepted) = (0u64, 0u64);
    for round in 0..2u64 {
        for key in &keys {
            for (p, name) in payloads(round) {
                tried += 1;
                let mut put = rogue.put(key.as_str(), p);
                if let Some(n) = name {
                    put = put.attachment(n.as_bytes().to_vec());
                }
                accepted += u64::from(put.wait().is_ok());
            }
        }
    }
    // 2 MiB puts on every omm key of the robot.
    for _ in 0..10 {
        for t in ["command", "state", "status", "trajectory"] {
            let _ = rogue
                .put(format!("omm/{robot}/{t}"), vec![GARBAGE; 2 << 20])
                .attachment(ControllerStatus::TYPE_NAME.as_bytes().to_vec())
                .wait();
        }
    }
    eprintln!(
        "rogue: {tried} puts tried on {} keys, {accepted} sent",
        keys.len()
    );
    assert!(
        accepted > tried / 2,
        "the rogue's puts were sent: {accepted}/{tried}"
    );
    // The tunnel still carries the robot's status after the attack.
    let n = watch_b.own();
    watch_b.until_own(n + 3, "statuses crossed to B after the attack");
    let a_own = watch_a.own();
    watch_a.until_own(a_own + 100, "domain A alive after the attack");
    let (rss_exp1, rss_imp1) = (rss_kb(exp.pid()), rss_kb(imp.pid()));
    drop(rogue);

    assert!(
        exp.try_status().is_none(),
        "export alive:\n{}",
        exp.output()
    );
    assert!(
        imp.try_status().is_none(),
        "import alive:\n{}",
        imp.output()
    );
    assert_eq!(
        watch_a.forged(),
        0,
        "forged samples reached domain A (the robot)"
    );
    assert_eq!(
        watch_b.forged(),
        0,
        "forged samples reached domain B (the monitor)"
    );
    eprintln!(
        "RSS before/after the attack [KiB]: export {rss_exp0} -> {rss_exp1}, import {rss_imp0} -> {rss_imp1}"
    );
    for (who, r0, r1) in [
        ("export", rss_exp0, rss_exp1),
        ("import", rss_imp0, rss_imp1),
    ] {
        assert!(
            r1 < r0 + 20 * 1024,
            "{who} RSS grew from {r0} KiB to {r1} KiB under the attack"
        );
    }
    let last = watch_a.last_status().expect("a status in A");
    assert_eq!(last.traj_accepted, 0, "{last:?}");
    assert_eq!(
        last.traj_refused.iter().sum::<u64>(),
        0,
        "refusals: {last:?}"
    );

    run.signal(libc::SIGINT);
    run.wait(GIVE_UP);
    let s = read_json(&out.join("run").join("controller").join("summary.json"));
    let ctx = || format!("controller summary: {s}\nrun:\n{}", run.output());
    assert!(s["armed_cycles"].as_u64().unwrap() > 1000, "{}", ctx());
    assert_eq!(s["seq_gaps"], 0, "{}", ctx());
    assert_eq!(s["seq_resets"], 0, "{}", ctx());
    if let Some(f) = s.get("foreign_samples") {
        assert_eq!(*f, 0, "{}", ctx());
    }
    let alloc = &s["loop_allocations"];
    assert_eq!(alloc["counting_active"], true, "{}", ctx());
    assert_eq!(alloc["count"], 0, "{}", ctx());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn an_import_into_a_domain_with_a_live_controller_or_plant_is_refused() {
    let iso = Isolation::new("refuse");
    let out = temp_dir("tunnel-refuse");
    let robot = iso.robot.clone();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    ipc::init_logging();

    // No --domain: refused (it would fall back to the robot's default domain).
    let o = tunnel()
        .args(["--import", "--connect", &ep])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--import needs --domain"), "{err}");

    // A plant alone (no controller) in the test's domain.
    let mut plant = iso.plant("realtime", &out, &["--duration", "60"], "plant.log");
    let node = ipc::create_node("omm-test-refuse", &iso.iox_config()).unwrap();
    let state =
        Channel::<PlantState>::open(&node, &state_service(&robot), qos::MAX_PUBLISHERS).unwrap();
    assert!(
        poll_until(GIVE_UP, || (state.number_of_publishers() > 0).then_some(())).is_some(),
        "the plant publishes:\n{}",
        plant.output()
    );
    let o = tunnel()
        .args(["--import", "--domain", &iso.prefix, "--connect", &ep])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("refused")
            && err.contains(&format!("omm/{robot}/state"))
            && err.contains("plant"),
        "{err}"
    );
    // Nothing was published: the import created no status service (the
    // plant has none) and the state service still has the plant's publisher only.
    let mut names = Vec::new();
    Ipc::list(&iso.iox_config(), |s| {
        names.push(s.static_details.name().to_string());
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .unwrap();
    assert!(
        !names.contains(&status_service(&robot)),
        "a status service appeared: {names:?}"
    );
    assert_eq!(state.number_of_publishers(), 1);
    assert!(plant.try_status().is_none(), "{}", plant.output());
    drop(plant);
    // Domain A's name starts with this domain's: iceoryx2 (0.9.3) would
    // list A's node files as this domain's when this node goes, so it goes first.
    drop(state);
    drop(node);

    // A controller and plant (omm run) in domain A.
    let a = format!("{}a", iso.prefix);
    let mut run = Cmd::new(bin_path("omm"));
    run.args([
        "run",
        "--mode",
        "paced",
        "--duration",
        "30",
        "--domain",
        &a,
        "--robot",
        &robot,
    ])
    .arg("--out")
    .arg(out.join("run"));
    let run = Spawned::start("omm run", run, out.join("run.log"));
    let node_a = ipc::create_node("omm-test-refuse-a", &domain_config(&a)).unwrap();
    let status =
        Channel::<ControllerStatus>::open(&node_a, &status_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let rx = status.receiver().unwrap();
    assert!(
        poll_until(GIVE_UP, || rx.newest()).is_some(),
        "the controller publishes:\n{}",
        run.output()
    );
    let o = tunnel()
        .args([
            "--import",
            "--domain",
            &a,
            "--robot",
            &robot,
            "--connect",
            &ep,
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("refused")
            && err.contains(&format!("omm/{robot}/command"))
            && err.contains("controller"),
        "{err}"
    );
    assert_eq!(
        status.number_of_publishers(),
        1,
        "only the controller's status publisher"
    );
    drop(run);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn big_puts_are_dropped_and_a_listening_rogue_peer_gets_no_connection_from_the_import() {
    let iso = Isolation::new("big");
    let out = temp_dir("tunnel-big");
    let (a, b) = (format!("{}a", iso.prefix), format!("{}b", iso.prefix));
    let robot = iso.robot.clone();
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let rogue_ep = format!("tcp/127.0.0.1:{}", free_port());
    ipc::init_logging();

    // The test is the robot: it publishes a status in A and watches A's trajectory service.
    let node_a = ipc::create_node("omm-test-big-a", &domain_config(&a)).unwrap();
    let status_a =
        Channel::<ControllerStatus>::open(&node_a, &status_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let status_tx = status_a.sender().unwrap();
    let traj_a =
        Channel::<Trajectory>::open_trajectory(&node_a, &trajectory_service(&robot)).unwrap();
    let traj_rx = traj_a.receiver().unwrap();
    let watch_b = Watch::new(&b, &robot, false);

    let mut exp = tunnel();
    exp.args([
        "--export",
        "--domain",
        &a,
        "--robot",
        &robot,
        "--listen",
        &ep,
        "--allow-inbound-trajectory",
    ]);
    let mut exp = Spawned::start("tunnel export", exp, out.join("export.log"));
    // A rogue peer that listens, with gossip on, connected to the export.
    let peer = poll_until(GIVE_UP, || {
        std::thread::sleep(Duration::from_millis(200));
        rogue(&[
            ("mode", serde_json::json!("peer")),
            ("listen/endpoints", serde_json::json!([rogue_ep])),
            ("connect/endpoints", serde_json::json!([ep])),
            ("scouting/gossip/enabled", serde_json::json!(true)),
            ("scouting/gossip/multihop", serde_json::json!(true)),
        ])
        .ok()
    })
    .expect("the rogue peer connects to the export");
    let mut imp = tunnel();
    imp.args([
        "--import",
        "--domain",
        &b,
        "--robot",
        &robot,
        "--connect",
        &ep,
    ]);
    let mut imp = Spawned::start("tunnel import", imp, out.join("import.log"));

    let mut seq = 0u64;
    let mut publish = |n: u64| {
        for _ in 0..n {
            seq += 1;
            let mut s = ControllerStatus::zeroed();
            s.seq = seq;
            s.cycles = seq * 100;
            status_tx.send(&s).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let t0 = Instant::now();
    while watch_b.own() < 3 {
        publish(5);
        assert!(
            t0.elapsed() < GIVE_UP,
            "no status crossed:\n{}\n{}",
            exp.output(),
            imp.output()
        );
    }
    let (rss_exp0, rss_imp0) = (rss_kb(exp.pid()), rss_kb(imp.pid()));

    // 2 MiB puts: on the one key the export accepts puts on, and on status.
    for i in 0..40u64 {
        for t in ["trajectory", "status"] {
            let _ = peer
                .put(format!("omm/{robot}/{t}"), vec![GARBAGE; 2 << 20])
                .attachment(Trajectory::TYPE_NAME.as_bytes().to_vec())
                .wait();
        }
        if i % 10 == 0 {
            publish(2);
        }
    }
    // A well-formed trajectory on the same key passes: the cap is above every omm sample.
    let mut t = Trajectory::zeroed();
    t.seq = 77;
    t.n_points = 1;
    let got = poll_until(GIVE_UP, || {
        peer.put(format!("omm/{robot}/trajectory"), bytes_of(&t))
            .attachment(Trajectory::TYPE_NAME.as_bytes().to_vec())
            .wait()
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        traj_rx.next()
    })
    .expect("a 9,760 B trajectory crosses an --allow-inbound-trajectory export");
    assert_eq!(got.seq, 77);
    while let Some(x) = traj_rx.next() {
        assert_eq!(x.seq, 77, "only the well-formed trajectory arrived: {x:?}");
    }
    let n = watch_b.own();
    let t0 = Instant::now();
    while watch_b.own() < n + 3 {
        publish(5);
        assert!(t0.elapsed() < GIVE_UP, "status stopped crossing");
    }
    let (rss_exp1, rss_imp1) = (rss_kb(exp.pid()), rss_kb(imp.pid()));
    eprintln!(
        "RSS before/after 80 puts of 2 MiB [KiB]: export {rss_exp0} -> {rss_exp1}, import {rss_imp0} -> {rss_imp1}"
    );
    for (who, r0, r1) in [
        ("export", rss_exp0, rss_exp1),
        ("import", rss_imp0, rss_imp1),
    ] {
        assert!(
            r1 < r0 + 20 * 1024,
            "{who} RSS grew from {r0} KiB to {r1} KiB after 80 puts of 2 MiB"
        );
    }
    assert_eq!(watch_b.forged(), 0);
    // The rogue peer is connected to the export only: the import, told
    // nothing (gossip off), never connected to the rogue's listener.
    let peers: Vec<_> = peer.info().peers_zid().wait().collect();
    assert_eq!(peers.len(), 1, "the rogue peer's sessions: {peers:?}");
    assert!(exp.try_status().is_none(), "{}", exp.output());
    assert!(imp.try_status().is_none(), "{}", imp.output());
    assert!(
        exp.output().contains("inbound trajectory seq 77"),
        "{}",
        exp.output()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Certificates made with the openssl commands of docs/monitor.md
/// ("Mutual TLS"): a CA, the export's, the monitor's, a rogue's of the
/// same CA, and one of another CA with the export's own name.
fn certificates(dir: &Path) -> PathBuf {
    let sh = |args: &[&str]| {
        let o = Cmd::new("openssl")
            .current_dir(dir)
            .args(args)
            .output()
            .expect("the openssl command (package openssl)");
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    std::fs::write(
        dir.join("leaf.ext"),
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=critical,CA:FALSE\n\
         keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n",
    )
    .unwrap();
    for ca in ["ca", "other-ca"] {
        sh(&[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-days",
            "30",
            "-subj",
            &format!("/CN=omm-{ca}"),
            "-addext",
            "basicConstraints=critical,CA:TRUE",
            "-addext",
            "keyUsage=critical,keyCertSign,cRLSign",
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
        ]);
    }
    for (file, cn, ca) in [
        ("export", "omm-export", "ca"),
        ("monitor", "omm-monitor", "ca"),
        ("rogue", "omm-rogue", "ca"),
        ("foreign", "omm-export", "other-ca"),
    ] {
        sh(&[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-subj",
            &format!("/CN={cn}"),
            "-keyout",
            &format!("{file}.key"),
            "-out",
            &format!("{file}.csr"),
        ]);
        sh(&[
            "x509",
            "-req",
            "-in",
            &format!("{file}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-days",
            "30",
            "-extfile",
            "leaf.ext",
            "-out",
            &format!("{file}.pem"),
        ]);
    }
    dir.to_path_buf()
}

/// A TLS client (or peer) with `cert` (none: CA only) trusting `ca`.
fn tls_rogue(
    mode: &str,
    connect: &str,
    dir: &Path,
    cert: Option<&str>,
    ca: &str,
) -> zenoh::Result<zenoh::Session> {
    let p = |f: String| serde_json::json!(dir.join(f).display().to_string());
    let mut pairs = vec![
        ("mode", serde_json::json!(mode)),
        ("connect/endpoints", serde_json::json!([connect])),
        (
            "transport/link/tls/root_ca_certificate",
            p(format!("{ca}.pem")),
        ),
    ];
    if let Some(c) = cert {
        pairs.push((
            "transport/link/tls/connect_certificate",
            p(format!("{c}.pem")),
        ));
        pairs.push((
            "transport/link/tls/connect_private_key",
            p(format!("{c}.key")),
        ));
        pairs.push(("transport/link/tls/enable_mtls", serde_json::json!(true)));
    }
    rogue(&pairs)
}

#[test]
fn mutual_tls_refuses_strangers_and_only_the_exports_certificate_puts_status() {
    let iso = Isolation::new("tls");
    let out = temp_dir("tunnel-tls");
    let dir = certificates(&out);
    let (a, b) = (format!("{}a", iso.prefix), format!("{}b", iso.prefix));
    let robot = iso.robot.clone();
    let (pe, pi) = (free_port(), free_port());
    let (ep, ip) = (format!("tls/127.0.0.1:{pe}"), format!("tls/127.0.0.1:{pi}"));
    ipc::init_logging();
    let f = |n: &str| dir.join(n).display().to_string();

    let node_a = ipc::create_node("omm-test-tls-a", &domain_config(&a)).unwrap();
    let status_a =
        Channel::<ControllerStatus>::open(&node_a, &status_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let status_tx = status_a.sender().unwrap();
    let watch_b = Watch::new(&b, &robot, false);

    let mut exp = tunnel();
    exp.args([
        "--export", "--domain", &a, "--robot", &robot, "--listen", &ep,
    ])
    .args([
        "--tls-cert",
        &f("export.pem"),
        "--tls-key",
        &f("export.key"),
    ])
    .args(["--tls-ca", &f("ca.pem"), "--tls-peer-cn", "omm-monitor"]);
    let mut exp = Spawned::start("tunnel export", exp, out.join("export.log"));
    // The import also listens, so that a rogue can try it directly.
    let mut imp = tunnel();
    imp.args([
        "--import",
        "--domain",
        &b,
        "--robot",
        &robot,
        "--connect",
        &ep,
    ])
    .args(["--listen", &ip])
    .args([
        "--tls-cert",
        &f("monitor.pem"),
        "--tls-key",
        &f("monitor.key"),
    ])
    .args(["--tls-ca", &f("ca.pem"), "--tls-peer-cn", "omm-export"]);
    let mut imp = Spawned::start("tunnel import", imp, out.join("import.log"));

    let mut seq = 0u64;
    let mut publish = |n: u64| {
        for _ in 0..n {
            seq += 1;
            let mut s = ControllerStatus::zeroed();
            s.seq = seq;
            s.cycles = seq * 100;
            status_tx.send(&s).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let t0 = Instant::now();
    while watch_b.own() < 3 {
        publish(5);
        assert!(
            t0.elapsed() < GIVE_UP,
            "no status crossed over mutual TLS:\n{}\n{}",
            exp.output(),
            imp.output()
        );
    }

    // Refused at the handshake: no certificate, another CA's, plain TCP.
    for (what, target) in [("export", &ep), ("import", &ip)] {
        let none = tls_rogue("client", target, &dir, None, "ca");
        assert!(
            none.is_err(),
            "{what}: a client without a certificate was accepted"
        );
        let other = tls_rogue("client", target, &dir, Some("foreign"), "ca");
        assert!(
            other.is_err(),
            "{what}: a certificate of another CA was accepted"
        );
        let plain = client_to(&target.replace("tls/", "tcp/"));
        assert!(
            plain.is_err(),
            "{what}: plain TCP to the TLS listener was accepted"
        );
    }
    // A certificate of the right CA with another name connects, and gets nothing through.
    let mut forged = ControllerStatus::zeroed();
    forged.faults = 4242;
    let rogues: Vec<zenoh::Session> = [&ep, &ip]
        .iter()
        .map(|t| {
            tls_rogue("peer", t, &dir, Some("rogue"), "ca")
                .expect("the rogue's certificate is of the right CA: TLS lets it connect")
        })
        .collect();
    // A third session of the rogue certificate only listens (a session
    // also receives its own puts), on the export, which relays the robot's status.
    let listener = tls_rogue("peer", &ep, &dir, Some("rogue"), "ca").unwrap();
    let sub = listener.declare_subscriber("omm/**").wait().unwrap();
    let n = watch_b.own();
    for i in 0..100u64 {
        forged.seq = MARK + i;
        for r in &rogues {
            for k in [format!("omm/{robot}/status"), format!("omm/{robot}/state")] {
                r.put(k, bytes_of(&forged))
                    .attachment(ControllerStatus::TYPE_NAME.as_bytes().to_vec())
                    .wait()
                    .unwrap();
            }
        }
        if i % 10 == 0 {
            publish(1);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let t0 = Instant::now();
    while watch_b.own() < n + 5 {
        publish(5);
        assert!(t0.elapsed() < GIVE_UP, "status stopped crossing");
    }
    assert_eq!(
        watch_b.forged(),
        0,
        "a forged status reached the import's domain"
    );
    let leaked = std::iter::from_fn(|| sub.try_recv().ok().flatten()).count();
    assert_eq!(
        leaked, 0,
        "the rogue certificate could subscribe to the telemetry"
    );
    assert!(exp.try_status().is_none(), "{}", exp.output());
    assert!(imp.try_status().is_none(), "{}", imp.output());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn help_and_examples_show_loopback_or_tls_never_plain_tcp_on_all_addresses() {
    let o = tunnel().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(!help.contains("0.0.0.0"), "{help}");
    assert!(
        help.contains("tcp/127.0.0.1:7447") && help.contains("tls/"),
        "{help}"
    );
    let doc = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/monitor.md"),
    )
    .unwrap();
    assert!(
        !doc.contains("tcp/0.0.0.0"),
        "docs/monitor.md shows plain TCP on 0.0.0.0"
    );
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md"))
            .unwrap();
    assert!(
        !readme.contains("tcp/0.0.0.0"),
        "README.md shows plain TCP on 0.0.0.0"
    );
    // Plain TCP on an address that is not loopback: a warning at start.
    let iso = Isolation::new("warn");
    let out = temp_dir("tunnel-warn");
    let mut exp = tunnel();
    exp.args([
        "--export",
        "--domain",
        &iso.prefix,
        "--connect",
        "tcp/192.0.2.1:7447",
    ]);
    let exp = Spawned::start("tunnel export", exp, out.join("export.log"));
    let warned = poll_until(GIVE_UP, || {
        let o = exp.output();
        o.contains("warning: --connect tcp/192.0.2.1:7447 is plain TCP")
            .then_some(o)
    });
    assert!(warned.is_some(), "no warning:\n{}", exp.output());
    drop(exp);
    let _ = std::fs::remove_dir_all(&out);
}

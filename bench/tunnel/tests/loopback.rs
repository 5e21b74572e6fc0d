//! `omm-tunnel` on one machine, with explicit Zenoh endpoints on 127.0.0.1
//! (no multicast scouting): a controller and plant (`omm run`) in domain A,
//! the tunnel exporting A and importing into B, and `omm monitor --domain B
//! --json` receiving A's status; a `command`, `state` and `trajectory`
//! published in domain B never reach domain A.
//!
//! Behaviour only: the durations are bounds after which the test gives up.

use iceoryx2::prelude::{FileName, SemanticString};
use omm_shared::abi::{
    command_service, qos, state_service, status_service, trajectory_service, Command,
    ControllerStatus, PlantState, Trajectory,
};
use omm_shared::ipc::{self, Channel};
use omm_tests::{bin_path, temp_dir, Isolation, Spawned};
use std::process::Command as Cmd;
use std::time::{Duration, Instant};

const GIVE_UP: Duration = Duration::from_secs(60);
const MARK: u64 = 0x0BAD_0000_0000_0001;

fn domain_config(domain: &str) -> ipc::IoxConfig {
    let mut c = ipc::IoxConfig::default();
    c.global.prefix = FileName::new(domain.as_bytes()).unwrap();
    c
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn status_crosses_from_domain_a_to_b_and_nothing_gets_back_in() {
    let iso = Isolation::new("tunnel");
    let out = temp_dir("tunnel");
    let (a, b) = (format!("{}a", iso.prefix), format!("{}b", iso.prefix));
    let robot = iso.robot.clone();
    let omm = bin_path("omm");
    let tunnel = env!("CARGO_BIN_EXE_omm-tunnel");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());

    let mut run = Cmd::new(&omm);
    run.args([
        "run",
        "--mode",
        "paced",
        "--duration",
        "12",
        "--domain",
        &a,
        "--robot",
        &robot,
    ])
    .arg("--out")
    .arg(out.join("run"));
    let mut run = Spawned::start("omm run", run, out.join("run.log"));
    let mut exp = Cmd::new(tunnel);
    exp.args([
        "--export", "--domain", &a, "--robot", &robot, "--listen", &endpoint,
    ]);
    let _exp = Spawned::start("tunnel export", exp, out.join("export.log"));
    let mut imp = Cmd::new(tunnel);
    imp.args(["--import", "--domain", &b, "--connect", &endpoint]);
    let _imp = Spawned::start("tunnel import", imp, out.join("import.log"));

    // omm monitor in domain B sees A's status.
    let mut mon = Cmd::new(&omm);
    mon.args([
        "monitor",
        "--json",
        "--domain",
        &b,
        "--robot",
        &robot,
        "--wait",
        "40",
        "--duration",
        "4",
    ]);
    let o = mon.output().unwrap();
    assert!(
        o.status.success(),
        "omm monitor --domain B: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let samples: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON"))
        .collect();
    assert!(
        samples.len() >= 3,
        "only {} samples crossed: {samples:?}",
        samples.len()
    );
    let cycles: Vec<u64> = samples
        .iter()
        .map(|v| v["cycles"].as_u64().unwrap())
        .collect();
    assert!(
        cycles.last() > cycles.first(),
        "A's cycles rise as seen from B: {cycles:?}"
    );

    // Domain A, seen by the test: commands and states of the robot.
    ipc::init_logging();
    let node_a = ipc::create_node("omm-test-a", &domain_config(&a)).unwrap();
    let cmd_a = Channel::<Command>::open(
        &node_a,
        &command_service(&robot),
        qos::COMMAND_MAX_PUBLISHERS,
    )
    .unwrap();
    let state_a =
        Channel::<PlantState>::open(&node_a, &state_service(&robot), qos::MAX_PUBLISHERS).unwrap();
    let status_a =
        Channel::<ControllerStatus>::open(&node_a, &status_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let (cmd_rx, state_rx, status_rx) = (
        cmd_a.receiver().unwrap(),
        state_a.receiver().unwrap(),
        status_a.receiver().unwrap(),
    );

    // Domain B: someone publishes a command, a state and a trajectory for the robot.
    let node_b = ipc::create_node("omm-test-b", &domain_config(&b)).unwrap();
    let cmd_b = Channel::<Command>::open(
        &node_b,
        &command_service(&robot),
        qos::COMMAND_MAX_PUBLISHERS,
    )
    .unwrap();
    let state_b =
        Channel::<PlantState>::open(&node_b, &state_service(&robot), qos::MAX_PUBLISHERS).unwrap();
    let traj_b =
        Channel::<Trajectory>::open_trajectory(&node_b, &trajectory_service(&robot)).unwrap();
    let (cmd_tx, state_tx, traj_tx) = (
        cmd_b.sender().unwrap(),
        state_b.sender().unwrap(),
        traj_b.sender().unwrap(),
    );
    let (mut cmds_a, mut states_a, mut statuses_a) = (0u64, 0u64, 0u64);
    let mut last_status = None;
    let t0 = Instant::now();
    let mut i = 0;
    while t0.elapsed() < Duration::from_secs(3) {
        i += 1;
        let mut c = Command::zeroed();
        c.seq = MARK + i;
        c.stamp_ns = ipc::monotonic_ns();
        c.valid_until_ns = c.stamp_ns + 1_000_000_000;
        c.wheel_rate = [1.0; 6];
        cmd_tx.send(&c).unwrap();
        let mut s = PlantState::zeroed();
        s.seq = MARK + i;
        s.stamp_ns = ipc::monotonic_ns();
        state_tx.send(&s).unwrap();
        let mut t = Trajectory::zeroed();
        t.seq = MARK + i;
        t.n_points = 1;
        traj_tx.send(&t).unwrap();
        if let Some(c) = cmd_rx.newest() {
            cmds_a += 1;
            assert!(
                c.seq < MARK,
                "a command from domain B reached domain A: {c:?}"
            );
        }
        if let Some(s) = state_rx.newest() {
            states_a += 1;
            assert!(
                s.seq < MARK,
                "a state from domain B reached domain A: {s:?}"
            );
        }
        if let Some(s) = status_rx.newest() {
            statuses_a += 1;
            last_status = Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Domain A was alive all along (so "nothing arrived" is not a dead domain).
    assert!(
        cmds_a > 10 && states_a > 10 && statuses_a > 5,
        "{cmds_a} {states_a} {statuses_a}"
    );
    let s = last_status.unwrap();
    // A received trajectory would have been refused (the controller follows
    // the scenario) and counted: none arrived.
    assert_eq!(s.traj_accepted, 0, "{s:?}");
    assert_eq!(
        s.traj_refused.iter().sum::<u64>(),
        0,
        "a trajectory from B reached A: {s:?}"
    );
    let st = run.wait(GIVE_UP);
    assert!(st.success(), "omm run:\n{}", run.output());
}

//! Trajectories over `omm/<robot>/trajectory` (issue 11): the real
//! `omm-plant` and `omm-controller --reference trajectory` in lockstep, fed
//! by `omm trajectory send` or by the test's own sender.
//!
//! Behaviour only, never timing: the time limits are generous bounds after
//! which a test gives up. Each test has its own iceoryx2 prefix and robot.

use omm_shared::abi::{
    qos, status_service, trajectory_service, ControllerStatus, Trajectory, MODE_RUN,
    REFERENCE_TRAJECTORY, TRAJ_REFUSED_ENVELOPE, TRAJ_REFUSED_JUMP, TRAJ_REFUSED_NON_FINITE,
    TRAJ_REFUSED_PAST, TRAJ_REFUSED_RATE, TRAJ_REFUSED_TIMES,
};
use omm_shared::ipc::{self, Channel, Receiver};
use omm_tests::{poll_until, read_json, temp_dir, Isolation, Spawned};
use std::path::{Path, PathBuf};

use std::time::Duration;

const SOON: Duration = Duration::from_secs(60);
const MS: u64 = 1_000_000;

/// Logs every state (so every waypoint instant has its row), and publishes
/// the status at 1 kHz: lockstep runs several times faster than real time,
/// so at the default 10 Hz a status is up to a second or more of simulated
/// time old, and a message timed from it can miss the instant it is meant
/// for (the splice test once sent its second message after the splice time).
const CONFIG: &str =
    "defaults = true\nreference = \"trajectory\"\nstatus_rate_hz = 1000.0\n[log]\nevery = 1\n";

fn start_pair(iso: &Isolation, out: &Path, kind: &str, duration: f64) -> (Spawned, Spawned) {
    std::fs::write(out.join("controller.toml"), CONFIG).unwrap();
    let plant = iso.plant("lockstep", out, &["--priority", "0"], "plant.log");
    let mut c = iso.command("omm-controller");
    c.arg("--config")
        .arg(out.join("controller.toml"))
        .args([
            "--robot",
            &iso.robot,
            "--mode",
            "lockstep",
            "--controller",
            kind,
        ])
        .args(["--priority", "0", "--cpu", "none", "--duration"])
        .arg(format!("{duration}"))
        .arg("--out")
        .arg(out);
    let ctl = Spawned::start("omm-controller", c, out.join("controller.log"));
    (plant, ctl)
}

fn finish(mut plant: Spawned, mut ctl: Spawned, out: &Path) -> serde_json::Value {
    let cs = ctl.wait(Duration::from_secs(600));
    assert!(cs.success(), "controller: {cs:?}\n{}", ctl.output());
    plant.signal(libc::SIGTERM);
    plant.wait(SOON);
    read_json(&ctl_dir_of(out).join("summary.json"))
}

/// `(t_ms, q, q_des)` of every row of `trajectory.csv`.
fn rows(dir: &Path) -> Vec<(u64, [f64; 6], [f64; 6])> {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (
                (v[0] * 1000.0).round() as u64,
                core::array::from_fn(|i| v[1 + i]),
                core::array::from_fn(|i| v[7 + i]),
            )
        })
        .collect()
}

/// Waypoints relative to the initial pose of the paper scenario
/// `[2, 2, 0.5, 1, 1, 1]`: a point-to-point motion, then the hold.
fn waypoints() -> Vec<(f64, [f64; 6])> {
    vec![
        (1.0, [2.3, 2.2, 0.6, 1.3, 0.8, 1.2]),
        (2.5, [2.8, 1.8, 0.9, 1.8, 0.5, 1.5]),
        (4.0, [3.0, 1.5, 0.7, 1.5, 0.9, 1.0]),
        (5.0, [3.0, 1.5, 0.7, 1.5, 0.9, 1.0]),
    ]
}

fn write_csv(path: &Path, pts: &[(f64, [f64; 6])]) {
    let mut s = String::from("t,x,y,theta_b,theta1,theta2,theta3\n");
    for (t, q) in pts {
        s += &format!("{t}");
        for v in q {
            s += &format!(",{v}");
        }
        s += "\n";
    }
    std::fs::write(path, s).unwrap();
}

fn omm_send(iso: &Isolation, file: &Path, extra: &[&str]) -> std::process::Output {
    let mut c = iso.command("omm");
    c.args(["trajectory", "send"])
        .arg(file)
        .args(["--robot", &iso.robot])
        .args(extra);
    c.output().expect("omm trajectory send")
}

/// `t = 0 at trajectory time N ns` from the sender's output.
fn t0_ns(stdout: &str) -> u64 {
    stdout
        .lines()
        .find_map(|l| l.split("t = 0 at trajectory time ").nth(1))
        .and_then(|r| r.trim_end_matches(" ns").trim().parse().ok())
        .unwrap_or_else(|| panic!("no start time in:\n{stdout}"))
}

#[test]
fn a_waypoint_file_is_followed_every_waypoint_passed_and_the_end_held() {
    let iso = Isolation::new("wp");
    let out = temp_dir("traj-wp");
    let (plant, ctl) = start_pair(&iso, &out, "ahc", 120.0);
    let file = out.join("wp.csv");
    write_csv(&file, &waypoints());
    let o = omm_send(&iso, &file, &["--start-in", "1"]);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let t0 = t0_ns(&stdout) / MS;
    let summary = finish(plant, ctl, &out);
    assert_eq!(summary["reference"]["kind"], "trajectory");
    assert_eq!(summary["reference"]["accepted"], 1);
    let r = rows(&ctl_dir_of(&out));
    // Before the start: the armed pose.
    let armed = r.iter().find(|x| x.0 >= 500).unwrap().2;
    for (t, _, qd) in &r {
        if (500..t0).contains(t) {
            assert_eq!(*qd, armed, "holds the armed pose at {t} ms");
        }
    }
    // Each waypoint at its instant (to the 10 significant digits of the CSV).
    for (tw, qw) in waypoints() {
        let at = t0 + (tw * 1000.0).round() as u64;
        let row = r.iter().find(|x| x.0 == at).expect("row at the waypoint");
        for i in 0..6 {
            assert!(
                (row.2[i] - qw[i]).abs() <= 1e-9 * qw[i].abs().max(1.0),
                "waypoint t = {tw}: q_d[{i}] = {} ≠ {}",
                row.2[i],
                qw[i]
            );
        }
    }
    // After the end: q_d is the last point, and the robot holds it.
    let last = waypoints().last().unwrap().1;
    let end = t0 + 5000;
    let mut worst = [0.0f64; 6];
    for (t, q, qd) in &r {
        if *t >= end {
            for i in 0..6 {
                assert!(
                    (qd[i] - last[i]).abs() <= 1e-9 * last[i].abs().max(1.0),
                    "q_d holds the end at {t} ms: {qd:?}"
                );
            }
        }
        if *t >= end + 5000 {
            for i in 0..6 {
                worst[i] = worst[i].max((q[i] - last[i]).abs());
            }
        }
    }
    // Tolerance: the plant keeps the disturbance d2 = [3, 2, 1] sin t N·m
    // on the arm during the hold, so the arm never settles exactly; measured
    // here: 0.015 / 0.031 / 0.061 rad on θ1..θ3, 0 on the platform
    // (kinematic, kp1 = 5), with the simulator and AHC filters of the
    // realistic-sensing work (one RK4 step per period, slower q̈ filter;
    // before them 0.0045 / 0.0093 / 0.0196). 0.1 m / 0.1 rad leaves a factor
    // 1.6 over the worst axis; CTC, which lags this kind of motion by up to
    // 0.7 rad, fails it.
    println!("hold error from 5 s after the end: {worst:?}");
    for (i, w) in worst.iter().enumerate() {
        assert!(*w < 0.1, "hold error of axis {i}: {w} ({worst:?})");
    }
}

fn ctl_dir_of(out: &Path) -> PathBuf {
    out.join("controller")
}

/// The test's own sender and status reader.
struct Client {
    tx: ipc::Sender<Trajectory>,
    st: Receiver<ControllerStatus>,
    last: ControllerStatus,
    // Dropped last, after its ports.
    _node: iceoryx2::prelude::Node<ipc::Ipc>,
}

impl Client {
    fn new(iso: &Isolation) -> Self {
        ipc::init_logging();
        let node = iceoryx2::prelude::NodeBuilder::new()
            .config(&iso.iox_config())
            .create::<ipc::Ipc>()
            .unwrap();
        let tch =
            Channel::<Trajectory>::open_trajectory(&node, &trajectory_service(&iso.robot)).unwrap();
        let tx = tch.sender().unwrap();
        let sch = Channel::<ControllerStatus>::open(
            &node,
            &status_service(&iso.robot),
            qos::MAX_PUBLISHERS,
        )
        .unwrap();
        let st = sch.receiver().unwrap();
        Self {
            _node: node,
            tx,
            st,
            last: ControllerStatus::zeroed(),
        }
    }

    fn status_until(
        &mut self,
        what: &str,
        f: impl Fn(&ControllerStatus) -> bool,
    ) -> ControllerStatus {
        let st = &self.st;
        let got = poll_until(SOON, || st.newest().filter(|s| f(s)));
        self.last = got.unwrap_or_else(|| panic!("no status with {what}; last {:?}", self.last));
        self.last
    }
}

fn message(seq: u64, start_ns: u64, pts: &[(u64, [f64; 6])]) -> Trajectory {
    let mut m = Trajectory::zeroed();
    m.seq = seq;
    m.start_time_ns = start_ns;
    m.n_points = pts.len() as u32;
    for (k, (t, q)) in pts.iter().enumerate() {
        m.time_from_start_ns[k] = *t;
        m.q[k] = *q;
    }
    m
}

#[test]
fn a_second_message_mid_motion_splices_without_a_jump() {
    let iso = Isolation::new("splice");
    let out = temp_dir("traj-splice");
    let (plant, ctl) = start_pair(&iso, &out, "ctc", 60.0);
    let mut c = Client::new(&iso);
    let s = c.status_until("Run", |s| {
        s.mode == MODE_RUN && s.reference == REFERENCE_TRAJECTORY
    });
    let q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
    let t0 = (s.sim_time_ns / MS + 1000) * MS;
    let p = |d: f64| q0.map(|x| x + d);
    c.tx.send(&message(1, t0, &[(2000 * MS, p(1.0)), (4000 * MS, p(2.0))]))
        .unwrap();
    let s = c.status_until("message 1 in force", |s| s.traj_active_seq == 1);
    // Mid-motion (1.8 s into the first 2 s segment).
    let t1 = t0 + 1800 * MS;
    assert!(
        s.sim_time_ns + 200 * MS < t1,
        "the lockstep ran to {} ms before message 2 could be sent for {} ms",
        s.sim_time_ns / MS,
        t1 / MS
    );
    c.tx.send(&message(
        2,
        t1,
        &[(1000 * MS, p(0.2)), (2500 * MS, p(-0.5))],
    ))
    .unwrap();
    c.status_until("message 2 in force", |s| s.traj_active_seq == 2);
    let summary = finish(plant, ctl, &out);
    assert_eq!(summary["reference"]["accepted"], 2);
    let r = rows(&ctl_dir_of(&out));
    let t1_ms = t1 / MS;
    let k = r
        .iter()
        .position(|x| x.0 == t1_ms)
        .expect("row at the splice");
    // Finite differences at the 1 ms rows: velocity and acceleration
    // estimates must not step across the splice more than inside a segment.
    // (A velocity jump of v would show as v / 1 ms in the acceleration
    // estimate; an acceleration jump a as a step of a between neighbours.)
    let acc = |j: usize, i: usize| (r[j + 1].2[i] - 2.0 * r[j].2[i] + r[j - 1].2[i]) * 1e6;
    let vel = |j: usize, i: usize| (r[j + 1].2[i] - r[j - 1].2[i]) * 500.0;
    for i in 0..6 {
        let v_before = vel(k - 2, i);
        let v_after = vel(k + 2, i);
        assert!(v_before.abs() > 0.1, "moving at the splice: {v_before}");
        assert!(
            (v_after - v_before).abs() < 0.01,
            "axis {i}: q̇_d {v_before} → {v_after}"
        );
        for j in (k - 5)..(k + 5) {
            let step = (acc(j + 1, i) - acc(j, i)).abs();
            assert!(
                step < 0.05,
                "axis {i}: q̈_d steps by {step} at row {j} (splice row {k})"
            );
        }
    }
    // The second message's first point is passed exactly.
    let row = r.iter().find(|x| x.0 == t1_ms + 1000).unwrap();
    for i in 0..6 {
        assert!((row.2[i] - p(0.2)[i]).abs() < 1e-8);
    }
}

#[test]
fn refusals_are_counted_leave_the_robot_where_it_was_and_a_second_sender_is_refused() {
    let iso = Isolation::new("refuse");
    let out = temp_dir("traj-refuse");
    let (plant, ctl) = start_pair(&iso, &out, "ahc", 60.0);
    let mut c = Client::new(&iso);
    let s = c.status_until("Run after 3 s", |s| {
        s.mode == MODE_RUN && s.sim_time_ns > 3000 * MS
    });
    let q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
    let now = s.sim_time_ns;
    let fut = now + 2000 * MS;
    let p = |d: f64| q0.map(|x| x + d);
    let mut nan = message(1, fut, &[(1000 * MS, p(0.1)), (2000 * MS, p(0.2))]);
    nan.q[1][3] = f64::NAN;
    let cases = [
        (nan, TRAJ_REFUSED_NON_FINITE),
        (
            message(2, fut, &[(1000 * MS, p(0.1)), (1000 * MS, p(0.2))]),
            TRAJ_REFUSED_TIMES,
        ),
        (
            message(3, fut, &[(1000 * MS, p(0.1)), (2000 * MS, p(500.0))]),
            TRAJ_REFUSED_ENVELOPE,
        ),
        (
            message(4, fut, &[(1000 * MS, p(0.1)), (1010 * MS, p(1.0))]),
            TRAJ_REFUSED_RATE,
        ),
        (
            message(5, 1000 * MS, &[(10 * MS, p(0.0))]),
            TRAJ_REFUSED_PAST,
        ),
        (
            message(6, 0, &[(0, p(0.5)), (1000 * MS, p(0.5))]),
            TRAJ_REFUSED_JUMP,
        ),
    ];
    for (m, reason) in &cases {
        c.tx.send(m).unwrap();
        let st = c.status_until("the refusal", |s| s.traj_last_refused_seq == m.seq);
        assert_eq!(st.traj_last_refusal, *reason, "seq {}", m.seq);
        assert_eq!(st.traj_refused[*reason as usize - 1], 1);
        assert_eq!(st.traj_accepted, 0);
        assert_eq!(st.traj_active_seq, 0);
    }
    // A second sender (this test holds the single publisher).
    let file = out.join("wp.csv");
    write_csv(&file, &waypoints());
    let o = omm_send(&iso, &file, &["--timeout", "5"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("another sender is already publishing trajectories"),
        "{err}"
    );
    let summary = finish(plant, ctl, &out);
    let refused = &summary["reference"]["refused"];
    assert_eq!(
        refused
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .sum::<u64>(),
        6
    );
    // The robot held its armed pose all along.
    let r = rows(&ctl_dir_of(&out));
    let armed = r.iter().find(|x| x.0 >= 500).unwrap().2;
    let mut worst = 0.0f64;
    for (t, q, qd) in &r {
        if *t >= 500 {
            assert_eq!(*qd, armed, "q_d unchanged at {t} ms");
            for i in 0..6 {
                worst = worst.max((q[i] - armed[i]).abs());
            }
        }
    }
    // The same bound as the hold after a trajectory (the disturbance keeps
    // acting on the held arm; measured 0.054 here).
    assert!(worst < 0.1, "the robot moved by {worst}");
}

#[test]
fn a_controller_following_its_scenario_refuses_and_the_sender_says_why() {
    let iso = Isolation::new("scen");
    let out = temp_dir("traj-scen");
    std::fs::write(out.join("controller.toml"), "defaults = true\n").unwrap();
    let plant = iso.plant("lockstep", &out, &["--priority", "0"], "plant.log");
    let mut c = iso.command("omm-controller");
    c.args([
        "--robot",
        &iso.robot,
        "--mode",
        "lockstep",
        "--priority",
        "0",
        "--cpu",
        "none",
    ])
    .args(["--duration", "30", "--out"])
    .arg(&out);
    let ctl = Spawned::start("omm-controller", c, out.join("controller.log"));
    let file = out.join("wp.csv");
    write_csv(&file, &waypoints());
    let o = omm_send(&iso, &file, &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--reference trajectory"), "{err}");
    let bad = out.join("bad.csv");
    std::fs::write(
        &bad,
        "t,x,y,theta_b,theta1,theta2,theta3\n0,1,2,3,4,5,6\n1,1,2,x3,4,5,6\n",
    )
    .unwrap();
    let o = omm_send(&iso, &bad, &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.csv:3:4: theta_b: 'x3' is not a number"),
        "{err}"
    );
    let _ = finish(plant, ctl, &out);
}

/// The venv's python with `iceoryx2==0.9.3` (`.ci/python-venv.sh`, which
/// reuses a good venv without network access); `OMM_PYTHON` overrides it.
/// Fails (never skips) when it cannot be made.
fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("OMM_PYTHON") {
        return PathBuf::from(p);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let target = omm_tests::bin_path("omm-controller")
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .to_path_buf();
    let venv = target.join("python-venv");
    let out = std::process::Command::new("bash")
        .arg(root.join(".ci").join("python-venv.sh"))
        .arg(&venv)
        .output()
        .expect("bash .ci/python-venv.sh");
    assert!(
        out.status.success(),
        "the Python sender test needs a venv with iceoryx2==0.9.3 (.ci/python-venv.sh):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    venv.join("bin").join("python")
}

#[test]
fn the_python_sender_streams_a_long_trajectory_to_the_controller() {
    let py = python(); // before any timed process starts
    let iso = Isolation::new("py");
    let out = temp_dir("traj-py");
    let (plant, ctl) = start_pair(&iso, &out, "ahc", 120.0);
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("examples")
        .join("trajectory")
        .join("circle.py");
    let o = std::process::Command::new(&py)
        .arg(&script)
        .args(["--robot", &iso.robot, "--start-in", "1"])
        .env(ipc::PREFIX_ENV, &iso.prefix)
        .output()
        .expect("python circle.py");
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let t0 = t0_ns(&stdout) / MS;
    let summary = finish(plant, ctl, &out);
    // 200 points: 4 messages (64 + 64 + 64 + 11), all accepted, none refused.
    assert_eq!(
        summary["reference"]["accepted"], 4,
        "{}",
        summary["reference"]
    );
    assert_eq!(summary["reference"]["active_seq"], 4);
    let refused: u64 = summary["reference"]["refused"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(refused, 0);
    // The first point (t = 1 s, the initial pose) and the last
    // (t = 21 s, back at the start of the circle) are passed.
    let r = rows(&ctl_dir_of(&out));
    let last = r
        .iter()
        .find(|x| x.0 == t0 + 21_000)
        .expect("row at the end");
    let q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
    for i in 0..6 {
        assert!((last.2[i] - q0[i]).abs() < 1e-9, "end: {:?}", last.2);
    }
}

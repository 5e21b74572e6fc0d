//! omm's ROS 2 bridge (`omm ros2`, `examples/ros2/omm_ros2.py`, issue 26) against a
//! real ROS 2 node: `tests/ros2_probe.py`, plain rclpy on Fast DDS from
//! PyPI's ROS 2 wheels, with the real `omm-plant` and `omm-controller` in
//! paced mode.
//!
//! The venv comes from `.ci/ros2-venv.sh` (`target/ros2-venv`, which
//! `.ci/run` creates before `cargo test`; the tests call the script, which
//! reuses a good venv without network access). When it cannot be made the
//! tests FAIL with the script's message; they never skip.
//! `OMM_ROS2_PYTHON=/path/to/python` selects an interpreter that has the
//! packages of `examples/ros2/requirements.txt` instead.
//!
//! Isolation: an iceoryx2 prefix and robot per test ([`Isolation`]), a ROS
//! domain id per test, and `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`.
//! Behaviour only, never timing: the limits are bounds after which a test
//! gives up.

use omm_shared::abi::{qos, status_service, ControllerStatus, MODE_RUN};
use omm_shared::ipc::{self, Channel};
use omm_shared::record::file::read_record;
use omm_shared::record::{ControllerCycle, PlainRecord, CYCLE_RECEIVED};
use omm_tests::{bin_path, poll_until, read_json, repo_root, temp_dir, Isolation, Spawned};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

const SOON: Duration = Duration::from_secs(60);

/// The default joint names of docs/ros2.md.
const NAMES: [&str; 12] = [
    "x",
    "y",
    "theta_b",
    "theta1",
    "theta2",
    "theta3",
    "wheel1_roll",
    "wheel1_steer",
    "wheel2_roll",
    "wheel2_steer",
    "wheel3_roll",
    "wheel3_steer",
];

/// One paced pair at a time: each test runs two 1 kHz processes and two
/// ROS 2 nodes on the 2-core machine.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The ROS 2 venv's python (`.ci/ros2-venv.sh target/ros2-venv`), made once.
fn ros2_python() -> PathBuf {
    static PY: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let r =
        PY.get_or_init(|| omm_tests::venv_python("OMM_ROS2_PYTHON", "ros2-venv.sh", "ros2-venv"));
    match r {
        Ok(p) => p.clone(),
        Err(e) => panic!(
            "the ROS 2 tests need the venv of examples/ros2/requirements.txt (rclpy + Fast DDS wheels \
             from PyPI; .ci/run makes it with .ci/ros2-venv.sh). They do not skip.\n{e}"
        ),
    }
}

/// A ROS domain id for test `k` of this binary (10..=99), so two test runs
/// on one machine rarely share one, and tests of one run never do.
fn ros_domain_id(k: u32) -> u32 {
    10 + (std::process::id() % 30) * 3 + k
}

fn ros_env(c: &mut Command, domain_id: u32) {
    c.env("ROS_DOMAIN_ID", domain_id.to_string())
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("PYTHONUNBUFFERED", "1");
}

/// Controller config: trajectories from the service, every state logged,
/// and timeouts that ride out this VM's stalls (as in tests/tests/paced.rs).
const CONFIG: &str = "defaults = true\nreference = \"trajectory\"\nstate_timeout_periods = 50\n\
                      command_validity_periods = 50\n[log]\nevery = 1\n";

/// `omm-plant` and `omm-controller` in paced mode; returns once the
/// controller runs past its allocation warm-up (status `cycles` > 2000).
fn start_pair(iso: &Isolation, out: &Path) -> (Spawned, Spawned) {
    std::fs::write(out.join("controller.toml"), CONFIG).unwrap();
    let plant = iso.plant("paced", out, &["--priority", "0"], "plant.log");
    let mut c = iso.command("omm-controller");
    c.arg("--config")
        .arg(out.join("controller.toml"))
        .args(["--robot", &iso.robot, "--mode", "paced"])
        .args(["--priority", "0", "--cpu", "none", "--out"])
        .arg(out);
    let ctl = Spawned::start("omm-controller", c, out.join("controller.log"));
    ipc::init_logging();
    let node = ipc::create_node("omm-test-ros2", &iso.iox_config()).unwrap();
    let ch =
        Channel::<ControllerStatus>::open(&node, &status_service(&iso.robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let rx = ch.receiver().unwrap();
    let st = poll_until(SOON, || {
        rx.newest()
            .filter(|s| s.mode == MODE_RUN && s.cycles > 2000)
    });
    assert!(
        st.is_some(),
        "the controller did not run past its warm-up:\n{}\n{}",
        ctl.output(),
        plant.output()
    );
    (plant, ctl)
}

/// `omm ros2 --robot R --ros-domain-id N --python PY EXTRA…`.
fn bridge(iso: &Isolation, out: &Path, domain_id: u32, extra: &[&str]) -> Spawned {
    let mut c = iso.command("omm");
    c.args(["ros2", "--robot", &iso.robot, "--ros-domain-id"])
        .arg(domain_id.to_string())
        .arg("--python")
        .arg(ros2_python())
        .args(extra);
    ros_env(&mut c, domain_id);
    Spawned::start("omm ros2", c, out.join("bridge.log"))
}

fn probe(iso: &Isolation, out: &Path, domain_id: u32, args: &[&str]) -> Spawned {
    let mut c = Command::new(ros2_python());
    c.arg(repo_root().join("tests").join("ros2_probe.py"))
        .args(args)
        .args(["--robot", &iso.robot, "--out"])
        .arg(out.join("probe.json"));
    ros_env(&mut c, domain_id);
    Spawned::start("ros2 probe", c, out.join("probe.log"))
}

/// Waits for `mark` in `p`'s output.
fn wait_mark(p: &mut Spawned, mark: &str) {
    let t0 = Instant::now();
    while !p.output().contains(mark) {
        assert!(
            p.try_status().is_none(),
            "{} ended before '{mark}':\n{}",
            p.name,
            p.output()
        );
        assert!(
            t0.elapsed() < Duration::from_secs(180),
            "no '{mark}' from {}:\n{}",
            p.name,
            p.output()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn stop(p: &mut Spawned) {
    p.signal(libc::SIGTERM);
    let st = p.wait(SOON);
    assert!(st.success(), "{}: {st:?}\n{}", p.name, p.output());
}

fn finish_probe(p: &mut Spawned, out: &Path, others: &[&Spawned]) -> Value {
    let st = p.wait(Duration::from_secs(240));
    let logs: String = others
        .iter()
        .map(|o| format!("--- {}:\n{}\n", o.name, o.output()))
        .collect();
    let res = std::fs::read_to_string(out.join("probe.json")).unwrap_or_default();
    assert!(st.success(), "probe: {st:?}\n{}\n{res}\n{logs}", p.output());
    read_json(&out.join("probe.json"))
}

/// `CLOCK_REALTIME − CLOCK_MONOTONIC` [ns].
fn epoch_offset_ns() -> i64 {
    let read = |id| {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid timespec out-pointer.
        unsafe { libc::clock_gettime(id, &mut t) };
        t.tv_sec * 1_000_000_000 + t.tv_nsec
    };
    let m = read(libc::CLOCK_MONOTONIC);
    read(libc::CLOCK_REALTIME) - m
}

fn kv<'a>(d: &'a Value, key: &str) -> &'a str {
    d["values"][key]
        .as_str()
        .unwrap_or_else(|| panic!("no value '{key}' in {d}"))
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

#[test]
fn joint_states_diagnostics_and_tracking_error_reach_rclpy_and_the_bridge_is_read_only() {
    let _serial = serial();
    let py = ros2_python(); // before any timed process
    let _ = bin_path("omm");
    let iso = Isolation::new("ros2-out");
    let out = temp_dir("ros2-out");
    let dom = ros_domain_id(0);
    let off0 = epoch_offset_ns();
    let (mut plant, mut ctl) = start_pair(&iso, &out);
    let mut br = bridge(&iso, &out, dom, &[]);
    let mut pr = probe(&iso, &out, dom, &["observe"]);
    let res = finish_probe(&mut pr, &out, &[&br, &ctl, &plant]);
    stop(&mut br);
    let blog = br.output();
    assert!(
        blog.contains("inbound trajectories off"),
        "the bridge says it is read-only:\n{blog}"
    );
    std::thread::sleep(Duration::from_millis(300));
    stop(&mut ctl);
    stop(&mut plant);
    let _ = py;

    // /joint_states: ≥ 100 messages in 2 s at the default 100 Hz, the names of
    // the table, finite values, stamps rising.
    let js = res["joint_states"].as_array().expect("joint_states");
    assert!(js.len() >= 100, "{} /joint_states in 2 s", js.len());
    let mut last_stamp = 0u64;
    let mut rows: Vec<(u64, Vec<f64>)> = Vec::new();
    for m in js {
        let names: Vec<&str> = m["names"]
            .as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap())
            .collect();
        assert_eq!(names, NAMES);
        let pos = f64s(&m["position"]);
        let vel = f64s(&m["velocity"]);
        assert_eq!((pos.len(), vel.len()), (12, 12));
        assert!(pos.iter().chain(&vel).all(|v| v.is_finite()), "{m}");
        assert!(
            m["effort"].as_array().unwrap().is_empty(),
            "no effort without --effort"
        );
        let stamp = m["stamp_ns"].as_u64().unwrap();
        assert!(
            stamp > last_stamp,
            "stamps rise: {stamp} after {last_stamp}"
        );
        last_stamp = stamp;
        rows.push((stamp, pos));
    }
    // Positions match the controller's own record within one sample: find
    // the received state of the nearest stamp; each value lies between those
    // of the states before and after it.
    let mut rec: Vec<(u64, [f64; 12])> = Vec::new();
    read_record(&out.join("controller").join("record.mcap"), |m| {
        if m.topic == ControllerCycle::TOPIC {
            let c = ControllerCycle::from_bytes(m.record).expect("cycle size");
            if c.flags & CYCLE_RECEIVED != 0 {
                let mut v = [0.0; 12];
                v[..6].copy_from_slice(&c.state.q);
                v[6..].copy_from_slice(&c.state.wheel);
                rec.push((c.state.stamp_ns, v));
            }
        }
        Ok(())
    })
    .unwrap();
    rec.sort_by_key(|r| r.0);
    rec.dedup_by_key(|r| r.0);
    assert!(rec.len() > 1000, "{} states in the record", rec.len());
    // The bridge's CLOCK_REALTIME − CLOCK_MONOTONIC, as the test sees it
    // before and after (the two differ only by NTP's slewing meanwhile).
    let off1 = epoch_offset_ns();
    let off = off0 / 2 + off1 / 2;
    let slack = (off1 - off0).abs();
    // A state the controller skipped (newest wins: a seq gap) is not in its
    // record; it lies between the recorded states before and after it, and
    // within one sample of them.
    let (mut matched, mut skipped) = (0usize, 0usize);
    for (stamp, pos) in &rows {
        let mono = (*stamp as i64 - off) as u64;
        let k = rec.partition_point(|r| r.0 < mono);
        let near = [k.saturating_sub(1), k.min(rec.len() - 1)]
            .into_iter()
            .min_by_key(|&j| (rec[j].0 as i64 - mono as i64).abs())
            .unwrap();
        let dt = (rec[near].0 as i64 - mono as i64).abs();
        let (lo, hi) = if dt < 500_000 + slack {
            matched += 1;
            (near.saturating_sub(1), (near + 1).min(rec.len() - 1))
        } else {
            skipped += 1;
            assert!(
                k > 0 && k < rec.len(),
                "stamp {stamp} lies outside the record ({} .. {} ns)",
                rec[0].0,
                rec[rec.len() - 1].0
            );
            (k - 1, k)
        };
        for i in 0..12 {
            let (a, b) = (lo..=hi).fold((f64::MAX, f64::MIN), |(a, b), j| {
                (a.min(rec[j].1[i]), b.max(rec[j].1[i]))
            });
            let d = if dt < 500_000 + slack { 0.0 } else { b - a };
            assert!(
                pos[i] >= a - d - 1e-12 && pos[i] <= b + d + 1e-12,
                "{} = {} at stamp {stamp}, the record has {a}..{b} around it",
                NAMES[i],
                pos[i]
            );
        }
    }
    // Most states reach the controller: the stamps line up with its record.
    assert!(
        matched > rows.len() / 2,
        "{matched} of {} stamps match a recorded state",
        rows.len()
    );
    println!(
        "{} /joint_states in 2 s: {matched} are states in the controller's record, \
         {skipped} states it skipped (seq gaps) lie within one sample of it",
        rows.len()
    );

    // /diagnostics: Run, with the controller's counters and latencies.
    let run = &res["diag_run"];
    assert_eq!(run["level"], 0, "{run}");
    for k in [
        "cycles",
        "overruns",
        "faults",
        "seq_gaps",
        "hold_cycles",
        "compute_us_p50",
        "compute_us_p99",
        "compute_us_max",
        "wake_latency_us_max",
    ] {
        let v: f64 = kv(run, k)
            .parse()
            .unwrap_or_else(|_| panic!("{k} = {}", kv(run, k)));
        assert!(v.is_finite() && v >= 0.0);
    }
    assert!(kv(run, "cycles").parse::<u64>().unwrap() > 2000);
    assert_eq!(kv(run, "mode"), "Run");
    // /omm/<robot>/tracking_error: the six axes.
    let te = &res["tracking_error"][0];
    let te_names: Vec<&str> = te[0]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(te_names, NAMES[..6]);
    assert!(f64s(&te[1]).iter().all(|v| v.is_finite()));

    // Read-only: the probe's JointTrajectory publisher matched no
    // subscription, nothing was received or forwarded, nothing accepted.
    assert_eq!(res["trajectory_subscriptions"], 0, "{res}");
    let b = &res["bridge_before_stop"];
    assert_eq!(kv(b, "inbound_trajectory"), "off");
    assert_eq!(kv(b, "trajectories_received"), "0");
    assert_eq!(kv(&res["controller_end"], "traj_accepted"), "0");
    let summary = read_json(&out.join("controller").join("summary.json"));
    assert_eq!(summary["reference"]["accepted"], 0);
    // The controller's loop made no allocation while the bridge attached,
    // ran and left (the counter was armed before the bridge started).
    let alloc = &summary["loop_allocations"];
    assert_eq!(alloc["counting_active"], true, "{alloc}");
    assert!(alloc["armed_cycles"].as_u64().unwrap() > 2000, "{alloc}");
    assert_eq!(
        alloc["count"], 0,
        "controller loop allocations with the ROS 2 bridge: {alloc}"
    );
}

#[test]
fn a_joint_trajectory_moves_the_arm_bad_ones_are_refused_and_hold_is_reported() {
    let _serial = serial();
    let _ = ros2_python();
    let _ = bin_path("omm");
    let iso = Isolation::new("ros2-in");
    let out = temp_dir("ros2-in");
    let dom = ros_domain_id(1);
    // NaN, an unknown joint, a jump at t = 0 over max_jump, a jump in 50 ms
    // over max_rate; then 3 points for theta1..theta3 (the platform is left
    // out and must keep its desired pose).
    let last = [1.3, 0.85, 1.15];
    let cases = r#"[
 {"name":"nan","joint_names":["theta1","theta2","theta3"],"points":[{"t":1.0,"positions":[NaN,1.0,1.0]}]},
 {"name":"unknown","joint_names":["theta1","elbow"],"points":[{"t":1.0,"positions":[1.0,1.0]}]},
 {"name":"jump","joint_names":["theta1","theta2","theta3"],"points":[{"t":0.0,"positions":[1.5,1.0,1.0]}]},
 {"name":"rate","joint_names":["theta1","theta2","theta3"],"points":[{"t":0.05,"positions":[2.0,1.0,1.0]}]},
 {"name":"good","joint_names":["theta1","theta2","theta3"],"points":[
   {"t":1.0,"positions":[1.1,0.95,1.05]},{"t":2.0,"positions":[1.2,0.9,1.1]},{"t":3.0,"positions":[1.3,0.85,1.15]}]}
]"#;
    std::fs::write(out.join("cases.json"), cases).unwrap();
    let (mut plant, mut ctl) = start_pair(&iso, &out);
    let mut br = bridge(&iso, &out, dom, &["--allow-inbound-trajectory"]);
    let cases_path = out.join("cases.json").display().to_string();
    let mut pr = probe(
        &iso,
        &out,
        dom,
        &[
            "send",
            "--cases",
            &cases_path,
            "--settle-s",
            "3",
            "--then-hold",
        ],
    );
    wait_mark(&mut pr, "PROBE: stop the plant");
    stop(&mut plant);
    let res = finish_probe(&mut pr, &out, &[&br, &ctl]);
    stop(&mut br);
    stop(&mut ctl);

    let by_name = |n: &str| -> &Value {
        res["cases"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == n)
            .unwrap_or_else(|| panic!("no case {n}: {res}"))
    };
    for (name, reason) in [
        ("nan", "positions[0] (theta1) = nan is not finite"),
        ("unknown", "unknown joint 'elbow'"),
        ("jump", "farther than max_jump"),
        ("rate", "a rate above the configured limit"),
    ] {
        let c = by_name(name);
        assert_eq!(c["verdict"], "refused", "{c}");
        let why = kv(&c["bridge"], "last_refusal");
        assert!(why.contains(reason), "{name}: {why}");
        assert_eq!(kv(&c["controller"], "traj_accepted"), "0", "{c}");
        assert_eq!(kv(&c["controller"], "traj_active_seq"), "0", "{c}");
    }
    let blog = br.output();
    assert!(
        blog.contains("unknown joint 'elbow'") && blog.contains("farther than max_jump"),
        "refusals are logged:\n{blog}"
    );
    let good = by_name("good");
    assert_eq!(good["verdict"], "accepted", "{good}");

    // The arm reached the last point (the trajectory tests' hold bound,
    // 0.1 rad; the plant's disturbance keeps acting on the held arm).
    let fin = f64s(&res["final"]["mean"]);
    for j in 0..3 {
        assert!(
            (fin[3 + j] - last[j]).abs() < 0.1,
            "theta{}: {} vs {}",
            j + 1,
            fin[3 + j],
            last[j]
        );
    }
    // /diagnostics: Hold once the plant stopped.
    let hold = &res["diag_hold"];
    assert!(
        hold["message"].as_str().unwrap().starts_with("Hold"),
        "{hold}"
    );
    assert_eq!(hold["level"], 1, "WARN: {hold}");

    // The controller's record: one message accepted, two refused (the
    // bridge refused NaN and the unknown joint itself); the desired motion
    // unchanged until the splice, the platform's desired pose unchanged all
    // along, the arm at the last point in the end.
    let summary = read_json(&out.join("controller").join("summary.json"));
    let r = &summary["reference"];
    assert_eq!(r["accepted"], 1, "{r}");
    let refused: u64 = r["refused"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(refused, 2, "{r}");
    let splice = r["first_splice_s"].as_f64().expect("first_splice_s");
    let text = std::fs::read_to_string(out.join("controller").join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let armed: Vec<f64> = rows.iter().find(|v| v[0] >= 0.5).unwrap()[7..13].to_vec();
    let mut platform_dev = 0.0f64;
    let mut arm_end = [0.0f64; 3];
    for v in &rows {
        let (t, q, qd) = (v[0], &v[1..7], &v[7..13]);
        if (0.5..splice - 0.0015).contains(&t) {
            assert_eq!(qd, &armed[..], "q_d unchanged before the splice, t = {t}");
        }
        if t >= 0.5 {
            for i in 0..3 {
                platform_dev = platform_dev.max((qd[i] - armed[i]).abs());
                platform_dev = platform_dev.max((q[i] - armed[i]).abs());
            }
        }
        if t >= splice + 5.0 {
            for j in 0..3 {
                arm_end[j] = arm_end[j].max((q[3 + j] - last[j]).abs());
            }
        }
    }
    println!("platform deviation {platform_dev}, arm error after the end {arm_end:?}");
    assert!(
        platform_dev < 0.01,
        "the platform stays on course: {platform_dev}"
    );
    assert!(
        rows.last().unwrap()[0] > splice + 5.5,
        "the run outlasts the motion"
    );
    for (j, e) in arm_end.iter().enumerate() {
        assert!(*e < 0.1, "theta{} held within 0.1 rad: {e}", j + 1);
    }
}

#[test]
fn the_conversion_follows_joint_trajectory_controller_and_omm_trajectory_send() {
    let py = ros2_python();
    let o = Command::new(py)
        .arg(
            repo_root()
                .join("examples")
                .join("ros2")
                .join("test_omm_ros2.py"),
        )
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn omm_ros2_says_how_to_make_the_venv_and_refuses_bad_arguments() {
    let o = Command::new(bin_path("omm"))
        .args(["ros2", "--python", "/nonexistent/python"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(".ci/ros2-venv.sh"), "{err}");
    for (args, what) in [
        (&["--rate", "0"][..], "--rate"),
        (&["--ros-domain-id", "300"][..], "--ros-domain-id"),
        (&["--robot", "a/b"][..], "--robot"),
    ] {
        let o = Command::new(bin_path("omm"))
            .arg("ros2")
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(what));
    }
}

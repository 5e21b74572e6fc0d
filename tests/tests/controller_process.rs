//! The real `omm-controller` process against a fake plant played by the test
//! itself through `omm_shared::ipc` (issue 4, controller side).
//!
//! Each test has its own iceoryx2 prefix and robot name. Behaviour only,
//! never timing: the durations below are bounds after which a test gives
//! up, not measurements.

use iceoryx2::prelude::Node;
use omm_shared::abi::{
    command_service, qos, state_service, status_service, Command, ControllerStatus, PlantState,
    HOLD_SEQ_STUCK, HOLD_SHUTDOWN, HOLD_STALE, MODE_HOLD, MODE_RUN, STATUS_SIMULATED,
};
use omm_shared::ipc::{self, Channel, Ipc, Receiver, Sender};
use omm_tests::{read_json, temp_dir, Isolation, Spawned};
use std::path::Path;
use std::process::ExitStatus;
use std::time::{Duration, Instant};

/// Bound for anything that should happen "soon" (a few cycles, a start-up).
const SOON: Duration = Duration::from_secs(15);

/// The test acting as the plant: publishes states, reads commands and status.
struct FakePlant {
    state: Sender<PlantState>,
    command: Receiver<Command>,
    status: Receiver<ControllerStatus>,
    seq: u64,
    _channels: (
        Channel<PlantState>,
        Channel<Command>,
        Channel<ControllerStatus>,
    ),
    // Dropped last.
    _node: Node<Ipc>,
}

impl FakePlant {
    fn new(iso: &Isolation) -> Self {
        ipc::init_logging();
        let node = ipc::create_node("omm-test-plant", &iso.iox_config()).unwrap();
        let st =
            Channel::<PlantState>::open(&node, &state_service(&iso.robot), qos::MAX_PUBLISHERS)
                .unwrap();
        let cmd = Channel::<Command>::open(
            &node,
            &command_service(&iso.robot),
            qos::COMMAND_MAX_PUBLISHERS,
        )
        .unwrap();
        let status = Channel::<ControllerStatus>::open(
            &node,
            &status_service(&iso.robot),
            qos::MAX_PUBLISHERS,
        )
        .unwrap();
        Self {
            state: st.sender().unwrap(),
            command: cmd.receiver().unwrap(),
            status: status.receiver().unwrap(),
            seq: 0,
            _channels: (st, cmd, status),
            _node: node,
        }
    }

    /// A plausible state (the paper's initial pose at rest) with seq `seq`.
    fn state(seq: u64) -> PlantState {
        let mut s = PlantState::zeroed();
        s.seq = seq;
        s.sim_time_ns = seq * 1_000_000;
        s.stamp_ns = ipc::monotonic_ns();
        s.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
        s.status = STATUS_SIMULATED;
        s
    }

    /// Publishes the next state, changed by `edit`; returns its seq.
    fn publish_with(&mut self, edit: impl FnOnce(&mut PlantState)) -> u64 {
        self.seq += 1;
        let mut s = Self::state(self.seq);
        edit(&mut s);
        self.state.send(&s).unwrap();
        self.seq
    }

    fn publish(&mut self) -> u64 {
        self.publish_with(|_| {})
    }

    /// The newest command satisfying `pred`, waiting up to `timeout`.
    fn command_where(&self, timeout: Duration, pred: impl Fn(&Command) -> bool) -> Option<Command> {
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.command.newest() {
                if pred(&c) {
                    return Some(c);
                }
            }
            if t0.elapsed() > timeout {
                return None;
            }
            self.command.wait(Duration::from_millis(5));
        }
    }

    /// Lockstep: publishes state k (edited) and returns the command whose
    /// `state_seq == k`. Until the controller is connected the state is
    /// re-sent (same seq, fresh stamp) every 100 ms.
    fn step_with(&mut self, edit: impl Fn(&mut PlantState)) -> Command {
        let k = self.publish_with(&edit);
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.command_where(Duration::from_millis(100), |c| c.state_seq == k) {
                return c;
            }
            assert!(
                t0.elapsed() < SOON,
                "no command answered state {k} within {SOON:?}"
            );
            let mut s = Self::state(k);
            edit(&mut s);
            self.state.send(&s).unwrap();
        }
    }

    fn step(&mut self) -> Command {
        self.step_with(|_| {})
    }

    /// Realtime: publishes one state per ~1 ms until `done` holds for the
    /// newest command (or `SOON` passes); returns that command.
    fn publish_until(&mut self, done: impl Fn(&Command) -> bool) -> Option<Command> {
        let t0 = Instant::now();
        while t0.elapsed() < SOON {
            self.publish();
            if let Some(c) = self.command.newest() {
                if done(&c) {
                    return Some(c);
                }
            }
            std::thread::sleep(Duration::from_micros(900));
        }
        None
    }
}

fn controller(iso: &Isolation, mode: &str, out: &Path, extra: &[&str]) -> Spawned {
    let mut c = iso.command("omm-controller");
    // No real-time priority or pinning: tests share two cores.
    c.args([
        "--robot",
        &iso.robot,
        "--mode",
        mode,
        "--priority",
        "0",
        "--cpu",
        "none",
        "--out",
    ])
    .arg(out)
    .args(extra);
    let log = out.join(format!("controller-{}.log", unique()));
    Spawned::start("omm-controller", c, log)
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

fn exit_code(s: ExitStatus) -> Option<i32> {
    s.code()
}

#[test]
fn lockstep_loop_with_ipc_makes_no_heap_allocation_after_warm_up() {
    let iso = Isolation::new("noalloc");
    let out = temp_dir("ctl-noalloc");
    let mut plant = FakePlant::new(&iso);
    // 22 s in lockstep = 22 001 states (t = 0 … 22 s): 1000 warm-up cycles,
    // then ≥ 20 000 armed ones.
    let mut ctl = controller(&iso, "lockstep", &out, &["--duration", "22"]);
    let mut runs = 0u64;
    for k in 1..=22_001u64 {
        let c = plant.step();
        assert_eq!(c.state_seq, k, "lockstep: the command answers state k");
        assert!(c.is_finite());
        if c.mode == MODE_RUN {
            runs += 1;
        }
    }
    let status = ctl.wait(SOON);
    assert!(status.success(), "{status:?}\n{}", ctl.output());
    assert!(runs > 21_000, "Run after the start-up re-arm: {runs}");
    let s = read_json(&out.join("controller/summary.json"));
    let alloc = &s["loop_allocations"];
    assert_eq!(alloc["counting_active"], true, "{alloc}");
    assert_eq!(alloc["count"], 0, "allocations in the loop: {alloc}");
    assert_eq!(alloc["bytes"], 0, "{alloc}");
    let armed = s["armed_cycles"].as_u64().unwrap();
    assert!(armed >= 20_000, "armed cycles {armed}");
    assert_eq!(s["stop"], "duration");
    assert_eq!(s["states_received"], 22_001);
    assert_eq!(s["faults"], 0);
}

#[test]
fn a_nan_state_means_hold_without_a_crash_and_good_states_rearm() {
    let iso = Isolation::new("nan");
    let out = temp_dir("ctl-nan");
    let mut plant = FakePlant::new(&iso);
    let mut ctl = controller(&iso, "lockstep", &out, &[]);
    for _ in 0..50 {
        plant.step();
    }
    assert_eq!(plant.step().mode, MODE_RUN, "armed after 50 good states");
    let bad = plant.step_with(|s| s.qd[4] = f64::NAN);
    assert_eq!(bad.mode, MODE_HOLD, "NaN ⇒ Hold");
    assert_eq!(bad.wheel_rate, [0.0; 6]);
    assert_eq!(bad.arm_torque, [0.0; 3]);
    assert!(ctl.try_status().is_none(), "still running after NaN");
    // Default rearm_good_states = 10: nine more Holds, then Run.
    for i in 1..=9 {
        assert_eq!(plant.step().mode, MODE_HOLD, "good state {i} of 10");
    }
    assert_eq!(
        plant.step().mode,
        MODE_RUN,
        "Run again after 10 good states"
    );
    let inf = plant.step_with(|s| s.q[0] = f64::INFINITY);
    assert_eq!(inf.mode, MODE_HOLD);
    let far = plant.step_with(|s| s.q[1] = 1e6);
    assert_eq!(far.mode, MODE_HOLD, "out of range ⇒ Hold");
    ctl.signal(libc::SIGTERM);
    let st = ctl.wait(SOON);
    assert!(st.success(), "{st:?}\n{}", ctl.output());
    let s = read_json(&out.join("controller/summary.json"));
    assert_eq!(s["faults"], 2, "two Run → Hold transitions");
    assert_eq!(s["stop"], "signal");
}

#[test]
fn a_silent_plant_means_hold_and_resumed_states_mean_run() {
    let iso = Isolation::new("stale");
    let out = temp_dir("ctl-stale");
    let mut plant = FakePlant::new(&iso);
    let mut ctl = controller(&iso, "realtime", &out, &[]);
    let run = plant.publish_until(|c| c.mode == MODE_RUN);
    assert!(run.is_some(), "never Run\n{}", ctl.output());
    // Silence.
    let last = plant.seq;
    let hold = plant.command_where(SOON, |c| c.mode == MODE_HOLD);
    let hold = hold.unwrap_or_else(|| panic!("no Hold after silence\n{}", ctl.output()));
    assert_eq!(hold.state_seq, last, "Hold names the last state seen");
    assert_eq!(hold.wheel_rate, [0.0; 6]);
    assert_eq!(hold.arm_torque, [0.0; 3]);
    // The status says why (stale and seq not advancing).
    let t0 = Instant::now();
    let mut why = 0;
    while t0.elapsed() < SOON {
        if let Some(st) = plant.status.newest() {
            // Samples taken before the silence's Hold (e.g. of the re-arming
            // at start, still the newest at 10 Hz) say nothing about it.
            if st.stamp_ns >= hold.stamp_ns && st.mode == MODE_HOLD && st.hold_reason != 0 {
                why = st.hold_reason;
                assert_eq!(st.state_seq, last);
                assert!(st.cycles > 0 && st.hold_cycles > 0 && st.faults >= 1);
                break;
            }
        }
        plant.status.wait(Duration::from_millis(20));
    }
    assert_eq!(
        why & (HOLD_STALE | HOLD_SEQ_STUCK),
        HOLD_STALE | HOLD_SEQ_STUCK
    );
    // Resume.
    let back = plant.publish_until(|c| c.mode == MODE_RUN && c.state_seq > last);
    assert!(back.is_some(), "no Run after resuming\n{}", ctl.output());
    assert!(ctl.try_status().is_none());
    ctl.signal(libc::SIGTERM);
    assert!(ctl.wait(SOON).success());
    let s = read_json(&out.join("controller/summary.json"));
    assert!(s["faults"].as_u64().unwrap() >= 1);
    assert!(s["hold_cycles"].as_u64().unwrap() >= 1);
}

#[test]
fn a_second_controller_for_the_same_robot_is_refused() {
    let iso = Isolation::new("second");
    let out = temp_dir("ctl-second");
    let plant = FakePlant::new(&iso);
    let mut first = controller(&iso, "realtime", &out, &[]);
    // The first one owns the command service once it publishes.
    assert!(
        plant.command_where(SOON, |_| true).is_some(),
        "first controller never published\n{}",
        first.output()
    );
    let out2 = out.join("second");
    std::fs::create_dir_all(&out2).unwrap();
    let mut second = controller(&iso, "realtime", &out2, &[]);
    let st = second.wait(SOON);
    let text = second.output();
    assert_eq!(exit_code(st), Some(2), "{st:?}\n{text}");
    assert!(
        text.contains(&format!("another controller owns robot {}", iso.robot)),
        "{text}"
    );
    assert!(first.try_status().is_none(), "the first keeps running");
    first.signal(libc::SIGTERM);
    assert!(first.wait(SOON).success());
}

#[test]
fn an_invalid_config_exits_non_zero_naming_the_field() {
    let iso = Isolation::new("config");
    let out = temp_dir("ctl-config");
    let cases: [(&str, &str); 4] = [
        ("period_ns = 0\n", "period_ns"),
        ("bogus_field = 1\n", "bogus_field"),
        ("[limits]\nangle_rad = -1.0\n", "limits.angle_rad"),
        ("status_rate_hz = 0.0\n", "status_rate_hz"),
    ];
    for (i, (text, field)) in cases.iter().enumerate() {
        let file = out.join(format!("bad{i}.toml"));
        // A short file: it takes the defaults of what it leaves out.
        std::fs::write(&file, format!("defaults = true\n{text}")).unwrap();
        let mut c = controller(
            &iso,
            "realtime",
            &out,
            &["--config", file.to_str().unwrap()],
        );
        let st = c.wait(SOON);
        let msg = c.output();
        assert_eq!(exit_code(st), Some(2), "{text}: {st:?}\n{msg}");
        assert!(
            msg.contains(field),
            "{text}: message must name {field}: {msg}"
        );
        assert!(
            msg.contains(file.to_str().unwrap()),
            "names the file: {msg}"
        );
    }
    // A bad flag value names the flag's field.
    let mut cmd = iso.command("omm-controller");
    cmd.args(["--robot", &iso.robot, "--priority", "120", "--out"])
        .arg(&out);
    let mut c = Spawned::start("omm-controller", cmd, out.join("flag.log"));
    let st = c.wait(SOON);
    let msg = c.output();
    assert_eq!(exit_code(st), Some(2), "{msg}");
    assert!(msg.contains("priority") && msg.contains("0..=99"), "{msg}");
}

#[test]
fn sigterm_sends_a_final_hold_writes_the_files_and_exits_zero() {
    let iso = Isolation::new("sigterm");
    let out = temp_dir("ctl-sigterm");
    let mut plant = FakePlant::new(&iso);
    let mut ctl = controller(&iso, "realtime", &out, &[]);
    assert!(
        plant.publish_until(|c| c.mode == MODE_RUN).is_some(),
        "never Run\n{}",
        ctl.output()
    );
    ctl.signal(libc::SIGTERM);
    // Keep the plant alive (so Run would go on) and watch until the exit.
    let (mut fin, mut status) = (None, None);
    let t0 = Instant::now();
    let st = loop {
        if let Some(c) = plant.command.newest() {
            fin = Some(c);
        }
        if let Some(s) = plant.status.newest() {
            status = Some(s);
        }
        if let Some(st) = ctl.try_status() {
            break st;
        }
        assert!(
            t0.elapsed() < SOON,
            "no exit after SIGTERM\n{}",
            ctl.output()
        );
        plant.publish();
        plant.command.wait(Duration::from_millis(1));
    };
    assert!(st.success(), "{st:?}\n{}", ctl.output());
    let fin = plant.command.newest().or(fin).expect("final command");
    assert_eq!(fin.mode, MODE_HOLD, "the final command is Hold: {fin:?}");
    assert!(fin.state_seq > 0 && fin.state_seq <= plant.seq);
    let status = plant.status.newest().or(status).expect("final status");
    assert_eq!(status.hold_reason, HOLD_SHUTDOWN, "{status:?}");
    assert_eq!(status.mode, MODE_HOLD);
    let dir = out.join("controller");
    for f in [
        "wake.hgrm",
        "period.hgrm",
        "compute.hgrm",
        "state_age.hgrm",
        "latency.hlog",
        "trajectory.csv",
        "summary.json",
    ] {
        let p = dir.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .len();
        assert!(len > 0, "{} is empty", p.display());
    }
    let hgrm = std::fs::read_to_string(dir.join("wake.hgrm")).unwrap();
    assert!(hgrm.contains("Value") && hgrm.contains("#[Max     ="));
    let rows = omm_shared::trajlog::read_csv(&dir.join("trajectory.csv")).unwrap();
    assert!(!rows.is_empty());
    let s = read_json(&dir.join("summary.json"));
    assert_eq!(s["stop"], "signal");
    for key in ["wake", "period", "compute", "state_age"] {
        for p in ["p50", "p90", "p99", "p999", "p9999", "max"] {
            assert!(s["latency_ns"][key][p].is_u64(), "latency_ns.{key}.{p}");
        }
    }
    for key in ["rms_after_settle", "max_after_settle"] {
        assert_eq!(s["tracking"][key].as_array().map(|a| a.len()), Some(6));
    }
    for key in [
        "cycles",
        "overruns",
        "hold_cycles",
        "seq_gaps",
        "faults",
        "rss_kb",
        "hwm_kb",
    ] {
        assert!(s[key].is_u64(), "{key} in summary.json");
    }
    assert!(s["rt"]["sched_fifo"].is_object());
}

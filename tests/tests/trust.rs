//! One trusted peer per inbound service (issue 20, process level) and
//! nothing that attaches or leaves makes a loop allocate (issue 24).
//!
//! * In-process: the state subscriber of the controller
//!   ([`omm_shared::ipc::KeptReceiver`] + its connection keeper) against a
//!   second publisher that attaches, sends and leaves: its samples are
//!   dropped as foreign and the reading thread never allocates; a plain
//!   subscriber on the same service does allocate (so the counter can see
//!   what the keeper prevents).
//! * Processes: a rogue `omm/<robot>/state` publisher next to `omm-plant`
//!   (foreign samples counted, the controller Holds while they persist and
//!   re-arms after, 0 loop allocations, sane seq counters); a rogue command
//!   publisher next to the controller (refused by the service, the plant
//!   obeys only its controller, a restarted controller is re-armed); seq
//!   that goes backwards and a restarted plant (resets, never gaps);
//!   trajectory senders (Rust and Python) that attach, send and leave five
//!   times in paced and realtime mode (0 loop allocations).
//!
//! Behaviour only, never timing: durations are bounds after which a test
//! gives up. Each test has its own iceoryx2 prefix and robot.

use omm_shared::abi::{
    command_service, qos, state_service, status_service, Command, ControllerStatus, PlantState,
    HOLD_FOREIGN, MODE_RUN, REFERENCE_TRAJECTORY, STATUS_SIMULATED,
};
use omm_shared::alloc_count::{self, CountingAlloc};
use omm_shared::ipc::{self, Channel, IpcError, Receiver};
use omm_shared::trust::PeerGate;
use omm_tests::{poll_until, read_json, temp_dir, Isolation, Spawned};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counts the allocations of armed threads (the in-process test).
#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

const SOON: Duration = Duration::from_secs(30);
const MS: u64 = 1_000_000;

/// The allocation counter is process-wide: one counting test at a time.
static COUNTING: Mutex<()> = Mutex::new(());

/// A plausible state (the paper's initial pose at rest).
fn state(seq: u64) -> PlantState {
    let mut s = PlantState::zeroed();
    s.seq = seq;
    s.sim_time_ns = seq * MS;
    s.stamp_ns = ipc::monotonic_ns();
    s.q = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0];
    s.status = STATUS_SIMULATED;
    s
}

/// A forged state: far-ahead seq, a pose far from the plant's.
fn forged(k: u64) -> PlantState {
    let mut s = state(1_000_000_000 + k);
    s.q = [40.0, -40.0, 3.0, -3.0, 3.0, -3.0];
    s
}

/// A thread that opens its own node and a second publisher on
/// `omm/<robot>/state`, sends `n` forged states one per ms, and leaves.
fn rogue_state_publisher(iso: &Isolation, n: u64) -> std::thread::JoinHandle<u64> {
    let cfg = iso.iox_config();
    let robot = iso.robot.clone();
    std::thread::spawn(move || {
        let node = ipc::create_node("omm-test-rogue", &cfg).unwrap();
        let ch = Channel::<PlantState>::open(&node, &state_service(&robot), qos::MAX_PUBLISHERS)
            .unwrap();
        let tx = ch
            .sender()
            .expect("the state service admits a second publisher");
        let mut sent = 0;
        for k in 1..=n {
            if tx.send(&forged(k)).is_ok() {
                sent += 1;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        sent
    })
}

#[test]
fn a_second_state_publisher_is_dropped_and_the_kept_subscriber_never_allocates() {
    let _one = COUNTING.lock().unwrap_or_else(|e| e.into_inner());
    assert!(alloc_count::counting_active());
    ipc::init_logging();
    let iso = Isolation::new("kept");
    let cfg = iso.iox_config();
    let node = ipc::create_node("omm-test-plant", &cfg).unwrap();
    let ch = Channel::<PlantState>::open(&node, &state_service(&iso.robot), qos::MAX_PUBLISHERS)
        .unwrap();
    let plant = ch.sender().unwrap();
    let ts_node = ipc::create_threadsafe_node("omm-test-ctl", &cfg).unwrap();
    let (mut kept, keeper) = ch.kept_receiver(&ts_node).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let keeper = std::thread::spawn(move || {
        keeper.run(Duration::from_micros(500), || flag.load(Ordering::Acquire))
    });
    let plain = ch.receiver().unwrap();
    let mut g_kept = PeerGate::new(3 * MS);
    let mut g_plain = PeerGate::new(3 * MS);
    let good = |s: &PlantState| s.is_finite() && s.q[0].abs() < 20.0;
    // Warm-up: both arm on the plant.
    for k in 1..=50 {
        plant.send(&state(k)).unwrap();
        let now = ipc::monotonic_ns();
        assert!(kept.newest_gated(&mut g_kept, now, good).is_some());
        assert!(plain.newest_gated(&mut g_plain, now, good).is_some());
    }
    assert!(g_kept.is_armed() && g_plain.is_armed());

    // Phase 1: the kept subscriber, armed, while a rogue attaches, sends, leaves.
    let mut seq = 50;
    let mut run_phase = |read: &mut dyn FnMut(u64) -> Option<PlantState>| {
        let rogue = rogue_state_publisher(&iso, 200);
        alloc_count::reset();
        alloc_count::arm();
        let t0 = Instant::now();
        let mut got = 0u64;
        let mut max_seq = 0;
        while t0.elapsed() < Duration::from_millis(600) {
            seq += 1;
            let _ = plant.send(&state(seq));
            if let Some(s) = read(seq) {
                got += 1;
                max_seq = max_seq.max(s.seq);
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        alloc_count::disarm();
        let stats = alloc_count::stats();
        let sent = rogue.join().unwrap();
        (stats, got, max_seq, sent)
    };
    let (kept_stats, got, max_seq, sent) =
        run_phase(&mut |_| kept.newest_gated(&mut g_kept, ipc::monotonic_ns(), good));
    println!(
        "kept subscriber: {} allocations ({} B) while a second publisher attached, sent {sent} and left; \
         {got} plant samples read, {} foreign dropped, {} reads deferred to the keeper",
        kept_stats.count,
        kept_stats.bytes,
        g_kept.foreign(),
        kept.deferred()
    );
    assert_eq!(sent, 200);
    assert!(
        max_seq < 1_000_000_000,
        "a forged state was used: seq {max_seq}"
    );
    assert!(got > 100, "the plant's states kept coming: {got}");
    assert!(
        g_kept.foreign() > 0,
        "the rogue's samples were seen and dropped"
    );
    assert_eq!(g_kept.rearms(), 0);
    assert_eq!(
        (kept_stats.count, kept_stats.bytes),
        (0, 0),
        "the reading thread allocated"
    );

    // Phase 2, for comparison: a plain subscriber sets the connection up
    // itself inside receive(), and the counter sees it.
    let (plain_stats, got, max_seq, _) =
        run_phase(&mut |_| plain.newest_gated(&mut g_plain, ipc::monotonic_ns(), good));
    println!(
        "plain subscriber: {} allocations ({} B) for the same attach and leave; {} foreign dropped",
        plain_stats.count,
        plain_stats.bytes,
        g_plain.foreign()
    );
    assert!(max_seq < 1_000_000_000 && got > 100);
    assert!(
        plain_stats.count > 0,
        "a plain subscriber's receive() sets connections up (iceoryx2 0.9.3); \
         if this no longer allocates, the keeper may be unnecessary"
    );
    stop.store(true, Ordering::Release);
    assert!(
        keeper.join().unwrap() >= 2,
        "the keeper saw the rogue come and go"
    );
}

/// `omm-controller` with `extra` flags, no real-time priority or pinning.
fn controller(iso: &Isolation, out: &Path, mode: &str, extra: &[&str], log: &str) -> Spawned {
    let mut c = iso.command("omm-controller");
    c.args(["--robot", &iso.robot, "--mode", mode])
        .args(["--priority", "0", "--cpu", "none", "--out"])
        .arg(out)
        .args(extra);
    Spawned::start("omm-controller", c, out.join(log))
}

/// The test's status reader.
struct StatusReader {
    rx: Receiver<ControllerStatus>,
    _ch: Channel<ControllerStatus>,
    _node: iceoryx2::prelude::Node<ipc::Ipc>,
}

impl StatusReader {
    fn new(iso: &Isolation) -> Self {
        ipc::init_logging();
        let node = ipc::create_node("omm-test-status", &iso.iox_config()).unwrap();
        let ch = Channel::<ControllerStatus>::open(
            &node,
            &status_service(&iso.robot),
            qos::MAX_PUBLISHERS,
        )
        .unwrap();
        Self {
            rx: ch.receiver().unwrap(),
            _ch: ch,
            _node: node,
        }
    }

    fn until(&self, what: &str, f: impl Fn(&ControllerStatus) -> bool) -> ControllerStatus {
        poll_until(SOON, || self.rx.newest().filter(|s| f(s)))
            .unwrap_or_else(|| panic!("no status with {what} within {SOON:?}"))
    }
}

fn u(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("{k} is not a number in {v}"))
}

fn assert_no_loop_allocations(summary: &serde_json::Value, who: &str) {
    let a = &summary["loop_allocations"];
    assert_eq!(a["counting_active"], true, "{who}: {a}");
    assert_eq!(a["count"], 0, "{who}: allocations in the loop: {a}");
}

#[test]
fn a_rogue_state_publisher_is_foreign_makes_the_controller_hold_and_never_allocate() {
    let iso = Isolation::new("rogue-state");
    let out = temp_dir("trust-rogue-state");
    let mut plant = iso.plant("realtime", &out, &["--priority", "0"], "plant.log");
    let mut ctl = controller(
        &iso,
        &out,
        "realtime",
        &["--duration", "12", "--controller", "ctc"],
        "controller.log",
    );
    let st = StatusReader::new(&iso);
    // Armed, and past the allocation counter's warm-up.
    st.until("Run after 3000 cycles", |s| {
        s.mode == MODE_RUN && s.cycles > 3000
    });
    // 1.5 s of forged states at 1 kHz beside the plant.
    let rogue = rogue_state_publisher(&iso, 1500);
    let held = st.until("a Hold for foreign samples", |s| {
        s.hold_reason & HOLD_FOREIGN != 0
    });
    assert!(held.foreign_samples > 0, "{held:?}");
    assert_eq!(rogue.join().unwrap(), 1500);
    // The rogue has left: re-armed on the plant.
    let back = st.until("Run after the rogue left", |s| {
        s.mode == MODE_RUN && s.hold_reason == 0
    });
    assert!(back.foreign_samples >= held.foreign_samples);
    let cs = ctl.wait(Duration::from_secs(60));
    assert!(cs.success(), "{cs:?}\n{}", ctl.output());
    plant.signal(libc::SIGTERM);
    plant.wait(SOON);
    let s = read_json(&out.join("controller/summary.json"));
    println!(
        "controller: foreign_samples {}, faults {}, seq_gaps {}, seq_resets {}, state_connections {}, loop_allocations {}",
        s["foreign_samples"],
        s["faults"],
        s["seq_gaps"],
        s["seq_resets"],
        s["state_connections"],
        s["loop_allocations"]
    );
    assert_no_loop_allocations(&s, "controller");
    // Most of the 1500 forged samples reached the subscriber and were dropped.
    assert!(u(&s, "foreign_samples") >= 500, "{s}");
    assert_eq!(u(&s, "state_publisher_rearms"), 0, "{s}");
    assert_eq!(
        u(&s, "seq_resets"),
        0,
        "the forged seqs were never used: {s}"
    );
    // Gaps are the plant's own newest-wins skips: with no reset, received +
    // skipped states span exactly the plant's seqs, so they cannot exceed
    // what it published (a forged seq of 10^9, or a wrap, would).
    let p = read_json(&out.join("plant/summary.json"));
    assert!(
        u(&s, "seq_gaps") + u(&s, "states_received") <= u(&p, "states_published"),
        "seq_gaps {} + states_received {} > states published {}",
        s["seq_gaps"],
        s["states_received"],
        p["states_published"]
    );
    assert!(
        u(&s, "faults") >= 1,
        "the Hold for foreign samples is a fault: {s}"
    );
    // The forged pose (x = 40 m) never became the arm's error.
    let e = s["tracking"]["max_after_settle"][0].as_f64().unwrap();
    assert!(e.abs() < 1.0, "x error {e}");
    // The plant outlives the controller: iceoryx2 0.9.3 allocates once
    // (288 B) in the survivor as it drops the connection (docs/timing.md).
    let pa = &p["loop_allocations"];
    assert!(u(pa, "count") <= 1, "plant: {pa}");
}

#[test]
fn a_rogue_command_publisher_is_refused_and_a_restarted_controller_is_rearmed() {
    let iso = Isolation::new("rogue-cmd");
    let out = temp_dir("trust-rogue-cmd");
    let mut plant = iso.plant("realtime", &out, &["--priority", "0"], "plant.log");
    let ctl_out = out.join("c1");
    std::fs::create_dir_all(&ctl_out).unwrap();
    let mut ctl = controller(
        &iso,
        &ctl_out,
        "realtime",
        &["--duration", "4"],
        "controller.log",
    );
    let st = StatusReader::new(&iso);
    st.until("Run", |s| s.mode == MODE_RUN);
    // A rogue next to the controller: the service admits one publisher.
    ipc::init_logging();
    let node = ipc::create_node("omm-test-rogue-cmd", &iso.iox_config()).unwrap();
    let ch = Channel::<Command>::open(
        &node,
        &command_service(&iso.robot),
        qos::COMMAND_MAX_PUBLISHERS,
    )
    .unwrap();
    let err = ch.sender().unwrap_err();
    assert!(matches!(err, IpcError::PublisherLimit { .. }), "{err}");
    // ... and a service with room for two is refused by every omm process.
    let err = Channel::<Command>::open(&node, &command_service(&iso.robot), 2).unwrap_err();
    assert!(matches!(err, IpcError::Incompatible { .. }), "{err}");
    drop(ch);
    let cs = ctl.wait(Duration::from_secs(60));
    assert!(cs.success(), "{cs:?}\n{}", ctl.output());
    // A restarted controller (a new publisher) is re-armed by the plant.
    let ctl2_out = out.join("c2");
    std::fs::create_dir_all(&ctl2_out).unwrap();
    let mut ctl2 = controller(
        &iso,
        &ctl2_out,
        "realtime",
        &["--duration", "3"],
        "controller.log",
    );
    let cs = ctl2.wait(Duration::from_secs(60));
    assert!(cs.success(), "{cs:?}\n{}", ctl2.output());
    plant.signal(libc::SIGTERM);
    assert!(plant.wait(SOON).success(), "{}", plant.output());
    let p = read_json(&out.join("plant/summary.json"));
    println!(
        "plant: foreign_commands {}, command_publisher_changes {}, commands_received {}",
        p["foreign_commands"], p["command_publisher_changes"], p["commands_received"]
    );
    assert_eq!(u(&p, "foreign_commands"), 0, "{p}");
    assert_eq!(u(&p, "command_publisher_changes"), 1, "{p}");
    let s2 = read_json(&ctl2_out.join("controller/summary.json"));
    assert!(
        s2["run_cycles"].as_u64().unwrap() > 0,
        "controller 2 ran: {s2}"
    );
}

/// The test as the plant, in lockstep: its own state publisher (replaceable,
/// as a restarted plant's) and the command subscriber.
struct LockstepPlant {
    node: iceoryx2::prelude::Node<ipc::Ipc>,
    robot: String,
    st: Option<(ipc::Sender<PlantState>, Channel<PlantState>)>,
    cmd: Receiver<Command>,
    _cmd_ch: Channel<Command>,
}

impl LockstepPlant {
    fn new(iso: &Isolation) -> Self {
        ipc::init_logging();
        let node = ipc::create_node("omm-test-plant", &iso.iox_config()).unwrap();
        let cmd_ch = Channel::<Command>::open(
            &node,
            &command_service(&iso.robot),
            qos::COMMAND_MAX_PUBLISHERS,
        )
        .unwrap();
        let mut p = Self {
            cmd: cmd_ch.receiver().unwrap(),
            _cmd_ch: cmd_ch,
            st: None,
            robot: iso.robot.clone(),
            node,
        };
        p.restart();
        p
    }

    /// Drops the state publisher (if any) and creates a new one.
    fn restart(&mut self) {
        self.st = None;
        let ch = Channel::<PlantState>::open(
            &self.node,
            &state_service(&self.robot),
            qos::MAX_PUBLISHERS,
        )
        .unwrap();
        self.st = Some((ch.sender().unwrap(), ch));
    }

    /// Publishes a state with `seq` (re-sent every 100 ms until answered)
    /// and returns the command that answers it.
    fn step(&self, seq: u64) -> Command {
        let tx = &self.st.as_ref().unwrap().0;
        let t0 = Instant::now();
        loop {
            tx.send(&state(seq)).unwrap();
            let t1 = Instant::now();
            while t1.elapsed() < Duration::from_millis(100) {
                if let Some(c) = self.cmd.newest() {
                    if c.state_seq == seq {
                        return c;
                    }
                }
                self.cmd.wait(Duration::from_millis(5));
            }
            assert!(t0.elapsed() < SOON, "no answer to state {seq}");
        }
    }
}

#[test]
fn seq_going_backwards_and_a_restarted_plant_are_resets_never_gaps() {
    let iso = Isolation::new("seq");
    let out = temp_dir("trust-seq");
    let mut plant = LockstepPlant::new(&iso);
    let mut ctl = controller(&iso, &out, "lockstep", &[], "controller.log");
    for k in 1..=1500 {
        plant.step(k);
    }
    // The same publisher goes back to seq 1 (a plant that reset its counter).
    for k in 1..=300 {
        plant.step(k);
    }
    // A restarted plant (a new publisher) whose seq starts far ahead: a
    // reset, not 10^12 gaps. A real restart takes far longer than the
    // keeper's 0.5 ms poll; wait as long here.
    plant.restart();
    std::thread::sleep(Duration::from_millis(50));
    let base = 1_000_000_000_000u64;
    let mut last = Command::zeroed();
    for k in 0..300 {
        last = plant.step(base + k);
    }
    assert_eq!(last.mode, MODE_RUN, "re-armed on the restarted plant");
    ctl.signal(libc::SIGTERM);
    assert!(ctl.wait(SOON).success(), "{}", ctl.output());
    let s = read_json(&out.join("controller/summary.json"));
    println!(
        "controller: seq_gaps {}, seq_resets {}, state_publisher_rearms {}, foreign_samples {}, loop_allocations {}",
        s["seq_gaps"], s["seq_resets"], s["state_publisher_rearms"], s["foreign_samples"], s["loop_allocations"]
    );
    assert_eq!(u(&s, "seq_gaps"), 0, "lockstep skips nothing: {s}");
    assert_eq!(u(&s, "seq_resets"), 2, "{s}");
    assert_eq!(u(&s, "state_publisher_rearms"), 1, "{s}");
    assert_eq!(u(&s, "foreign_samples"), 0, "{s}");
    assert_no_loop_allocations(&s, "controller");
}

/// A short motion around the paper's initial pose whose first point is
/// 1 s after the splice (no jump check), so it is accepted mid-motion too.
fn write_motion(path: &Path) {
    std::fs::write(
        path,
        "[[point]]\nt = 1.0\nq = [2.1, 2.0, 0.5, 1.1, 1.0, 1.0]\n\n\
         [[point]]\nt = 2.0\nq = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0]\n",
    )
    .unwrap();
}

/// Plant and `omm-controller --reference trajectory` in `mode` (realtime
/// or paced); `send` is called five times (each one a sender that attaches,
/// sends and leaves); returns the controller's summary.
fn attach_and_leave_five_times(
    tag: &str,
    mode: &str,
    mut send: impl FnMut(&Isolation, &Path) -> std::process::Output,
) -> serde_json::Value {
    let iso = Isolation::new(tag);
    let out = temp_dir(&format!("trust-{tag}"));
    let plant_mode = mode;
    let mut plant = iso.plant(plant_mode, &out, &["--priority", "0"], "plant.log");
    let mut ctl = controller(
        &iso,
        &out,
        mode,
        &["--reference", "trajectory", "--controller", "ctc"],
        "controller.log",
    );
    let st = StatusReader::new(&iso);
    st.until("Run past the warm-up", |s| {
        s.mode == MODE_RUN && s.reference == REFERENCE_TRAJECTORY && s.cycles > 2000
    });
    for k in 1..=5u64 {
        let o = send(&iso, &out);
        assert!(
            o.status.success(),
            "send {k}: {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        st.until("the message accepted", |s| s.traj_accepted >= k);
    }
    ctl.signal(libc::SIGTERM);
    assert!(ctl.wait(SOON).success(), "{}", ctl.output());
    plant.signal(libc::SIGTERM);
    plant.wait(SOON);
    let s = read_json(&out.join("controller/summary.json"));
    println!(
        "{tag}: accepted {}, refused {}, trajectory_receiver {}, loop_allocations {}",
        s["reference"]["accepted"],
        s["reference"]["refused"],
        s["trajectory_receiver"],
        s["loop_allocations"]
    );
    assert_no_loop_allocations(&s, "controller");
    assert!(u(&s["reference"], "accepted") >= 5, "{}", s["reference"]);
    assert_eq!(u(&s["trajectory_receiver"], "foreign"), 0);
    s
}

fn rust_send(iso: &Isolation, out: &Path) -> std::process::Output {
    let file = out.join("motion.toml");
    write_motion(&file);
    let mut c = iso.command("omm");
    c.args(["trajectory", "send"])
        .arg(&file)
        .args(["--robot", &iso.robot, "--start-in", "0.2"]);
    c.output().expect("omm trajectory send")
}

#[test]
fn rust_trajectory_senders_attach_and_leave_five_times_paced_without_loop_allocations() {
    attach_and_leave_five_times("traj-rs-paced", "paced", rust_send);
}

#[test]
fn rust_trajectory_senders_attach_and_leave_five_times_realtime_without_loop_allocations() {
    attach_and_leave_five_times("traj-rs-rt", "realtime", rust_send);
}

fn python_send(py: &Path) -> impl FnMut(&Isolation, &Path) -> std::process::Output + '_ {
    move |iso, _out| {
        let script = omm_tests::repo_root()
            .join("examples")
            .join("trajectory")
            .join("circle.py");
        std::process::Command::new(py)
            .arg(&script)
            .args(["--robot", &iso.robot, "--start-in", "0.2", "--points", "20"])
            .env(ipc::PREFIX_ENV, &iso.prefix)
            .output()
            .expect("python circle.py")
    }
}

#[test]
fn python_trajectory_senders_attach_and_leave_five_times_paced_and_realtime_without_loop_allocations(
) {
    let py = omm_tests::python(); // before any timed process starts
    attach_and_leave_five_times("traj-py-paced", "paced", python_send(&py));
    attach_and_leave_five_times("traj-py-rt", "realtime", python_send(&py));
}

//! End-to-end tests: the real `omm-plant`, `omm-controller` and `omm`
//! binaries as separate processes over iceoryx2 (issue 4).
//!
//! Every test has its own iceoryx2 prefix (`OMM_IOX_PREFIX`) and robot name,
//! so the tests run in parallel. They check behaviour only, never timing:
//! the time limits below are generous bounds after which a test gives up,
//! not measurements.

use omm_shared::abi::{
    command_service, qos, state_service, Command, PlantState, MODE_HOLD, MODE_RUN,
    STATUS_SAFE_STATE,
};
use omm_shared::ipc::{self, Channel};
use omm_tests::{poll_until, read_json, temp_dir, Isolation, Spawned};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

/// Upper bound for anything that should happen "within a few cycles".
const SOON: Duration = Duration::from_secs(10);

fn plant(iso: &Isolation, mode: &str, out: &Path, extra: &[&str]) -> Spawned {
    iso.plant(mode, out, extra, &format!("plant-{}.log", unique()))
}

fn controller(iso: &Isolation, mode: &str, kind: &str, out: &Path, extra: &[&str]) -> Spawned {
    let mut c = iso.command("omm-controller");
    c.args([
        "--robot",
        &iso.robot,
        "--mode",
        mode,
        "--controller",
        kind,
        "--out",
    ])
    .arg(out)
    .args(extra);
    Spawned::start(
        "omm-controller",
        c,
        out.join(format!("controller-{}.log", unique())),
    )
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn u64_of(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("'{key}' missing or not an integer in {v}"))
}

/// Runs plant + controller in lockstep for `duration` simulated seconds;
/// returns (controller summary, plant summary).
fn lockstep_pair(kind: &str, duration: f64) -> (Value, Value) {
    let iso = Isolation::new(kind);
    let out = temp_dir(&format!("lockstep-{kind}"));
    // No real-time priority: two lockstep pairs run at once on two cores.
    let mut p = plant(&iso, "lockstep", &out, &["--priority", "0"]);
    let d = format!("{duration}");
    let mut c = controller(
        &iso,
        "lockstep",
        kind,
        &out,
        &["--duration", &d, "--priority", "0", "--cpu", "none"],
    );
    let cs = c.wait(Duration::from_secs(300));
    assert!(
        cs.success(),
        "controller {kind}: {cs:?}\n{}\nplant:\n{}",
        c.output(),
        p.output()
    );
    // The plant runs until signalled (as under `omm run`).
    p.signal(libc::SIGTERM);
    let ps = p.wait(SOON);
    assert!(ps.success(), "plant: {ps:?}\n{}", p.output());
    (
        read_json(&out.join("controller").join("summary.json")),
        read_json(&out.join("plant").join("summary.json")),
    )
}

#[test]
fn lockstep_processes_ahc_beats_ctc_and_every_state_gets_its_command() {
    let duration = 20.0;
    let ctc = std::thread::spawn(move || lockstep_pair("ctc", duration));
    let (ahc_c, ahc_p) = lockstep_pair("ahc", duration);
    let (ctc_c, ctc_p) = ctc.join().expect("ctc run");

    for (kind, c, p) in [("ahc", &ahc_c, &ahc_p), ("ctc", &ctc_c, &ctc_p)] {
        // ≥ 20 simulated seconds were controlled.
        let cycles = u64_of(c, "cycles");
        assert!(cycles >= 20_000, "{kind}: only {cycles} controller cycles");
        // Seq linking: every command's state_seq is a published state, and in
        // lockstep every state the plant published got its command.
        assert_eq!(u64_of(p, "unmatched_commands"), 0, "{kind}: {p}");
        assert_eq!(u64_of(p, "lockstep_timeouts"), 0, "{kind}: {p}");
        assert_eq!(
            u64_of(p, "states_answered"),
            u64_of(p, "cycles"),
            "{kind}: {p}"
        );
        // Every command received answered its state, except possibly the
        // controller's final Hold, which names the last state it saw (already
        // answered) and reaches the plant while it waits for the next one.
        let extra = u64_of(p, "discarded_commands");
        assert!(extra <= 1, "{kind}: {p}");
        assert_eq!(
            u64_of(p, "commands_received"),
            u64_of(p, "cycles") + extra,
            "{kind}: {p}"
        );
        assert!(u64_of(p, "cycles") >= 20_000, "{kind}: {p}");
        assert_eq!(p["mode"], "lockstep");
        assert_eq!(
            c["tracking"]["settle_s"].as_f64(),
            Some(10.0),
            "{kind}: the statistics start at 10 s"
        );
    }
    let ahc = f64s(&ahc_c["tracking"]["rms_after_settle"]);
    let ctc = f64s(&ctc_c["tracking"]["rms_after_settle"]);
    for j in 3..6 {
        assert!(
            ahc[j].is_finite() && ahc[j] > 0.0,
            "θ{}: AHC rms {}",
            j - 2,
            ahc[j]
        );
        assert!(
            5.0 * ahc[j] <= ctc[j],
            "θ{}: AHC rms {:.4} is not 5× below CTC's {:.4}",
            j - 2,
            ahc[j],
            ctc[j]
        );
    }
}

#[test]
fn killing_the_plant_makes_the_controller_hold_and_a_restarted_plant_resumes_run() {
    let iso = Isolation::new("kp");
    let out = temp_dir("kill-plant");
    ipc::init_logging();
    let node = ipc::create_node("omm-e2e-observer", &iso.iox_config()).unwrap();
    let commands = Channel::<Command>::open(
        &node,
        &command_service(&iso.robot),
        qos::COMMAND_MAX_PUBLISHERS,
    )
    .unwrap()
    .receiver()
    .unwrap();
    let newest_mode = |want: u32| {
        poll_until(SOON, || {
            commands.newest().filter(|c| c.mode == want).map(|c| c.seq)
        })
    };

    let mut p1 = plant(&iso, "realtime", &out, &[]);
    let mut c = controller(&iso, "realtime", "ahc", &out, &[]);
    assert!(
        newest_mode(MODE_RUN).is_some(),
        "controller never ran:\n{}\nplant:\n{}",
        c.output(),
        p1.output()
    );

    p1.kill9();
    let hold = newest_mode(MODE_HOLD);
    assert!(
        hold.is_some(),
        "no Hold after the plant was killed:\n{}",
        c.output()
    );
    assert!(c.try_status().is_none(), "the controller must not exit");

    let mut p2 = plant(&iso, "realtime", &out, &[]);
    let run = newest_mode(MODE_RUN);
    assert!(
        run.is_some(),
        "no Run after the plant restarted:\ncontroller:\n{}\nplant:\n{}",
        c.output(),
        p2.output()
    );
    assert!(run > hold);

    c.signal(libc::SIGTERM);
    let cs = c.wait(SOON);
    assert!(cs.success(), "controller: {cs:?}\n{}", c.output());
    p2.signal(libc::SIGTERM);
    let ps = p2.wait(SOON);
    assert!(ps.success(), "plant: {ps:?}\n{}", p2.output());
    let ctl = read_json(&out.join("controller").join("summary.json"));
    assert!(u64_of(&ctl, "hold_cycles") > 0, "{ctl}");
}

#[test]
fn killing_the_controller_puts_the_plant_in_safe_state_until_a_new_controller_starts_and_a_second_plant_is_refused(
) {
    let iso = Isolation::new("kc");
    let out = temp_dir("kill-controller");
    ipc::init_logging();
    let node = ipc::create_node("omm-e2e-observer", &iso.iox_config()).unwrap();
    let states =
        Channel::<PlantState>::open(&node, &state_service(&iso.robot), qos::MAX_PUBLISHERS)
            .unwrap()
            .receiver()
            .unwrap();
    // The newest state whose safe-state bit equals `safe`.
    let newest_safe = |safe: bool| {
        poll_until(SOON, || {
            states
                .newest()
                .filter(|s| (s.status & STATUS_SAFE_STATE != 0) == safe)
        })
    };

    let mut p = plant(&iso, "realtime", &out, &[]);
    let first = newest_safe(true).expect("the plant publishes, in safe state without a controller");
    assert_eq!(first.applied_command_seq, 0);
    // One plant per robot.
    let mut dup = plant(&iso, "realtime", &out, &[]);
    let ds = dup.wait(SOON);
    assert!(
        !ds.success() && dup.output().contains("another plant"),
        "a second plant for the robot must be refused: {ds:?}\n{}",
        dup.output()
    );
    let mut c1 = controller(&iso, "realtime", "ahc", &out, &[]);
    let running = newest_safe(false);
    assert!(
        running.is_some_and(|s| s.applied_command_seq > 0),
        "the plant never left safe state:\n{}\ncontroller:\n{}",
        p.output(),
        c1.output()
    );

    c1.kill9();
    let safe = newest_safe(true);
    assert!(
        safe.is_some_and(|s| s.applied_command_seq == 0),
        "no safe state after the controller was killed:\n{}",
        p.output()
    );

    // No manual clean-up: the dead controller's publisher slot is reclaimed.
    let mut c2 = controller(&iso, "realtime", "ahc", &out, &[]);
    let resumed = newest_safe(false);
    assert!(
        resumed.is_some(),
        "the plant did not leave safe state with a new controller:\n{}\ncontroller:\n{}",
        p.output(),
        c2.output()
    );
    assert!(c2.try_status().is_none(), "{}", c2.output());

    c2.signal(libc::SIGTERM);
    assert!(c2.wait(SOON).success(), "{}", c2.output());
    p.signal(libc::SIGTERM);
    assert!(p.wait(SOON).success(), "{}", p.output());
    let ps = read_json(&out.join("plant").join("summary.json"));
    assert!(u64_of(&ps, "stale_commands") > 0, "{ps}");
    assert!(u64_of(&ps, "safe_state_cycles") > 0, "{ps}");
    assert_eq!(ps["mode"], "realtime");
}

#[test]
fn omm_run_lockstep_smoke_writes_the_merged_summary() {
    let iso = Isolation::new("run");
    let out = temp_dir("omm-run");
    // 12 s: past the paper scenario's settle time (10 s), so the tracking
    // statistics have samples; lockstep runs it in well under a second.
    let mut cmd = iso.command("omm");
    cmd.args([
        "run",
        "--mode",
        "lockstep",
        "--duration",
        "12",
        "--robot",
        &iso.robot,
        "--out",
    ])
    .arg(&out);
    let mut run = Spawned::start("omm run", cmd, out.join("omm-run.log"));
    let status = run.wait(Duration::from_secs(120));
    assert!(status.success(), "omm run: {status:?}\n{}", run.output());
    let s = read_json(&out.join("summary.json"));
    // 12 s at 1 kHz: states 1..=12001, each answered once; no deadlines in
    // lockstep, so no overruns; nothing skipped, nothing faulted.
    assert_eq!(u64_of(&s, "cycles"), 12_001, "{s}");
    assert_eq!(u64_of(&s, "overruns"), 0, "{s}");
    assert_eq!(u64_of(&s, "seq_gaps"), 0, "{s}");
    assert_eq!(u64_of(&s, "faults"), 0, "{s}");
    // Hold only while arming at start-up: `rearm_good_states` good states
    // are needed and the last of them is answered with Run, so the first
    // N − 1 are held (the final shutdown Hold is not a loop cycle).
    let rearm = u64::from(omm_controller::config::ControllerConfig::default().rearm_good_states);
    assert_eq!(u64_of(&s, "hold_cycles"), rearm - 1, "{s}");
    assert_eq!(u64_of(&s["plant"], "states_answered"), 12_001, "{s}");
    // Tracking over 10..12 s: the default controller (TDE) keeps every arm joint within 0.1 rad RMS
    // (CTC's RMS on this scenario is 0.26 / 0.27 / 0.50 rad, docs/controller.md)
    // and the platform, a kinematic loop on the wheels, within 1 mm.
    let rms = f64s(&s["tracking"]["rms_after_settle"]);
    assert!(u64_of(&s["tracking"], "samples") > 1000, "{s}");
    for (i, bound) in [1e-3, 1e-3, 1e-3, 0.1, 0.1, 0.1].into_iter().enumerate() {
        assert!(
            rms[i].is_finite() && rms[i] < bound,
            "rms_after_settle[{i}] = {} ≥ {bound}: {s}",
            rms[i]
        );
    }
    let t = &s["tracking"];
    assert_eq!(f64s(&t["rms_after_settle"]).len(), 6, "{s}");
    assert_eq!(f64s(&t["max_after_settle"]).len(), 6, "{s}");
    assert!(t["settle_s"].is_number(), "{s}");
    for h in ["wake", "period", "compute", "state_age", "round_trip"] {
        for q in ["p50", "p90", "p99", "p999", "max"] {
            assert!(s["latency_ns"][h][q].is_u64(), "latency_ns.{h}.{q}: {s}");
        }
    }
    assert_eq!(s["mode"], "lockstep");
    // omm run's default controller (docs/controller.md, "Which controller omm ships").
    assert_eq!(s["controller"], "tde");
    assert!(
        s["speed_x_realtime"].as_f64().is_some_and(|v| v > 0.0),
        "{s}"
    );
    assert_eq!(s["plant"]["unmatched_commands"], 0, "{s}");
    assert_eq!(s["plant"]["lockstep_timeouts"], 0, "{s}");
    for f in [
        "th1_error.png",
        "plant/round_trip.hgrm",
        "controller/trajectory.csv",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let text = run.output();
    assert!(text.contains("latency [µs]"), "{text}");
}

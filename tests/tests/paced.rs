//! Paced mode end to end (issue 10): the real `omm-plant` paces the real
//! `omm-controller`; and the loops of both processes make no heap
//! allocation in the free-running modes (realtime and paced).
//!
//! Behaviour only, never timing: the durations are bounds after which a
//! test gives up, or run lengths, not measurements.

use omm_shared::abi::{Command, PlantState, MODE_HOLD, MODE_RUN, STATUS_SAFE_STATE};
use omm_tests::{poll_until, read_json, temp_dir, Isolation, Monitor, Spawned};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// Upper bound for anything that should happen "within a few cycles".
const SOON: Duration = Duration::from_secs(10);

/// The tests of this file run one at a time: each runs two real-time
/// processes on the 2-core machine, and the tracking test must not compete
/// with the others for the CPU.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn spawn(iso: &Isolation, bin: &str, mode: &str, out: &Path, extra: &[&str]) -> Spawned {
    let mut c = iso.command(bin);
    c.args(["--robot", &iso.robot, "--mode", mode, "--out"])
        .arg(out)
        .args(extra);
    let log = out.join(format!("{bin}-{}.log", unique()));
    Spawned::start(bin, c, log)
}

fn unique() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    N.fetch_add(1, Ordering::Relaxed)
}

fn u64_of(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("'{key}' missing or not an integer in {v}"))
}

fn rms_arm(v: &Value) -> [f64; 3] {
    let r = v["tracking"]["rms_after_settle"]
        .as_array()
        .unwrap_or_else(|| panic!("no tracking in {v}"));
    core::array::from_fn(|j| r[3 + j].as_f64().unwrap())
}

/// The newest state for which `pred` holds, within [`SOON`].
fn state_where(m: &Monitor, pred: impl Fn(&PlantState) -> bool) -> Option<PlantState> {
    poll_until(SOON, || m.state.newest().filter(|s| pred(s)))
}

/// The newest command for which `pred` holds, within [`SOON`].
fn command_where(m: &Monitor, pred: impl Fn(&Command) -> bool) -> Option<Command> {
    poll_until(SOON, || m.cmd.newest().filter(|c| pred(c)))
}

#[test]
fn paced_links_each_state_to_the_answer_of_the_previous_one_and_tracks_like_lockstep() {
    let _serial = serial();
    let iso = Isolation::new("pl");
    let out = temp_dir("paced-link");
    // The lockstep reference first (deterministic), then the paced run.
    let ctc = lockstep_ctc(20.0);
    // This VM stalls for milliseconds (hypervisor steal); with the default
    // 3-period timeouts every stall is a Hold, and the Holds, not the mode,
    // would set the tracking error. Timeouts of 50 periods keep the loop
    // running through stalls, so the test compares the modes, not the VM.
    let cfg = out.join("controller.toml");
    std::fs::write(
        &cfg,
        "defaults = true\nstate_timeout_periods = 50\ncommand_validity_periods = 50\n",
    )
    .unwrap();
    let cfg = cfg.display().to_string();
    let obs = Monitor::new(&iso);
    let mut p = spawn(&iso, "omm-plant", "paced", &out, &["--cpu", "1"]);
    let mut c = spawn(
        &iso,
        "omm-controller",
        "paced",
        &out,
        &["--config", &cfg, "--duration", "20", "--cpu", "1"],
    );
    // Watch states and commands while the run lasts (the observer polls far
    // faster than 1 kHz; what it misses is simply not checked).
    let mut cmd_by_seq: HashMap<u64, u64> = HashMap::new();
    let mut links: Vec<(u64, u64)> = Vec::new();
    let t0 = Instant::now();
    while c.try_status().is_none() && t0.elapsed() < Duration::from_secs(120) {
        if let Some(k) = obs.cmd.newest() {
            cmd_by_seq.insert(k.seq, k.state_seq);
        }
        if let Some(s) = obs.state.newest() {
            if s.applied_command_seq > 0 {
                links.push((s.seq, s.applied_command_seq));
            }
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    let cs = c.wait(SOON);
    assert!(cs.success(), "controller: {cs:?}\n{}", c.output());
    p.signal(libc::SIGTERM);
    let ps = p.wait(SOON);
    assert!(ps.success(), "plant: {ps:?}\n{}", p.output());
    let plant = read_json(&out.join("plant").join("summary.json"));
    let ctl = read_json(&out.join("controller").join("summary.json"));

    // Each linked state k+1 carries the command computed from state k — or,
    // after a late answer, an older one that stayed in force; never a
    // command for a later state.
    let (mut on_time, mut older) = (0u64, 0u64);
    for (state_seq, applied) in &links {
        let Some(&answered) = cmd_by_seq.get(applied) else {
            continue;
        };
        assert!(
            answered < *state_seq,
            "state {state_seq} applied a command for state {answered}"
        );
        if answered == state_seq - 1 {
            on_time += 1;
        } else {
            older += 1;
        }
    }
    let late = u64_of(&plant, "late_answers") + u64_of(&plant, "unanswered_periods");
    assert!(on_time >= 1_000, "too few links observed: {on_time}");
    assert!(
        older <= late,
        "{older} states applied an older command, but only {late} answers were late: {plant}"
    );
    assert_eq!(u64_of(&plant, "unmatched_commands"), 0, "{plant}");
    assert_eq!(plant["mode"], "paced");
    assert_eq!(ctl["mode"], "paced");
    // No loop allocation. The controller stops first, so its count covers
    // only cycles with the plant connected: exactly zero. The plant runs on
    // after the controller left, and a peer's departure costs the other side
    // one allocation inside iceoryx2 (docs/timing.md): at most that one.
    // (`realtime_loops_of_both_processes_make_no_heap_allocation` has the
    // opposite order.)
    let ca = &ctl["loop_allocations"];
    assert_eq!(ca["counting_active"], true, "{ctl}");
    assert!(u64_of(ca, "armed_cycles") >= 10_000, "{ctl}");
    assert_eq!(u64_of(ca, "count"), 0, "controller loop allocated: {ctl}");
    let pa = &plant["loop_allocations"];
    assert_eq!(pa["counting_active"], true, "{plant}");
    assert!(
        u64_of(pa, "count") <= 1,
        "plant loop allocated beyond the one-off at the controller's departure: {plant}"
    );

    // Tracking: as good as lockstep, with the lockstep test's tolerance (5×
    // below CTC). The CTC reference ran in lockstep (deterministic).
    let ahc = rms_arm(&ctl);
    for j in 0..3 {
        assert!(
            ahc[j].is_finite() && 5.0 * ahc[j] <= ctc[j],
            "θ{}: paced AHC rms {:.4} is not 5× below lockstep CTC's {:.4}",
            j + 1,
            ahc[j],
            ctc[j]
        );
    }
}

/// Arm RMS of a lockstep CTC run of `duration` simulated seconds.
fn lockstep_ctc(duration: f64) -> [f64; 3] {
    let iso = Isolation::new("plc");
    let out = temp_dir("paced-ctc-ref");
    let mut p = spawn(&iso, "omm-plant", "lockstep", &out, &["--priority", "0"]);
    let d = format!("{duration}");
    let mut c = spawn(
        &iso,
        "omm-controller",
        "lockstep",
        &out,
        &[
            "--controller",
            "ctc",
            "--duration",
            &d,
            "--priority",
            "0",
            "--cpu",
            "none",
        ],
    );
    assert!(c.wait(Duration::from_secs(300)).success(), "{}", c.output());
    p.signal(libc::SIGTERM);
    assert!(p.wait(SOON).success(), "{}", p.output());
    rms_arm(&read_json(&out.join("controller").join("summary.json")))
}

#[test]
fn paced_plant_killed_means_hold_then_rearm_and_duplicates_are_refused() {
    let _serial = serial();
    let iso = Isolation::new("pk");
    let out = temp_dir("paced-kill");
    let obs = Monitor::new(&iso);
    let mut p1 = spawn(&iso, "omm-plant", "paced", &out, &[]);
    assert!(
        state_where(&obs, |s| s.status & STATUS_SAFE_STATE != 0).is_some(),
        "the paced plant publishes, in safe state without a controller:\n{}",
        p1.output()
    );
    let c1 = spawn(&iso, "omm-controller", "paced", &out, &[]);
    let run = command_where(&obs, |k| k.mode == MODE_RUN);
    assert!(run.is_some(), "controller never ran:\n{}", c1.output());
    assert!(
        state_where(&obs, |s| s.status & STATUS_SAFE_STATE == 0
            && s.applied_command_seq > 0)
        .is_some(),
        "the plant never applied a command:\n{}",
        p1.output()
    );

    // A second controller and a second plant are refused, as in the other modes.
    let mut dup_c = spawn(&iso, "omm-controller", "paced", &out, &[]);
    let dcs = dup_c.wait(SOON);
    assert_eq!(dcs.code(), Some(2), "{}", dup_c.output());
    assert!(dup_c.output().contains("another controller"));
    let mut dup_p = spawn(&iso, "omm-plant", "paced", &out, &[]);
    let dps = dup_p.wait(SOON);
    assert!(
        !dps.success() && dup_p.output().contains("another plant"),
        "{dps:?}\n{}",
        dup_p.output()
    );

    // kill -9 of the controller and the safe state after `valid_until`:
    // `paced_kill_of_the_controller_keeps_its_last_command_until_valid_until`.
    let mut c2 = c1;

    // kill -9 of the plant: the controller holds, never exits, and re-arms
    // when a plant comes back.
    p1.kill9();
    let hold = command_where(&obs, |k| k.mode == MODE_HOLD);
    assert!(
        hold.is_some(),
        "no Hold after the plant died:\n{}",
        c2.output()
    );
    assert!(c2.try_status().is_none(), "the controller must not exit");
    let mut p2 = spawn(&iso, "omm-plant", "paced", &out, &[]);
    let rearmed = command_where(&obs, |k| k.mode == MODE_RUN);
    assert!(
        rearmed.is_some_and(|k| k.seq > hold.unwrap().seq),
        "no re-arm after the plant restarted:\n{}\nplant:\n{}",
        c2.output(),
        p2.output()
    );

    c2.signal(libc::SIGTERM);
    assert!(c2.wait(SOON).success(), "{}", c2.output());
    p2.signal(libc::SIGTERM);
    assert!(p2.wait(SOON).success(), "{}", p2.output());
    let ps = read_json(&out.join("plant").join("summary.json"));
    // The first plant was killed, so this is the second one's: it saw the
    // controller's final Hold or the stale command after it left.
    assert!(u64_of(&ps, "safe_state_cycles") > 0, "{ps}");
    let cs = read_json(&out.join("controller").join("summary.json"));
    assert!(u64_of(&cs, "faults") >= 1, "{cs}");
    assert!(u64_of(&cs, "hold_cycles") > 0, "{cs}");
}

#[test]
fn paced_kill_of_the_controller_keeps_its_last_command_until_valid_until() {
    let _serial = serial();
    let iso = Isolation::new("pv");
    let out = temp_dir("paced-valid");
    let obs = Monitor::new(&iso);
    let mut p = spawn(&iso, "omm-plant", "paced", &out, &[]);
    let mut c = spawn(&iso, "omm-controller", "paced", &out, &[]);
    assert!(
        state_where(&obs, |s| s.status & STATUS_SAFE_STATE == 0
            && s.applied_command_seq > 0)
        .is_some(),
        "never ran:\n{}",
        c.output()
    );
    // Stop the controller dead (no final Hold) and watch the next states.
    c.kill9();
    let mut seen: Vec<PlantState> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        if let Some(s) = obs.state.newest() {
            seen.push(s);
            if s.status & STATUS_SAFE_STATE != 0 {
                break;
            }
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    let last = seen.last().copied().expect("states after the kill");
    assert!(
        last.status & STATUS_SAFE_STATE != 0 && last.applied_command_seq == 0,
        "no safe state after the last command expired: {last:?}"
    );
    // Before that, states kept applying one and the same last command (the
    // one in force at the kill), with no safe-state bit.
    let kept: Vec<&PlantState> = seen
        .iter()
        .filter(|s| s.status & STATUS_SAFE_STATE == 0)
        .collect();
    if let Some(first) = kept.first() {
        assert!(kept
            .iter()
            .all(|s| s.applied_command_seq >= first.applied_command_seq));
    }
    p.signal(libc::SIGTERM);
    assert!(p.wait(SOON).success(), "{}", p.output());
    let ps = read_json(&out.join("plant").join("summary.json"));
    assert!(u64_of(&ps, "stale_commands") > 0, "{ps}");
    assert!(u64_of(&ps, "late_answers") > 0, "{ps}");
}

#[test]
fn realtime_loops_of_both_processes_make_no_heap_allocation() {
    let _serial = serial();
    let iso = Isolation::new("ra");
    let out = temp_dir("realtime-alloc");
    // The controller outlives the plant: the plant's count covers only
    // cycles with its peer connected. (A peer's departure costs the other
    // side one allocation inside iceoryx2; docs/timing.md.)
    let mut c = spawn(
        &iso,
        "omm-controller",
        "realtime",
        &out,
        &["--duration", "8"],
    );
    std::thread::sleep(Duration::from_millis(300));
    let mut p = spawn(&iso, "omm-plant", "realtime", &out, &["--duration", "5"]);
    assert!(p.wait(Duration::from_secs(60)).success(), "{}", p.output());
    assert!(c.wait(Duration::from_secs(60)).success(), "{}", c.output());
    let plant = read_json(&out.join("plant").join("summary.json"));
    let ctl = read_json(&out.join("controller").join("summary.json"));
    let pa = &plant["loop_allocations"];
    assert_eq!(pa["counting_active"], true, "{plant}");
    assert!(u64_of(pa, "armed_cycles") >= 3_000, "{plant}");
    assert_eq!(u64_of(pa, "count"), 0, "plant loop allocated: {plant}");
    let ca = &ctl["loop_allocations"];
    assert_eq!(ca["counting_active"], true, "{ctl}");
    assert!(u64_of(ca, "armed_cycles") >= 5_000, "{ctl}");
    assert!(
        u64_of(ca, "count") <= 1,
        "controller loop allocated beyond the one-off at the plant's departure: {ctl}"
    );
    assert!(u64_of(&ctl, "law_updates") >= 3_000, "{ctl}");
}

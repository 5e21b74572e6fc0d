//! The flight recorder (issue 13, `docs/recording.md`): the real
//! `omm-plant` and `omm-controller` record every cycle; a `kill -9` loses
//! no cycle that `omm record recover` cannot restore; `omm replay`
//! reproduces every command bit for bit (and notices a changed gain); the
//! memory of a 10 h run is that of a short one; the record reads back with
//! the Python `mcap` packages; bad files get a clear error.
//!
//! Behaviour only, never timing: durations are bounds after which a test
//! gives up, or lengths of runs.

use omm_controller::recorder::summarize;
use omm_shared::abi::{Command, HOLD_STALE, MODE_HOLD};
use omm_shared::record::file::{read_record, RecordWriter, RunInfo};
use omm_shared::record::{ControllerCycle, PlainRecord, CYCLE_REARMED, CYCLE_SHUTDOWN};
use omm_tests::{python, read_json, temp_dir, Isolation, Monitor, Spawned, SOON};
use std::path::Path;
use std::process::{Command as Process, Output};
use std::time::{Duration, Instant};

fn plant(iso: &Isolation, mode: &str, out: &Path, duration: &str, tag: &str) -> Spawned {
    let extra = ["--priority", "0", "--duration", duration];
    iso.plant(mode, out, &extra, &format!("plant-{tag}.log"))
}

fn controller(iso: &Isolation, mode: &str, out: &Path, extra: &[&str], tag: &str) -> Spawned {
    let mut c = iso.command("omm-controller");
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
    Spawned::start(
        "omm-controller",
        c,
        out.join(format!("controller-{tag}.log")),
    )
}

fn omm(args: &[&str]) -> Output {
    Process::new(omm_tests::bin_path("omm"))
        .args(args)
        .output()
        .expect("run omm")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every controller cycle of a record, in file order.
fn cycles(path: &Path) -> Vec<ControllerCycle> {
    let mut v = Vec::new();
    read_record(path, |m| {
        if m.topic == ControllerCycle::TOPIC {
            v.push(ControllerCycle::from_bytes(m.record).expect("cycle size"));
        }
        Ok(())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    v
}

fn assert_replays_identical(mcap: &Path) -> u64 {
    let o = omm(&["replay", mcap.to_str().unwrap()]);
    let t = text(&o);
    assert!(
        o.status.success(),
        "replay of {} failed:\n{t}",
        mcap.display()
    );
    let line = t
        .lines()
        .find(|l| l.starts_with("replayed "))
        .expect("replay line");
    let words: Vec<&str> = line.split_whitespace().collect();
    let (n, m): (u64, u64) = (words[1].parse().unwrap(), words[3].parse().unwrap());
    assert_eq!(n, m, "{t}");
    assert!(n > 0, "{t}");
    n
}

fn u(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

#[test]
fn a_lockstep_record_replays_exactly_exports_the_csv_and_reads_back_in_python() {
    // The venv before any timed process (pip may take a while).
    let py = python();
    let iso = Isolation::new("rec-lock");
    let out = temp_dir("rec-lockstep");
    let mut p = plant(&iso, "lockstep", &out, "3", "1");
    let mut c = controller(&iso, "lockstep", &out, &["--duration", "3"], "1");
    assert!(c.wait(Duration::from_secs(120)).success(), "{}", c.output());
    assert!(p.wait(SOON).success(), "{}", p.output());
    let dir = out.join("controller");
    let mcap = dir.join("record.mcap");
    let s = read_json(&dir.join("summary.json"));

    // No allocation on the loop thread with the recorder on.
    let alloc = &s["loop_allocations"];
    assert!(alloc["counting_active"].as_bool().unwrap());
    assert!(u(alloc, "armed_cycles") > 1000, "{alloc}");
    assert_eq!((u(alloc, "count"), u(alloc, "bytes")), (0, 0), "{alloc}");
    assert!(
        s["record"]["ring_locked"].as_bool().unwrap(),
        "{}",
        s["record"]
    );

    // Every cycle and the final Hold, in order, no gap.
    let cy = cycles(&mcap);
    let n = u(&s, "cycles");
    assert_eq!(cy.len() as u64, n + 1);
    for (i, c) in cy.iter().enumerate() {
        assert_eq!(c.seq, i as u64 + 1);
        assert_eq!(c.command.seq, i as u64 + 1, "one command per cycle");
    }
    assert!(cy.last().unwrap().flags & CYCLE_SHUTDOWN != 0);
    assert_eq!(cy.last().unwrap().command.mode, MODE_HOLD);

    // The summary derived from the record agrees with the process's own.
    let (d, _) = summarize(&mcap, None, None).unwrap();
    assert_eq!(d.cycles, n);
    assert_eq!(d.hold_cycles, u(&s, "hold_cycles"));
    assert_eq!(d.law_updates, u(&s, "law_updates"));
    assert_eq!(d.states_received, u(&s, "states_received"));
    assert_eq!(d.commands_sent, u(&s, "commands_sent"));
    let rms = s["tracking"]["rms_after_settle"].as_array().unwrap();
    for i in 0..6 {
        assert_eq!(
            d.tracking.rms_after_settle[i],
            rms[i].as_f64().unwrap(),
            "axis {i}"
        );
    }

    // trajectory.csv (streamed by the writer thread) = the export.
    let csv = out.join("export.csv");
    let o = omm(&[
        "record",
        "export",
        mcap.to_str().unwrap(),
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read(&csv).unwrap(),
        std::fs::read(dir.join("trajectory.csv")).unwrap()
    );
    let rows = omm_shared::trajlog::read_csv(&csv).unwrap();
    assert_eq!(
        rows.len() as u64,
        u(&s, "states_received").div_ceil(10),
        "every 10th state"
    );

    // Replay: identical.
    assert_eq!(assert_replays_identical(&mcap), n + 1);

    // A changed gain: the first law cycle differs.
    let scen = out.join("scenario.toml");
    let o = omm(&[
        "record",
        "export",
        mcap.to_str().unwrap(),
        "--scenario",
        scen.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let t = std::fs::read_to_string(&scen).unwrap();
    assert!(t.contains("\nkp2 = 19.0\n"), "{t}");
    std::fs::write(&scen, t.replace("\nkp2 = 19.0\n", "\nkp2 = 19.5\n")).unwrap();
    let o = omm(&[
        "replay",
        mcap.to_str().unwrap(),
        "--scenario",
        scen.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    let first_run = cy.iter().find(|c| c.command.mode != MODE_HOLD).unwrap().seq;
    assert!(
        t.contains(&format!(
            "first mismatch: cycle {first_run}, field arm_torque["
        )),
        "{t}"
    );

    // The Python `mcap` reader with the ROS 2 decoder sees the same values.
    let script = r#"
import json, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
with open(sys.argv[1], "rb") as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    n = 0
    last = None
    meta = {m.name: m.metadata for m in r.iter_metadata()}
    for schema, channel, message, msg in r.iter_decoded_messages(topics=["/controller/cycle"]):
        n += 1
        if msg.seq == 100:
            last = msg
    print(json.dumps({"n": n, "seq": last.seq, "torque": [repr(x) for x in last.command_arm_torque],
                      "q": [repr(x) for x in last.state_q], "flags": last.flags,
                      "log_time_ok": message.log_time > 1_600_000_000 * 10**9,
                      "program": meta["omm.run"]["program"]}))
"#;
    let o = Process::new(&py)
        .args(["-c", script])
        .arg(&mcap)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(u(&v, "n"), n + 1);
    let c100 = &cy[99];
    assert_eq!(u(&v, "seq"), 100);
    assert_eq!(u(&v, "flags"), u64::from(c100.flags));
    for i in 0..3 {
        let x: f64 = v["torque"][i].as_str().unwrap().parse().unwrap();
        assert_eq!(x.to_bits(), c100.command.arm_torque[i].to_bits());
    }
    for i in 0..6 {
        let x: f64 = v["q"][i].as_str().unwrap().parse().unwrap();
        assert_eq!(x.to_bits(), c100.state.q[i].to_bits());
    }
    assert_eq!(
        v["log_time_ok"],
        serde_json::Value::Bool(true),
        "Unix-epoch log_time"
    );
    assert_eq!(v["program"], "omm-controller");

    // The plant side recorded every period too.
    let o = omm(&["record", "recover", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("plant/record.mcap: complete"),
        "{}",
        text(&o)
    );
}

/// Starts a realtime plant and controller, waits for Run, optionally stops
/// the plant for a while (the controller Holds, then re-arms), kills the
/// controller with SIGKILL after `run_for`, and returns the last command
/// seen on the bus before the kill.
fn realtime_run_killed(
    iso: &Isolation,
    out: &Path,
    run_for: Duration,
    pause_plant: bool,
    tag: &str,
) -> (Command, Spawned) {
    let p = plant(iso, "realtime", out, "120", tag);
    let mon = Monitor::new(iso);
    let mut c = controller(iso, "realtime", out, &["--duration", "120"], tag);
    let mut last = mon.until_command("in Run", |k| (k.mode == 0).then_some(*k));
    if pause_plant {
        p.signal(libc::SIGSTOP);
        mon.until_command("Hold while the plant is stopped", |k| {
            (k.mode == MODE_HOLD).then_some(())
        });
        p.signal(libc::SIGCONT);
        last = mon.until_command("Run again", |k| (k.mode == 0).then_some(*k));
    }
    let t0 = Instant::now();
    while t0.elapsed() < run_for {
        if let Some(k) = mon.cmd.newest() {
            last = k;
        }
    }
    if let Some(k) = mon.cmd.newest() {
        last = k;
    }
    c.kill9();
    assert!(last.seq > 0, "saw commands");
    (last, p)
}

#[test]
fn kill_9_of_the_controller_then_recover_keeps_every_cycle_and_replays_exactly() {
    let iso = Isolation::new("rec-kill");
    for (k, (ms, pause)) in [(0u64, false), (700, false), (1500, true)]
        .into_iter()
        .enumerate()
    {
        let out = temp_dir(&format!("rec-kill-{k}"));
        let (last, mut p) =
            realtime_run_killed(&iso, &out, Duration::from_millis(ms), pause, &k.to_string());
        let dir = out.join("controller");
        assert!(
            !dir.join("summary.json").exists(),
            "a killed controller writes no summary"
        );
        let o = omm(&["record", "recover", dir.to_str().unwrap()]);
        let t = text(&o);
        assert!(o.status.success(), "{t}");
        assert!(t.contains("0 torn, 0 lost"), "{t}");
        let mcap = dir.join("record.mcap");
        let cy = cycles(&mcap);
        // Contiguous from cycle 1, one command per cycle, and every command
        // that reached the bus is in the record (the kill may land between
        // a publish and its record: one cycle).
        for (i, c) in cy.iter().enumerate() {
            assert_eq!(c.seq, i as u64 + 1);
            assert_eq!(c.command.seq, i as u64 + 1);
        }
        let n = cy.len() as u64;
        assert!(
            n + 1 >= last.seq,
            "run {k}: record ends at {n}, bus saw command {}",
            last.seq
        );
        if let Some(r) = cy.iter().find(|c| c.command.seq == last.seq) {
            assert_eq!(r.command, last, "the recorded command is the one sent");
        }
        assert!(
            cy.iter().all(|c| c.flags & CYCLE_SHUTDOWN == 0),
            "killed: no final Hold"
        );
        if pause {
            assert!(
                cy.iter().any(|c| c.hold_reason & HOLD_STALE != 0),
                "stale Hold recorded"
            );
            assert!(
                cy.iter().filter(|c| c.flags & CYCLE_REARMED != 0).count() >= 2,
                "armed at start and re-armed after the pause"
            );
        }
        // recover wrote the summary the process could not, and the CSV.
        let s = read_json(&dir.join("summary.json"));
        assert_eq!(s["recovered_from_record"], true);
        assert_eq!(s["stop"], "killed");
        assert_eq!(u(&s, "cycles"), n);
        assert!(omm_shared::trajlog::read_csv(&dir.join("trajectory.csv")).is_ok());
        // Idempotent.
        let before = std::fs::read(&mcap).unwrap();
        let o = omm(&["record", "recover", out.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        assert!(
            text(&o).contains("controller/record.mcap: complete"),
            "{}",
            text(&o)
        );
        assert_eq!(std::fs::read(&mcap).unwrap(), before);
        // The realtime run (Holds, re-arms, repeated ticks) replays exactly.
        assert_eq!(assert_replays_identical(&mcap), n);
        p.signal(libc::SIGTERM);
        assert!(p.wait(SOON).success(), "{}", p.output());
    }
}

#[test]
fn a_realtime_run_records_without_loop_allocations_and_replays_exactly() {
    let iso = Isolation::new("rec-rt");
    let out = temp_dir("rec-realtime");
    let mut p = plant(&iso, "realtime", &out, "30", "1");
    let mut c = controller(&iso, "realtime", &out, &["--duration", "3"], "1");
    assert!(c.wait(Duration::from_secs(60)).success(), "{}", c.output());
    p.signal(libc::SIGTERM);
    assert!(p.wait(SOON).success(), "{}", p.output());
    let dir = out.join("controller");
    let s = read_json(&dir.join("summary.json"));
    let alloc = &s["loop_allocations"];
    assert!(u(alloc, "armed_cycles") > 1000, "{alloc}");
    assert_eq!((u(alloc, "count"), u(alloc, "bytes")), (0, 0), "{alloc}");
    let mcap = dir.join("record.mcap");
    assert_eq!(assert_replays_identical(&mcap), u(&s, "commands_sent"));
    // The plant recorded its periods, and its safe-state periods.
    let ps = omm_plant::recorder::summarize(&out.join("plant").join("record.mcap")).unwrap();
    assert!(ps.periods > 1000, "{ps:?}");
    assert!(ps.safe_state_cycles >= 1, "start-up Holds: {ps:?}");
    assert!(!ps.safe_state_periods.is_empty());
}

/// VmRSS of a process [KiB].
fn rss_kib(pid: u32) -> u64 {
    let t = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    t.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap()
}

#[test]
fn the_memory_of_a_10_h_run_is_that_of_a_short_one() {
    let mut rss = Vec::new();
    for (k, d) in ["30", "36000"].into_iter().enumerate() {
        let iso = Isolation::new(&format!("rec-rss{k}"));
        let out = temp_dir(&format!("rec-rss-{k}"));
        let mut c = controller(&iso, "realtime", &out, &["--duration", d], &k.to_string());
        // The banner is printed once everything is allocated and locked.
        omm_tests::poll_until(SOON, || c.output().contains("real-time:").then_some(()))
            .unwrap_or_else(|| panic!("no banner: {}", c.output()));
        std::thread::sleep(Duration::from_millis(300));
        rss.push(rss_kib(c.pid()));
        c.signal(libc::SIGTERM);
        assert!(c.wait(SOON).success(), "{}", c.output());
    }
    // Same memory within 10 % (the 10 h run preallocated 830 MB before).
    assert!(
        rss[1] * 10 <= rss[0] * 11,
        "RSS 30 s run {} KiB, 10 h run {} KiB",
        rss[0],
        rss[1]
    );
}

#[test]
fn truncated_foreign_and_corrupt_files_get_a_clear_error() {
    let out = temp_dir("rec-bad");
    let junk = out.join("junk.mcap");
    std::fs::write(&junk, b"this is not an mcap file at all").unwrap();
    for args in [
        vec!["replay", junk.to_str().unwrap()],
        vec![
            "record",
            "export",
            junk.to_str().unwrap(),
            "--csv",
            "/dev/null",
        ],
    ] {
        let o = omm(&args);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{t}");
        assert!(
            t.contains(junk.to_str().unwrap()) && t.contains("not an MCAP file"),
            "{t}"
        );
        assert!(!t.contains("panicked"), "{t}");
    }
    // An MCAP file that is not an omm record.
    let foreign = out.join("foreign.mcap");
    RecordWriter::create(&foreign, &[], &RunInfo::default())
        .unwrap()
        .finish()
        .unwrap();
    let o = omm(&["replay", foreign.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("not an omm record"), "{}", text(&o));

    // A real record, cut in the middle and with bytes flipped.
    let iso = Isolation::new("rec-bad");
    let mut p = plant(&iso, "lockstep", &out, "2", "1");
    let mut c = controller(&iso, "lockstep", &out, &["--duration", "2"], "1");
    assert!(c.wait(Duration::from_secs(120)).success(), "{}", c.output());
    assert!(p.wait(SOON).success());
    let good = std::fs::read(out.join("controller").join("record.mcap")).unwrap();
    // Cut in the middle of the last chunk: the chunks before it are read.
    let data = chunk_data_ranges(&good);
    assert!(data.len() >= 2, "a 2 s record spans chunks: {data:?}");
    let last = data.last().unwrap();
    let cut = out.join("cut.mcap");
    std::fs::write(&cut, &good[..(last.start + last.end) / 2]).unwrap();
    let o = omm(&[
        "record",
        "export",
        cut.to_str().unwrap(),
        "--csv",
        out.join("c.csv").to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(o.status.success(), "a cut file exports what it holds: {t}");
    assert!(
        t.contains("omm record recover"),
        "says it is cut short: {t}"
    );
    let rows = std::fs::read_to_string(out.join("c.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(
        rows > 100,
        "the complete chunks are exported: {rows} lines: {t}"
    );
    // Flip 64 bytes inside the compressed data of the chunk nearest the
    // middle of the file (the middle itself may fall in a message index,
    // which a linear read does not need).
    let mut bad = good.clone();
    let data = chunk_data_ranges(&good);
    let r = data
        .iter()
        .find(|r| r.end > good.len() / 2)
        .or(data.last())
        .expect("the record has chunks")
        .clone();
    let mid = (r.start + r.end) / 2;
    for b in &mut bad[mid.saturating_sub(32).max(r.start)..(mid + 32).min(r.end)] {
        *b ^= 0x5a;
    }
    let corrupt = out.join("corrupt.mcap");
    std::fs::write(&corrupt, &bad).unwrap();
    let o = omm(&["replay", corrupt.to_str().unwrap()]);
    let t = text(&o);
    assert!(!t.contains("panicked"), "{t}");
    // The chunk no longer decodes or fails its CRC: the file has its
    // footer, so this is damage, not a crash's cut (exit 1, "damaged").
    assert!(!o.status.success(), "a corrupt chunk fails the replay: {t}");
    assert!(t.contains("damaged"), "a corrupt chunk is reported: {t}");
    assert!(!t.contains("recover` completes"), "no false advice: {t}");
}

/// The byte ranges of each chunk's (compressed) records in an MCAP file,
/// from its record framing: opcode u8, length u64, then for a chunk (0x06)
/// start and end time u64, uncompressed size u64, CRC u32, compression
/// string (u32 length + bytes), records (u64 length + bytes).
fn chunk_data_ranges(f: &[u8]) -> Vec<std::ops::Range<usize>> {
    let u64_at = |i: usize| u64::from_le_bytes(f[i..i + 8].try_into().unwrap()) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(f[i..i + 4].try_into().unwrap()) as usize;
    let mut out = Vec::new();
    let mut pos = 8; // magic
    while pos + 9 <= f.len() {
        let (op, len) = (f[pos], u64_at(pos + 1));
        let body = pos + 9;
        if op == 0x06 {
            let s = u32_at(body + 28);
            let at = body + 32 + s;
            let n = u64_at(at);
            out.push(at + 8..at + 8 + n);
        }
        if op == 0x0f {
            break; // data end
        }
        pos = body + len;
    }
    out
}

#[test]
fn a_run_that_followed_trajectories_records_each_message_and_replays_exactly() {
    let iso = Isolation::new("rec-traj");
    let out = temp_dir("rec-traj");
    let mut p = plant(&iso, "lockstep", &out, "120", "1");
    let mut c = controller(
        &iso,
        "lockstep",
        &out,
        &["--duration", "120", "--reference", "trajectory"],
        "1",
    );
    let send = |file: &Path| {
        let mut s = iso.command("omm");
        s.args(["trajectory", "send"])
            .arg(file)
            .args(["--robot", &iso.robot, "--start-in", "1"]);
        s.output().expect("omm trajectory send")
    };
    let good = omm_tests::repo_root().join("examples/trajectory/point_to_point.csv");
    let o = send(&good);
    assert!(o.status.success(), "{}", text(&o));
    // Outside the envelope (x = 500 m > 100 m): refused by the controller.
    let bad = out.join("bad.csv");
    std::fs::write(
        &bad,
        "t,x,y,theta_b,theta1,theta2,theta3\n0.5,500,2,0.5,1,1,1\n1.0,500,2,0.5,1,1,1\n",
    )
    .unwrap();
    let _ = send(&bad);
    assert!(c.wait(Duration::from_secs(300)).success(), "{}", c.output());
    p.signal(libc::SIGTERM);
    let _ = p.wait(SOON);
    let dir = out.join("controller");
    let s = read_json(&dir.join("summary.json"));
    let mcap = dir.join("record.mcap");
    let (d, _) = summarize(&mcap, None, None).unwrap();
    assert_eq!(
        d.trajectories_accepted,
        s["reference"]["accepted"].as_u64().unwrap()
    );
    assert_eq!(d.trajectories_accepted, 1, "{s}");
    assert_eq!(d.trajectories_refused, 1, "{s}");
    let o = omm(&["replay", mcap.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("2 trajectory message(s)"), "{t}");
    assert_replays_identical(&mcap);
    // A different gain diverges once the trajectory moves the arm.
    let scen = out.join("s.toml");
    let o = omm(&[
        "record",
        "export",
        mcap.to_str().unwrap(),
        "--scenario",
        scen.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let st = std::fs::read_to_string(&scen)
        .unwrap()
        .replace("\nkd2 = 8.0\n", "\nkd2 = 8.5\n");
    std::fs::write(&scen, st).unwrap();
    let o = omm(&[
        "replay",
        mcap.to_str().unwrap(),
        "--scenario",
        scen.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
}

//! `omm monitor` and the controller's telemetry thread (issue 14) against
//! real `omm run` processes: JSON samples whose `cycles` rise, zero loop
//! allocations while monitors attach and leave mid-run, a monitor started
//! before the robot that outlives it (and sees it restart), and the TUI
//! driven in tmux.
//!
//! Behaviour only: the durations are bounds after which a test gives up.

use omm_shared::abi::{qos, status_service, ControllerStatus, MODE_HOLD, MODE_RUN};
use omm_shared::ipc::{self, Channel};
use omm_tests::{bin_path, read_json, temp_dir, Isolation, Spawned, SOON};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// `omm run` for `iso`'s robot, paced, `duration` s, into `out`.
fn omm_run(iso: &Isolation, out: &Path, duration: f64) -> Spawned {
    std::fs::create_dir_all(out).unwrap();
    let mut c = iso.command("omm");
    c.args([
        "run",
        "--mode",
        "paced",
        "--robot",
        &iso.robot,
        "--duration",
    ])
    .arg(duration.to_string())
    .arg("--out")
    .arg(out);
    Spawned::start("omm run", c, out.join("omm-run.log"))
}

/// `omm monitor --json` for `iso`'s robot with extra arguments; stdout into
/// `out/<tag>.jsonl`, stderr into `out/<tag>.err`.
fn monitor_json(
    iso: &Isolation,
    out: &Path,
    tag: &str,
    extra: &[&str],
) -> (std::process::Child, std::path::PathBuf, std::path::PathBuf) {
    let jsonl = out.join(format!("{tag}.jsonl"));
    let err = out.join(format!("{tag}.err"));
    let mut c = iso.command("omm");
    c.args(["monitor", "--json", "--robot", &iso.robot])
        .args(extra)
        .stdout(std::fs::File::create(&jsonl).unwrap())
        .stderr(std::fs::File::create(&err).unwrap());
    (c.spawn().expect("omm monitor"), jsonl, err)
}

fn samples(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}: not JSON: {e}: {l}", path.display()))
        })
        .collect()
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < SOON, "{what}: not within {SOON:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn stop(child: &mut std::process::Child) -> std::process::ExitStatus {
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > SOON {
            let _ = child.kill();
            panic!("omm monitor did not stop on SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn json_samples_arrive_cycles_rise_and_monitors_coming_and_going_never_make_the_loops_allocate() {
    let iso = Isolation::new("mon-json");
    let out = temp_dir("mon-json");
    let _ = bin_path("omm");
    let mut run = omm_run(&iso, &out, 8.0);
    // A JSON monitor for the whole run (status only, the default: it never
    // touches the plant's state publisher).
    let (mut mon, jsonl, err) = monitor_json(&iso, &out, "whole", &["--wait", "20"]);
    wait_until("first JSON sample", || !samples(&jsonl).is_empty());

    // Monitors attach and leave mid-run: `omm monitor --once` processes, and
    // status subscribers of the test's own node created and dropped.
    ipc::init_logging();
    let node = ipc::create_node("omm-test-monitors", &iso.iox_config()).unwrap();
    let ch =
        Channel::<ControllerStatus>::open(&node, &status_service(&iso.robot), qos::MAX_PUBLISHERS)
            .unwrap();
    let mut once_ok = 0;
    for i in 0..6 {
        {
            let rx = ch.receiver().unwrap();
            let t0 = Instant::now();
            while rx.newest().is_none() && t0.elapsed() < Duration::from_secs(5) {
                rx.wait(Duration::from_millis(50));
            }
        } // dropped: the subscriber leaves
        let mut c = iso.command("omm");
        c.args(["monitor", "--once", "--robot", &iso.robot]);
        let o = c.output().unwrap();
        assert!(
            o.status.success(),
            "omm monitor --once #{i}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let line = String::from_utf8_lossy(&o.stdout);
        let v: serde_json::Value = serde_json::from_str(line.trim()).expect("one JSON object");
        assert_eq!(v["robot"], iso.robot.as_str());
        once_ok += 1;
    }
    assert_eq!(once_ok, 6);
    let st = run.wait(Duration::from_secs(60));
    assert!(st.success(), "omm run failed:\n{}", run.output());
    let st = stop(&mut mon);
    assert!(
        st.success(),
        "{}",
        std::fs::read_to_string(&err).unwrap_or_default()
    );

    // The samples: ControllerStatus's field names, cycles rise, seq +1 per sample.
    let s = samples(&jsonl);
    assert!(s.len() >= 10, "only {} samples in 8 s", s.len());
    for k in [
        "cycles",
        "mode",
        "hold_reason",
        "error",
        "overruns",
        "faults",
        "seq_gaps",
        "seq_resets",
        "foreign_samples",
        "rho_hat",
        "w_norm",
    ] {
        assert!(s[0].get(k).is_some(), "field {k} missing: {}", s[0]);
    }
    let cycles: Vec<u64> = s.iter().map(|v| v["cycles"].as_u64().unwrap()).collect();
    assert!(
        cycles.windows(2).all(|w| w[1] >= w[0]),
        "cycles never go down: {cycles:?}"
    );
    assert!(cycles.last() > cycles.first(), "cycles rise: {cycles:?}");
    let seqs: Vec<u64> = s.iter().map(|v| v["seq"].as_u64().unwrap()).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "seq rises per sample: {seqs:?}"
    );
    assert!(s.iter().any(|v| v["mode"] == MODE_RUN), "the robot ran");
    // Rate: at the default 10 Hz, far fewer samples than loop cycles (the
    // loop does not publish each cycle), yet a steady stream.
    let span = cycles.last().unwrap() - cycles.first().unwrap();
    let per_sample = span as f64 / (s.len() - 1) as f64;
    assert!(
        per_sample > 20.0 && per_sample < 1000.0,
        "{per_sample} cycles per sample (10 Hz at 1 kHz is 100)"
    );

    // Zero loop allocations in both processes.
    let ctl = read_json(&out.join("controller").join("summary.json"));
    let alloc = &ctl["loop_allocations"];
    assert_eq!(alloc["counting_active"], true, "{alloc}");
    assert!(alloc["armed_cycles"].as_u64().unwrap() > 1000, "{alloc}");
    assert_eq!(
        alloc["count"], 0,
        "controller loop allocations with monitors coming and going: {alloc}"
    );
    let plant = read_json(&out.join("plant").join("summary.json"));
    let pa = &plant["loop_allocations"];
    // The plant outlives the controller: at most the one allocation of iceoryx2
    // 0.9.3 when its peer's port goes away (docs/timing.md); none from monitors.
    assert!(
        pa["count"].as_u64().unwrap() <= 1,
        "plant loop allocations: {pa}"
    );
}

#[test]
fn a_monitor_started_before_the_robot_sees_it_come_stop_and_restart() {
    let iso = Isolation::new("mon-life");
    let out = temp_dir("mon-life");
    let _ = bin_path("omm");
    let (mut mon, jsonl, err) = monitor_json(&iso, &out, "life", &["--wait", "0"]);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        mon.try_wait().unwrap().is_none(),
        "the monitor waits for the robot"
    );

    let mut run = omm_run(&iso, &out.join("a"), 2.0);
    wait_until("samples of the first run", || !samples(&jsonl).is_empty());
    assert!(
        run.wait(Duration::from_secs(60)).success(),
        "{}",
        run.output()
    );
    wait_until("the monitor says the robot stopped", || {
        std::fs::read_to_string(&err)
            .unwrap_or_default()
            .contains("stopped")
    });
    assert!(
        mon.try_wait().unwrap().is_none(),
        "the monitor outlives the robot"
    );
    let first = samples(&jsonl);
    let last_first = first.last().unwrap().clone();
    assert_eq!(
        last_first["mode"], MODE_HOLD,
        "the last sample of a run is the final Hold"
    );

    let mut run2 = omm_run(&iso, &out.join("b"), 2.0);
    wait_until("the monitor sees the restart", || {
        std::fs::read_to_string(&err)
            .unwrap_or_default()
            .contains("restarted")
    });
    assert!(
        run2.wait(Duration::from_secs(60)).success(),
        "{}",
        run2.output()
    );
    let all = samples(&jsonl);
    assert!(all.len() > first.len(), "samples of the second run arrive");
    let after = &all[first.len()..];
    assert!(
        after
            .iter()
            .any(|v| v["cycles"].as_u64() < last_first["cycles"].as_u64()),
        "the second run counts its cycles from 0"
    );
    assert!(stop(&mut mon).success());
}

#[test]
fn the_tui_in_tmux_shows_the_robot_and_its_mode_and_quits_on_q() {
    assert!(
        Command::new("tmux")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success()),
        "tmux is needed for this test (.ci/run installs it: apt-get install tmux)"
    );
    let iso = Isolation::new("mon-tui");
    let out = temp_dir("mon-tui");
    let omm = bin_path("omm");
    let mut run = omm_run(&iso, &out, 6.0);
    let session = format!("omm-test-{}", iso.robot);
    let cmd = format!(
        "env {}={} {} monitor --state --robot {}",
        ipc::PREFIX_ENV,
        iso.prefix,
        omm.display(),
        iso.robot
    );
    let st = Command::new("tmux")
        .args([
            "new-session",
            "-d",
            "-s",
            &session,
            "-x",
            "150",
            "-y",
            "45",
            &cmd,
        ])
        .status()
        .unwrap();
    assert!(st.success(), "tmux new-session");
    let capture = || {
        let o = Command::new("tmux")
            .args(["capture-pane", "-p", "-t", &session])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let mut screen = String::new();
    let t0 = Instant::now();
    while t0.elapsed() < SOON {
        screen = capture();
        if screen.contains(&iso.robot) && screen.contains(" RUN ") {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(
        screen.contains(&iso.robot),
        "the robot's name on screen:\n{screen}"
    );
    assert!(screen.contains(" RUN "), "the mode on screen:\n{screen}");
    assert!(
        screen.contains("cycles") && screen.contains("tracking error"),
        "{screen}"
    );
    assert!(
        screen.contains("● simulated") && screen.contains("○ e-stop"),
        "the plant's status bits:\n{screen}"
    );
    let _ = Command::new("tmux")
        .args(["send-keys", "-t", &session, "q"])
        .status();
    let t0 = Instant::now();
    let mut gone = false;
    while t0.elapsed() < SOON {
        let alive = Command::new("tmux")
            .args(["has-session", "-t", &session])
            .output()
            .is_ok_and(|o| o.status.success());
        if !alive {
            gone = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if !gone {
        let _ = Command::new("tmux")
            .args(["kill-session", "-t", &session])
            .status();
    }
    assert!(gone, "q quits the TUI");
    assert!(
        run.wait(Duration::from_secs(60)).success(),
        "{}",
        run.output()
    );
}

#[test]
fn a_state_subscriber_costs_the_plant_a_bounded_one_off_per_attach_never_per_cycle() {
    // iceoryx2 0.9.3 sets a connection up (and tears it down) on the
    // publisher's thread; `omm monitor --state` subscribes to the plant's
    // state. Measured: about 105 allocations per attach + leave, none while
    // attached (docs/monitor.md). Each monitor here stays ~1 s (≈ 1000
    // plant cycles), so a per-cycle cost would show as thousands.
    let iso = Isolation::new("mon-state");
    let out = temp_dir("mon-state");
    let _ = bin_path("omm");
    let mut run = omm_run(&iso, &out, 8.0);
    std::thread::sleep(Duration::from_secs(2));
    let attaches = 3;
    for i in 0..attaches {
        let mut c = iso.command("omm");
        c.args([
            "monitor",
            "--json",
            "--state",
            "--duration",
            "1",
            "--robot",
            &iso.robot,
        ]);
        let o = c.output().unwrap();
        assert!(
            o.status.success(),
            "monitor #{i}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert!(
        run.wait(Duration::from_secs(60)).success(),
        "{}",
        run.output()
    );
    let ctl = read_json(&out.join("controller").join("summary.json"));
    assert_eq!(
        ctl["loop_allocations"]["count"], 0,
        "{}",
        ctl["loop_allocations"]
    );
    let plant = read_json(&out.join("plant").join("summary.json"));
    let n = plant["loop_allocations"]["count"].as_u64().unwrap();
    assert!(
        n > 0,
        "the state subscribers made the plant's publisher set connections up"
    );
    assert!(
        n <= 150 * attaches + 1,
        "{n} allocations for {attaches} attaches: more than a one-off each"
    );
}

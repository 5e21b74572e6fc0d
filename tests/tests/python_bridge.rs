//! The Python bridge (`examples/python-bridge/bridge.py`, official iceoryx2
//! Python package pinned to the Rust side's 0.9.3) against the real
//! `omm-controller` (issue 6, item 2).
//!
//! The venv comes from `.ci/python-venv.sh` (`target/python-venv`, which
//! `.ci/run` creates before `cargo test`; the test calls the script itself,
//! which reuses a good venv without network access). When the venv cannot be
//! made — no python3, no venv module, PyPI unreachable — the tests FAIL with
//! the script's message; they never skip. `OMM_PYTHON=/path/to/python`
//! selects an interpreter that already has `iceoryx2==0.9.3` instead.
//!
//! Behaviour only, never timing: the time limits are generous bounds after
//! which a test gives up, not measurements. Each test has its own iceoryx2
//! prefix and robot name ([`Isolation`]).

use omm_shared::abi::{MODE_HOLD, MODE_RUN, STATUS_SAFE_STATE, STATUS_SIMULATED};
use omm_shared::ipc;
use omm_shared::kinematics::{platform_rates, wheel_jacobian};
use omm_shared::params::RobotParams;
use omm_tests::{python, read_json, repo_root, temp_dir, Isolation, Monitor, Spawned, SOON};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command as Process;
use std::time::{Duration, Instant};

fn bridge_script() -> PathBuf {
    repo_root()
        .join("examples")
        .join("python-bridge")
        .join("bridge.py")
}

fn bridge(iso: &Isolation, mode: &str, report: &Path, log: &Path, extra: &[&str]) -> Spawned {
    let mut c = Process::new(python());
    c.arg(bridge_script())
        .args(["--robot", &iso.robot, "--mode", mode, "--report"])
        .arg(report)
        .args(extra)
        .env(ipc::PREFIX_ENV, &iso.prefix)
        .env("PYTHONUNBUFFERED", "1");
    Spawned::start("python bridge", c, log.to_path_buf())
}

fn controller(iso: &Isolation, mode: &str, out: &Path, log: &Path, extra: &[&str]) -> Spawned {
    let mut c = iso.command("omm-controller");
    c.args(["--robot", &iso.robot, "--mode", mode, "--out"])
        .arg(out)
        // No real-time priority or pinning: the test shares two cores.
        .args(["--priority", "0", "--cpu", "none"])
        .args(extra);
    Spawned::start("omm-controller", c, log.to_path_buf())
}

fn u(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("'{key}' missing or not an integer in {v}"))
}

/// SIGTERM, then the exit status must be success.
fn stop(p: &mut Spawned) {
    p.signal(libc::SIGTERM);
    let st = p.wait(SOON);
    assert!(
        st.success(),
        "{} exited with {st} after SIGTERM; output:\n{}",
        p.name,
        p.output()
    );
}

/// Checks a bridge report: states 1..=last_seq published, commands answered
/// them, no Run command for a state it never published.
fn check_report(rep: &Value, label: &str) {
    let published = u(rep, "states_published");
    assert!(published > 0, "{label}: no states published: {rep}");
    assert_eq!(
        u(rep, "first_seq"),
        1,
        "{label}: seq must start at 1: {rep}"
    );
    assert_eq!(
        u(rep, "last_seq"),
        published,
        "{label}: seq must be +1 per state: {rep}"
    );
    assert!(
        u(rep, "answered_states") > 0,
        "{label}: no command answered a published state: {rep}"
    );
    assert_eq!(
        u(rep, "unmatched_run_commands"),
        0,
        "{label}: Run commands for states the bridge never published: {rep}"
    );
    assert!(
        u(rep, "run_applied") > 0,
        "{label}: no Run command applied: {rep}"
    );
    assert_eq!(u(rep, "send_errors"), 0, "{label}: {rep}");
}

/// Every Run command the monitor saw while bridge instance `label` ran
/// answers a state that instance published (its seqs are 1..=last_seq).
fn check_seen(seen: &[u64], rep: &Value, label: &str) {
    let last = u(rep, "last_seq");
    assert!(!seen.is_empty(), "{label}: the monitor saw no Run command");
    let bad: Vec<_> = seen.iter().filter(|&&k| k == 0 || k > last).collect();
    assert!(
        bad.is_empty(),
        "{label}: Run commands for unpublished states {bad:?} (bridge published 1..={last})"
    );
}

/// Realtime: the controller runs against the Python bridge; a second
/// controller is refused (the bridge created the command service with
/// max_publishers = 1), and so are a second bridge and an omm-plant for the
/// same robot; the bridge stops ⇒ the controller holds; it returns ⇒ Run
/// resumes; the controller is killed ⇒ the bridge goes to the safe state
/// after `valid_until_ns`; a new controller takes over.
#[test]
fn python_bridge_exchange_hold_and_resume_with_the_controller() {
    python(); // fail early, with the venv script's message
    let iso = Isolation::new("pyrt");
    let dir = temp_dir(&format!("pybridge-rt-{}", iso.robot));
    let out = dir.join("out");
    let mon = Monitor::new(&iso);

    // 1. Bridge first (it creates the services), then the controller.
    let r1 = dir.join("bridge1.json");
    let mut b1 = bridge(&iso, "realtime", &r1, &dir.join("bridge1.log"), &[]);
    mon.until_state("from the Python bridge", |s| {
        assert_ne!(s.status & STATUS_SIMULATED, 0, "status bit 3: {s:?}");
        Some(())
    });
    let mut c1 = controller(&iso, "realtime", &out, &dir.join("controller1.log"), &[]);
    let mut seen1 = Vec::new();
    mon.until_command("in Run answering the bridge", |c| {
        (c.mode == MODE_RUN).then(|| seen1.push(c.state_seq))
    });
    // A stretch of Run (a few seconds), recording what the commands answer.
    let mut runs = 0;
    mon.until_command("(2000 Run commands)", |c| {
        if c.mode == MODE_RUN {
            seen1.push(c.state_seq);
            runs += 1;
        }
        (runs >= 2000).then_some(())
    });
    mon.until_state(
        "with the safe-state bit clear (a Run command applied)",
        |s| (s.status & STATUS_SAFE_STATE == 0 && s.applied_command_seq > 0).then_some(()),
    );

    // 2. A second controller for the same robot is refused.
    let mut c_dup = controller(
        &iso,
        "realtime",
        &dir.join("dup"),
        &dir.join("dup.log"),
        &[],
    );
    let st = c_dup.wait(SOON);
    assert_eq!(
        st.code(),
        Some(2),
        "a second controller must be refused (exit 2: the set-up); output:\n{}",
        c_dup.output()
    );
    assert!(
        c_dup.output().contains("another controller"),
        "{}",
        c_dup.output()
    );

    // A second plant for the same robot is refused too: another Python
    // bridge (it finds the first one's node), and omm-plant (it counts the
    // Python bridge's publisher).
    let mut b_dup = bridge(
        &iso,
        "realtime",
        &dir.join("dup.json"),
        &dir.join("bridge-dup.log"),
        &[],
    );
    let st = b_dup.wait(SOON);
    assert_eq!(
        st.code(),
        Some(3),
        "a second bridge must be refused (exit 3); output:\n{}",
        b_dup.output()
    );
    assert!(
        b_dup
            .output()
            .contains("another plant or bridge owns robot"),
        "{}",
        b_dup.output()
    );
    let mut p_dup = iso.command("omm-plant");
    p_dup
        .args(["--robot", &iso.robot, "--priority", "0", "--out"])
        .arg(dir.join("plant-dup"));
    let mut p_dup = Spawned::start("omm-plant", p_dup, dir.join("plant-dup.log"));
    let st = p_dup.wait(SOON);
    assert!(
        !st.success() && p_dup.output().contains("another plant or bridge"),
        "omm-plant must refuse a robot the Python bridge serves ({st}):\n{}",
        p_dup.output()
    );

    // 3. The bridge stops (SIGTERM: clean exit, report written).
    stop(&mut b1);
    while let Some(c) = mon.cmd.newest() {
        if c.mode == MODE_RUN {
            seen1.push(c.state_seq);
        }
    }
    let rep1 = read_json(&r1);
    check_report(&rep1, "bridge 1");
    check_seen(&seen1, &rep1, "bridge 1");
    assert!(
        b1.output().contains("round_trip"),
        "the bridge prints its percentiles at exit:\n{}",
        b1.output()
    );

    // ⇒ the controller holds, and keeps holding while no state arrives.
    mon.until_command("Hold after the bridge stopped", |c| {
        (c.mode == MODE_HOLD).then_some(())
    });
    let mut holds = 0;
    mon.until_command("(100 commands while the bridge is down)", |c| {
        assert_eq!(
            c.mode, MODE_HOLD,
            "the controller must hold while no state arrives: {c:?}"
        );
        holds += 1;
        (holds >= 100).then_some(())
    });

    // 4. The bridge returns (seq starts again at 1) ⇒ Run resumes (until
    // the controller re-arms, the bridge obeys its Hold in the safe state:
    // checked in the report below).
    let r2 = dir.join("bridge2.json");
    let mut b2 = bridge(&iso, "realtime", &r2, &dir.join("bridge2.log"), &[]);
    let mut seen2 = Vec::new();
    let mut runs = 0;
    mon.until_command(
        "Run again after the bridge returned (1000 Run commands)",
        |c| {
            if c.mode == MODE_RUN {
                seen2.push(c.state_seq);
                runs += 1;
            }
            (runs >= 1000).then_some(())
        },
    );

    // 5. The controller dies (kill -9) ⇒ the bridge's last command expires
    // (valid_until_ns) ⇒ safe state, status bit 0.
    c1.kill9();
    mon.until_state("in the safe state after the controller was killed", |s| {
        (s.status & STATUS_SAFE_STATE != 0 && s.applied_command_seq == 0).then_some(())
    });

    // 6. A new controller starts without manual cleanup and drives the bridge.
    let out2 = dir.join("out2");
    let mut c2 = controller(&iso, "realtime", &out2, &dir.join("controller2.log"), &[]);
    let mut runs = 0;
    mon.until_command("Run from the new controller (1000 Run commands)", |c| {
        if c.mode == MODE_RUN {
            seen2.push(c.state_seq);
            runs += 1;
        }
        (runs >= 1000).then_some(())
    });
    stop(&mut c2);
    let cs = read_json(&out2.join("controller").join("summary.json"));
    assert!(
        u(&cs, "run_cycles") > 0,
        "controller 2 never ran against the bridge: {cs}"
    );
    assert!(u(&cs, "states_received") > 0, "{cs}");

    stop(&mut b2);
    let rep2 = read_json(&r2);
    check_report(&rep2, "bridge 2");
    check_seen(&seen2, &rep2, "bridge 2");
    assert!(
        u(&rep2, "hold_commands") > 0,
        "bridge 2 started while the controller held: {rep2}"
    );
    assert!(
        u(&rep2, "stale_commands") > 0,
        "bridge 2 must have seen the killed controller's command expire: {rep2}"
    );
}

/// Lockstep: every state the bridge publishes is answered by exactly the
/// command for it, and both ends agree on the count.
#[test]
fn python_bridge_lockstep_answers_every_state() {
    // Every prerequisite before the first timed process: the venv (pip
    // install on a fresh clone, tens of seconds) and the binaries. The
    // controller counts one-second lockstep timeouts from its start.
    python();
    let iso = Isolation::new("pyls");
    let dir = temp_dir(&format!("pybridge-ls-{}", iso.robot));
    let out = dir.join("out");
    let rep_path = dir.join("bridge.json");
    // Controller first: the bridge's first state must not wait for it, and
    // the controller must not need the bridge to be there first.
    let mut c = controller(
        &iso,
        "lockstep",
        &out,
        &dir.join("controller.log"),
        &["--duration", "3"],
    );
    let mut b = bridge(
        &iso,
        "lockstep",
        &rep_path,
        &dir.join("bridge.log"),
        &["--duration", "3"],
    );
    let t0 = Instant::now();
    let st = b.wait(Duration::from_secs(120));
    assert!(st.success(), "bridge: {st}\n{}", b.output());
    let st = c.wait(Duration::from_secs(120).saturating_sub(t0.elapsed()));
    assert!(st.success(), "controller: {st}\n{}", c.output());

    let rep = read_json(&rep_path);
    check_report(&rep, "lockstep bridge");
    // 3 s at 1 kHz: states 1..=3001 (the last one, at t = 3 s, is not
    // stepped), each of the first 3000 answered by its own command; the
    // controller answers all 3001 (it stops after the state at t = 3 s).
    assert_eq!(u(&rep, "cycles"), 3000, "{rep}");
    assert_eq!(u(&rep, "answered_states"), 3000, "{rep}");
    assert_eq!(u(&rep, "last_seq"), 3001, "{rep}");
    assert_eq!(u(&rep, "discarded_commands"), 0, "{rep}");
    assert_eq!(u(&rep, "overruns"), 0, "{rep}");
    let cs = read_json(&out.join("controller").join("summary.json"));
    // The controller answers all 3001 states. Its cycles also count the
    // lockstep timeouts while it waited for the bridge's interpreter to
    // start (before the first state), so they are states + timeouts.
    assert_eq!(u(&cs, "states_received"), 3001, "{cs}");
    assert_eq!(u(&cs, "cycles"), 3001 + u(&cs, "lockstep_timeouts"), "{cs}");
    assert_eq!(u(&cs, "seq_gaps"), 0, "{cs}");
    assert_eq!(u(&cs, "faults"), 0, "{cs}");
    assert!(u(&cs, "run_cycles") > 2900, "{cs}");
}

/// The Python backend's wheel Jacobian and least-squares odometry
/// (`examples/python-bridge/robot.py`) are eq. (2) exactly as Rust has it.
#[test]
fn python_wheel_kinematics_match_rust() {
    let cases: [(f64, [f64; 3], [f64; 6]); 3] = [
        (0.0, [0.0, 0.0, 0.0], [1.0, 0.0, -2.0, 0.5, 0.3, 0.0]),
        (0.5, [0.3, -1.2, 2.0], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
        (-2.7, [3.0, 0.01, -0.7], [-5.0, 1.0, 4.0, -1.0, 2.0, 0.0]),
    ];
    let w = RobotParams::nominal().wheels;
    let dir = repo_root().join("examples").join("python-bridge");
    let abi = repo_root().join("shared").join("python");
    let mut script = format!(
        "import json, sys\nsys.path[:0] = [{:?}, {:?}]\nimport robot\nout = []\n",
        abi.display().to_string(),
        dir.display().to_string()
    );
    for (tb, eta, zd) in &cases {
        script += &format!(
            "j = robot.wheel_jacobian({}, {}, {}, {tb:?}, {eta:?})\n\
             out.append([[list(r) for r in j], robot.platform_rates(j, {zd:?})])\n",
            w.r, w.d, w.big_d
        );
    }
    script += "print(json.dumps(out))\n";
    let o = Process::new(python())
        .args(["-c", &script])
        .output()
        .expect("python");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).expect("json");
    for (n, (tb, eta, zd)) in cases.iter().enumerate() {
        let j = wheel_jacobian(&w, *tb, eta);
        for r in 0..6 {
            for c in 0..3 {
                let p = v[n][0][r][c].as_f64().unwrap();
                assert!(
                    (p - j[(r, c)]).abs() <= 1e-12 * (1.0 + j[(r, c)].abs()),
                    "case {n}: J0[{r}][{c}] python {p} rust {}",
                    j[(r, c)]
                );
            }
        }
        let q = platform_rates(&j, zd).expect("rank 3");
        for i in 0..3 {
            let p = v[n][1][i].as_f64().unwrap();
            assert!(
                (p - q[i]).abs() <= 1e-9 * (1.0 + q[i].abs()),
                "case {n}: J0⁺ζ̇[{i}] python {p} rust {}",
                q[i]
            );
        }
    }
}

/// Paced: the Python bridge's cycle paces `omm-controller`; the answers
/// come back inside the period and are applied in it (late ones counted).
#[test]
fn python_bridge_paced_paces_the_controller() {
    // The venv first: nothing timed runs while pip installs.
    let _ = python();
    let iso = Isolation::new("pypc");
    let dir = temp_dir(&format!("pybridge-pc-{}", iso.robot));
    let out = dir.join("out");
    let rep_path = dir.join("bridge.json");
    // A Python loop on a shared 2-core VM misses deadlines; with 3-period
    // timeouts each miss would be a Hold. 50 periods keep the law running,
    // so the test checks the pacing, not the VM.
    let cfg = dir.join("controller.toml");
    std::fs::write(
        &cfg,
        "defaults = true\nstate_timeout_periods = 50\ncommand_validity_periods = 50\n",
    )
    .unwrap();
    let cfg = cfg.display().to_string();
    let mut c = controller(
        &iso,
        "paced",
        &out,
        &dir.join("controller.log"),
        &["--config", &cfg, "--duration", "4"],
    );
    let mut b = bridge(
        &iso,
        "paced",
        &rep_path,
        &dir.join("bridge.log"),
        &["--duration", "5"],
    );
    let st = c.wait(Duration::from_secs(60));
    assert!(st.success(), "controller: {st}\n{}", c.output());
    let st = b.wait(Duration::from_secs(60));
    assert!(st.success(), "bridge: {st}\n{}", b.output());
    let rep = read_json(&rep_path);
    check_report(&rep, "paced bridge");
    assert_eq!(rep["mode"], "paced");
    // Every period published one state (cycles + the skipped ones).
    assert_eq!(
        u(&rep, "states_published"),
        u(&rep, "cycles"),
        "paced publishes once per executed period: {rep}"
    );
    // Answers: all but the late ones (the bridge runs one second past the
    // controller, so those periods count as late too).
    let answered = u(&rep, "answered_states");
    let late = u(&rep, "late_answers");
    assert!(answered >= 1_000, "{rep}");
    assert!(answered + late >= u(&rep, "cycles"), "{rep}");
    let cs = read_json(&out.join("controller").join("summary.json"));
    assert_eq!(cs["mode"], "paced");
    assert!(u(&cs, "law_updates") >= 1_000, "{cs}");
}

//! The example bridges on `libomm_bridge` — `omm-c-bridge` (C, the runtime
//! API) and `omm-cpp-bridge` (C++17, the port API through `omm_bridge.hpp`)
//! — built with the system compilers (`make -C examples/c-bridge`) and run
//! against the real `omm-controller` (issue 15).
//!
//! Behaviour only, never timing: the time limits are generous bounds after
//! which a test gives up. Each test has its own iceoryx2 prefix and robot
//! name ([`Isolation`]). The examples are built before any process starts.

use omm_shared::abi::{MODE_HOLD, MODE_RUN, STATUS_SAFE_STATE, STATUS_SIMULATED};
use omm_tests::{c_bridge_examples, read_json, temp_dir, Isolation, Monitor, Spawned, SOON};
use serde_json::Value;
use std::path::Path;
use std::process::Command as Process;
use std::time::{Duration, Instant};

fn c_bridge(iso: &Isolation, mode: &str, out: &Path, log: &Path, extra: &[&str]) -> Spawned {
    let (c, _) = c_bridge_examples();
    let mut p = Process::new(c);
    p.args(["--robot", &iso.robot, "--mode", mode, "--out"])
        .arg(out)
        .args(extra)
        .env(omm_shared::ipc::PREFIX_ENV, &iso.prefix);
    Spawned::start("omm-c-bridge", p, log.to_path_buf())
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

fn plant_summary(out: &Path) -> Value {
    read_json(&out.join("plant").join("summary.json"))
}

/// Both processes end by themselves and succeed.
fn both_finish(bridge: &mut Spawned, ctl: &mut Spawned) {
    let t0 = Instant::now();
    let st = bridge.wait(Duration::from_secs(120));
    assert!(st.success(), "{}: {st}\n{}", bridge.name, bridge.output());
    let st = ctl.wait(Duration::from_secs(120).saturating_sub(t0.elapsed()));
    assert!(st.success(), "controller: {st}\n{}", ctl.output());
}

/// Lockstep: the C bridge answers every state it publishes with exactly the
/// command for it; the controller sees no gap and no fault.
#[test]
fn c_bridge_serves_the_controller_in_lockstep() {
    c_bridge_examples();
    let iso = Isolation::new("cls");
    let dir = temp_dir(&format!("cbridge-ls-{}", iso.robot));
    let (out_c, out_b) = (dir.join("ctl"), dir.join("bridge"));
    let mut c = controller(
        &iso,
        "lockstep",
        &out_c,
        &dir.join("controller.log"),
        &["--duration", "3"],
    );
    let mut b = c_bridge(
        &iso,
        "lockstep",
        &out_b,
        &dir.join("bridge.log"),
        &["--duration", "3"],
    );
    both_finish(&mut b, &mut c);

    // 3 s at 1 kHz: states 1..=3001 (t = 0 ..= 3 s), every one answered by
    // its own command (the last one is answered, not stepped).
    let p = plant_summary(&out_b);
    assert_eq!(p["mode"], "lockstep", "{p}");
    assert_eq!(u(&p, "states_published"), 3001, "{p}");
    assert_eq!(u(&p, "states_answered"), 3001, "{p}");
    assert_eq!(u(&p, "cycles"), 3001, "{p}");
    for zero in [
        "lockstep_timeouts",
        "unmatched_commands",
        "discarded_commands",
        "non_finite_commands",
        "stale_commands",
        "send_errors",
    ] {
        assert_eq!(u(&p, zero), 0, "{zero}: {p}");
    }
    assert_eq!(p["sim_time_s"].as_f64(), Some(3.0), "{p}");
    assert!(
        b.output().contains("3001 of 3001 states answered"),
        "the bridge reports its counters at exit:\n{}",
        b.output()
    );
    let cs = read_json(&out_c.join("controller").join("summary.json"));
    assert_eq!(u(&cs, "cycles"), 3001, "{cs}");
    assert_eq!(u(&cs, "seq_gaps"), 0, "{cs}");
    assert_eq!(u(&cs, "faults"), 0, "{cs}");
    assert!(u(&cs, "run_cycles") > 2900, "{cs}");
    // The C runtime keeps the plant's flight record too (with out_dir):
    // every published state; each step after the first applied the
    // controller's Run answer or, for its start-up Holds only, the safe state.
    let rec = omm_plant::recorder::summarize(&out_b.join("plant").join("record.mcap"))
        .expect("the C bridge's plant/record.mcap");
    assert_eq!(rec.periods, 3001, "{rec:?}");
    assert_eq!(
        rec.commands_applied + rec.safe_state_cycles,
        3000,
        "{rec:?}"
    );
    assert_eq!(
        rec.commands_applied,
        u(&cs, "run_cycles") - 1,
        "{rec:?} {cs}"
    );
    assert!(rec.safe_state_periods.len() <= 1, "{rec:?}");
    assert!(rec.safe_state_periods.iter().all(|p| p[0] <= 2), "{rec:?}");
    assert!((rec.sim_time_s - 3.0).abs() < 1e-9, "{rec:?}");
}

/// Realtime: the controller runs against the C bridge; a second C bridge for
/// the robot is refused; the bridge stops ⇒ the controller holds; it comes
/// back ⇒ Run resumes; the controller is killed (kill -9) ⇒ the bridge's
/// last command expires (valid_until_ns) ⇒ safe state, status bit 0, counted
/// in its summary; a new controller takes over without manual cleanup.
#[test]
fn c_bridge_realtime_hold_resume_refusal_and_controller_crash() {
    c_bridge_examples();
    let iso = Isolation::new("crt");
    let dir = temp_dir(&format!("cbridge-rt-{}", iso.robot));
    let mon = Monitor::new(&iso);

    // 1. Bridge, then controller; a stretch of Run.
    let out1 = dir.join("bridge1");
    let mut b1 = c_bridge(&iso, "realtime", &out1, &dir.join("bridge1.log"), &[]);
    mon.until_state("from the C bridge", |s| {
        assert_ne!(s.status & STATUS_SIMULATED, 0, "status bit 3: {s:?}");
        Some(())
    });
    let mut c1 = controller(
        &iso,
        "realtime",
        &dir.join("ctl1"),
        &dir.join("c1.log"),
        &[],
    );
    let mut runs = 0;
    mon.until_command("(1000 Run commands)", |c| {
        runs += u64::from(c.mode == MODE_RUN);
        (runs >= 1000).then_some(())
    });
    mon.until_state(
        "with the safe-state bit clear (a Run command applied)",
        |s| (s.status & STATUS_SAFE_STATE == 0 && s.applied_command_seq > 0).then_some(()),
    );

    // 2. A second C bridge for the same robot is refused (exit 3).
    let mut dup = c_bridge(
        &iso,
        "realtime",
        &dir.join("dup"),
        &dir.join("dup.log"),
        &[],
    );
    let st = dup.wait(SOON);
    assert_eq!(
        st.code(),
        Some(3),
        "a second bridge must be refused (exit 3); output:\n{}",
        dup.output()
    );
    assert!(
        dup.output().contains("another plant or bridge owns robot")
            && dup.output().contains("OMM_BRIDGE_ERR_ROBOT_TAKEN"),
        "{}",
        dup.output()
    );

    // 3. The bridge stops (SIGTERM: exit 0, summary written) ⇒ the
    // controller holds, and keeps holding while no state arrives.
    stop(&mut b1);
    let p1 = plant_summary(&out1);
    assert_eq!(p1["mode"], "realtime", "{p1}");
    assert!(u(&p1, "states_answered") > 0, "{p1}");
    assert_eq!(u(&p1, "unmatched_commands"), 0, "{p1}");
    assert_eq!(u(&p1, "send_errors"), 0, "{p1}");
    mon.until_command("Hold after the bridge stopped", |c| {
        (c.mode == MODE_HOLD).then_some(())
    });
    let mut holds = 0;
    mon.until_command("(100 commands while the bridge is down)", |c| {
        assert_eq!(c.mode, MODE_HOLD, "must hold while no state arrives: {c:?}");
        holds += 1;
        (holds >= 100).then_some(())
    });

    // 4. The bridge comes back (seq from 1 again) ⇒ Run resumes.
    let out2 = dir.join("bridge2");
    let mut b2 = c_bridge(&iso, "realtime", &out2, &dir.join("bridge2.log"), &[]);
    let mut runs = 0;
    mon.until_command("Run again after the bridge returned (1000)", |c| {
        runs += u64::from(c.mode == MODE_RUN);
        (runs >= 1000).then_some(())
    });

    // 5. kill -9 of the controller ⇒ safe state after valid_until_ns.
    c1.kill9();
    mon.until_state("in the safe state after the controller was killed", |s| {
        (s.status & STATUS_SAFE_STATE != 0 && s.applied_command_seq == 0).then_some(())
    });

    // 6. A new controller starts (dead-node cleanup, no manual step) and
    // drives the bridge.
    let out_c2 = dir.join("ctl2");
    let mut c2 = controller(&iso, "realtime", &out_c2, &dir.join("c2.log"), &[]);
    let mut runs = 0;
    mon.until_command("Run from the new controller (1000)", |c| {
        runs += u64::from(c.mode == MODE_RUN);
        (runs >= 1000).then_some(())
    });
    mon.until_state("applying the new controller's Run commands", |s| {
        (s.status & STATUS_SAFE_STATE == 0 && s.applied_command_seq > 0).then_some(())
    });
    stop(&mut c2);
    let cs = read_json(&out_c2.join("controller").join("summary.json"));
    assert!(u(&cs, "run_cycles") > 0, "controller 2 never ran: {cs}");

    stop(&mut b2);
    let p2 = plant_summary(&out2);
    assert!(
        u(&p2, "stale_commands") > 0,
        "bridge 2 must count the killed controller's command expiring: {p2}"
    );
    assert!(
        u(&p2, "hold_commands") > 0,
        "bridge 2 started while the controller held: {p2}"
    );
    // Bridge 2 started while controller 1 held on bridge 1's last state: a
    // Hold sent after bridge 2's first state went out but before the
    // controller read it names bridge 1's seq, ahead of any bridge 2 has
    // published, and is counted as unmatched (seen once in a run). Nothing
    // else may be.
    assert!(u(&p2, "unmatched_commands") <= 1, "{p2}");
    assert!(
        b2.output().contains("stale"),
        "the bridge reports the stale commands at exit:\n{}",
        b2.output()
    );
}

/// Paced, both ways of owning the cycle: the C bridge (the runtime's paced
/// loop) and the C++ bridge (its own cycle on the port) each drive a paced
/// controller: states answered by their own commands, applied in Run, no
/// command for a state never published, no controller fault.
///
/// Both start orders, each made certain rather than left to the scheduler:
/// the C bridge joins a controller that is already holding (what a slow
/// first start of a freshly built bridge produced, issue 25: the
/// controller's start-up Holds name state 0, and the command service's
/// history hands the newest to the bridge, which once counted it as
/// unmatched); the controller joins a C++ bridge already publishing.
#[test]
fn c_and_cpp_bridges_drive_a_paced_controller() {
    let (c_exe, cpp_exe) = c_bridge_examples();
    for (tag, exe, controller_first) in [("cpaced", c_exe, true), ("cpppaced", cpp_exe, false)] {
        let iso = Isolation::new(tag);
        let dir = temp_dir(&format!("paced-{}", iso.robot));
        let mon = Monitor::new(&iso);
        let out_b = dir.join("bridge");
        let out_c = dir.join("ctl");
        let start_bridge = || {
            let mut p = Process::new(&exe);
            p.args(["--robot", &iso.robot, "--mode", "paced", "--out"])
                .arg(&out_b)
                .env(omm_shared::ipc::PREFIX_ENV, &iso.prefix);
            Spawned::start(tag, p, dir.join("bridge.log"))
        };
        let (mut b, mut c) = if controller_first {
            let c = controller(&iso, "paced", &out_c, &dir.join("c.log"), &[]);
            mon.until_command("(a start-up Hold before any state)", |c| {
                (c.mode == MODE_HOLD && c.state_seq == 0).then_some(())
            });
            (start_bridge(), c)
        } else {
            let b = start_bridge();
            mon.until_state("from the bridge", |_| Some(()));
            (
                b,
                controller(&iso, "paced", &out_c, &dir.join("c.log"), &[]),
            )
        };
        let mut runs = 0;
        mon.until_command("(1000 Run commands)", |c| {
            runs += u64::from(c.mode == MODE_RUN);
            (runs >= 1000).then_some(())
        });
        mon.until_state("applying a Run command", |s| {
            (s.status & STATUS_SAFE_STATE == 0 && s.applied_command_seq > 0).then_some(())
        });
        stop(&mut c);
        stop(&mut b);
        let s = plant_summary(&out_b);
        assert_eq!(s["mode"], "paced", "{tag}: {s}");
        assert!(u(&s, "states_answered") > 1000, "{tag}: {s}");
        assert_eq!(u(&s, "unmatched_commands"), 0, "{tag}: {s}");
        assert_eq!(u(&s, "send_errors"), 0, "{tag}: {s}");
        assert!(
            s["latency_ns"]["sense_to_actuate"]["count"].as_u64() > Some(0),
            "{tag}: {s}"
        );
        let cs = read_json(&out_c.join("controller").join("summary.json"));
        assert!(u(&cs, "run_cycles") > 1000, "{tag}: {cs}");
    }
}

/// The C++ example (port API, RAII wrapper) compiles with the system C++
/// compiler and runs a short lockstep exchange: every state answered.
#[test]
fn cpp_bridge_runs_a_lockstep_exchange() {
    let (_, cpp) = c_bridge_examples();
    let iso = Isolation::new("cpp");
    let dir = temp_dir(&format!("cppbridge-{}", iso.robot));
    let (out_c, out_b) = (dir.join("ctl"), dir.join("bridge"));
    let mut c = controller(
        &iso,
        "lockstep",
        &out_c,
        &dir.join("controller.log"),
        &["--duration", "1"],
    );
    let mut p = Process::new(cpp);
    p.args([
        "--robot",
        &iso.robot,
        "--mode",
        "lockstep",
        "--duration",
        "1",
        "--out",
    ])
    .arg(&out_b)
    .env(omm_shared::ipc::PREFIX_ENV, &iso.prefix);
    let mut b = Spawned::start("omm-cpp-bridge", p, dir.join("bridge.log"));
    both_finish(&mut b, &mut c);

    let s = plant_summary(&out_b);
    assert_eq!(s["api"], "port", "{s}");
    assert_eq!(u(&s, "states_published"), 1001, "{s}");
    assert_eq!(u(&s, "states_answered"), 1001, "{s}");
    assert_eq!(u(&s, "wait_timeouts"), 0, "{s}");
    assert_eq!(u(&s, "unmatched_commands"), 0, "{s}");
    assert_eq!(u(&s, "send_errors"), 0, "{s}");
    let cs = read_json(&out_c.join("controller").join("summary.json"));
    assert_eq!(u(&cs, "cycles"), 1001, "{cs}");
    assert_eq!(u(&cs, "seq_gaps"), 0, "{cs}");
    assert_eq!(u(&cs, "faults"), 0, "{cs}");
}

/// The C bridge refuses bad arguments with the field and the range (exit 2),
/// also those only the library checks (the robot name, the paced deadline).
#[test]
fn c_bridge_names_bad_arguments() {
    let (c, _) = c_bridge_examples();
    let run = |args: &[&str]| {
        let o = Process::new(&c)
            .args(args)
            .env(omm_shared::ipc::PREFIX_ENV, Isolation::new("cargs").prefix)
            .output()
            .expect("omm-c-bridge");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["--mode", "fast"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--mode must be one of lockstep, paced, realtime"),
        "{err}"
    );
    let (code, err) = run(&["--robot", "bad name"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("robot"), "{err}");
    let (code, err) = run(&["--robot", "x", "--mode", "paced", "--deadline-us", "1500"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("OMM_BRIDGE_ERR_CONFIG") && err.contains("deadline_ns = 1500000"),
        "{err}"
    );
}

/// The install story of docs/c-api.md: `plant/capi/install.sh PREFIX`, then
/// a C bridge built with `pkg-config --cflags --libs omm_bridge` (shared)
/// and the C++ one against the installed static library; both run.
#[test]
fn installed_library_builds_bridges_through_pkg_config() {
    let lib = omm_tests::capi_lib_dir();
    let root = omm_tests::repo_root();
    let prefix = temp_dir("capi-install").join("usr");
    let o = Process::new("bash")
        .arg(root.join("plant").join("capi").join("install.sh"))
        .arg(&prefix)
        .env("LIBDIR", &lib)
        .output()
        .expect("bash");
    assert!(
        o.status.success(),
        "install.sh: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "lib/libomm_bridge.so",
        "lib/libomm_bridge.a",
        "include/omm/omm_bridge.h",
        "include/omm/omm_bridge.hpp",
        "include/omm/omm_abi.h",
        "lib/pkgconfig/omm_bridge.pc",
    ] {
        assert!(prefix.join(f).is_file(), "{f} not installed");
    }
    let pc = |args: &[&str]| {
        let o = Process::new("pkg-config")
            .args(args)
            .arg("omm_bridge")
            .env("PKG_CONFIG_PATH", prefix.join("lib").join("pkgconfig"))
            .output()
            .expect("pkg-config (install pkg-config; .ci/run does)");
        assert!(
            o.status.success(),
            "pkg-config {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    let ex = root.join("examples").join("c-bridge");
    let libdir = pc(&["--variable=libdir"]).join("");
    let exe_c = prefix.join("my-c-bridge");
    let o = Process::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c11", "-O1"])
        .arg(format!("-I{}", ex.display()))
        .arg(ex.join("bridge.c"))
        .arg(ex.join("model.c"))
        .args(pc(&["--cflags", "--libs"]))
        .arg(format!("-Wl,-rpath,{libdir}"))
        .arg("-lm")
        .arg("-o")
        .arg(&exe_c)
        .output()
        .expect("cc");
    assert!(
        o.status.success(),
        "cc: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let exe_cpp = prefix.join("my-cpp-bridge");
    let model_o = prefix.join("model.o");
    let o = Process::new(std::env::var("CC").unwrap_or_else(|_| "cc".into()))
        .args(["-std=c11", "-O1", "-c"])
        .args(pc(&["--cflags"]))
        .arg(ex.join("model.c"))
        .arg("-o")
        .arg(&model_o)
        .output()
        .expect("cc");
    assert!(
        o.status.success(),
        "cc model.c: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = Process::new(std::env::var("CXX").unwrap_or_else(|_| "c++".into()))
        .args(["-std=c++17", "-O1"])
        .arg(format!("-I{}", ex.display()))
        .args(pc(&["--cflags"]))
        .arg(ex.join("cpp_bridge.cpp"))
        .arg(&model_o)
        .arg(format!("{libdir}/libomm_bridge.a"))
        .args([
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
            "-o",
        ])
        .arg(&exe_cpp)
        .output()
        .expect("c++");
    assert!(
        o.status.success(),
        "c++: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Both load and answer: a bad mode is named (exit 2).
    for exe in [&exe_c, &exe_cpp] {
        let o = Process::new(exe)
            .args(["--mode", "fast"])
            .output()
            .expect("bridge");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", exe.display());
        assert!(
            err.contains("--mode must be one of lockstep, paced, realtime"),
            "{err}"
        );
    }
}

/// Lockstep, `kill -9` of the controller at random points, with and without
/// its dead node cleaned up at once (as another process's start does): the
/// C bridge always takes a step in the safe state (zeros written, a
/// lockstep timeout counted) instead of pausing with the last `Run`
/// set-point in force (issue 25: the cleaned-up case paused without a
/// timeout).
#[test]
fn lockstep_kill_9_of_the_controller_always_reaches_the_safe_state() {
    c_bridge_examples();
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(7, |d| d.subsec_nanos() as u64);
    let mut rng = seed | 1;
    let mut next = move || {
        // xorshift64: a different kill point each run and each round.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for round in 0..4 {
        let iso = Isolation::new(&format!("lskill{round}"));
        let dir = temp_dir(&format!("lskill-{}", iso.robot));
        let mon = Monitor::new(&iso);
        let out_b = dir.join("bridge");
        let mut b = c_bridge(
            &iso,
            "lockstep",
            &out_b,
            &dir.join("bridge.log"),
            &["--lockstep-timeout", "0.2"],
        );
        let mut c = controller(&iso, "lockstep", &dir.join("ctl"), &dir.join("c.log"), &[]);
        mon.until_state("applying a Run command", |s| {
            (s.status & STATUS_SAFE_STATE == 0 && s.applied_command_seq > 0).then_some(())
        });
        let wait_ms = next() % 300;
        std::thread::sleep(Duration::from_millis(wait_ms));
        c.kill9();
        let cleaned = round % 2 == 1;
        if cleaned {
            omm_shared::ipc::cleanup_dead_nodes(&iso.iox_config());
        }
        mon.until_state(
            &format!(
                "in the safe state after kill -9 (round {round}, {wait_ms} ms, seed {seed}, cleaned {cleaned})"
            ),
            |s| (s.status & STATUS_SAFE_STATE != 0).then_some(()),
        );
        stop(&mut b);
        let s = plant_summary(&out_b);
        assert!(
            u(&s, "lockstep_timeouts") >= 1,
            "round {round} (cleaned {cleaned}): the last Run must time out: {s}"
        );
    }
}

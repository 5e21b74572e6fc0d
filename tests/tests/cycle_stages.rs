//! The cost of a cycle (issue 24), checked from the summaries of real
//! runs: the per-stage histograms of `omm-controller` and `omm-plant` add
//! up to their cycle work within the timer's floor, the controller's
//! read → publish histogram agrees with the stages it spans, and the
//! controller's memory is accounted for by owner.
//!
//! Behaviour only, never timing: the durations are run lengths and bounds
//! after which a test gives up; the checks compare the process's own
//! histograms with each other.

use omm_tests::{read_json, temp_dir, Isolation, Spawned};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const CONTROLLER: [&str; 8] = [
    "receive",
    "checks",
    "trajectory",
    "law",
    "publish",
    "record",
    "events",
    "status",
];
const PLANT: [&str; 5] = ["receive", "apply", "step", "publish", "record"];

fn spawn(iso: &Isolation, bin: &str, mode: &str, out: &Path, extra: &[&str]) -> Spawned {
    let mut c = iso.command(bin);
    c.args(["--robot", &iso.robot, "--mode", mode, "--out"])
        .arg(out)
        .args(extra);
    Spawned::start(bin, c, out.join(format!("{bin}.log")))
}

/// The smallest difference of two back-to-back `CLOCK_MONOTONIC` reads
/// here [ns] (what one stage boundary costs at least), at least 1.
fn timer_floor_ns() -> f64 {
    let mut best = u64::MAX;
    for _ in 0..10_000 {
        let a = omm_shared::ipc::monotonic_ns();
        let b = omm_shared::ipc::monotonic_ns();
        best = best.min(b - a);
    }
    best.max(1) as f64
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("'{k}' missing in {v}"))
}

/// The stage means add up to the work's mean within the floor (and the
/// histograms' 0.1 % quantisation of each); every stage has one value per
/// cycle. Returns the stages object.
fn check_stages(summary: &Value, names: &[&str], min_cycles: u64, floor: f64) -> Value {
    let st = summary["stages"].clone();
    let rows = st["stages"]
        .as_array()
        .unwrap_or_else(|| panic!("no stages in {summary}"));
    let got: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(got, names, "{st}");
    let work = &st["work"];
    let cycles = work["count"].as_u64().unwrap();
    assert!(cycles >= min_cycles, "only {cycles} cycles timed: {st}");
    let mut sum = 0.0;
    for r in rows {
        assert_eq!(
            r["count"].as_u64(),
            Some(cycles),
            "one value per cycle: {r}"
        );
        sum += f(r, "mean_ns");
    }
    let w = f(work, "mean_ns");
    assert!(w > 0.0, "{st}");
    let tol = floor.max(0.002 * w);
    assert!(
        (sum - w).abs() <= tol,
        "stage means add up to {sum} ns, the work's mean is {w} ns (tolerance {tol} ns): {st}"
    );
    assert!((f(&st, "sum_of_means_ns") - sum).abs() < 1e-6 * sum.max(1.0));
    st
}

fn mean_of(st: &Value, name: &str) -> f64 {
    st["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["name"] == name)
        .map(|r| f(r, "mean_ns"))
        .unwrap()
}

/// The controller's `compute` (read → publish) spans receive, checks,
/// trajectory and law: its mean equals theirs within the floor.
fn check_compute(ctl: &Value, st: &Value, floor: f64) {
    let compute = f(&ctl["latency_ns"]["compute"], "mean");
    let span: f64 = ["receive", "checks", "trajectory", "law"]
        .iter()
        .map(|n| mean_of(st, n))
        .sum();
    let tol = floor.max(0.003 * span) + 1.0;
    assert!(
        (compute - span).abs() <= tol,
        "compute mean {compute} ns vs receive..law {span} ns (tolerance {tol}): {st}"
    );
}

/// Every resident and locked KiB has an owner: the owners add up to
/// `VmRSS`, their mappings (when `mlockall` was granted) to `VmLck`.
fn check_memory(ctl: &Value) {
    let m = &ctl["memory"];
    let owners = m["owners"]
        .as_object()
        .unwrap_or_else(|| panic!("no memory breakdown in {ctl}"));
    for k in ["recorder_ring", "iceoryx2", "stacks", "heap", "program"] {
        assert!(owners.contains_key(k), "{k} missing: {m}");
    }
    assert!(
        owners["recorder_ring"]["rss_kb"].as_u64().unwrap() > 0,
        "{m}"
    );
    assert!(owners["iceoryx2"]["rss_kb"].as_u64().unwrap() > 0, "{m}");
    let rss = m["rss_kb"].as_u64().unwrap() as f64;
    let vm_rss = m["vm_rss_kb"].as_u64().unwrap() as f64;
    assert!((rss - vm_rss).abs() <= 0.05 * vm_rss, "{m}");
    // One malloc arena: no 64 MiB per-thread reserves.
    let reserve = owners["heap_reserve"]["size_kb"].as_u64().unwrap();
    assert!(reserve < 64 * 1024, "arena reserves of {reserve} KiB: {m}");
    if ctl["rt"]["memory_locked"]["granted"] == true {
        // VmLck counts whole locked mappings; the owners' mappings cover it.
        let mapped: u64 = owners
            .values()
            .map(|o| o["size_kb"].as_u64().unwrap())
            .sum();
        let vm_lck = m["vm_lck_kb"].as_u64().unwrap() as f64;
        assert!(
            (mapped as f64 - vm_lck).abs() <= 0.05 * vm_lck,
            "locked memory without an owner (owners' mappings {mapped} KiB, VmLck {vm_lck} KiB): {m}"
        );
    }
}

fn run(mode: &str, tag: &str) -> (Value, Value) {
    let iso = Isolation::new(tag);
    let out = temp_dir(&format!("cycle-stages-{mode}"));
    let mut p = spawn(&iso, "omm-plant", mode, &out, &["--duration", "6"]);
    std::thread::sleep(Duration::from_millis(300));
    let mut c = spawn(&iso, "omm-controller", mode, &out, &["--duration", "3"]);
    assert!(c.wait(Duration::from_secs(60)).success(), "{}", c.output());
    assert!(p.wait(Duration::from_secs(60)).success(), "{}", p.output());
    (
        read_json(&out.join("controller").join("summary.json")),
        read_json(&out.join("plant").join("summary.json")),
    )
}

#[test]
fn paced_stages_add_up_to_the_cycle_work_on_both_sides() {
    let _s = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let floor = timer_floor_ns();
    let (ctl, plant) = run("paced", "sp");
    let st = check_stages(&ctl, &CONTROLLER, 1_000, floor);
    check_compute(&ctl, &st, floor);
    assert!(mean_of(&st, "law") > 0.0, "{st}");
    assert_eq!(
        mean_of(&st, "events"),
        0.0,
        "paced drains events in receive"
    );
    let pst = check_stages(&plant, &PLANT, 1_000, floor);
    assert!(mean_of(&pst, "step") > 0.0 && mean_of(&pst, "publish") > 0.0);
    check_memory(&ctl);
}

#[test]
fn realtime_stages_add_up_to_the_cycle_work_on_both_sides() {
    let _s = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let floor = timer_floor_ns();
    let (ctl, plant) = run("realtime", "sr");
    let st = check_stages(&ctl, &CONTROLLER, 1_000, floor);
    check_compute(&ctl, &st, floor);
    assert!(mean_of(&st, "events") > 0.0, "{st}");
    check_stages(&plant, &PLANT, 1_000, floor);
}

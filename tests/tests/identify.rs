//! `omm identify` on records of the real `omm-plant` and `omm-controller`
//! in lockstep (issue 23): the exciting trajectory of `omm identify excite`
//! sent with `omm trajectory send`, identified from the plant's record, and
//! CTC run on the identified model.
//!
//! Behaviour only, never timing: time limits are generous bounds.

use omm_bench::simrun::{self, SimOptions};
use omm_shared::scenario::{ControllerKind, ParamsSpec, Scenario};
use omm_shared::RobotParams;
use omm_tests::{read_json, repo_root, temp_dir, Isolation, Spawned};
use std::path::{Path, PathBuf};
use std::time::Duration;

const CONFIG: &str = "defaults = true\nreference = \"trajectory\"\nstatus_rate_hz = 1000.0\n";

/// Runs plant + controller (AHC) in lockstep on `scenario` for `duration`
/// seconds; with `traj`, the controller follows that file sent by
/// `omm trajectory send`, else the scenario's sinusoids. Returns `out`.
fn record(tag: &str, scenario: &Path, traj: Option<&Path>, duration: f64) -> PathBuf {
    let iso = Isolation::new(tag);
    let out = temp_dir(&format!("ident-rec-{tag}"));
    let scen = scenario.to_str().unwrap();
    let mut plant = iso.plant(
        "lockstep",
        &out,
        &["--priority", "0", "--scenario", scen],
        "plant.log",
    );
    let mut c = iso.command("omm-controller");
    if traj.is_some() {
        std::fs::write(out.join("controller.toml"), CONFIG).unwrap();
        c.arg("--config").arg(out.join("controller.toml"));
    }
    c.args([
        "--robot",
        &iso.robot,
        "--mode",
        "lockstep",
        "--controller",
        "ahc",
    ])
    .args(["--scenario", scen])
    .args(["--priority", "0", "--cpu", "none", "--duration"])
    .arg(format!("{duration}"))
    .arg("--out")
    .arg(&out);
    let mut ctl = Spawned::start("omm-controller", c, out.join("controller.log"));
    if let Some(f) = traj {
        let o = iso
            .command("omm")
            .args(["trajectory", "send"])
            .arg(f)
            .args([
                "--robot",
                &iso.robot,
                "--start-in",
                "0.5",
                "--timeout",
                "60",
            ])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let cs = ctl.wait(Duration::from_secs(900));
    assert!(cs.success(), "controller: {cs:?}\n{}", ctl.output());
    plant.signal(libc::SIGTERM);
    plant.wait(Duration::from_secs(60));
    let s = read_json(&out.join("controller/summary.json"));
    if traj.is_some() {
        assert_eq!(s["reference"]["last_refused_seq"], 0, "{}", s["reference"]);
        assert!(
            s["reference"]["accepted"].as_u64().unwrap() >= 1,
            "{}",
            s["reference"]
        );
    }
    out
}

fn omm(args: &[&str]) -> std::process::Output {
    std::process::Command::new(omm_tests::bin_path("omm"))
        .args(args)
        .output()
        .unwrap()
}

fn excite(out: &Path) -> PathBuf {
    let f = out.join("excite.csv");
    let o = omm(&[
        "identify",
        "excite",
        "--duration",
        "60",
        "--out",
        f.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    f
}

/// `(value, se)` of the six link parameters and the JSON.
fn identify(rec: &Path, out: &Path, extra: &[&str]) -> (Vec<(f64, f64)>, serde_json::Value) {
    let p = out.join("ident.toml");
    let j = out.join("ident.json");
    let mut args = vec![
        "identify",
        rec.to_str().unwrap(),
        "--out",
        p.to_str().unwrap(),
        "--json",
        j.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = omm(&args);
    println!("{}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&j).unwrap()).unwrap();
    let names = [
        "link1.mass",
        "link2.mass",
        "link3.mass",
        "link1.inertia",
        "link2.inertia",
        "link3.inertia",
    ];
    let est = names
        .iter()
        .map(|n| {
            (
                v["parameters"][n]["value"].as_f64().unwrap(),
                v["parameters"][n]["se"].as_f64().unwrap(),
            )
        })
        .collect();
    (est, v)
}

fn truth() -> [f64; 6] {
    let p = RobotParams::actual();
    [
        p.link1.mass,
        p.link2.mass,
        p.link3.mass,
        p.link1.inertia,
        p.link2.inertia,
        p.link3.inertia,
    ]
}

/// CTC's arm RMS on the paper scenario with the given controller model.
fn ctc_rms(model: RobotParams) -> [f64; 3] {
    let mut s = Scenario::paper();
    s.controller.model = ParamsSpec::Table(Box::new(model));
    let opts = SimOptions {
        kind: ControllerKind::Ctc,
        duration_s: 30.0,
        learning_sign: -1.0,
        log_every: 1000,
    };
    let t = simrun::run(&s, &opts, |_| {}).unwrap();
    [
        t.rms_after_settle[3],
        t.rms_after_settle[4],
        t.rms_after_settle[5],
    ]
}

#[test]
fn ideal_sensors_no_disturbance_identify_within_1_percent_and_ctc_tracks_as_on_av() {
    let out = temp_dir("ident-ideal");
    let scen = out.join("ideal.toml");
    let base = std::fs::read_to_string(repo_root().join("config/paper.toml")).unwrap();
    let text = base.replace("amplitude = [3.0, 2.0, 1.0]", "amplitude = [0.0, 0.0, 0.0]");
    assert_ne!(text, base);
    std::fs::write(&scen, text).unwrap();
    let ex = excite(&out);
    let run = record("ideal", &scen, Some(&ex), 63.0);
    let (est, v) = identify(&run.join("plant/record.mcap"), &out, &[]);
    let tr = truth();
    for i in 0..6 {
        let rel = (est[i].0 - tr[i]).abs() / tr[i];
        println!(
            "param {i}: {} ± {} (AV {}), {:.3} %",
            est[i].0,
            est[i].1,
            tr[i],
            100.0 * rel
        );
        assert!(
            rel < 0.01,
            "parameter {i}: {} vs AV {} ({:.3} %)",
            est[i].0,
            tr[i],
            100.0 * rel
        );
    }
    assert!(v["cond"].as_f64().unwrap() < 1000.0);
    // The controller on the identified model: CTC within 1.5× of CTC on AV.
    let ident = RobotParams::from_toml_file(&out.join("ident.toml")).unwrap();
    let on_ident = ctc_rms(ident);
    let on_av = ctc_rms(RobotParams::actual());
    let on_nv = ctc_rms(RobotParams::nominal());
    println!("CTC arm RMS: identified {on_ident:?}, AV {on_av:?}, NV {on_nv:?}");
    for j in 0..3 {
        assert!(
            on_ident[j] <= 1.5 * on_av[j],
            "joint {j}: {} vs {}",
            on_ident[j],
            on_av[j]
        );
    }
    // The same record's controller side gives the same answer.
    let (est_c, _) = identify(&run.join("controller/record.mcap"), &out, &[]);
    for i in 0..6 {
        assert!(
            (est_c[i].0 - tr[i]).abs() / tr[i] < 0.01,
            "controller record, parameter {i}: {}",
            est_c[i].0
        );
    }
}

#[test]
fn realistic_sensors_and_the_paper_disturbance_identify_within_5_percent() {
    let out = temp_dir("ident-real");
    let scen = repo_root().join("config/realistic.toml");
    let ex = excite(&out);
    let run = record("real", &scen, Some(&ex), 63.0);
    let (est, v) = identify(&run.join("plant/record.mcap"), &out, &[]);
    // realistic.toml: every command acts one period late.
    assert_eq!(v["delay"], 1, "{v}");
    let tr = truth();
    let mut covered = 0;
    for i in 0..6 {
        let rel = (est[i].0 - tr[i]).abs() / tr[i];
        let z = (est[i].0 - tr[i]).abs() / est[i].1;
        println!(
            "param {i}: {} ± {} (AV {}), {:.3} %, |error|/se = {z:.2}",
            est[i].0,
            est[i].1,
            tr[i],
            100.0 * rel
        );
        assert!(
            rel < 0.05,
            "parameter {i}: {} vs AV {} ({:.2} %)",
            est[i].0,
            tr[i],
            100.0 * rel
        );
        if z <= 3.0 {
            covered += 1;
        }
    }
    // Standard errors cover the truth within three standard errors (measured
    // in the run that set this bound: |error|/se = 0.27, 0.43, 0.06, 0.74,
    // 2.39, 0.19; two standard errors cover five of the six).
    assert_eq!(covered, 6, "{est:?}");
    // Huber gives the same within the standard errors' order.
    let (eh, _) = identify(&run.join("plant/record.mcap"), &out, &["--huber"]);
    for i in 0..6 {
        assert!(
            (eh[i].0 - tr[i]).abs() / tr[i] < 0.05,
            "huber {i}: {}",
            eh[i].0
        );
    }
}

#[test]
fn a_record_of_the_paper_sinusoids_is_refused_as_poorly_excited() {
    let out = temp_dir("ident-paper");
    let run = record("paper", &repo_root().join("config/paper.toml"), None, 30.0);
    let p = out.join("p.toml");
    let o = omm(&[
        "identify",
        run.join("plant/record.mcap").to_str().unwrap(),
        "--out",
        p.to_str().unwrap(),
        // The start-up swing from q(0) to q_d(0) is not the sinusoids.
        "--from",
        "10",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    println!("{e}");
    assert!(!o.status.success());
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("poorly excited") && e.contains("theta"), "{e}");
    assert!(!p.exists());
}

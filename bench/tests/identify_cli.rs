//! `omm identify` on synthetic records: controller records written with the
//! recorder's own writer, whose states follow an exciting trajectory exactly
//! and whose torques are the model's inverse dynamics plus the plant's
//! friction form. Checks the whole pipeline (read, filter, fit, TOML,
//! report) and every error path: each exits non-zero with one line.

use nalgebra::Vector6;
use omm_bench::ident::excite::{self, Fourier, Limits};
use omm_bench::ident::regressor::Geometry;
use omm_shared::abi::{MODE_HOLD, MODE_RUN};
use omm_shared::record::file::{ChannelSpec, RecordWriter, RunInfo};
use omm_shared::record::{
    ControllerCycle, PlainRecord, TrajectoryEvent, CYCLE_FRESH, CYCLE_RECEIVED,
};
use omm_shared::scenario::{ArmFriction, Scenario};
use omm_shared::{Model, ModelData, RobotParams};
use std::path::{Path, PathBuf};
use std::process::Command;

fn omm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_omm"))
}

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("omm-ident-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_info() -> RunInfo {
    let mut info = RunInfo::default();
    info.metadata
        .insert("program".into(), "omm-controller".into());
    info.metadata.insert("period_ns".into(), "1000000".into());
    info.metadata.insert(
        "scenario_toml".into(),
        toml::to_string(&Scenario::paper()).unwrap(),
    );
    info
}

fn exciting() -> Fourier {
    let g = Geometry::of(&RobotParams::nominal());
    let lim = Limits {
        lo: [-100.0; 6],
        hi: [100.0; 6],
        max_rate: [2.0, 2.0, 2.0, 3.0, 3.0, 3.0],
    };
    excite::design(&g, Scenario::paper().initial.q, 10.0, 5, 1, &lim, 300).0
}

/// Writes a controller record of `seconds` of motion `f(t)` with the
/// torques of `params` and `fr` (scaled by `sign`); `nan_at` puts a NaN
/// into that cycle's state.
fn synth(
    path: &Path,
    seconds: f64,
    f: impl Fn(f64) -> ([f64; 6], [f64; 6], [f64; 6]),
    params: &RobotParams,
    fr: &ArmFriction,
    sign: f64,
    nan_at: Option<u64>,
) {
    let mut w =
        RecordWriter::create(path, &[ChannelSpec::of::<ControllerCycle>()], &run_info()).unwrap();
    let model = Model::new(params);
    let mut d = ModelData::new();
    let dt = 0.001;
    let n = (seconds / dt) as u64;
    for k in 0..n {
        let t = k as f64 * dt;
        let (q, _, _) = f(t);
        // The command acts over [t, t + dt): the torque at its middle.
        let (qm, qdm, qddm) = f(t + 0.5 * dt);
        model.compute(&Vector6::from(qm), &Vector6::from(qdm), &mut d);
        let tau = d.m * Vector6::from(qddm) + d.c * Vector6::from(qdm);
        let fric = fr.torque(&[qdm[3], qdm[4], qdm[5]]);
        let mut c = ControllerCycle::zeroed();
        c.seq = k + 1;
        c.flags = CYCLE_RECEIVED | CYCLE_FRESH;
        c.state.seq = k + 1;
        c.state.sim_time_ns = k * 1_000_000;
        c.state.q = q;
        if nan_at == Some(k + 1) {
            c.state.q[4] = f64::NAN;
        }
        c.command.mode = if k < 10 { MODE_HOLD } else { MODE_RUN };
        c.command.arm_torque = core::array::from_fn(|i| sign * (tau[3 + i] + fric[i]));
        w.write(0, 1_000_000_000 + k * 1_000_000, c.as_bytes())
            .unwrap();
    }
    w.finish().unwrap();
}

fn ident(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let o = omm().arg("identify").args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// One clear line on stderr, exit status 1.
fn assert_one_line_error(ok: bool, stderr: &str, contains: &[&str]) {
    assert!(!ok, "expected failure, got success; stderr: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line expected: {stderr}");
    for c in contains {
        assert!(stderr.contains(c), "'{c}' not in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn an_exact_synthetic_record_gives_back_the_parameters() {
    let d = dir("exact");
    let f = exciting();
    let rec = d.join("rec.mcap");
    let truth = RobotParams::actual();
    let fr = ArmFriction::paper();
    synth(&rec, 40.0, |t| f.eval(t), &truth, &fr, 1.0, None);
    let out = d.join("p.toml");
    let json = d.join("p.json");
    let rep = d.join("report");
    let (ok, stdout, stderr) = ident(&[
        rec.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
        "--report".as_ref(),
        rep.as_os_str(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    println!("{stdout}");
    let p = RobotParams::from_toml_file(&out).unwrap();
    let est = [
        p.link1.mass,
        p.link2.mass,
        p.link3.mass,
        p.link1.inertia,
        p.link2.inertia,
        p.link3.inertia,
    ];
    let tru = omm_bench::ident::regressor::rod_params(&truth);
    for i in 0..6 {
        let rel = (est[i] - tru[i]).abs() / tru[i];
        assert!(
            rel < 2e-3,
            "parameter {i}: {} vs {} ({rel})",
            est[i],
            tru[i]
        );
    }
    // The platform is not identifiable: the prior's (the record's controller model, NV).
    assert_eq!(p.platform, RobotParams::nominal().platform);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["delay"], 0);
    let fc1 = j["parameters"]["theta1.Fc"]["value"].as_f64().unwrap();
    let fs1 = j["parameters"]["theta1.Fs"]["value"].as_f64().unwrap();
    assert!(
        (fc1 - 1.25).abs() < 0.02 && (fs1 - 2.5).abs() < 0.05,
        "{fc1} {fs1}"
    );
    assert!(rep.join("report.md").exists() && rep.join("torque_theta2.png").exists());
    // `omm model --params` takes the file.
    let o = omm()
        .args(["model", "--q", "0,0,0,0.1,0.2,0.3", "--params"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn every_bad_input_exits_non_zero_with_one_line() {
    let d = dir("bad");
    let f = exciting();
    let out = d.join("p.toml");
    let truth = RobotParams::actual();
    let fr = ArmFriction::paper();
    let o = out.as_os_str();

    // Physically inconsistent: the torques' sign flipped gives negative masses.
    let neg = d.join("neg.mcap");
    synth(&neg, 30.0, |t| f.eval(t), &truth, &fr, -1.0, None);
    let (ok, _, e) = ident(&[neg.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["physically inconsistent", "mass"]);
    assert!(!out.exists(), "nothing written on refusal");

    // The paper's sinusoids: poorly excited, naming the parameters.
    let paper = d.join("paper.mcap");
    let tr = Scenario::paper().trajectory;
    synth(
        &paper,
        30.0,
        |t| {
            let x = tr.eval(t);
            (x.q, x.qd, x.qdd)
        },
        &truth,
        &fr,
        1.0,
        None,
    );
    let (ok, _, e) = ident(&[paper.as_os_str(), "--out".as_ref(), o]);
    // One frequency per joint at ≤ 0.3 rad/s: sgn(θ̇) and sgn(θ̇) e^(−|θ̇|)
    // are nearly proportional, so Coulomb and Stribeck cannot be told apart.
    assert_one_line_error(
        ok,
        &e,
        &[
            "poorly excited",
            "cannot tell apart",
            "theta1.Fc",
            "theta1.Fs",
        ],
    );
    println!("paper: {e}");

    // Too short.
    let short = d.join("short.mcap");
    synth(&short, 1.5, |t| f.eval(t), &truth, &fr, 1.0, None);
    let (ok, _, e) = ident(&[short.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["too short"]);

    // A non-finite sample.
    let nan = d.join("nan.mcap");
    synth(&nan, 30.0, |t| f.eval(t), &truth, &fr, 1.0, Some(5000));
    let (ok, _, e) = ident(&[nan.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["non-finite", "5000"]);

    // No state channel.
    let none = d.join("none.mcap");
    let w =
        RecordWriter::create(&none, &[ChannelSpec::of::<TrajectoryEvent>()], &run_info()).unwrap();
    w.finish().unwrap();
    let (ok, _, e) = ident(&[none.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["no states", "/controller/cycle"]);

    // Not a file, not MCAP.
    let (ok, _, e) = ident(&[d.join("missing.mcap").as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["missing.mcap"]);
    let txt = d.join("x.mcap");
    std::fs::write(&txt, "hello, not a record").unwrap();
    let (ok, _, e) = ident(&[txt.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["not an MCAP file"]);

    // Damaged: bytes changed inside a chunk.
    let good = d.join("good.mcap");
    synth(&good, 30.0, |t| f.eval(t), &truth, &fr, 1.0, None);
    let mut bytes = std::fs::read(&good).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let dam = d.join("damaged.mcap");
    std::fs::write(&dam, &bytes).unwrap();
    let (ok, _, e) = ident(&[dam.as_os_str(), "--out".as_ref(), o]);
    assert_one_line_error(ok, &e, &["damaged"]);

    // Truncated to its first chunks: too little left.
    let bytes = std::fs::read(&good).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 20]).unwrap();
    let (ok, _, e) = ident(&[cut.as_os_str(), "--out".as_ref(), o]);
    assert!(!ok, "{e}");
    let lines: Vec<&str> = e.lines().filter(|l| !l.starts_with("note:")).collect();
    assert_eq!(lines.len(), 1, "{e}");
    assert!(e.contains("too short") || e.contains("cut.mcap"), "{e}");
}

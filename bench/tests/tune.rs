//! `omm tune`: on a small budget it improves a deliberately bad starting
//! point, and the same seed gives the same result (the library and the
//! command line).

use omm_bench::tune::{tune, TuneOptions};
use omm_shared::scenario::{ControllerKind, GainSpec, Scenario};
use std::path::PathBuf;
use std::process::Command;

/// The realistic scenario with a TDE tuned badly: soft gains and an `M̄`
/// ten times too small on every joint.
fn bad() -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/realistic.toml");
    let mut s = Scenario::from_toml_file(&path).unwrap();
    s.controller.kp2 = GainSpec::Scalar(10.0);
    s.controller.kd2 = GainSpec::Scalar(4.0);
    s.controller.tde.mbar = [0.005, 0.005, 0.001];
    s.controller.tde.accel_filter_hz = 20.0;
    s.duration_s = 14.0;
    s.settle_s = 6.0;
    s
}

fn opts(seed: u64) -> TuneOptions {
    TuneOptions {
        kind: ControllerKind::Tde,
        budget: 12,
        seed,
        duration_s: 14.0,
        perturb: 0.3,
        torque_weight: 0.25,
    }
}

#[test]
fn a_small_budget_improves_a_bad_start_and_a_seed_repeats() {
    let s = bad();
    let a = tune(&s, &opts(3), &|_, _| {}).unwrap();
    assert_eq!(a.evaluated.len(), 12);
    let (start, best) = (a.start().score, a.best().score);
    // The start is bad enough to diverge on some plant (score +∞), or at
    // least to be clearly beaten.
    assert!(best.is_finite(), "{best}");
    assert!(best < start - 0.1, "best {best} vs start {start}");
    // Deterministic for a seed; another seed searches elsewhere.
    let b = tune(&s, &opts(3), &|_, _| {}).unwrap();
    for (x, y) in a.evaluated.iter().zip(&b.evaluated) {
        assert_eq!(x.x, y.x);
        assert_eq!(x.score.to_bits(), y.score.to_bits());
    }
    assert_eq!(a.tuned, b.tuned);
    let c = tune(&s, &opts(4), &|_, _| {}).unwrap();
    assert_ne!(a.evaluated[1].x, c.evaluated[1].x);
    // The tuned scenario loads and carries the best point.
    let tuned: Scenario = a.tuned.clone().try_into().unwrap();
    tuned.validate().unwrap();
    assert_eq!(
        tuned.controller.kp2,
        GainSpec::Scalar(a.best().x[0]),
        "kp2 is the first parameter"
    );
}

#[test]
fn the_command_writes_the_tuned_toml_and_the_report() {
    let dir = std::env::temp_dir().join(format!("omm-tune-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let start = dir.join("bad.toml");
    std::fs::write(&start, toml::to_string(&bad()).unwrap()).unwrap();
    let run = |out: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_omm"))
            .args(["tune"])
            .arg(&start)
            .args([
                "--controller",
                "tde",
                "--budget",
                "4",
                "--seed",
                "9",
                "--out",
            ])
            .arg(dir.join(out))
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(
            o.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        stdout
    };
    let out1 = run("a");
    run("b");
    assert!(out1.contains("best score"), "{out1}");
    let t1 = std::fs::read_to_string(dir.join("a/tuned.toml")).unwrap();
    let t2 = std::fs::read_to_string(dir.join("b/tuned.toml")).unwrap();
    // Same seed, same tuned file (the comment line names the out dir).
    assert_eq!(
        t1.lines().skip(1).collect::<Vec<_>>(),
        t2.lines().skip(1).collect::<Vec<_>>()
    );
    Scenario::from_toml_str(&t1, "tuned.toml").unwrap();
    let report = std::fs::read_to_string(dir.join("a/report.md")).unwrap();
    for s in [
        "## Best point",
        "## Trade-off",
        "## Sensitivity",
        "controller.tde.mbar[2]",
    ] {
        assert!(report.contains(s), "no '{s}' in {report}");
    }
    // A usage error exits 2 and names the argument.
    let o = Command::new(env!("CARGO_BIN_EXE_omm"))
        .args(["tune", "paper", "--controller", "pid", "--out"])
        .arg(dir.join("c"))
        .output()
        .unwrap();
    assert_ne!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--controller"));
    let _ = std::fs::remove_dir_all(&dir);
}

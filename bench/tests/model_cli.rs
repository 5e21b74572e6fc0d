//! `omm model` end to end: spawns the built `omm` binary, parses its JSON,
//! and checks it against values computed by hand, plus the error paths.

use serde_json::Value;
use std::process::{Command, Output};

fn omm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_omm"))
        .args(args)
        .output()
        .expect("spawn omm")
}

/// Runs `omm model ARGS`, expects success and one JSON object.
fn model_json(args: &[&str]) -> Value {
    let mut all = vec!["model"];
    all.extend_from_slice(args);
    let out = omm(&all);
    assert!(
        out.status.success(),
        "omm {all:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("stdout is one JSON value");
    assert!(v.is_object());
    v
}

fn vector(v: &Value, key: &str, n: usize) -> Vec<f64> {
    let a = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is not an array"));
    assert_eq!(a.len(), n, "{key} length");
    a.iter().map(|x| x.as_f64().expect("number")).collect()
}

fn matrix(v: &Value, key: &str, rows: usize, cols: usize) -> Vec<Vec<f64>> {
    let a = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is not an array"));
    assert_eq!(a.len(), rows, "{key} rows");
    a.iter()
        .enumerate()
        .map(|(i, r)| {
            let r = r.as_array().expect("row is an array");
            assert_eq!(r.len(), cols, "{key} row {i} length");
            r.iter().map(|x| x.as_f64().expect("number")).collect()
        })
        .collect()
}

fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got}, want {want} (tol {tol})"
    );
}

/// Runs `omm model ARGS`, expects failure with one stderr line containing `needle`.
fn expect_error(args: &[&str], needle: &str) {
    let mut all = vec!["model"];
    all.extend_from_slice(args);
    let out = omm(&all);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "omm {all:?} should fail");
    assert!(
        out.stdout.is_empty(),
        "no JSON on failure: {:?}",
        out.stdout
    );
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one-line error, got {err:?}"
    );
    assert!(err.contains(needle), "error {err:?} should name {needle:?}");
}

const ZERO6: &str = "0,0,0,0,0,0";

#[test]
fn golden_all_zero_state_nominal() {
    let v = model_json(&["--q", ZERO6]);
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(keys.len(), 6, "exactly six keys: {keys:?}");

    // TABLE I NV: m0 = 60, (m, l, I about the proximal joint) =
    // (5, 0.25, 0.1042), (3, 0.35, 0.1225), (2, 0.21, 0.0294); I0 = 3.072.
    // Centre-of-mass inertias Ic = I − m l²/4:
    //   Ic1 = 0.1042 − 5·0.0625/4  = 0.1042 − 0.078125 = 0.026075
    //   Ic2 = 0.1225 − 3·0.1225/4  = 0.1225 − 0.091875 = 0.030625
    //   Ic3 = 0.0294 − 2·0.0441/4  = 0.0294 − 0.02205  = 0.00735
    // All angles 0, arm mounted at C: every link COM lies on the x axis at
    //   c1 = l1/2 = 0.125, c2 = l1 + l2/2 = 0.425, c3 = l1 + l2 + l3/2 = 0.705,
    // so rotations move COMs only along y, with levers (θb, θ1, θ2, θ3):
    //   link1 [0.125, 0.125, 0,     0    ]
    //   link2 [0.425, 0.425, 0.175, 0    ]
    //   link3 [0.705, 0.705, 0.455, 0.105]
    // M[0][0] = M[1][1] = 60 + 5 + 3 + 2 = 70; x couples to nothing.
    // M[1][θb] = M[1][θ1] = 5·0.125 + 3·0.425 + 2·0.705 = 0.625 + 1.275 + 1.41 = 3.31
    // M[1][θ2] = 3·0.175 + 2·0.455 = 0.525 + 0.91 = 1.435
    // M[1][θ3] = m3 l3/2 = 2·0.105 = 0.21
    // M[θ1][θ1] = Σ m c² + Σ Ic = 0.078125 + 0.541875 + 0.99405 + 0.06405 = 1.6781
    // M[θ1][θ2] = 3·0.425·0.175 + Ic2 + 2·0.705·0.455 + Ic3
    //           = 0.223125 + 0.030625 + 0.64155 + 0.00735 = 0.90265
    // M[θ1][θ3] = 2·0.705·0.105 + Ic3 = 0.14805 + 0.00735 = 0.1554
    // M[θ2][θ2] = I2 + m3 (l2 + l3/2)² + Ic3 = 0.1225 + 2·0.455² + 0.00735 = 0.5439
    // M[θ2][θ3] = 2·0.455·0.105 + Ic3 = 0.09555 + 0.00735 = 0.1029
    // M[θ3][θ3] = I3 (about joint 3) = 0.0294
    // θb turns the arm about the same point as θ1 (mount at C), so its row
    // equals θ1's, plus the platform on the diagonal:
    // M[θb][θb] = I0 + M[θ1][θ1] = 3.072 + 1.6781 = 4.7501.
    let want_m = [
        [70.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 70.0, 3.31, 3.31, 1.435, 0.21],
        [0.0, 3.31, 4.7501, 1.6781, 0.90265, 0.1554],
        [0.0, 3.31, 1.6781, 1.6781, 0.90265, 0.1554],
        [0.0, 1.435, 0.90265, 0.90265, 0.5439, 0.1029],
        [0.0, 0.21, 0.1554, 0.1554, 0.1029, 0.0294],
    ];
    let m = matrix(&v, "mass_matrix", 6, 6);
    for i in 0..6 {
        for j in 0..6 {
            assert_close(m[i][j], want_m[i][j], 1e-12, &format!("M[{i}][{j}]"));
        }
    }

    // q̇ = 0: C(q, 0) = 0, G = 0 (planar), bias = C q̇ + G = 0.
    for (i, r) in matrix(&v, "coriolis", 6, 6).iter().enumerate() {
        for (j, c) in r.iter().enumerate() {
            assert_eq!(*c, 0.0, "C[{i}][{j}]");
        }
    }
    assert!(vector(&v, "gravity", 6).iter().all(|g| *g == 0.0));
    assert!(vector(&v, "bias", 6).iter().all(|b| *b == 0.0));

    // J0 at θb = 0, η = 0, eq. (2), with r = 0.1, d = 0.05, D = 0.2, β_i = α_i:
    //   rolling row  [−cos α/r, −sin α/r, −(D/r) sin η = 0]
    //   steering row [ sin α/d, −cos α/d, −(D/d) cos η − 1 = −4 − 1 = −5]
    // α = 0:      [−10, 0, 0],              [0, −20, −5]
    // α = −2π/3:  [5, 5√3 = 8.660254, 0],   [−10√3 = −17.320508, 10, −5]
    // α = 2π/3:   [5, −5√3, 0],             [10√3, 10, −5]
    let s3 = 3f64.sqrt();
    let want_j = [
        [-10.0, 0.0, 0.0],
        [0.0, -20.0, -5.0],
        [5.0, 5.0 * s3, 0.0],
        [-10.0 * s3, 10.0, -5.0],
        [5.0, -5.0 * s3, 0.0],
        [10.0 * s3, 10.0, -5.0],
    ];
    let j = matrix(&v, "wheel_jacobian", 6, 3);
    for i in 0..6 {
        for k in 0..3 {
            assert_close(j[i][k], want_j[i][k], 1e-12, &format!("J0[{i}][{k}]"));
        }
    }

    // Columns of J0 are orthogonal here: J0ᵀJ0 = diag(100+25+300+25+300,
    // 400+75+100+75+100, 25·3) = diag(750, 750, 75), so
    // J0⁺ = (J0ᵀJ0)⁻¹ J0ᵀ = diag(1/750, 1/750, 1/75) J0ᵀ.
    let p = matrix(&v, "wheel_jacobian_pinv", 3, 6);
    let scale = [1.0 / 750.0, 1.0 / 750.0, 1.0 / 75.0];
    for k in 0..3 {
        for i in 0..6 {
            let want = scale[k] * want_j[i][k];
            assert_close(p[k][i], want, 1e-12, &format!("J0⁺[{k}][{i}]"));
        }
    }
    // J0⁺ J0 = I₃ (with the printed numbers).
    for a in 0..3 {
        for b in 0..3 {
            let s: f64 = (0..6).map(|i| p[a][i] * j[i][b]).sum();
            let want = if a == b { 1.0 } else { 0.0 };
            assert_close(s, want, 1e-12, &format!("(J0⁺J0)[{a}][{b}]"));
        }
    }
}

#[test]
fn bias_is_coriolis_times_qd_at_a_moving_state() {
    let qd = [0.3, -0.2, 0.5, 1.0, -0.7, 0.4];
    let qd_text = qd.map(|x| x.to_string()).join(",");
    let v = model_json(&[
        "--params",
        "actual",
        "--q=-1.5,2,0.5,1,-1,0.25",
        "--qd",
        &qd_text,
        "--eta",
        "0.1,-0.2,0.3",
    ]);
    let c = matrix(&v, "coriolis", 6, 6);
    let bias = vector(&v, "bias", 6);
    let g = vector(&v, "gravity", 6);
    let norm: f64 = c.iter().flatten().map(|x| x * x).sum::<f64>().sqrt();
    assert!(
        norm > 1e-3,
        "C(q, q̇) must not vanish for q̇ ≠ 0, ‖C‖ = {norm}"
    );
    for i in 0..6 {
        let cq: f64 = (0..6).map(|k| c[i][k] * qd[k]).sum();
        assert_close(bias[i], cq + g[i], 1e-12, &format!("bias[{i}]"));
    }
    // The mass matrix stays symmetric, and J0⁺ J0 = I at an arbitrary β, η.
    let m = matrix(&v, "mass_matrix", 6, 6);
    for i in 0..6 {
        for k in 0..6 {
            assert_close(m[i][k], m[k][i], 1e-12, &format!("M symmetric [{i}][{k}]"));
        }
    }
    let j = matrix(&v, "wheel_jacobian", 6, 3);
    let p = matrix(&v, "wheel_jacobian_pinv", 3, 6);
    for a in 0..3 {
        for b in 0..3 {
            let s: f64 = (0..6).map(|i| p[a][i] * j[i][b]).sum();
            assert_close(s, if a == b { 1.0 } else { 0.0 }, 1e-12, "J0⁺J0");
        }
    }
}

#[test]
fn actual_preset_changes_the_mass() {
    // TABLE I AV: 100 + 5.5 + 3.5 + 2.5 = 111.5 kg.
    let m = matrix(
        &model_json(&["--params", "actual", "--q", ZERO6]),
        "mass_matrix",
        6,
        6,
    );
    assert_close(m[0][0], 111.5, 1e-12, "AV total mass");
}

#[test]
fn negative_numbers_with_a_space_work() {
    let v = model_json(&[
        "--q",
        "-1,-2,-0.5,0,0,0",
        "--qd",
        "-1,0,0,0,0,0",
        "--eta",
        "-0.1,0,0",
    ]);
    assert!(v["mass_matrix"].is_array());
}

#[test]
fn wrong_count_names_the_argument() {
    expect_error(
        &["--q", "1,2,3,4,5"],
        "--q: expected 6 comma-separated numbers, got 5",
    );
    expect_error(&["--q", ZERO6, "--qd", "1,2,3,4,5,6,7"], "--qd");
    expect_error(&["--q", ZERO6, "--eta", "1,2"], "--eta");
}

#[test]
fn non_number_names_the_argument() {
    expect_error(&["--q", "1,2,x,4,5,6"], "--q");
    expect_error(&["--q", ZERO6, "--qd", "0,0,0,0,0,"], "--qd");
}

#[test]
fn non_finite_names_the_argument() {
    expect_error(&["--q", "0,0,nan,0,0,0"], "--q");
    expect_error(&["--q", ZERO6, "--eta", "inf,0,0"], "--eta");
}

#[test]
fn missing_q_names_the_argument() {
    expect_error(&[], "--q");
}

#[test]
fn missing_file_names_the_argument() {
    expect_error(
        &["--params", "/nonexistent/robot.toml", "--q", ZERO6],
        "--params",
    );
}

#[test]
fn unknown_preset_names_the_argument() {
    expect_error(
        &["--params", "nominl", "--q", ZERO6],
        "--params: unknown preset 'nominl'",
    );
}

#[test]
fn params_file_with_an_invalid_field_names_the_field() {
    let good = "\
[platform]
mass = 60.0
radius = 0.32
inertia = 3.072

[link1]
mass = 5.0
length = 0.25
inertia = 0.1042

[link2]
mass = 3.0
length = 0.35
inertia = 0.1225

[link3]
mass = 2.0
length = 0.21
inertia = 0.0294

[wheels]
r = 0.1
d = 0.05
D = 0.2
";
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    let ok = dir.join("model_cli_nominal.toml");
    std::fs::write(&ok, good).unwrap();
    // The file with the nominal values reproduces the preset.
    let from_file = model_json(&[
        "--params",
        ok.to_str().unwrap(),
        "--q",
        "0.1,0.2,0.3,0.4,0.5,0.6",
    ]);
    let from_preset = model_json(&["--params", "nominal", "--q", "0.1,0.2,0.3,0.4,0.5,0.6"]);
    assert_eq!(from_file, from_preset);

    let bad = dir.join("model_cli_bad_link2.toml");
    let text = good.replace("[link2]\nmass = 3.0", "[link2]\nmass = -1.0");
    assert_ne!(text, good);
    std::fs::write(&bad, text).unwrap();
    expect_error(
        &["--params", bad.to_str().unwrap(), "--q", ZERO6],
        "link2.mass",
    );
    expect_error(
        &["--params", bad.to_str().unwrap(), "--q", ZERO6],
        "--params",
    );
}

#[test]
fn unknown_option_is_one_line() {
    expect_error(&["--q", ZERO6, "--bogus"], "--bogus");
}

#[test]
fn run_rejects_bad_arguments_in_one_line_before_starting_anything() {
    // `omm run` itself is exercised end to end in tests/tests/e2e.rs; here
    // only its argument checks, which fail before any process is started.
    for (args, needle) in [
        (&["run", "--mode", "bogus"][..], "--mode"),
        (&["run", "--controller", "pid"][..], "--controller"),
        (&["run", "--duration", "-1"][..], "--duration"),
    ] {
        let out = omm(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "omm {args:?} should fail");
        assert_eq!(err.trim_end().lines().count(), 1, "{err:?}");
        assert!(err.contains(needle), "{err:?} should name {needle}");
    }
}

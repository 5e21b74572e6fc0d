//! Smoke test of `omm bench`: a very short run (2 s per quantity, 1 s
//! windows) must produce the table, one parseable `.hgrm` per measured
//! quantity and decodable PNG plots — so the benchmark cannot rot.
//!
//! It asserts **no timing** (`docs/timing.md`: timing is measured in `omm bench`, never asserted): only that the outputs
//! exist, parse and are consistent with each other. cyclictest and
//! stress-ng are optional: their rows are expected only when they are on
//! PATH. Isolated from other tests by a unique `OMM_IOX_PREFIX` and robot
//! name. It runs from inside the repository without `--update-results` and
//! checks that the tracked `bench/RESULTS.md` is left as it was: results go
//! only to `--out`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Builds `omm-plant` and `omm-controller` next to `omm` (cargo builds
/// other packages' binaries for a test only when those packages have
/// integration tests). `OMM_TEST_NO_BUILD=1` skips this.
fn build_sibling_binaries(profile_dir: &Path) {
    if std::env::var_os("OMM_TEST_NO_BUILD").is_some() {
        return;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut cmd = Command::new(cargo);
    cmd.current_dir(&root)
        .args(["build", "--bins", "-p", "omm-plant", "-p", "omm-controller"]);
    match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("release") => {
            cmd.arg("--release");
        }
        Some("debug") | None => {}
        Some(other) => {
            cmd.args(["--profile", other]);
        }
    }
    let out = cmd.output().expect("running cargo build");
    assert!(
        out.status.success(),
        "building omm-plant and omm-controller failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn on_path(name: &str) -> bool {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/local/sbin", "/usr/sbin", "/sbin"].map(PathBuf::from))
        .any(|d| d.join(name).is_file())
}

/// Parses an HdrHistogram percentile distribution: returns the total count
/// (checking that percentiles and counts never decrease and that the
/// footer agrees).
fn check_hgrm(path: &Path) -> u64 {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    assert!(
        header.contains("Value") && header.contains("Percentile") && header.contains("TotalCount"),
        "{}: header '{header}'",
        path.display()
    );
    let (mut last_q, mut last_total, mut last_value, mut footer_total) =
        (0.0f64, 0u64, 0.0f64, None);
    for l in lines {
        let t = l.trim();
        if t.is_empty() {
            continue;
        }
        if let Some(rest) = t.strip_prefix("#[Max") {
            let total = rest.split("Total count").nth(1).and_then(|s| {
                s.trim_start_matches([' ', '='])
                    .trim_end_matches(']')
                    .trim()
                    .parse::<u64>()
                    .ok()
            });
            footer_total = total;
            continue;
        }
        if t.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = t.split_whitespace().collect();
        assert!(f.len() >= 3, "{}: line '{t}'", path.display());
        let value: f64 = f[0].parse().expect("value");
        let q: f64 = f[1].parse().expect("percentile");
        let total: u64 = f[2].parse().expect("total count");
        assert!(
            value >= last_value && q >= last_q && total >= last_total,
            "{}: not monotone at '{t}'",
            path.display()
        );
        assert!((0.0..=1.0).contains(&q));
        (last_value, last_q, last_total) = (value, q, total);
    }
    let footer = footer_total
        .unwrap_or_else(|| panic!("{}: no `#[Max … Total count …]` footer", path.display()));
    assert_eq!(footer, last_total, "{}: footer count", path.display());
    footer
}

/// Decodes a PNG; checks its size and that something was drawn on it.
fn check_png(path: &Path) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let decoder = png::Decoder::new(file);
    let mut reader = decoder
        .read_info()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG frame");
    assert!(
        info.width >= 800 && info.height >= 500,
        "{}: {}×{}",
        path.display(),
        info.width,
        info.height
    );
    let data = &buf[..info.buffer_size()];
    let non_white = data.iter().filter(|&&b| b < 200).count();
    assert!(non_white > 1000, "{}: nearly blank", path.display());
}

#[test]
fn a_short_bench_run_writes_table_histograms_and_plots() {
    let omm = PathBuf::from(env!("CARGO_BIN_EXE_omm"));
    let profile_dir = omm.parent().expect("profile dir").to_path_buf();
    build_sibling_binaries(&profile_dir);
    let with_omm =
        profile_dir.join("omm-plant").is_file() && profile_dir.join("omm-controller").is_file();
    assert!(
        with_omm,
        "omm-plant / omm-controller missing in {}",
        profile_dir.display()
    );
    assert!(
        profile_dir.join("omm-pingpong").is_file(),
        "omm-pingpong missing"
    );

    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("omm-bench-smoke-{pid}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out_dir = dir.join("out");
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let tracked = repo.join("bench").join("RESULTS.md");
    let tracked_before = std::fs::read(&tracked).expect("bench/RESULTS.md");
    let out = Command::new(&omm)
        .current_dir(&repo)
        .env("OMM_IOX_PREFIX", format!("ommbs{pid}_"))
        .args([
            "bench",
            "--duration",
            "2",
            "--window",
            "1",
            "--steps",
            "2000",
            "--tracking-duration",
            "11",
        ])
        .args(["--robot", &format!("smoke{pid}")])
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("running omm bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "omm bench failed ({}):\n{stdout}\n{stderr}",
        out.status
    );

    // The tables, on stdout and in RESULTS.md.
    for text in [
        stdout.to_string(),
        std::fs::read_to_string(out_dir.join("RESULTS.md")).unwrap(),
    ] {
        assert!(text.contains("| quantity | windows | samples | p50 [µs] | p90 [µs] | p99 [µs] | p99.9 [µs] | max [µs] |"), "{text}");
        assert!(text.contains("| comparison |"), "{text}");
        assert!(text.contains("| AHC | 400 |"), "{text}");
        assert!(
            text.contains("round trip p50: omm (lockstep) / omm-pingpong"),
            "{text}"
        );
        assert!(
            text.contains("round trip p50 at 1 kHz: omm (paced) / omm-pingpong --period-us 1000"),
            "{text}"
        );
        assert!(
            text.contains("AHC step p50: trajectory messages / built-in sinusoid"),
            "{text}"
        );
        // The tracking comparison: both runs, and their ratio row.
        assert!(
            text.contains("| paced | ") && text.contains("| lockstep | "),
            "{text}"
        );
        assert!(text.contains("| paced / lockstep |"), "{text}");
    }
    let results = std::fs::read_to_string(out_dir.join("RESULTS.md")).unwrap();
    assert!(
        results.contains("## Machine") && results.contains("Preemption model"),
        "{results}"
    );
    assert!(
        results.contains("omm bench --duration 2"),
        "the exact command: {results}"
    );

    // bench.json: every row has its .hgrm with the same count.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("bench.json")).unwrap())
            .unwrap();
    let rows = json["rows"].as_array().expect("rows");
    let keys: Vec<&str> = rows.iter().map(|r| r["key"].as_str().unwrap()).collect();
    let mut expected = vec![
        "wake_omm",
        "round_trip_omm",
        "round_trip_pingpong",
        "round_trip_paced",
        "round_trip_realtime",
        "round_trip_pingpong_1khz",
        "sense_to_actuate_paced",
        "sense_to_actuate_realtime",
        "cycle_omm",
        "step_ahc",
        "step_ahc_trajectory",
        "step_ctc",
        "step_ahc_25",
        "step_ahc_100",
        "step_ahc_400",
        "timer_floor",
    ];
    let cyclictest = on_path("cyclictest");
    if cyclictest {
        expected.push("wake_cyclictest");
        if on_path("stress-ng") {
            expected.extend(["wake_omm_load", "wake_cyclictest_load"]);
        }
    } else {
        assert!(
            stdout.contains("apt-get install rt-tests")
                || results.contains("apt-get install rt-tests")
        );
    }
    for k in &expected {
        assert!(keys.contains(k), "row {k} missing: {keys:?}");
    }
    for r in rows {
        let key = r["key"].as_str().unwrap();
        let count = check_hgrm(&out_dir.join(format!("{key}.hgrm")));
        assert_eq!(count, r["p"]["count"].as_u64().unwrap(), "{key}: count");
        assert!(count > 0, "{key}: empty");
        let p = &r["p"];
        let v = |n: &str| p[n].as_u64().unwrap();
        assert!(
            v("p50") <= v("p90")
                && v("p90") <= v("p99")
                && v("p99") <= v("p999")
                && v("p999") <= v("max"),
            "{key}: {p}"
        );
    }
    let scaling = json["scaling"].as_array().expect("scaling");
    let nodes: Vec<u64> = scaling
        .iter()
        .map(|s| s["nodes"].as_u64().unwrap())
        .collect();
    assert_eq!(nodes, [7, 25, 100, 400]);
    // Both tracking runs left their arm RMS (1 s after the 10 s settle).
    for mode in ["paced", "lockstep"] {
        let t = &json["tracking"][mode];
        assert!(t["samples"].as_u64().unwrap() > 0, "{mode}: {t}");
        for x in t["rms"].as_array().unwrap() {
            let x = x.as_f64().unwrap();
            assert!(x.is_finite() && x > 0.0, "{mode}: {t}");
        }
    }
    assert!(json["ratios"]
        .as_array()
        .unwrap()
        .iter()
        .any(|r| r["what"].as_str().unwrap().starts_with("round trip p50")));
    if cyclictest {
        assert!(json["ratios"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["what"].as_str().unwrap().starts_with("wake-up p99.9")));
    }
    for png in ["wake.png", "round_trip.png", "node_scaling.png"] {
        check_png(&out_dir.join(png));
    }
    assert!(
        std::fs::read(&tracked).expect("bench/RESULTS.md") == tracked_before,
        "omm bench without --update-results rewrote {}",
        tracked.display()
    );
    assert!(
        !stdout.contains("rewrote"),
        "without --update-results nothing outside --out is written:\n{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--update-results` outside the repository fails at once, naming the
/// flag, before anything is measured.
#[test]
fn update_results_outside_the_repository_is_refused_before_measuring() {
    let omm = PathBuf::from(env!("CARGO_BIN_EXE_omm"));
    let dir = std::env::temp_dir().join(format!("omm-bench-norepo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(&omm)
        .current_dir(&dir)
        .args(["bench", "--duration", "1", "--update-results", "--out"])
        .arg(dir.join("out"))
        .output()
        .expect("running omm bench");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("--update-results") && stderr.contains("bench/RESULTS.md"),
        "{stderr}"
    );
    assert!(!stdout.contains("rotation"), "measured anyway: {stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--sim-speed-only` writes the simulator-speed table and JSON (baseline,
/// former default, event default, realistic) and measures nothing else.
#[test]
fn sim_speed_only_writes_the_four_rows_and_nothing_else() {
    let omm = PathBuf::from(env!("CARGO_BIN_EXE_omm"));
    let dir = std::env::temp_dir().join(format!("omm-bench-simspeed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(&omm)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["bench", "--sim-speed-only", "--duration", "10", "--out"])
        .arg(&dir)
        .output()
        .expect("running omm bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(!stdout.contains("rotation"), "measured more: {stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sim_speed.json")).unwrap())
            .unwrap();
    let rows = json.as_array().unwrap();
    let schemes: Vec<(u64, &str)> = rows
        .iter()
        .map(|r| {
            assert_eq!(r["simulated_s"].as_f64(), Some(10.0), "{r}");
            (
                r["substeps"].as_u64().unwrap(),
                r["coulomb"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        schemes,
        [
            (4, "fixed_step"),
            (1, "fixed_step"),
            (1, "events"),
            (1, "events")
        ]
    );
    let md = std::fs::read_to_string(dir.join("sim_speed.md")).unwrap();
    assert_eq!(md.lines().count(), 2 + rows.len(), "{md}");
    // Every core at once: one run per thread, per-core and total speed.
    let cores: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sim_speed_cores.json")).unwrap())
            .unwrap();
    let threads = cores["threads"].as_u64().unwrap();
    assert!(threads >= 1, "{cores}");
    assert_eq!(cores["cpu_s"].as_array().unwrap().len() as u64, threads);
    assert!(cores["wall_s"].as_f64().unwrap() > 0.0);
    let cmd = std::fs::read_to_string(dir.join("sim_speed_cores.md")).unwrap();
    assert_eq!(cmd.lines().count(), 3, "{cmd}");
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(
        names.iter().all(|n| n.starts_with("sim_speed")),
        "{names:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

//! A newcomer's first hour (issue 25): outputs that never clobber, configs
//! that never guess, help texts that list every value, children that die
//! with `omm run`.
//!
//! Behaviour only: the time limits are bounds after which a test gives up.

use omm_shared::scenario::ControllerKind;
use omm_tests::{bin_path, poll_until, repo_root, temp_dir, Isolation, Spawned, SOON};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

fn omm(iso: &Isolation, args: &[&str], cwd: &Path) -> Output {
    let mut c = iso.command("omm");
    c.env_remove(omm_shared::outdir::FORCE_ENV);
    c.args(args).current_dir(cwd);
    c.output().expect("omm")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Every regular file under `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            let meta = std::fs::symlink_metadata(&p).unwrap();
            if meta.is_dir() {
                stack.push(p);
            } else if meta.is_file() {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

/// `omm run` without `--out` writes a fresh `out/run/<timestamp>/` with a
/// `latest` link; a second one gets its own folder; an `omm-plant` started
/// by hand with the first run's folder as `--out` is refused and leaves
/// every file of that run byte-identical; a non-empty `--out` is refused
/// (exit 2) unless `--force`.
#[test]
fn runs_get_fresh_folders_and_nothing_overwrites_a_run() {
    let iso = Isolation::new("fresh");
    let cwd = temp_dir(&format!("fresh-{}", iso.robot));
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--robot",
            &iso.robot,
        ];
        args.extend_from_slice(extra);
        omm(&iso, &args, &cwd)
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", text(&o));
    let latest = cwd.join("out").join("run").join("latest");
    let first = std::fs::canonicalize(&latest).expect("out/run/latest");
    assert!(first.join("summary.json").is_file(), "{}", text(&o));
    assert!(first.join("plant").join("summary.json").is_file());
    assert!(text(&o).contains("verdict: "), "{}", text(&o));
    let before = snapshot(&first);

    let o = run(&[]);
    assert!(o.status.success(), "{}", text(&o));
    let second = std::fs::canonicalize(&latest).unwrap();
    assert_ne!(first, second, "the second run has its own folder");
    assert_eq!(snapshot(&first), before, "the second run touched the first");

    // A hand-started plant aimed at the first run's folder is refused.
    let mut p = iso.command("omm-plant");
    p.env_remove(omm_shared::outdir::FORCE_ENV);
    p.args([
        "--robot",
        &iso.robot,
        "--mode",
        "lockstep",
        "--duration",
        "0.1",
    ])
    .arg("--out")
    .arg(&first)
    .args(["--priority", "0"]);
    let o = p.output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("is not empty") && text(&o).contains("--force"),
        "{}",
        text(&o)
    );
    assert_eq!(
        snapshot(&first),
        before,
        "omm-plant touched the run's files"
    );

    // A given non-empty --out: refused, then written with --force.
    let given = first.to_str().unwrap();
    let o = run(&["--out", given]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert_eq!(snapshot(&first), before);
    let o = run(&["--out", given, "--force"]);
    assert!(o.status.success(), "{}", text(&o));
}

/// A second `omm run` for a robot that is taken is refused, and the first
/// run's files (its plant.log above all) are untouched.
#[test]
fn a_refused_second_run_leaves_the_first_runs_log_intact() {
    let iso = Isolation::new("refused");
    let cwd = temp_dir(&format!("refused-{}", iso.robot));
    let mut first = iso.command("omm");
    first.env_remove(omm_shared::outdir::FORCE_ENV);
    first
        .args([
            "run",
            "--mode",
            "realtime",
            "--duration",
            "30",
            "--robot",
            &iso.robot,
        ])
        .current_dir(&cwd);
    let mut first = Spawned::start("omm run", first, cwd.join("first.log"));
    let dir = poll_until(SOON, || {
        let d = std::fs::canonicalize(cwd.join("out").join("run").join("latest")).ok()?;
        let log = std::fs::read_to_string(d.join("controller.log")).ok()?;
        log.contains("omm-controller").then_some(d)
    })
    .expect("the first run's controller started");
    let plant_log = std::fs::read(dir.join("plant.log")).unwrap();
    let o = omm(
        &iso,
        &[
            "run",
            "--mode",
            "realtime",
            "--duration",
            "2",
            "--robot",
            &iso.robot,
        ],
        &cwd,
    );
    assert!(
        !o.status.success(),
        "the second run must be refused: {}",
        text(&o)
    );
    assert!(text(&o).contains("another plant"), "{}", text(&o));
    let now = std::fs::read(dir.join("plant.log")).unwrap();
    assert!(
        now.starts_with(&plant_log),
        "the first run's plant.log was rewritten:\nbefore: {}\nnow: {}",
        String::from_utf8_lossy(&plant_log),
        String::from_utf8_lossy(&now)
    );
    assert!(!now.contains(&0u8), "NUL bytes in plant.log");
    first.signal(libc::SIGINT);
    first.wait(Duration::from_secs(60));
}

/// The pids of processes whose command line mentions `needle`.
fn pids_with(needle: &str) -> Vec<u32> {
    let me = std::process::id();
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == me {
            continue;
        }
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        if String::from_utf8_lossy(&cmd).contains(needle) {
            v.push(pid);
        }
    }
    v
}

/// `kill -9` of `omm run`: its plant and controller die with it
/// (PR_SET_PDEATHSIG: a clean SIGTERM stop).
#[test]
fn kill_9_of_omm_run_leaves_no_omm_process() {
    let iso = Isolation::new("orphans");
    let cwd = temp_dir(&format!("orphans-{}", iso.robot));
    let mut c = iso.command("omm");
    c.env_remove(omm_shared::outdir::FORCE_ENV);
    c.args([
        "run",
        "--mode",
        "realtime",
        "--duration",
        "60",
        "--robot",
        &iso.robot,
    ])
    .current_dir(&cwd);
    let mut run = Spawned::start("omm run", c, cwd.join("run.log"));
    poll_until(SOON, || (pids_with(&iso.robot).len() >= 3).then_some(())).unwrap_or_else(|| {
        panic!(
            "omm run, omm-plant, omm-controller never all ran: {:?}",
            pids_with(&iso.robot)
        )
    });
    run.kill9();
    // Behaviour, not timing: they must end by themselves (without the
    // parent-death signal they ran on for their 60 s); the time it took is
    // printed (within 2 s on an idle machine: a clean SIGTERM stop).
    let t0 = std::time::Instant::now();
    let gone = poll_until(SOON, || pids_with(&iso.robot).is_empty().then_some(()));
    eprintln!(
        "children of omm run gone {:?} after its kill -9",
        t0.elapsed()
    );
    let left = pids_with(&iso.robot);
    for p in &left {
        // Leave nothing behind even when the test fails.
        // SAFETY: kill(2) on processes of this test's own robot.
        unsafe { libc::kill(*p as i32, libc::SIGKILL) };
    }
    assert!(
        gone.is_some(),
        "still running {SOON:?} after kill -9 of omm run: {left:?}"
    );
}

/// Every binary's `--help` lists every accepted value of its enum flags:
/// the controller kinds from `ControllerKind::ALL`, the modes.
#[test]
fn help_texts_list_every_value_of_every_enum_flag() {
    let kinds: Vec<&str> = ControllerKind::ALL.iter().map(|k| k.name()).collect();
    let modes = ["realtime", "paced", "lockstep"];
    let help = |bin: &str, args: &[&str]| {
        let o = Command::new(bin_path(bin))
            .args(args)
            .arg("--help")
            .output()
            .unwrap();
        assert!(o.status.success(), "{bin} {args:?} --help: {}", text(&o));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // The help paragraph of flag `flag`: from its line to the next flag.
    let para = |h: &str, flag: &str| -> String {
        let start = h
            .find(&format!("      {flag}"))
            .unwrap_or_else(|| panic!("{flag} not in:\n{h}"));
        let rest = &h[start + flag.len() + 6..];
        let end = ["\n  -", "\n      --"]
            .iter()
            .filter_map(|m| rest.find(m))
            .min()
            .unwrap_or(rest.len());
        rest[..end].to_string()
    };
    let cases: [(&str, &[&str], &str, &[&str]); 8] = [
        ("omm", &["run"], "--controller", &kinds),
        ("omm", &["run"], "--mode", &modes),
        ("omm", &["sim"], "--controller", &kinds),
        ("omm", &["replay"], "--controller", &kinds),
        ("omm-controller", &[], "--controller", &kinds),
        ("omm-controller", &[], "--mode", &modes),
        (
            "omm-controller",
            &[],
            "--reference",
            &["scenario", "trajectory"],
        ),
        ("omm-plant", &[], "--mode", &modes),
    ];
    for (bin, sub, flag, values) in cases {
        let h = help(bin, sub);
        let p = para(&h, flag);
        for v in values {
            assert!(
                p.contains(v),
                "{bin} {sub:?} --help: {flag} does not list {v}:\n{p}"
            );
        }
    }
    let sim = para(&help("omm", &["sim"]), "--controller");
    assert!(sim.contains("both") && sim.contains("all"), "{sim}");
    // An unknown value is a usage error (exit 2) naming the accepted ones.
    for (bin, args) in [
        ("omm", vec!["run", "--controller", "pid"]),
        ("omm-controller", vec!["--controller", "pid"]),
        ("omm-plant", vec!["--mode", "fast"]),
    ] {
        let o = Command::new(bin_path(bin)).args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{bin} {args:?}: {}", text(&o));
    }
    // `omm tunnel --help` answers, built or not.
    let o = Command::new(bin_path("omm"))
        .args(["tunnel", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("tunnel"), "{}", text(&o));
}

/// The files `omm check` must accept: every configuration, sweep and
/// waypoint file shipped in config/, bench/sweeps/ and examples/.
fn shipped_files() -> Vec<PathBuf> {
    let root = repo_root();
    let mut v = Vec::new();
    for dir in ["config", "bench/sweeps", "examples/trajectory"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap().flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "toml" || x == "csv") {
                v.push(p);
            }
        }
    }
    v.sort();
    v
}

/// `omm check` accepts every shipped file and refuses a broken copy of
/// each (a field removed, or a value of the wrong kind), naming the file.
#[test]
fn omm_check_accepts_every_shipped_file_and_refuses_a_broken_copy() {
    let files = shipped_files();
    assert!(files.len() >= 9, "{files:?}");
    let iso = Isolation::new("check");
    let dir = temp_dir("check");
    let mut args = vec!["check".to_string()];
    args.extend(files.iter().map(|p| p.display().to_string()));
    let o = Command::new(bin_path("omm")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter(|l| l.starts_with("ok "))
            .count(),
        files.len(),
        "{}",
        text(&o)
    );
    for f in &files {
        let src = std::fs::read_to_string(f).unwrap();
        let broken = break_file(&src, f);
        let copy = dir.join(format!(
            "broken-{}",
            f.file_name().unwrap().to_string_lossy()
        ));
        std::fs::write(&copy, &broken).unwrap();
        // Sweeps name their scenario relative to the repository root.
        let o = Command::new(bin_path("omm"))
            .arg("check")
            .arg(&copy)
            .current_dir(repo_root())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{}: {}", f.display(), text(&o));
        let t = text(&o);
        assert!(t.contains(copy.to_str().unwrap()), "names the file: {t}");
        for rust in ["f64", "usize", "untagged", "struct ", "GainSpec"] {
            assert!(!t.contains(rust), "names a Rust type ({rust}): {t}");
        }
    }
    drop(iso);
}

/// A broken copy of a shipped file: the first line that sets a field loses
/// it (TOML; a sweep's `controllers`), or (CSV) a value becomes a word.
fn break_file(src: &str, f: &Path) -> String {
    if f.extension().is_some_and(|x| x == "csv") {
        let mut lines: Vec<String> = src.lines().map(str::to_string).collect();
        let last = lines.len() - 1;
        lines[last] = lines[last].replacen(|c: char| c.is_ascii_digit(), "x", 1);
        return lines.join("\n") + "\n";
    }
    let mut done = false;
    src.lines()
        .filter(|l| {
            let is_field = !l.trim_start().starts_with('#')
                && !l.trim_start().starts_with('[')
                && l.contains('=')
                && !l.trim_start().starts_with("defaults");
            if is_field && !done {
                done = true;
                return false;
            }
            true
        })
        .map(|l| format!("{l}\n"))
        .collect()
}

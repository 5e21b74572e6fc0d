//! `omm bench`: omm's timing against the field's reference tools, side by
//! side in one run, as ratios.
//!
//! ```text
//! omm bench [--duration S] [--window S] [--out DIR] [--priority P] [--cpu N]
//! ```
//!
//! Measured in interleaved windows (see `benchkit/report.rs`, "Method"):
//!
//! | quantity | omm | baseline |
//! |---|---|---|
//! | wake-up latency | `omm-controller` realtime (`omm-plant` beside it) | `cyclictest -m -p P -i 1000 -t 1 -a N -q -h …` |
//! | round trip | `omm-plant` ⇄ `omm-controller` lockstep | `omm-pingpong` back to back (raw iceoryx2, same payloads and wake) |
//! | round trip at 1 kHz | `omm-plant` ⇄ `omm-controller` paced (and realtime, from the wake-up windows) | `omm-pingpong --period-us 1000` |
//! | wake-up under load | the same, `stress-ng --cpu 1 --cpu-method matrixprod` on the other core | the same |
//! | step compute | `ArmLaw::update` AHC / CTC, 7 / 25 / 100 / 400 nodes, in process; AHC fed by trajectory messages | timer floor; AHC on the built-in sinusoid |
//! | arm tracking | paced run of `--tracking-duration` s | lockstep run of the same simulated length |
//!
//! `--duration S` is the measured time **per quantity** (each is measured
//! for S seconds in total, in windows of `--window` seconds), so a run takes
//! about 8 × S plus 2 × `--tracking-duration` plus start-up. cyclictest and
//! stress-ng are optional: when missing, the run says how to install them
//! and measures the rest.
//!
//! Outputs in DIR: `<quantity>.hgrm` (ns), `wake.png`, `round_trip.png`,
//! `node_scaling.png`, `bench.json`, `RESULTS.md`, and per window the
//! tools' own files and logs under `windows/`. Only with `--update-results`
//! does it also rewrite the tracked `bench/RESULTS.md` (run from inside the
//! repository), so an ordinary run never dirties a checkout.

#[path = "benchkit/mod.rs"]
mod benchkit;

use crate::cli::CliError;
use benchkit::compute::{self, Reference, StepBench};
use benchkit::hist::{self, new_hist, Hist};
use benchkit::report::{self, Ratio, Report, Row, Scaling};
use omm_bench::plot::{self as plots, Curve};
use omm_bench::procs::{self, Proc};
use omm_plant::PLANT_READY_MARK;
use omm_shared::rt;
use omm_shared::scenario::ControllerKind;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `omm bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Measured time per quantity [s] (the run takes about 6× this plus start-up).
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    duration: f64,
    /// Length of one window [s] (default: 10, at most half of --duration).
    #[arg(long)]
    window: Option<f64>,
    /// Output directory: refused when it holds files unless --force
    /// [default: a fresh out/bench/<UTC timestamp>/, linked as out/bench/latest].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write into a --out directory that holds another run's files.
    #[arg(long)]
    force: bool,
    /// SCHED_FIFO priority of the controller, cyclictest and the pong side
    /// (the plant side runs at P − 10).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    /// CPU of the controller, cyclictest and the pong side (default: the
    /// last one); the plant side and stress-ng take another one.
    #[arg(long)]
    cpu: Option<usize>,
    /// Robot name prefix of the windows' services (`<robot>-<window>`).
    #[arg(long, default_value = "bench")]
    robot: String,
    /// Timed steps per controller configuration (default: 2000 × duration,
    /// at most 100 000).
    #[arg(long)]
    steps: Option<usize>,
    /// Simulated length of the paced and the lockstep tracking run [s]
    /// (the paper scenario settles for 10 s; the RMS is over the rest);
    /// 0 skips the tracking comparison.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    tracking_duration: f64,
    /// Do not hold /dev/cpu_dma_latency at 0 during the run (and run
    /// cyclictest with --laptop, which then does not either).
    #[arg(long)]
    no_cpu_dma_latency: bool,
    /// Also write the results into the repository's tracked
    /// bench/RESULTS.md (found above the current directory).
    #[arg(long)]
    update_results: bool,
    /// Only measure the simulator's speed (`sim_speed.md`, `sim_speed.json`
    /// in --out; `--duration` simulated seconds per row, at least 10) and
    /// exit: no real-time windows, no SCHED_FIFO, no stress-ng.
    #[arg(long)]
    sim_speed_only: bool,
    /// Only the cost of a cycle (`cycle.md` in --out): per-stage tables,
    /// round trips, wake-ups and memory in interleaved windows of
    /// --window s (default 5), 2 rotations (`benchkit/cycle.rs`).
    #[arg(long)]
    cycle: bool,
    /// With --cycle: also run the omm-plant and omm-controller in DIR (an
    /// earlier build) in the same interleaved windows, as "before".
    #[arg(long, value_name = "DIR", requires = "cycle")]
    before: Option<PathBuf>,
}

/// Node counts of the scaling measurement (the first is the default, 7).
const NODES: [usize; 4] = [7, 25, 100, 400];
/// cyclictest's histogram range [µs] (`-h`); beyond it only the count and the max are known.
const CYCLICTEST_HIST_US: u64 = 100_000;
/// Time a child gets to start or finish beyond its window.
const SLACK: Duration = Duration::from_secs(30);

/// One kind of window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Win {
    OmmWake {
        load: bool,
    },
    Cyclictest {
        load: bool,
    },
    OmmRoundTrip,
    PingPong,
    /// `omm-plant` ⇄ `omm-controller` paced, both on the controller's CPU.
    OmmPaced,
    /// `omm-pingpong --period-us 1000`, both sides on the controller's CPU.
    PingPongPaced,
    /// A paced or lockstep run of `--tracking-duration` (simulated) seconds.
    Tracking {
        paced: bool,
    },
}

impl Win {
    fn slug(self) -> &'static str {
        match self {
            Win::OmmWake { load: false } => "omm-wake",
            Win::OmmWake { load: true } => "omm-wake-load",
            Win::Cyclictest { load: false } => "cyclictest",
            Win::Cyclictest { load: true } => "cyclictest-load",
            Win::OmmRoundTrip => "omm-round-trip",
            Win::PingPong => "pingpong",
            Win::OmmPaced => "omm-paced",
            Win::PingPongPaced => "pingpong-1khz",
            Win::Tracking { paced: true } => "tracking-paced",
            Win::Tracking { paced: false } => "tracking-lockstep",
        }
    }
}

/// Where and how everything runs.
struct Plan {
    dir: PathBuf,
    window: f64,
    rotations: usize,
    steps_per_window: usize,
    cpu: usize,
    other_cpu: Option<usize>,
    priority: i32,
    plant_priority: i32,
    robot: String,
    laptop: bool,
    plant: Option<PathBuf>,
    controller: Option<PathBuf>,
    pingpong: Option<PathBuf>,
    cyclictest: Option<PathBuf>,
    stress: Option<PathBuf>,
    /// cyclictest samples beyond its histogram, all windows.
    overflows: std::cell::Cell<u64>,
    /// Simulated length of the tracking runs [s]; 0 = none.
    tracking_duration: f64,
    /// Arm tracking of the tracking runs, by mode (`paced`, `lockstep`).
    tracking: std::cell::RefCell<BTreeMap<&'static str, report::Tracking>>,
}

/// Aggregated histograms and their window counts.
#[derive(Default)]
struct Agg {
    h: BTreeMap<&'static str, (Hist, u32)>,
}

impl Agg {
    fn add(&mut self, key: &'static str, h: &Hist) {
        self.add_windows(key, h, 1);
    }
    fn add_windows(&mut self, key: &'static str, h: &Hist, windows: u32) {
        let e = self.h.entry(key).or_insert_with(|| (new_hist(), 0));
        hist::add(&mut e.0, h);
        e.1 += windows;
    }
    fn get(&self, key: &str) -> Option<&Hist> {
        self.h.get(key).map(|e| &e.0).filter(|h| !h.is_empty())
    }
}

fn read_hgrm(path: &Path) -> Result<Hist, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    hist::parse_hgrm(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// One of `omm-controller`'s histograms: from its interval log
/// (`latency.hlog`, lossless) when that agrees in count with the `.hgrm`,
/// else rebuilt from `<metric>.hgrm`.
fn read_controller(cdir: &Path, metric: &str) -> Result<Hist, String> {
    let from_hgrm = read_hgrm(&cdir.join(format!("{metric}.hgrm")))?;
    if let Ok(bytes) = std::fs::read(cdir.join("latency.hlog")) {
        if let Ok((h, _)) = hist::parse_hlog(&bytes, metric) {
            if h.len() == from_hgrm.len() {
                return Ok(h);
            }
        }
    }
    Ok(from_hgrm)
}

fn sleep_checked(d: Duration, procs: &mut [&mut Proc]) -> Result<(), String> {
    let t0 = Instant::now();
    while t0.elapsed() < d {
        if rt::stop_requested() {
            return Err("interrupted".into());
        }
        for p in procs.iter_mut() {
            if let Some(s) = p.poll() {
                return Err(format!(
                    "{} ended early ({}): {}",
                    p.name,
                    procs::describe(s),
                    p.tail()
                ));
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}

fn wait_ready(p: &mut Proc) -> Result<(), String> {
    p.wait_for_mark(PLANT_READY_MARK, SLACK, &rt::stop_requested)
}

fn finish(p: &mut Proc, timeout: Duration) -> Result<(), String> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = p.poll() {
            return if s.success() {
                Ok(())
            } else {
                Err(format!(
                    "{} failed ({}): {}",
                    p.name,
                    procs::describe(s),
                    p.tail()
                ))
            };
        }
        if rt::stop_requested() {
            p.stop();
            return Err("interrupted".into());
        }
        if t0.elapsed() > timeout {
            p.stop();
            return Err(format!(
                "{} did not finish within {:.0} s; stopped it",
                p.name,
                timeout.as_secs_f64()
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

impl Plan {
    fn s(v: impl ToString) -> String {
        v.to_string()
    }

    /// The plant's arguments; paced puts it on the controller's CPU (as
    /// `omm run` does: the two never run at once there, and the hand-over
    /// stays in one core's cache).
    fn plant_args(&self, robot: &str, dir: &Path, mode: &str) -> Vec<String> {
        let mut a: Vec<String> = vec![
            "--robot".into(),
            robot.into(),
            "--mode".into(),
            mode.into(),
            "--out".into(),
            dir.display().to_string(),
            "--priority".into(),
            Self::s(self.plant_priority),
        ];
        let cpu = if mode == "paced" {
            Some(self.cpu)
        } else {
            self.other_cpu
        };
        if let Some(c) = cpu {
            a.extend(["--cpu".into(), Self::s(c)]);
        }
        a
    }

    fn controller_args(&self, robot: &str, dir: &Path, mode: &str) -> Vec<String> {
        vec![
            "--robot".into(),
            robot.into(),
            "--mode".into(),
            mode.into(),
            "--controller".into(),
            "ahc".into(),
            "--out".into(),
            dir.display().to_string(),
            "--cpu".into(),
            Self::s(self.cpu),
            "--priority".into(),
            Self::s(self.priority),
        ]
    }

    fn cyclictest_args(&self) -> Vec<String> {
        let loops = ((self.window * 1000.0).round() as u64).max(1);
        let mut a: Vec<String> = [
            "-m",
            "-p",
            &Self::s(self.priority),
            "-i",
            "1000",
            "-t",
            "1",
            "-a",
            &Self::s(self.cpu),
            "-q",
            "-h",
            &Self::s(CYCLICTEST_HIST_US),
            "-l",
            &Self::s(loops),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if self.laptop {
            a.push("--laptop".into());
        }
        a
    }

    fn stress_args(&self) -> Vec<String> {
        let other = self.other_cpu.unwrap_or(0);
        vec![
            "--cpu".into(),
            "1".into(),
            "--cpu-method".into(),
            "matrixprod".into(),
            "--taskset".into(),
            Self::s(other),
            // A safety net: stress-ng ends by itself even if we were killed.
            "--timeout".into(),
            format!("{}s", (self.window * 2.0 + 60.0).ceil() as u64),
            "--quiet".into(),
        ]
    }

    fn wd(&self) -> Duration {
        Duration::from_secs_f64(self.window)
    }

    /// Runs one window; returns the histograms it produced.
    fn run_window(
        &self,
        w: Win,
        dir: &Path,
        robot: &str,
    ) -> Result<Vec<(&'static str, Hist)>, String> {
        let out = self.run_window_inner(w, dir, robot);
        // The trajectory logs and flight records are not used here (a
        // lockstep window's controller record alone is ~100 MB): keep only
        // histograms, summaries and logs.
        for side in ["controller", "plant"] {
            let Ok(entries) = std::fs::read_dir(dir.join(side)) else {
                continue;
            };
            for e in entries.flatten() {
                let p = e.path();
                let bulky = matches!(
                    p.extension().and_then(|x| x.to_str()),
                    Some("mcap" | "ring" | "csv")
                );
                if bulky {
                    let _ = std::fs::remove_file(&p);
                }
            }
        }
        out
    }

    fn run_window_inner(
        &self,
        w: Win,
        dir: &Path,
        robot: &str,
    ) -> Result<Vec<(&'static str, Hist)>, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        match w {
            Win::OmmWake { load } => {
                let (mut p, mut c) = self.start_pair(
                    dir,
                    robot,
                    "realtime",
                    Some(self.window + 20.0),
                    Some(self.window),
                )?;
                finish(&mut c, self.wd() + SLACK)?;
                procs::stopped_ok(&mut p)?;
                let cdir = dir.join("controller");
                let wake = read_controller(&cdir, "wake")?;
                let mut out = vec![(if load { "wake_omm_load" } else { "wake_omm" }, wake)];
                if !load {
                    out.push(("cycle_omm", read_controller(&cdir, "compute")?));
                    let pdir = dir.join("plant");
                    out.push((
                        "round_trip_realtime",
                        read_hgrm(&pdir.join("round_trip.hgrm"))?,
                    ));
                    out.push((
                        "sense_to_actuate_realtime",
                        read_hgrm(&pdir.join("sense_to_actuate.hgrm"))?,
                    ));
                }
                Ok(out)
            }
            Win::Cyclictest { load } => {
                let exe = self.cyclictest.as_ref().unwrap();
                let log = dir.join("cyclictest.txt");
                let mut p = Proc::spawn("cyclictest", exe, &self.cyclictest_args(), log, false)?;
                finish(&mut p, self.wd() + SLACK)?;
                let text = p.log_text();
                let c = hist::parse_cyclictest(&text).map_err(|e| format!("cyclictest: {e}"))?;
                // Keep only the non-empty bins on disk (the full output has one line per µs).
                let compact: String = text
                    .lines()
                    .filter(|l| !l.ends_with(" 000000"))
                    .map(|l| format!("{l}\n"))
                    .collect();
                let _ = std::fs::write(dir.join("cyclictest.txt"), compact);
                if c.overflows > 0 {
                    self.overflows.set(self.overflows.get() + c.overflows);
                }
                Ok(vec![(
                    if load {
                        "wake_cyclictest_load"
                    } else {
                        "wake_cyclictest"
                    },
                    c.hist,
                )])
            }
            Win::OmmRoundTrip => {
                let (mut p, mut c) = self.start_pair(dir, robot, "lockstep", None, None)?;
                sleep_checked(self.wd(), &mut [&mut p, &mut c])?;
                // The plant first: it measures the round trip.
                procs::stopped_ok(&mut p)?;
                procs::stopped_ok(&mut c)?;
                Ok(vec![(
                    "round_trip_omm",
                    read_hgrm(&dir.join("plant").join("round_trip.hgrm"))?,
                )])
            }
            Win::OmmPaced => {
                let (_, pdir) = self.paced_run(dir, robot, self.window)?;
                Ok(vec![
                    (
                        "round_trip_paced",
                        read_hgrm(&pdir.join("round_trip.hgrm"))?,
                    ),
                    (
                        "sense_to_actuate_paced",
                        read_hgrm(&pdir.join("sense_to_actuate.hgrm"))?,
                    ),
                ])
            }
            Win::Tracking { paced } => {
                let cdir = if paced {
                    self.paced_run(dir, robot, self.tracking_duration)?.0
                } else {
                    self.lockstep_run(dir, robot, self.tracking_duration)?
                };
                let t = read_tracking(&cdir)?;
                self.tracking
                    .borrow_mut()
                    .insert(if paced { "paced" } else { "lockstep" }, t);
                Ok(Vec::new())
            }
            Win::PingPongPaced => self.pingpong_window(dir, robot, true),
            Win::PingPong => self.pingpong_window(dir, robot, false),
        }
    }
}

impl Plan {
    /// Starts `omm-plant`, waits until it is ready, then starts
    /// `omm-controller`, both in `mode`, each with `--duration` when given.
    fn start_pair(
        &self,
        dir: &Path,
        robot: &str,
        mode: &str,
        plant_s: Option<f64>,
        controller_s: Option<f64>,
    ) -> Result<(Proc, Proc), String> {
        let (plant, ctl) = (
            self.plant.as_ref().unwrap(),
            self.controller.as_ref().unwrap(),
        );
        let mut pa = self.plant_args(robot, dir, mode);
        if let Some(s) = plant_s {
            pa.extend(["--duration".into(), format!("{s}")]);
        }
        let mut p = Proc::spawn("omm-plant", plant, &pa, dir.join("plant.log"), false)?;
        wait_ready(&mut p)?;
        let mut ca = self.controller_args(robot, dir, mode);
        if let Some(s) = controller_s {
            ca.extend(["--duration".into(), format!("{s}")]);
        }
        let c = Proc::spawn(
            "omm-controller",
            ctl,
            &ca,
            dir.join("controller.log"),
            false,
        )?;
        Ok((p, c))
    }

    /// A paced run of `seconds`, plant and controller on the controller's
    /// CPU; returns the controller's and the plant's output folders.
    fn paced_run(
        &self,
        dir: &Path,
        robot: &str,
        seconds: f64,
    ) -> Result<(PathBuf, PathBuf), String> {
        let (mut p, mut c) =
            self.start_pair(dir, robot, "paced", Some(seconds + 20.0), Some(seconds))?;
        finish(&mut c, Duration::from_secs_f64(seconds) + SLACK)?;
        procs::stopped_ok(&mut p)?;
        Ok((dir.join("controller"), dir.join("plant")))
    }

    /// A lockstep run of `seconds` simulated; returns the controller's
    /// output folder.
    fn lockstep_run(&self, dir: &Path, robot: &str, seconds: f64) -> Result<PathBuf, String> {
        let (mut p, mut c) = self.start_pair(dir, robot, "lockstep", None, Some(seconds))?;
        // Lockstep runs faster than real time; a minute per simulated
        // second is a generous bound for a loaded machine.
        finish(&mut c, Duration::from_secs_f64(seconds * 60.0) + SLACK)?;
        procs::stopped_ok(&mut p)?;
        Ok(dir.join("controller"))
    }
}

impl Plan {
    /// `omm-pingpong` for one window: back to back with the ping on the
    /// other CPU, or (`paced`) at `--period-us 1000` with both sides on the
    /// controller's CPU, as the paced windows place plant and controller.
    fn pingpong_window(
        &self,
        dir: &Path,
        robot: &str,
        paced: bool,
    ) -> Result<Vec<(&'static str, Hist)>, String> {
        let exe = self.pingpong.as_ref().unwrap();
        let mut a = vec![
            "--duration".into(),
            format!("{}", self.window),
            "--out".into(),
            dir.display().to_string(),
            "--robot".into(),
            robot.into(),
            "--cpu".into(),
            Self::s(self.cpu),
            "--priority".into(),
            Self::s(self.priority),
            "--plant-priority".into(),
            Self::s(self.plant_priority),
        ];
        let ping_cpu = if paced {
            Some(self.cpu)
        } else {
            self.other_cpu
        };
        if let Some(c) = ping_cpu {
            a.extend(["--plant-cpu".into(), Self::s(c)]);
        }
        if paced {
            a.extend(["--period-us".into(), "1000".into()]);
        }
        let mut p = Proc::spawn("omm-pingpong", exe, &a, dir.join("pingpong.log"), false)?;
        finish(&mut p, self.wd() + SLACK)?;
        Ok(vec![(
            if paced {
                "round_trip_pingpong_1khz"
            } else {
                "round_trip_pingpong"
            },
            read_hgrm(&dir.join("pingpong").join("round_trip.hgrm"))?,
        )])
    }
}

/// The arm tracking of a finished controller run (its `summary.json`).
fn read_tracking(cdir: &Path) -> Result<report::Tracking, String> {
    let p = cdir.join("summary.json");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?;
    let t = &v["tracking"];
    let arm = |k: &str| -> Result<[f64; 3], String> {
        let a = t[k]
            .as_array()
            .filter(|a| a.len() == 6)
            .ok_or_else(|| format!("{}: tracking.{k} is not an array of 6 numbers", p.display()))?;
        let mut out = [0.0; 3];
        for (o, x) in out.iter_mut().zip(&a[3..]) {
            *o = x
                .as_f64()
                .ok_or_else(|| format!("{}: tracking.{k} holds a non-number", p.display()))?;
        }
        Ok(out)
    };
    Ok(report::Tracking {
        samples: t["samples"].as_u64().unwrap_or(0),
        settle_s: t["settle_s"].as_f64().unwrap_or(0.0),
        rms: arm("rms_after_settle")?,
        max: arm("max_after_settle")?,
        faults: v["faults"].as_u64().unwrap_or(0),
        hold_cycles: v["hold_cycles"].as_u64().unwrap_or(0),
    })
}

/// Holds `/dev/cpu_dma_latency` at 0 µs while alive (what cyclictest does
/// by default), so every window — omm's and the baselines' — runs with the
/// same CPU idle-state policy.
struct DmaLatency {
    _file: Option<std::fs::File>,
}

impl DmaLatency {
    fn hold() -> (Self, String) {
        use std::io::Write;
        match std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
        {
            Ok(mut f) => match f.write_all(&0i32.to_ne_bytes()) {
                Ok(()) => (
                    Self { _file: Some(f) },
                    "/dev/cpu_dma_latency held at 0 µs for the whole run (as cyclictest does), for omm and the baselines alike".into(),
                ),
                Err(e) => (Self { _file: None }, format!("/dev/cpu_dma_latency not set ({e})")),
            },
            Err(e) => (Self { _file: None }, format!("/dev/cpu_dma_latency not set ({e})")),
        }
    }
}

fn find_repo_results() -> Option<PathBuf> {
    let cwd = std::env::current_dir().ok()?;
    cwd.ancestors().find_map(|d| {
        let toml = std::fs::read_to_string(d.join("bench/Cargo.toml")).ok()?;
        toml.contains("name = \"omm-bench\"")
            .then(|| d.join("bench/RESULTS.md"))
    })
}

fn quote(a: &str) -> String {
    if !a.is_empty()
        && a.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+".contains(c))
    {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', "'\\''"))
    }
}

/// The validated numbers of one run.
struct Settings {
    /// Window length [s] (`--duration` split into whole rotations).
    window: f64,
    rotations: usize,
    /// Timed compute steps per controller configuration, whole run.
    steps: usize,
    /// CPU of the controller side.
    cpu: usize,
    /// CPUs of the machine.
    ncpu: usize,
    /// Simulated length of each tracking run [s]; 0 = none.
    tracking_duration: f64,
}

impl Settings {
    /// Checks every argument; the error names it and its valid range.
    fn from_args(args: &Args) -> Result<Self, CliError> {
        if !(args.duration.is_finite() && args.duration >= 0.2 && args.duration <= 1e5) {
            return Err(CliError::arg(
                "--duration",
                format!("{} must be in [0.2, 1e5] s", args.duration),
            ));
        }
        let window = args
            .window
            .unwrap_or_else(|| (args.duration / 2.0).clamp(0.2, 10.0));
        if !(window.is_finite() && window >= 0.1 && window <= args.duration) {
            return Err(CliError::arg(
                "--window",
                format!("{window} must be in [0.1, --duration] s"),
            ));
        }
        if !(0..=99).contains(&args.priority) {
            return Err(CliError::arg(
                "--priority",
                format!("{} must be in 0..=99 (0 = SCHED_OTHER)", args.priority),
            ));
        }
        omm_shared::abi::validate_robot_name(&format!("{}-000", args.robot))
            .map_err(|m| CliError::arg("--robot", m))?;
        let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpu = args.cpu.unwrap_or(ncpu - 1);
        if cpu >= ncpu {
            return Err(CliError::arg(
                "--cpu",
                format!("{cpu} is not available (CPUs 0..={})", ncpu - 1),
            ));
        }
        let rotations = ((args.duration / window).round() as usize).max(1);
        let steps = args
            .steps
            .unwrap_or(((args.duration * 2000.0) as usize).clamp(2000, 100_000));
        if steps == 0 {
            return Err(CliError::arg("--steps", "must be ≥ 1"));
        }
        let settle = omm_shared::scenario::Scenario::paper().settle_s;
        let td = args.tracking_duration;
        if !(td == 0.0 || (td.is_finite() && td > settle && td <= 3600.0)) {
            return Err(CliError::arg(
                "--tracking-duration",
                format!("{td} must be 0 (no tracking runs) or in ({settle}, 3600] s: the paper scenario settles for {settle} s and the RMS is taken after it"),
            ));
        }
        Ok(Self {
            window: args.duration / rotations as f64,
            rotations,
            steps,
            cpu,
            ncpu,
            tracking_duration: td,
        })
    }
}

impl Plan {
    /// Finds omm's binaries and the baseline tools; one note for each
    /// missing one (its windows are skipped).
    fn new(args: &Args, set: &Settings) -> (Self, Vec<String>) {
        let mut notes: Vec<String> = Vec::new();
        let plant = procs::sibling("omm-plant");
        let controller = procs::sibling("omm-controller");
        if plant.is_none() || controller.is_none() {
            notes.push("omm's wake-up and round-trip windows skipped: `omm-plant`/`omm-controller` not found next to `omm` (build them with `cargo build --release`)".into());
        }
        let pingpong = procs::sibling("omm-pingpong");
        if pingpong.is_none() {
            notes.push("ping-pong skipped: `omm-pingpong` not found next to `omm` (`cargo build --release -p omm-bench`)".into());
        }
        let cyclictest = procs::on_path("cyclictest");
        if cyclictest.is_none() {
            let m = "cyclictest not installed: the wake-up baseline is skipped. Install it with `apt-get install rt-tests` (Debian/Ubuntu; `dnf install rt-tests` on Fedora)";
            eprintln!("omm bench: {m}");
            notes.push(m.into());
        }
        let other_cpu = (0..set.ncpu).find(|&c| c != set.cpu);
        let mut stress = procs::on_path("stress-ng");
        if stress.is_none() {
            let m = "stress-ng not installed: the under-load windows are skipped. Install it with `apt-get install stress-ng`";
            eprintln!("omm bench: {m}");
            notes.push(m.into());
        } else if other_cpu.is_none() {
            notes.push(
                "one CPU only: no other core to load; the under-load windows are skipped".into(),
            );
            stress = None;
        }
        let plan = Plan {
            // Resolved by `run` (omm_shared::outdir) before any plan is made.
            dir: args.out.clone().unwrap_or_default(),
            window: set.window,
            rotations: set.rotations,
            steps_per_window: set.steps.div_ceil(set.rotations),
            cpu: set.cpu,
            other_cpu,
            priority: args.priority,
            plant_priority: if args.priority > 0 {
                (args.priority - 10).max(1)
            } else {
                0
            },
            robot: args.robot.clone(),
            laptop: args.no_cpu_dma_latency,
            plant,
            controller,
            pingpong,
            cyclictest,
            stress,
            overflows: std::cell::Cell::new(0),
            tracking_duration: set.tracking_duration,
            tracking: Default::default(),
        };
        (plan, notes)
    }

    /// The windows of one rotation: pairs (omm, baseline) of what can run
    /// here; the order within a pair flips every other rotation.
    fn rotation_pairs(&self) -> Vec<[Option<Win>; 2]> {
        let omm = self.plant.is_some() && self.controller.is_some();
        let cyclictest = |load| self.cyclictest.as_ref().map(|_| Win::Cyclictest { load });
        let mut pairs = vec![
            [
                omm.then_some(Win::OmmWake { load: false }),
                cyclictest(false),
            ],
            [
                omm.then_some(Win::OmmRoundTrip),
                self.pingpong.as_ref().map(|_| Win::PingPong),
            ],
            [
                omm.then_some(Win::OmmPaced),
                self.pingpong.as_ref().map(|_| Win::PingPongPaced),
            ],
        ];
        if self.stress.is_some() {
            pairs.push([omm.then_some(Win::OmmWake { load: true }), cyclictest(true)]);
        }
        pairs
    }

    /// The tracking pair (once per run, after the rotations): paced and
    /// lockstep, when omm's binaries are here and it was asked for.
    fn tracking_pair(&self) -> Option<[Option<Win>; 2]> {
        let omm = self.plant.is_some() && self.controller.is_some();
        (omm && self.tracking_duration > 0.0).then_some([
            Some(Win::Tracking { paced: true }),
            Some(Win::Tracking { paced: false }),
        ])
    }

    /// Starts stress-ng on the other core for a pair of load windows.
    fn start_load(&self, rotation: usize) -> Result<Proc, String> {
        let log = self
            .dir
            .join("windows")
            .join(format!("stress-ng-{rotation}.log"));
        let p = Proc::spawn(
            "stress-ng",
            self.stress
                .as_ref()
                .expect("load windows only with stress-ng"),
            &self.stress_args(),
            log,
            true,
        )?;
        std::thread::sleep(Duration::from_millis(300));
        Ok(p)
    }
}

/// Holds `/dev/cpu_dma_latency` unless `--no-cpu-dma-latency`; the note
/// says which.
fn hold_cpu_dma_latency(leave_alone: bool) -> (DmaLatency, String) {
    if leave_alone {
        (
            DmaLatency { _file: None },
            "/dev/cpu_dma_latency left alone (--no-cpu-dma-latency; cyclictest with --laptop)"
                .to_string(),
        )
    } else {
        DmaLatency::hold()
    }
}

/// The in-process step timing: one short window per rotation.
struct Compute {
    benches: Vec<StepBench>,
    hists: Vec<Hist>,
    floor: Hist,
    windows: u32,
}

/// Histogram keys of the compute benches, in the order of [`Compute::new`].
const STEP_KEYS: [&str; 6] = [
    "step_ahc",
    "step_ctc",
    "step_ahc_25",
    "step_ahc_100",
    "step_ahc_400",
    "step_ahc_trajectory",
];

impl Compute {
    /// AHC and CTC at the default node count, then AHC at the others, then
    /// AHC fed by trajectory messages; built before the windows (settling
    /// the simulation takes a while).
    fn new() -> Result<Self, CliError> {
        let sin = Reference::Sinusoid;
        let configs = [
            (ControllerKind::Ahc, NODES[0], sin),
            (ControllerKind::Ctc, NODES[0], sin),
        ]
        .into_iter()
        .chain(NODES[1..].iter().map(|&n| (ControllerKind::Ahc, n, sin)))
        .chain([(ControllerKind::Ahc, NODES[0], Reference::Trajectory)]);
        let benches = configs
            .map(|(kind, nodes, r)| StepBench::new(kind, nodes, r).map_err(CliError::msg))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            hists: benches.iter().map(|_| new_hist()).collect(),
            benches,
            floor: new_hist(),
            windows: 0,
        })
    }

    /// One compute window at the end of rotation `r`.
    fn window(&mut self, plan: &Plan, r: usize) {
        self.windows += 1;
        let warnings = compute::window(
            &mut self.benches,
            &mut self.hists,
            &mut self.floor,
            plan.steps_per_window,
            plan.priority,
            Some(plan.cpu),
        );
        if r == 0 {
            for w in warnings {
                eprintln!("omm bench: compute: {w}");
            }
        }
        let p = hist::percentiles(&self.hists[0]);
        println!(
            "[rotation {}/{}] compute: AHC step p50 {} µs (running total of {} steps)",
            r + 1,
            plan.rotations,
            report::us(p.p50),
            p.count
        );
    }

    /// Adds the step and timer-floor histograms to `agg`.
    fn add_to(&self, agg: &mut Agg) {
        for (k, h) in STEP_KEYS.iter().zip(&self.hists) {
            agg.add_windows(k, h, self.windows);
        }
        agg.add_windows("timer_floor", &self.floor, self.windows);
    }
}

/// The windows of a run and what they measured so far.
struct Session<'a> {
    plan: &'a Plan,
    agg: Agg,
    notes: Vec<String>,
    /// Windows of omm that failed (a failed baseline is a note).
    failures: Vec<String>,
    /// Windows run so far, and in all.
    idx: usize,
    total: usize,
    cyclictest_broken: bool,
    /// "windows done / left" on a terminal (None: plain lines only).
    progress: Option<indicatif::ProgressBar>,
}

impl<'a> Session<'a> {
    fn new(plan: &'a Plan, notes: Vec<String>, total: usize) -> Self {
        Self {
            plan,
            agg: Agg::default(),
            notes,
            failures: Vec::new(),
            idx: 0,
            total,
            cyclictest_broken: false,
            progress: omm_bench::progress::line(
                total as u64,
                "{bar:24} {pos}/{len} windows done, {msg}",
            ),
        }
    }

    /// A result line: above the progress line on a terminal, plain otherwise.
    fn say(&self, line: String) {
        match &self.progress {
            Some(pb) => pb.println(line),
            None => println!("{line}"),
        }
    }

    /// One pair of windows in rotation `r` (under load when it is a load
    /// pair). False when the run was interrupted.
    fn run_pair(&mut self, r: usize, pair: &[Option<Win>; 2]) -> bool {
        let mut order: Vec<Win> = pair.iter().flatten().copied().collect();
        if r % 2 == 1 {
            order.reverse();
        }
        let load = matches!(
            order.first(),
            Some(Win::OmmWake { load: true } | Win::Cyclictest { load: true })
        );
        let mut stress = None;
        if load {
            match self.plan.start_load(r) {
                Ok(p) => stress = Some(p),
                Err(e) => {
                    self.notes.push(format!(
                        "stress-ng could not start, load windows skipped: {e}"
                    ));
                    return true;
                }
            }
        }
        let mut go_on = true;
        for w in order {
            if self.cyclictest_broken && matches!(w, Win::Cyclictest { .. }) {
                continue;
            }
            if !self.run_window(w) {
                go_on = false;
                break;
            }
        }
        if let Some(mut p) = stress {
            p.stop_with(libc::SIGINT);
        }
        go_on
    }

    /// One window: runs it, prints its percentiles and adds its histograms.
    /// False when the run was interrupted.
    fn run_window(&mut self, w: Win) -> bool {
        self.idx += 1;
        let idx = self.idx;
        let wdir = self
            .plan
            .dir
            .join("windows")
            .join(format!("{idx:03}-{}", w.slug()));
        let robot = format!("{}-{idx:03}", self.plan.robot);
        let seconds = match w {
            Win::Tracking { .. } => self.plan.tracking_duration,
            _ => self.plan.window,
        };
        let head = format!("[{idx}/{}] {} ({seconds:.1} s) … ", self.total, w.slug());
        if let Some(pb) = &self.progress {
            pb.set_position(idx as u64 - 1);
            pb.set_message(format!("{} left; now {}", self.total + 1 - idx, w.slug()));
        } else {
            print!("{head}");
            use std::io::Write;
            let _ = std::io::stdout().flush();
        }
        let head = if self.progress.is_some() {
            head
        } else {
            String::new()
        };
        let result = self.plan.run_window(w, &wdir, &robot);
        if let Some(pb) = &self.progress {
            pb.set_position(idx as u64);
            if idx == self.total {
                omm_bench::progress::finish(self.progress.take());
            }
        }
        match result {
            Ok(hs) => {
                let mut parts = Vec::new();
                for (k, h) in hs {
                    let p = hist::percentiles(&h);
                    parts.push(format!(
                        "{k} p50 {} p99 {} max {} µs",
                        report::us(p.p50),
                        report::us(p.p99),
                        report::us(p.max)
                    ));
                    self.agg.add(k, &h);
                }
                if let Win::Tracking { paced } = w {
                    let m = if paced { "paced" } else { "lockstep" };
                    if let Some(t) = self.plan.tracking.borrow().get(m) {
                        parts.push(format!(
                            "arm RMS after {} s: {:.4} / {:.4} / {:.4} rad, {} faults",
                            t.settle_s, t.rms[0], t.rms[1], t.rms[2], t.faults
                        ));
                    }
                }
                self.say(format!("{head}{}", parts.join("; ")));
                true
            }
            Err(e) => {
                self.say(format!("{head}FAILED"));
                eprintln!("omm bench: window {idx} ({}): {e}", w.slug());
                if matches!(w, Win::Cyclictest { .. }) {
                    // A baseline tool that cannot run here (e.g. not
                    // permitted SCHED_FIFO/mlockall) is a remark, not a
                    // failure of omm; it is not retried.
                    self.cyclictest_broken = true;
                    self.notes.push(format!(
                        "cyclictest failed, its remaining windows skipped: window {idx}: {e}"
                    ));
                } else {
                    self.failures
                        .push(format!("window {idx} ({}): {e}", w.slug()));
                }
                !rt::stop_requested()
            }
        }
    }
}

/// Prints what the run will do and how long it takes.
fn announce(plan: &Plan, per_rotation: usize) {
    let total_windows = per_rotation * plan.rotations;
    println!(
        "omm bench: {} rotation{} × {per_rotation} windows of {:.1} s (+ compute), ≈ {:.0} s; controller side on cpu {} (SCHED_FIFO {}), plant side on cpu {} ({}), out {}",
        plan.rotations,
        if plan.rotations == 1 { "" } else { "s" },
        plan.window,
        total_windows as f64 * (plan.window + 0.5) + plan.rotations as f64 * 2.0,
        plan.cpu,
        plan.priority,
        plan.other_cpu.map_or("-".into(), |c| c.to_string()),
        plan.plant_priority,
        plan.dir.display()
    );
}

/// Runs the benchmark: checks the arguments, finds the tools, measures the
/// rotations of windows (each followed by a compute window), then writes
/// the report.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    let set = Settings::from_args(&args)?;
    // The run folder (omm_shared::outdir): fresh, or an empty/--force --out.
    let out = omm_shared::outdir::run_dir("bench", args.out.as_deref(), args.force)
        .map_err(|e| CliError::arg("--out", e.to_string()))?;
    let mut args = args;
    args.out = Some(out.clone());
    if args.sim_speed_only {
        benchkit::simspeed::report(&out, args.duration).map_err(CliError::msg)?;
        return Ok(ExitCode::SUCCESS);
    }
    if args.cycle {
        return cycle_only(&args, &set);
    }
    std::fs::create_dir_all(out.join("windows"))
        .map_err(|e| CliError::arg("--out", format!("{}: {e}", out.display())))?;
    // Before measuring for minutes: can the results be written where asked?
    let repo_results = if args.update_results {
        Some(find_repo_results().ok_or_else(|| {
            CliError::arg(
                "--update-results",
                "no bench/RESULTS.md of omm above the current directory; run from inside the repository",
            )
        })?)
    } else {
        None
    };
    rt::install_stop_handler().map_err(CliError::msg)?;
    let (plan, notes) = Plan::new(&args, &set);
    let (_dma, dma_note) = hold_cpu_dma_latency(args.no_cpu_dma_latency);
    let pairs = plan.rotation_pairs();
    let per_rotation: usize = pairs.iter().flatten().flatten().count();
    let tracking_windows = plan
        .tracking_pair()
        .map_or(0, |p| p.iter().flatten().count());
    announce(&plan, per_rotation);

    let mut compute = Compute::new()?;
    let mut session = Session::new(
        &plan,
        notes,
        per_rotation * plan.rotations + tracking_windows,
    );
    let started = Instant::now();
    'rotations: for r in 0..plan.rotations {
        for pair in &pairs {
            if !session.run_pair(r, pair) {
                break 'rotations;
            }
        }
        compute.window(&plan, r);
        if rt::stop_requested() {
            session
                .failures
                .push("interrupted (SIGINT/SIGTERM): partial results".into());
            break;
        }
    }
    if let Some(pair) = plan.tracking_pair() {
        if !rt::stop_requested() {
            session.run_pair(0, &pair);
        }
    }
    compute.add_to(&mut session.agg);
    println!(
        "omm bench: measured in {:.0} s",
        started.elapsed().as_secs_f64()
    );

    benchkit::simspeed::report(&plan.dir, args.duration).map_err(CliError::msg)?;
    // The flight recorder: cycle cost with / without (interleaved windows),
    // MB per hour, replay speed (docs/recording.md).
    let record_cost = benchkit::recordcost::report(&plan.dir, 20, 2_000).map_err(CliError::msg)?;

    let failures = session.failures.clone();
    let report = build_report(
        &args,
        &plan,
        &session.agg,
        session.notes,
        failures.clone(),
        dma_note,
    );
    write_outputs(&plan, &session.agg, &report, repo_results.as_deref())?;
    append_record_section(&plan.dir.join("RESULTS.md"), &record_cost)?;
    let law = session
        .agg
        .get("step_ahc")
        .map(|h| hist::percentiles(h).p50);
    let cycle = benchkit::cycle::section(&plan.dir.join("windows"), law);
    append_text(&plan.dir.join("RESULTS.md"), &cycle)?;
    if let Some(repo) = repo_results.as_deref() {
        append_record_section(repo, &record_cost)?;
        append_text(repo, &cycle)?;
    }
    if failures.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "omm bench: {} window(s) failed; see the remarks in {}",
            failures.len(),
            plan.dir.join("RESULTS.md").display()
        );
        Ok(ExitCode::from(1))
    }
}

/// Appends `text` to `results`.
fn append_text(results: &Path, text: &str) -> Result<(), CliError> {
    let mut t = std::fs::read_to_string(results).map_err(|e| io_error(results, &e))?;
    t.push_str(text);
    std::fs::write(results, t).map_err(|e| io_error(results, &e))
}

/// `omm bench --cycle [--before DIR]` (`benchkit/cycle.rs`).
fn cycle_only(args: &Args, set: &Settings) -> Result<ExitCode, CliError> {
    let mut builds = vec![benchkit::cycle::Build::this().ok_or_else(|| {
        CliError::msg("omm-plant/omm-controller not found next to omm".to_string())
    })?];
    if let Some(d) = &args.before {
        builds.push(benchkit::cycle::Build::before(d).map_err(|e| CliError::arg("--before", e))?);
    }
    rt::install_stop_handler().map_err(CliError::msg)?;
    let (_dma, _) = hold_cpu_dma_latency(args.no_cpu_dma_latency);
    let plan = benchkit::cycle::Plan {
        dir: args.out.clone().unwrap_or_default(),
        window: args.window.unwrap_or(5.0),
        rotations: ((args.duration / args.window.unwrap_or(5.0)).round() as usize).max(1),
        cpu: set.cpu,
        other_cpu: (0..set.ncpu).find(|&c| c != set.cpu),
        priority: args.priority,
        robot: args.robot.clone(),
        builds,
        pingpong: procs::sibling("omm-pingpong"),
        cyclictest: procs::on_path("cyclictest"),
        stress: procs::on_path("stress-ng"),
    };
    benchkit::cycle::run(&plan).map_err(CliError::msg)?;
    Ok(ExitCode::SUCCESS)
}

/// Appends the flight recorder's section to `RESULTS.md`.
fn append_record_section(
    results: &Path,
    c: &benchkit::recordcost::RecordCost,
) -> Result<(), CliError> {
    let mut text = std::fs::read_to_string(results).map_err(|e| io_error(results, &e))?;
    text.push_str("\n## Flight recorder (in process, same run)\n\n");
    text.push_str(&benchkit::recordcost::table(c));
    std::fs::write(results, text).map_err(|e| io_error(results, &e))
}

/// Row labels, in table order.
fn label(key: &str, plan: &Plan) -> String {
    let other = plan.other_cpu.map_or("-".into(), |c| c.to_string());
    match key {
        "wake_omm" => "wake-up latency: omm-controller (realtime)".into(),
        "wake_cyclictest" => "wake-up latency: cyclictest".into(),
        "wake_omm_load" => {
            format!("wake-up latency under load: omm-controller, stress-ng on cpu {other}")
        }
        "wake_cyclictest_load" => {
            format!("wake-up latency under load: cyclictest, stress-ng on cpu {other}")
        }
        "round_trip_omm" => "round trip: omm-plant → omm-controller → omm-plant (lockstep)".into(),
        "round_trip_pingpong" => {
            "round trip: omm-pingpong back to back (raw iceoryx2, same payloads)".into()
        }
        "round_trip_paced" => format!(
            "round trip: omm-plant → omm-controller → omm-plant (paced, both on cpu {})",
            plan.cpu
        ),
        "round_trip_realtime" => {
            "round trip: omm-plant → omm-controller → omm-plant (realtime)".into()
        }
        "round_trip_pingpong_1khz" => format!(
            "round trip: omm-pingpong --period-us 1000 (both on cpu {})",
            plan.cpu
        ),
        "sense_to_actuate_paced" => "sense → actuate in omm-plant (paced)".into(),
        "sense_to_actuate_realtime" => "sense → actuate in omm-plant (realtime)".into(),
        "step_ahc_trajectory" => "AHC step (7 nodes) fed by trajectory messages, in process".into(),
        "cycle_omm" => "controller cycle work (read → publish) in omm-controller".into(),
        "step_ahc" => "AHC step (7 nodes), in process".into(),
        "step_ctc" => "CTC step, in process".into(),
        "step_ahc_25" => "AHC step, 25 nodes".into(),
        "step_ahc_100" => "AHC step, 100 nodes".into(),
        "step_ahc_400" => "AHC step, 400 nodes".into(),
        "timer_floor" => "timer floor: two CLOCK_MONOTONIC reads".into(),
        k => k.into(),
    }
}

const ORDER: [&str; 19] = [
    "wake_omm",
    "wake_cyclictest",
    "wake_omm_load",
    "wake_cyclictest_load",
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

fn build_report(
    args: &Args,
    plan: &Plan,
    agg: &Agg,
    mut notes: Vec<String>,
    failures: Vec<String>,
    dma_note: String,
) -> Report {
    let pct = |k: &str| agg.get(k).map(hist::percentiles);
    let rows: Vec<Row> = ORDER
        .iter()
        .filter_map(|&k| {
            let (h, n) = agg.h.get(k)?;
            (!h.is_empty()).then(|| Row {
                key: k.into(),
                label: label(k, plan),
                windows: *n,
                p: hist::percentiles(h),
                note: String::new(),
            })
        })
        .collect();
    let mut ratios = Vec::new();
    let mut ratio = |what: String, o: Option<u64>, b: Option<u64>, goal: f64| {
        if let (Some(o), Some(b)) = (o, b) {
            let r = o as f64 / b.max(1) as f64;
            ratios.push(Ratio {
                what,
                omm_ns: o,
                baseline_ns: Some(b),
                ratio: Some(r),
                goal: format!("≤ {goal}"),
                met: Some(r <= goal),
            });
        }
    };
    let (wo, wc) = (pct("wake_omm"), pct("wake_cyclictest"));
    ratio(
        "wake-up p99: omm-controller / cyclictest".into(),
        wo.map(|p| p.p99),
        wc.map(|p| p.p99),
        1.2,
    );
    ratio(
        "wake-up p99.9: omm-controller / cyclictest".into(),
        wo.map(|p| p.p999),
        wc.map(|p| p.p999),
        1.2,
    );
    let (lo, lc) = (pct("wake_omm_load"), pct("wake_cyclictest_load"));
    ratio(
        "wake-up p99 under load: omm-controller / cyclictest".into(),
        lo.map(|p| p.p99),
        lc.map(|p| p.p99),
        1.2,
    );
    ratio(
        "wake-up p99.9 under load: omm-controller / cyclictest".into(),
        lo.map(|p| p.p999),
        lc.map(|p| p.p999),
        1.2,
    );
    ratio(
        "round trip p50: omm (lockstep) / omm-pingpong".into(),
        pct("round_trip_omm").map(|p| p.p50),
        pct("round_trip_pingpong").map(|p| p.p50),
        1.5,
    );
    ratio(
        "round trip p50 at 1 kHz: omm (paced) / omm-pingpong --period-us 1000".into(),
        pct("round_trip_paced").map(|p| p.p50),
        pct("round_trip_pingpong_1khz").map(|p| p.p50),
        1.5,
    );
    if let (Some(o), Some(b)) = (
        pct("round_trip_realtime").map(|p| p.p50),
        pct("round_trip_pingpong_1khz").map(|p| p.p50),
    ) {
        ratios.push(Ratio {
            what: "round trip p50 at 1 kHz: omm (realtime) / omm-pingpong --period-us 1000 (for comparison: realtime answers in the next period)".into(),
            omm_ns: o,
            baseline_ns: Some(b),
            ratio: Some(o as f64 / b.max(1) as f64),
            goal: "—".into(),
            met: None,
        });
    }
    if let (Some(t), Some(s)) = (pct("step_ahc_trajectory"), pct("step_ahc")) {
        ratios.push(Ratio {
            what: "AHC step p50: trajectory messages / built-in sinusoid".into(),
            omm_ns: t.p50,
            baseline_ns: Some(s.p50),
            ratio: Some(t.p50 as f64 / s.p50.max(1) as f64),
            goal: "—".into(),
            met: None,
        });
    }
    if let Some(p) = pct("step_ahc") {
        ratios.push(Ratio {
            what: "AHC step median (7 nodes, in process)".into(),
            omm_ns: p.p50,
            baseline_ns: None,
            ratio: None,
            goal: "≤ 1 µs".into(),
            met: Some(p.p50 <= 1000),
        });
    }
    let scaling: Vec<Scaling> = {
        let keys = ["step_ahc", "step_ahc_25", "step_ahc_100", "step_ahc_400"];
        let base = pct(keys[0]).map_or(1, |p| p.p50.max(1));
        NODES
            .iter()
            .zip(keys)
            .filter_map(|(&n, k)| {
                pct(k).map(|p| Scaling {
                    nodes: n,
                    p,
                    p50_ratio: p.p50 as f64 / base as f64,
                })
            })
            .collect()
    };
    let other = plan.other_cpu.map_or("-".into(), |c| c.to_string());
    let mut setup = vec![
        format!(
            "{} rotation(s) of interleaved windows of {:.1} s; {:.1} s measured per quantity; {} timed steps per controller configuration",
            plan.rotations, plan.window, args.duration, plan.steps_per_window * plan.rotations
        ),
        format!(
            "Controller side — `omm-controller`, cyclictest, the pong of `omm-pingpong`, the compute thread — on cpu {} at SCHED_FIFO {} with mlockall; plant side — `omm-plant`, the ping — on cpu {other} at SCHED_FIFO {}",
            plan.cpu, plan.priority, plan.plant_priority
        ),
    ];
    if plan.cyclictest.is_some() {
        setup.push(format!(
            "`cyclictest {}`",
            plan.cyclictest_args().join(" ").replace(
                &format!("-l {}", ((plan.window * 1000.0).round() as u64).max(1)),
                "-l <window in ms>"
            )
        ));
    }
    if plan.stress.is_some() {
        setup.push(format!(
            "Load: `stress-ng {}`",
            plan.stress_args()[..6].join(" ")
        ));
    }
    setup.push(dma_note);
    notes.extend(failures);
    if plan.overflows.get() > 0 {
        notes.push(format!(
            "cyclictest: {} sample(s) beyond its {} µs histogram, recorded at its maximum (an upper bound)",
            plan.overflows.get(),
            CYCLICTEST_HIST_US
        ));
    }
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let command = std::iter::once("omm".to_string())
        .chain(std::env::args().skip(1).map(|a| quote(&a)))
        .collect::<Vec<_>>()
        .join(" ");
    Report {
        machine: benchkit::machine::describe(),
        command,
        date_utc: report::utc(now),
        out_dir: plan.dir.display().to_string(),
        setup,
        ratios,
        rows,
        scaling,
        ctc: pct("step_ctc"),
        tracking: plan.tracking.borrow().clone(),
        tracking_duration: plan.tracking_duration,
        notes,
        plots: vec![
            (
                "Wake-up latency: omm-controller vs cyclictest, idle and under load".into(),
                "wake.png".into(),
            ),
            (
                "Round trip: omm (lockstep, paced, realtime) vs raw iceoryx2 ping-pong (back to back, 1 kHz)".into(),
                "round_trip.png".into(),
            ),
            (
                "AHC step cost vs RBF node count".into(),
                "node_scaling.png".into(),
            ),
        ],
    }
}

/// Writes everything into `--out` — the `.hgrm` files, the three plots,
/// `bench.json` and `RESULTS.md` — prints the tables, and, with
/// `--update-results`, rewrites the repository's `bench/RESULTS.md`.
fn write_outputs(
    plan: &Plan,
    agg: &Agg,
    report: &Report,
    repo_results: Option<&Path>,
) -> Result<(), CliError> {
    write_histograms(&plan.dir, agg)?;
    wake_plot(plan, agg)?;
    round_trip_plot(plan, agg)?;
    scaling_plot(plan, report)?;
    let results = write_report(&plan.dir, report)?;
    print_tables(report);
    println!(
        "omm bench: wrote {} (plots, .hgrm files, bench.json)",
        results.display()
    );
    if let Some(repo) = repo_results {
        let rel = pathdiff(&plan.dir, repo.parent().and_then(Path::parent));
        let md = report::markdown(report, Some(&rel));
        std::fs::write(repo, md).map_err(|e| io_error(repo, &e))?;
        println!("omm bench: rewrote {}", repo.display());
    }
    Ok(())
}

fn io_error(p: &Path, e: &dyn std::fmt::Display) -> CliError {
    CliError::msg(format!("{}: {e}", p.display()))
}

/// `<key>.hgrm` for every aggregated histogram.
fn write_histograms(dir: &Path, agg: &Agg) -> Result<(), CliError> {
    for (k, (h, _)) in &agg.h {
        let p = dir.join(format!("{k}.hgrm"));
        omm_shared::latency::write_hgrm(h, &p).map_err(|e| io_error(&p, &e))?;
    }
    Ok(())
}

/// The percentile curve of histogram `key`, if it was measured.
fn curve(agg: &Agg, key: &str, label: String, color: plots::Rgb, dashed: bool) -> Option<Curve> {
    agg.get(key).map(|h| Curve {
        dashed,
        ..Curve::line(label, hist::percentile_curve(h), color)
    })
}

/// The plot title, marked when nothing was measured.
fn title(t: &str, curves: &[Curve]) -> String {
    if curves.is_empty() {
        format!("{t} — not measured (see RESULTS.md)")
    } else {
        t.to_string()
    }
}

/// `wake.png`: omm-controller against cyclictest, idle and under load.
fn wake_plot(plan: &Plan, agg: &Agg) -> Result<(), CliError> {
    let other = plan.other_cpu.map_or("-".into(), |c| c.to_string());
    let curves: Vec<Curve> = [
        curve(agg, "wake_omm", "omm-controller".into(), plots::OMM, false),
        curve(
            agg,
            "wake_cyclictest",
            "cyclictest".into(),
            plots::BASELINE,
            false,
        ),
        curve(
            agg,
            "wake_omm_load",
            format!("omm-controller, stress-ng on cpu {other}"),
            plots::OMM_LOAD,
            true,
        ),
        curve(
            agg,
            "wake_cyclictest_load",
            format!("cyclictest, stress-ng on cpu {other}"),
            plots::BASELINE_LOAD,
            true,
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    let t = format!(
        "Wake-up latency, 1 ms period, cpu {}, SCHED_FIFO {}",
        plan.cpu, plan.priority
    );
    plots::percentile_plot(&plan.dir.join("wake.png"), &title(&t, &curves), &curves)
        .map_err(CliError::msg)
}

/// `round_trip.png`: omm in lockstep against the raw ping-pong.
fn round_trip_plot(plan: &Plan, agg: &Agg) -> Result<(), CliError> {
    let curves: Vec<Curve> = [
        curve(
            agg,
            "round_trip_omm",
            "omm: plant → controller → plant (lockstep)".into(),
            plots::OMM,
            false,
        ),
        curve(
            agg,
            "round_trip_pingpong",
            "omm-pingpong: raw iceoryx2, same payloads and wake".into(),
            plots::BASELINE,
            false,
        ),
        curve(
            agg,
            "round_trip_paced",
            "omm: paced, 1 kHz".into(),
            plots::OMM_LOAD,
            true,
        ),
        curve(
            agg,
            "round_trip_pingpong_1khz",
            "omm-pingpong --period-us 1000".into(),
            plots::BASELINE_LOAD,
            true,
        ),
        curve(
            agg,
            "round_trip_realtime",
            "omm: realtime (answered a period later)".into(),
            plots::REFERENCE,
            false,
        ),
    ]
    .into_iter()
    .flatten()
    .collect();
    let t = "Round trip PlantState (232 B) → Command (112 B)";
    plots::percentile_plot(
        &plan.dir.join("round_trip.png"),
        &title(t, &curves),
        &curves,
    )
    .map_err(CliError::msg)
}

/// `node_scaling.png`: AHC step p50 and p99 against the node count, CTC as
/// a reference line.
fn scaling_plot(plan: &Plan, report: &Report) -> Result<(), CliError> {
    let pts = |f: &dyn Fn(&omm_shared::latency::Percentiles) -> u64| -> Vec<(f64, f64)> {
        report
            .scaling
            .iter()
            .map(|s| (s.nodes as f64, f(&s.p) as f64 / 1000.0))
            .collect()
    };
    let mut curves: Vec<Curve> = Vec::new();
    if !report.scaling.is_empty() {
        curves.push(Curve {
            markers: true,
            labels_below: true,
            ..Curve::line("AHC p50", pts(&|p| p.p50), plots::OMM)
        });
        curves.push(Curve {
            dashed: true,
            markers: true,
            ..Curve::line("AHC p99", pts(&|p| p.p99), plots::OMM_LOAD)
        });
    }
    if let Some(c) = &report.ctc {
        let (lo, hi) = (NODES[0] as f64, NODES[NODES.len() - 1] as f64);
        let v = c.p50 as f64 / 1000.0;
        curves.push(Curve {
            dashed: true,
            ..Curve::line(
                format!("CTC p50 (no network): {}", plots::duration_label(v)),
                vec![(lo, v), (hi, v)],
                plots::REFERENCE,
            )
        });
    }
    plots::scaling_plot(
        &plan.dir.join("node_scaling.png"),
        &title("AHC step cost vs RBF node count (in process)", &curves),
        &NODES,
        &curves,
    )
    .map_err(CliError::msg)
}

/// `bench.json` and `RESULTS.md` in `dir`; returns the path of the latter.
fn write_report(dir: &Path, report: &Report) -> Result<PathBuf, CliError> {
    let json = dir.join("bench.json");
    std::fs::write(
        &json,
        serde_json::to_string_pretty(report).expect("plain data") + "\n",
    )
    .map_err(|e| io_error(&json, &e))?;
    let results = dir.join("RESULTS.md");
    std::fs::write(&results, report::markdown(report, None)).map_err(|e| io_error(&results, &e))?;
    Ok(results)
}

/// The ratio, percentile, load and scaling tables and the remarks, on stdout.
fn print_tables(report: &Report) {
    println!();
    println!("{}", report::ratio_table(&report.ratios));
    println!("{}", report::percentile_table(&report.rows));
    let load = report::load_table(&report.rows);
    if !load.is_empty() {
        println!("{load}");
    }
    let tracking = report::tracking_table(&report.tracking);
    if !tracking.is_empty() {
        println!("{tracking}");
    }
    println!(
        "{}",
        report::scaling_table(&report.scaling, report.ctc.as_ref())
    );
    for n in &report.notes {
        println!("* {n}");
    }
}

/// `dir` relative to the repository root when below it, else as given.
fn pathdiff(dir: &Path, root: Option<&Path>) -> String {
    let abs = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_path_buf());
    if let Some(root) = root.and_then(|r| std::fs::canonicalize(r).ok()) {
        if let Ok(rel) = abs.strip_prefix(&root) {
            return rel.display().to_string();
        }
    }
    abs.display().to_string()
}

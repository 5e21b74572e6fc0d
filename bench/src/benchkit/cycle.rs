//! The cost of a cycle (`omm bench --cycle`, and a section of every
//! `omm bench` report): where the controller's and the plant's cycle work
//! goes, stage by stage, against the law's own step, the raw iceoryx2
//! ping-pong and cyclictest; before and after a change when `--before DIR`
//! names the binaries of the earlier build; and where the controller's
//! memory goes.
//!
//! * **Stages.** `omm-controller` and `omm-plant` write one HdrHistogram
//!   per stage of their cycle (`stage_<name>.hgrm`, ns) and the stage
//!   means in their `summary.json` (`"stages"`); each histogram holds one
//!   value per cycle (0 when the stage did not run), so the means add up
//!   to the mean cycle work (`stage_work.hgrm`). The tables here add the
//!   windows up.
//! * **Interleaved windows.** `--cycle` runs, per rotation, each group of
//!   windows — lockstep round trip (after, before, `omm-pingpong`), paced
//!   at 1 kHz (after, before, `omm-pingpong --period-us 1000`), realtime
//!   wake-up (after, before, cyclictest) and the same under load
//!   (stress-ng on the other core) — in an order that rotates every
//!   rotation, so drift of the machine hits each alike.
//!
//! Not real-time code: it starts processes and reads their files.

use super::compute::{self, Reference, StepBench};
use super::hist::{self, new_hist, Hist};
use super::report::us;
use omm_bench::procs::{self, Proc};
use omm_shared::rt;
use omm_shared::scenario::ControllerKind;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The controller's stage names, in cycle order (`omm_controller::runtime::stage`).
pub const CONTROLLER_STAGES: [&str; 8] = [
    "receive",
    "checks",
    "trajectory",
    "law",
    "publish",
    "record",
    "events",
    "status",
];
/// The plant's stage names (`omm_plant::bridge::stage`).
pub const PLANT_STAGES: [&str; 5] = ["receive", "apply", "step", "publish", "record"];

/// Stage histograms and means of one side in one mode, over windows.
#[derive(Debug, Default)]
pub struct StageAgg {
    /// Stage (and `work`) → histogram.
    pub hists: BTreeMap<String, Hist>,
    /// Stage (and `work`) → (Σ mean·count, Σ count).
    pub means: BTreeMap<String, (f64, u64)>,
    /// Windows added.
    pub windows: u32,
}

impl StageAgg {
    /// Adds the stages of one output folder (`controller/` or `plant/`):
    /// its `stage_*.hgrm` and the means of its `summary.json`. False when
    /// the folder has no stage timing (an older build).
    pub fn add_dir(&mut self, dir: &Path, names: &[&str]) -> bool {
        let Ok(text) = std::fs::read_to_string(dir.join("summary.json")) else {
            return false;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            return false;
        };
        let Some(m) = v
            .get("stages")
            .and_then(omm_shared::stages::means_from_json)
        else {
            return false;
        };
        for n in names.iter().copied().chain(["work"]) {
            if let Some(&(mean, c)) = m.get(n) {
                let e = self.means.entry(n.to_string()).or_default();
                e.0 += mean * c as f64;
                e.1 += c;
            }
            let p = dir.join(format!("stage_{n}.hgrm"));
            if let Ok(t) = std::fs::read_to_string(&p) {
                if let Ok(h) = hist::parse_hgrm(&t) {
                    hist::add(self.hists.entry(n.to_string()).or_insert_with(new_hist), &h);
                }
            }
        }
        self.windows += 1;
        true
    }

    /// Mean [ns] of a stage over every cycle added.
    pub fn mean(&self, n: &str) -> Option<f64> {
        self.means
            .get(n)
            .filter(|(_, c)| *c > 0)
            .map(|(s, c)| s / *c as f64)
    }

    /// The Markdown table: mean, p50, p99, p99.9 per stage, the sum of the
    /// means against the work's mean, and (`law_ns`) the law's own step.
    pub fn table(&self, names: &[&str], law_ns: Option<(&str, u64)>) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "| stage | mean [µs] | share | p50 [µs] | p99 [µs] | p99.9 [µs] |"
        );
        let _ = writeln!(out, "|---|---:|---:|---:|---:|---:|");
        let work = self.mean("work").unwrap_or(0.0);
        let mut sum = 0.0;
        for n in names {
            let m = self.mean(n).unwrap_or(0.0);
            sum += m;
            let p = self
                .hists
                .get(*n)
                .map(hist::percentiles)
                .unwrap_or_default();
            let share = if work > 0.0 { 100.0 * m / work } else { 0.0 };
            let _ = writeln!(
                out,
                "| {n} | {} | {share:.0} % | {} | {} | {} |",
                us(m.round() as u64),
                us(p.p50),
                us(p.p99),
                us(p.p999)
            );
        }
        let p = self
            .hists
            .get("work")
            .map(hist::percentiles)
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "| **cycle work** (sum of the stages of each cycle) | {} | 100 % | {} | {} | {} |",
            us(work.round() as u64),
            us(p.p50),
            us(p.p99),
            us(p.p999)
        );
        let _ = writeln!(
            out,
            "| sum of the stage means | {} | | | | |",
            us(sum.round() as u64)
        );
        if let Some((label, law)) = law_ns {
            let _ = writeln!(
                out,
                "| cycle work p50 − {label} p50 | | | {} | | |",
                us(p.p50.saturating_sub(law))
            );
        }
        out
    }
}

/// Where `omm bench`'s windows put their outputs: the `windows/NNN-<slug>`
/// folders. Adds the stages of every folder whose slug is `slug`.
pub fn collect(windows: &Path, slug: &str, side: &str, names: &[&str]) -> StageAgg {
    let mut agg = StageAgg::default();
    let Ok(rd) = std::fs::read_dir(windows) else {
        return agg;
    };
    let mut dirs: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .and_then(|n| n.split_once('-'))
                .is_some_and(|(_, s)| s == slug)
        })
        .collect();
    dirs.sort();
    for d in dirs {
        agg.add_dir(&d.join(side), names);
    }
    agg
}

/// The memory of a finished controller run (its `summary.json`): `(VmRSS,
/// VmLck, owners table)`.
pub fn memory_of(cdir: &Path) -> Option<(u64, u64, String)> {
    let text = std::fs::read_to_string(cdir.join("summary.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let rss = v.get("rss_kb")?.as_u64()?;
    let lck = v.get("locked_kb")?.as_u64()?;
    let mut t = String::new();
    if let Some(owners) = v
        .get("memory")
        .and_then(|m| m.get("owners"))
        .and_then(|o| o.as_object())
    {
        let _ = writeln!(
            t,
            "| owner | resident [MiB] | locked [MiB] | mapped [MiB] |"
        );
        let _ = writeln!(t, "|---|---:|---:|---:|");
        let mib = |o: &serde_json::Value, k: &str| {
            o.get(k).and_then(|x| x.as_u64()).unwrap_or(0) as f64 / 1024.0
        };
        for (n, o) in owners {
            let _ = writeln!(
                t,
                "| {n} | {:.1} | {:.1} | {:.1} |",
                mib(o, "rss_kb"),
                mib(o, "locked_kb"),
                mib(o, "size_kb")
            );
        }
        let _ = writeln!(
            t,
            "| **total** (`VmRSS`, `VmLck`) | {:.1} | {:.1} | |",
            rss as f64 / 1024.0,
            lck as f64 / 1024.0
        );
    }
    Some((rss, lck, t))
}

/// The section appended to `omm bench`'s `RESULTS.md`: the stage tables
/// of the realtime, lockstep and paced windows (`law_p50_ns`: the
/// in-process AHC step) and the memory of the paced tracking run.
pub fn section(windows: &Path, law_p50_ns: Option<u64>) -> String {
    let mut out = String::new();
    out.push_str("\n## Where the cycle goes (per-stage timing, same run)\n\n");
    out.push_str(
        "Each process times the stages of every cycle (one `CLOCK_MONOTONIC` read per stage boundary; \
         a stage that did not run counts 0), so the stage means add up to the mean cycle work. \
         From `stage_*.hgrm` and `summary.json` of each window's `controller/` and `plant/`.\n\n",
    );
    let law = law_p50_ns.map(|l| ("in-process AHC step", l));
    for (slug, what) in [
        ("omm-wake", "realtime (wake-up windows)"),
        ("omm-round-trip", "lockstep (round-trip windows)"),
        ("omm-paced", "paced at 1 kHz"),
    ] {
        let c = collect(windows, slug, "controller", &CONTROLLER_STAGES);
        if c.windows > 0 {
            let _ = writeln!(out, "### omm-controller, {what}: {} window(s)\n", c.windows);
            out.push_str(&c.table(&CONTROLLER_STAGES, law));
            out.push('\n');
        }
        let p = collect(windows, slug, "plant", &PLANT_STAGES);
        if p.windows > 0 {
            let _ = writeln!(out, "### omm-plant, {what}: {} window(s)\n", p.windows);
            out.push_str(&p.table(&PLANT_STAGES, None));
            out.push('\n');
        }
    }
    // Memory: the paced tracking run (the longest controller run).
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(windows)
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    dirs.sort();
    if let Some((rss, lck, t)) = dirs
        .iter()
        .rev()
        .filter(|d| {
            d.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with("tracking-paced") || n.ends_with("omm-paced"))
        })
        .find_map(|d| memory_of(&d.join("controller")))
    {
        let _ = writeln!(
            out,
            "### omm-controller memory at the end of a paced run\n\nVmRSS {:.1} MiB, VmLck {:.1} MiB (goal ≤ 64 and ≤ 128), by owner (`/proc/self/smaps`, `docs/deploy.md`):\n",
            rss as f64 / 1024.0,
            lck as f64 / 1024.0
        );
        out.push_str(&t);
    }
    out
}

/// The binaries of one build.
#[derive(Debug, Clone)]
pub struct Build {
    /// `before` or `after`.
    pub name: &'static str,
    /// `omm-plant`.
    pub plant: PathBuf,
    /// `omm-controller`.
    pub controller: PathBuf,
    /// Knows the flags and files of this version (stage timing, `--helper-cpu`).
    pub current: bool,
}

impl Build {
    /// The build next to `omm` (this one).
    pub fn this() -> Option<Self> {
        Some(Self {
            name: "after",
            plant: procs::sibling("omm-plant")?,
            controller: procs::sibling("omm-controller")?,
            current: true,
        })
    }

    /// The build in `dir` (`omm-plant`, `omm-controller`).
    pub fn before(dir: &Path) -> Result<Self, String> {
        let b = Self {
            name: "before",
            plant: dir.join("omm-plant"),
            controller: dir.join("omm-controller"),
            current: false,
        };
        for p in [&b.plant, &b.controller] {
            if !p.is_file() {
                return Err(format!("--before: {} does not exist", p.display()));
            }
        }
        Ok(b)
    }
}

/// What `--cycle` runs.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Output directory.
    pub dir: PathBuf,
    /// Window length [s].
    pub window: f64,
    /// Rotations.
    pub rotations: usize,
    /// The controller's CPU.
    pub cpu: usize,
    /// The plant's CPU in lockstep and realtime, stress-ng's.
    pub other_cpu: Option<usize>,
    /// Controller priority (the plant runs at P − 10).
    pub priority: i32,
    /// Robot name prefix.
    pub robot: String,
    /// The builds (this one first).
    pub builds: Vec<Build>,
    /// `omm-pingpong`.
    pub pingpong: Option<PathBuf>,
    /// cyclictest.
    pub cyclictest: Option<PathBuf>,
    /// stress-ng.
    pub stress: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Lockstep,
    Paced,
    Realtime { load: bool },
}

impl Kind {
    fn slug(self) -> &'static str {
        match self {
            Kind::Lockstep => "lockstep",
            Kind::Paced => "paced",
            Kind::Realtime { load: false } => "realtime",
            Kind::Realtime { load: true } => "realtime-load",
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Job {
    Omm(usize, Kind),
    PingPong { paced: bool },
    Cyclictest { load: bool },
}

impl Plan {
    fn plant_priority(&self) -> i32 {
        if self.priority > 0 {
            (self.priority - 10).max(1)
        } else {
            0
        }
    }

    fn omm_window(&self, b: &Build, k: Kind, dir: &Path, robot: &str) -> Result<(), String> {
        let s = |v: &dyn ToString| v.to_string();
        let mode = match k {
            Kind::Lockstep => "lockstep",
            Kind::Paced => "paced",
            Kind::Realtime { .. } => "realtime",
        };
        let plant_cpu = if k == Kind::Paced {
            Some(self.cpu)
        } else {
            self.other_cpu
        };
        let mut pa: Vec<String> = vec![
            "--robot".into(),
            robot.into(),
            "--mode".into(),
            mode.into(),
            "--out".into(),
            dir.display().to_string(),
            "--priority".into(),
            s(&self.plant_priority()),
        ];
        if let Some(c) = plant_cpu {
            pa.extend(["--cpu".into(), s(&c)]);
        }
        if b.current && k != Kind::Paced {
            // The plant's helpers stay on its own core, off the controller's.
            if let Some(c) = self.other_cpu {
                pa.extend(["--helper-cpu".into(), s(&c)]);
            }
        }
        let timed = k != Kind::Lockstep;
        if timed {
            pa.extend(["--duration".into(), format!("{}", self.window + 20.0)]);
        }
        let mut p = Proc::spawn("omm-plant", &b.plant, &pa, dir.join("plant.log"), false)?;
        p.wait_for_mark(
            omm_plant::PLANT_READY_MARK,
            Duration::from_secs(30),
            &rt::stop_requested,
        )?;
        let mut ca: Vec<String> = vec![
            "--robot".into(),
            robot.into(),
            "--mode".into(),
            mode.into(),
            "--controller".into(),
            "ahc".into(),
            "--out".into(),
            dir.display().to_string(),
            "--cpu".into(),
            s(&self.cpu),
            "--priority".into(),
            s(&self.priority),
        ];
        if timed {
            ca.extend(["--duration".into(), format!("{}", self.window)]);
        }
        let mut c = Proc::spawn(
            "omm-controller",
            &b.controller,
            &ca,
            dir.join("controller.log"),
            false,
        )?;
        if timed {
            wait_ok(&mut c, Duration::from_secs_f64(self.window + 30.0))?;
            procs::stopped_ok(&mut p)?;
        } else {
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs_f64(self.window) {
                if rt::stop_requested() {
                    return Err("interrupted".into());
                }
                if let Some(st) = c.poll().or_else(|| p.poll()) {
                    return Err(format!("ended early ({})", procs::describe(st)));
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            procs::stopped_ok(&mut p)?;
            procs::stopped_ok(&mut c)?;
        }
        // Only histograms and summaries are used.
        for side in ["controller", "plant"] {
            if let Ok(rd) = std::fs::read_dir(dir.join(side)) {
                for e in rd.flatten() {
                    let path = e.path();
                    if matches!(
                        path.extension().and_then(|x| x.to_str()),
                        Some("mcap" | "ring" | "csv")
                    ) {
                        let _ = std::fs::remove_file(&path);
                    }
                }
            }
        }
        Ok(())
    }

    fn groups(&self) -> Vec<Vec<Job>> {
        let omm = |k: Kind| (0..self.builds.len()).map(move |i| Job::Omm(i, k));
        let mut g: Vec<Vec<Job>> = Vec::new();
        let mut l: Vec<Job> = omm(Kind::Lockstep).collect();
        let mut p: Vec<Job> = omm(Kind::Paced).collect();
        if self.pingpong.is_some() {
            l.push(Job::PingPong { paced: false });
            p.push(Job::PingPong { paced: true });
        }
        g.push(l);
        g.push(p);
        for load in [false, true] {
            if load && (self.stress.is_none() || self.other_cpu.is_none()) {
                continue;
            }
            let mut r: Vec<Job> = omm(Kind::Realtime { load }).collect();
            if self.cyclictest.is_some() {
                r.push(Job::Cyclictest { load });
            }
            g.push(r);
        }
        g
    }

    fn start_stress(&self, log: PathBuf) -> Result<Proc, String> {
        let other = self.other_cpu.unwrap_or(0);
        let a: Vec<String> = vec![
            "--cpu".into(),
            "1".into(),
            "--cpu-method".into(),
            "matrixprod".into(),
            "--taskset".into(),
            other.to_string(),
            "--timeout".into(),
            format!("{}s", (self.window * 8.0 + 120.0).ceil() as u64),
            "--quiet".into(),
        ];
        let p = Proc::spawn("stress-ng", self.stress.as_ref().unwrap(), &a, log, true)?;
        std::thread::sleep(Duration::from_millis(300));
        Ok(p)
    }
}

fn wait_ok(p: &mut Proc, timeout: Duration) -> Result<(), String> {
    match p.wait_for(timeout) {
        Some(s) if s.success() => Ok(()),
        Some(s) => Err(format!(
            "{} failed ({}): {}",
            p.name,
            procs::describe(s),
            p.tail()
        )),
        None => {
            p.stop();
            Err(format!("{} did not finish in time", p.name))
        }
    }
}

fn read_hgrm(p: &Path) -> Option<Hist> {
    let t = std::fs::read_to_string(p).ok()?;
    hist::parse_hgrm(&t).ok()
}

/// The controller's histogram `metric`: lossless from `latency.hlog`,
/// else from `<metric>.hgrm`.
fn controller_metric(cdir: &Path, metric: &str) -> Option<Hist> {
    if let Ok(bytes) = std::fs::read(cdir.join("latency.hlog")) {
        if let Ok((h, _)) = hist::parse_hlog(&bytes, metric) {
            if !h.is_empty() {
                return Some(h);
            }
        }
    }
    read_hgrm(&cdir.join(format!("{metric}.hgrm")))
}

#[derive(Debug, Default)]
struct Results {
    /// `"<build>/<kind>/<metric>"` or `"pingpong"`, `"pingpong_1khz"`,
    /// `"cyclictest"`, `"cyclictest_load"` → histogram.
    hists: BTreeMap<String, Hist>,
    /// `"<build>/<kind>/<side>"` → stages.
    stages: BTreeMap<String, StageAgg>,
    /// `"<build>"` → (VmRSS, VmLck, owners table) of the last paced run.
    memory: BTreeMap<String, (u64, u64, String)>,
    failures: Vec<String>,
}

impl Results {
    fn add(&mut self, k: String, h: &Hist) {
        hist::add(self.hists.entry(k).or_insert_with(new_hist), h);
    }
    fn p(&self, k: &str) -> Option<omm_shared::latency::Percentiles> {
        self.hists.get(k).map(hist::percentiles)
    }
}

/// Runs `--cycle`: the interleaved windows, an in-process law window, and
/// writes `cycle.md` into the plan's folder; returns its text.
pub fn run(plan: &Plan) -> Result<String, String> {
    let wdir = plan.dir.join("windows");
    std::fs::create_dir_all(&wdir).map_err(|e| format!("{}: {e}", wdir.display()))?;
    let groups = plan.groups();
    let total: usize = groups.iter().map(Vec::len).sum::<usize>() * plan.rotations;
    println!(
        "omm bench --cycle: {} rotation(s) × {} windows of {:.1} s, builds: {}",
        plan.rotations,
        total / plan.rotations.max(1),
        plan.window,
        plan.builds
            .iter()
            .map(|b| format!("{} ({})", b.name, b.controller.display()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut res = Results::default();
    let mut idx = 0;
    'outer: for r in 0..plan.rotations {
        for g in &groups {
            let mut order = g.clone();
            // Rotate the order within the group every rotation.
            let n = order.len();
            order.rotate_left(r % n.max(1));
            let load = order.iter().any(|j| {
                matches!(
                    j,
                    Job::Omm(_, Kind::Realtime { load: true }) | Job::Cyclictest { load: true }
                )
            });
            let mut stress = if load {
                Some(plan.start_stress(wdir.join(format!("stress-ng-{r}.log")))?)
            } else {
                None
            };
            for job in order {
                if rt::stop_requested() {
                    break 'outer;
                }
                idx += 1;
                let out = run_job(plan, job, idx, &wdir, &mut res);
                match out {
                    Ok(line) => println!("[{idx}/{total}] {line}"),
                    Err(e) => {
                        println!("[{idx}/{total}] FAILED: {e}");
                        res.failures.push(format!("window {idx}: {e}"));
                    }
                }
            }
            if let Some(p) = stress.as_mut() {
                p.stop_with(libc::SIGINT);
            }
        }
    }
    // The law's own step, in process, on the controller's core.
    let mut law = StepBench::new(ControllerKind::Ahc, 7, Reference::Sinusoid)?;
    let mut h = vec![new_hist()];
    let mut floor = new_hist();
    compute::window(
        std::slice::from_mut(&mut law),
        &mut h,
        &mut floor,
        20_000,
        plan.priority,
        Some(plan.cpu),
    );
    res.hists.insert("law".into(), h.remove(0));
    res.hists.insert("timer_floor".into(), floor);
    let md = markdown(plan, &res);
    let path = plan.dir.join("cycle.md");
    std::fs::write(&path, &md).map_err(|e| format!("{}: {e}", path.display()))?;
    println!("omm bench --cycle: wrote {}", path.display());
    Ok(md)
}

fn run_job(
    plan: &Plan,
    job: Job,
    idx: usize,
    wdir: &Path,
    res: &mut Results,
) -> Result<String, String> {
    let robot = format!("{}-c{idx:03}", plan.robot);
    match job {
        Job::Omm(bi, k) => {
            let b = &plan.builds[bi];
            let dir = wdir.join(format!("{idx:03}-{}-{}", b.name, k.slug()));
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            plan.omm_window(b, k, &dir, &robot)?;
            let (cdir, pdir) = (dir.join("controller"), dir.join("plant"));
            let key = |m: &str| format!("{}/{}/{m}", b.name, k.slug());
            let mut line = format!("{} {}:", b.name, k.slug());
            let compute = controller_metric(&cdir, "compute").ok_or("no compute histogram")?;
            let _ = write!(
                line,
                " read→publish p50 {} µs",
                us(hist::percentiles(&compute).p50)
            );
            res.add(key("compute"), &compute);
            match k {
                Kind::Realtime { .. } => {
                    let w = controller_metric(&cdir, "wake").ok_or("no wake histogram")?;
                    let p = hist::percentiles(&w);
                    let _ = write!(line, ", wake p99 {} p99.9 {} µs", us(p.p99), us(p.p999));
                    res.add(key("wake"), &w);
                }
                _ => {
                    let rtt = read_hgrm(&pdir.join("round_trip.hgrm")).ok_or("no round trip")?;
                    let _ = write!(
                        line,
                        ", round trip p50 {} µs",
                        us(hist::percentiles(&rtt).p50)
                    );
                    res.add(key("round_trip"), &rtt);
                }
            }
            for (side, d, names) in [
                ("controller", &cdir, &CONTROLLER_STAGES[..]),
                ("plant", &pdir, &PLANT_STAGES[..]),
            ] {
                let agg = res
                    .stages
                    .entry(format!("{}/{}/{side}", b.name, k.slug()))
                    .or_default();
                agg.add_dir(d, names);
            }
            if k == Kind::Paced {
                if let Some(m) = memory_of(&cdir) {
                    res.memory.insert(b.name.into(), m);
                }
            }
            Ok(line)
        }
        Job::PingPong { paced } => {
            let exe = plan.pingpong.as_ref().unwrap();
            let dir = wdir.join(format!(
                "{idx:03}-pingpong{}",
                if paced { "-1khz" } else { "" }
            ));
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let mut a: Vec<String> = vec![
                "--duration".into(),
                format!("{}", plan.window),
                "--out".into(),
                dir.display().to_string(),
                "--robot".into(),
                robot,
                "--cpu".into(),
                plan.cpu.to_string(),
                "--priority".into(),
                plan.priority.to_string(),
                "--plant-priority".into(),
                plan.plant_priority().to_string(),
            ];
            let ping = if paced {
                Some(plan.cpu)
            } else {
                plan.other_cpu
            };
            if let Some(c) = ping {
                a.extend(["--plant-cpu".into(), c.to_string()]);
            }
            if paced {
                a.extend(["--period-us".into(), "1000".into()]);
            }
            let mut p = Proc::spawn("omm-pingpong", exe, &a, dir.join("pingpong.log"), false)?;
            wait_ok(&mut p, Duration::from_secs_f64(plan.window + 30.0))?;
            let h = read_hgrm(&dir.join("pingpong").join("round_trip.hgrm"))
                .ok_or("no ping-pong histogram")?;
            let k = if paced { "pingpong_1khz" } else { "pingpong" };
            let line = format!("{k}: round trip p50 {} µs", us(hist::percentiles(&h).p50));
            res.add(k.into(), &h);
            Ok(line)
        }
        Job::Cyclictest { load } => {
            let exe = plan.cyclictest.as_ref().unwrap();
            let dir = wdir.join(format!(
                "{idx:03}-cyclictest{}",
                if load { "-load" } else { "" }
            ));
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let loops = ((plan.window * 1000.0).round() as u64).max(1);
            let a: Vec<String> = [
                "-m",
                "-p",
                &plan.priority.to_string(),
                "-i",
                "1000",
                "-t",
                "1",
                "-a",
                &plan.cpu.to_string(),
                "-q",
                "-h",
                "100000",
                "-l",
                &loops.to_string(),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            let mut p = Proc::spawn("cyclictest", exe, &a, dir.join("cyclictest.txt"), false)?;
            wait_ok(&mut p, Duration::from_secs_f64(plan.window + 30.0))?;
            let c = hist::parse_cyclictest(&p.log_text())?;
            let k = if load {
                "cyclictest_load"
            } else {
                "cyclictest"
            };
            let pc = hist::percentiles(&c.hist);
            let line = format!("{k}: wake p99 {} p99.9 {} µs", us(pc.p99), us(pc.p999));
            res.add(k.into(), &c.hist);
            Ok(line)
        }
    }
}

fn ratio(a: u64, b: u64) -> String {
    if b == 0 {
        "—".into()
    } else {
        format!("{:.2}", a as f64 / b as f64)
    }
}

fn markdown(plan: &Plan, res: &Results) -> String {
    let mut o = String::new();
    let names: Vec<&str> = plan.builds.iter().map(|b| b.name).collect();
    let _ = writeln!(o, "# omm bench --cycle: the cost of a cycle\n");
    let _ = writeln!(
        o,
        "{} rotation(s) of interleaved windows of {:.1} s (order rotated every rotation); controller on cpu {} at SCHED_FIFO {}, plant on cpu {} ({} in paced), stress-ng on cpu {} for the load windows. Builds: {}.\n",
        plan.rotations,
        plan.window,
        plan.cpu,
        plan.priority,
        plan.other_cpu.map_or("-".into(), |c| c.to_string()),
        plan.cpu,
        plan.other_cpu.map_or("-".into(), |c| c.to_string()),
        plan.builds
            .iter()
            .map(|b| format!("{} = `{}`", b.name, b.controller.display()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let law = res.p("law").map(|p| p.p50).unwrap_or(0);
    let floor = res.p("timer_floor").map(|p| p.p50).unwrap_or(0);
    let _ = writeln!(
        o,
        "In-process AHC step (7 nodes, warm, same core): p50 {} µs; timer floor {} µs.\n",
        us(law),
        us(floor)
    );
    // Goals.
    let _ = writeln!(o, "## Goals (same run)\n");
    let mut hdr = String::from("| quantity |");
    let mut sep = String::from("|---|");
    for n in &names {
        let _ = write!(hdr, " {n} [µs] |");
        sep.push_str("---:|");
    }
    hdr.push_str(" baseline [µs] |");
    sep.push_str("---:|");
    for n in &names {
        let _ = write!(hdr, " {n} ratio |");
        sep.push_str("---:|");
    }
    hdr.push_str(" goal |");
    sep.push_str("---|");
    let _ = writeln!(o, "{hdr}\n{sep}");
    let row = |o: &mut String,
               label: &str,
               metric: &str,
               q: fn(&omm_shared::latency::Percentiles) -> u64,
               base: Option<u64>,
               goal: &str| {
        let mut line = format!("| {label} |");
        let vals: Vec<Option<u64>> = names
            .iter()
            .map(|n| res.p(&format!("{n}/{metric}")).map(|p| q(&p)))
            .collect();
        for v in &vals {
            let _ = write!(line, " {} |", v.map_or("—".into(), us));
        }
        let _ = write!(line, " {} |", base.map_or("—".into(), us));
        for v in &vals {
            let _ = write!(
                line,
                " {} |",
                match (v, base) {
                    (Some(v), Some(b)) => ratio(*v, b),
                    _ => "—".into(),
                }
            );
        }
        let _ = writeln!(line, " {goal} |");
        o.push_str(&line);
    };
    let p50 = |p: &omm_shared::latency::Percentiles| p.p50;
    let p99 = |p: &omm_shared::latency::Percentiles| p.p99;
    let p999 = |p: &omm_shared::latency::Percentiles| p.p999;
    row(
        &mut o,
        "round trip p50, lockstep / omm-pingpong",
        "lockstep/round_trip",
        p50,
        res.p("pingpong").map(|p| p.p50),
        "≤ 1.3",
    );
    row(
        &mut o,
        "round trip p50, paced / omm-pingpong --period-us 1000",
        "paced/round_trip",
        p50,
        res.p("pingpong_1khz").map(|p| p.p50),
        "≤ 1.2",
    );
    row(
        &mut o,
        "wake-up p99 / cyclictest",
        "realtime/wake",
        p99,
        res.p("cyclictest").map(|p| p.p99),
        "≤ 1.2",
    );
    row(
        &mut o,
        "wake-up p99.9 / cyclictest",
        "realtime/wake",
        p999,
        res.p("cyclictest").map(|p| p.p999),
        "≤ 1.2",
    );
    row(
        &mut o,
        "wake-up p99 under load / cyclictest",
        "realtime-load/wake",
        p99,
        res.p("cyclictest_load").map(|p| p.p99),
        "≤ 1.2",
    );
    row(
        &mut o,
        "wake-up p99.9 under load / cyclictest",
        "realtime-load/wake",
        p999,
        res.p("cyclictest_load").map(|p| p.p999),
        "≤ 1.2",
    );
    o.push('\n');
    let _ = writeln!(o, "Controller read → publish (the `compute` histogram: the state read, checks, trajectory, law, up to the command's stamp), p50 minus the in-process law step. Note: builds before the stage timing started `compute` after the state read in paced and lockstep mode (only realtime included it); this build includes the read (the `receive` stage) in every mode, so in paced and lockstep \"after\" spans more code than \"before\" (compare \"after\" minus its `receive` stage mean).\n");
    let _ = writeln!(o, "| mode | {} |", names.join(" [µs] | ") + " [µs]");
    let _ = writeln!(o, "|---|{}", "---:|".repeat(names.len()));
    for k in ["realtime", "lockstep", "paced"] {
        let mut line = format!("| {k} |");
        for n in &names {
            let v = res.p(&format!("{n}/{k}/compute")).map(|p| p.p50);
            let _ = write!(
                line,
                " {} |",
                v.map_or("—".into(), |v| format!(
                    "{} ({} − law)",
                    us(v),
                    us(v.saturating_sub(law))
                ))
            );
        }
        let _ = writeln!(o, "{line}");
    }
    o.push('\n');
    // Stages.
    for n in &names {
        for k in ["realtime", "lockstep", "paced", "realtime-load"] {
            for (side, st) in [
                ("controller", &CONTROLLER_STAGES[..]),
                ("plant", &PLANT_STAGES[..]),
            ] {
                if let Some(a) = res.stages.get(&format!("{n}/{k}/{side}")) {
                    if a.windows == 0 || a.means.is_empty() {
                        continue;
                    }
                    let _ = writeln!(
                        o,
                        "## Stages: {n}, omm-{side}, {k} ({} window(s))\n",
                        a.windows
                    );
                    o.push_str(&a.table(
                        st,
                        (side == "controller").then_some(("in-process law", law)),
                    ));
                    o.push('\n');
                }
            }
        }
    }
    for n in &names {
        if let Some((rss, lck, t)) = res.memory.get(*n) {
            let _ = writeln!(
                o,
                "## Memory: {n}, omm-controller at the end of a paced window\n\nVmRSS {:.1} MiB, VmLck {:.1} MiB (goal ≤ 64 and ≤ 128).\n",
                *rss as f64 / 1024.0,
                *lck as f64 / 1024.0
            );
            o.push_str(t);
            o.push('\n');
        }
    }
    if !res.failures.is_empty() {
        let _ = writeln!(o, "## Failed windows\n");
        for f in &res.failures {
            let _ = writeln!(o, "* {f}");
        }
    }
    o
}

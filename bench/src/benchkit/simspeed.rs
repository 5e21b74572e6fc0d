//! Simulator speed (`omm bench`, `sim_speed` in `summary.json`): how many
//! times faster than real time `omm sim` runs AHC against the simulated
//! robot, by wall clock and by the thread's CPU time (the latter does not
//! count time the thread waited for a core on a shared machine). The
//! baseline, measured in the same run, is the former integrator setting
//! (RK4 with 4 substeps per period, `sgn(θ̇)` at every stage); the
//! speed-up is the ratio of CPU times. The former default (one such step)
//! is measured too, for the cost of the stick–slip event scheme.

use omm_bench::simrun::{self, SimOptions};
use omm_shared::scenario::{ControllerKind, CoulombScheme, Scenario};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// One measured configuration.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimSpeed {
    /// What ran.
    pub label: String,
    /// RK4 steps per period.
    pub substeps: usize,
    /// Coulomb scheme (`events` or `fixed_step`).
    pub coulomb: CoulombScheme,
    /// Simulated time [s].
    pub simulated_s: f64,
    /// Wall-clock time [s].
    pub wall_s: f64,
    /// Thread CPU time [s].
    pub cpu_s: f64,
}

impl SimSpeed {
    /// Simulated seconds per CPU second.
    pub fn cpu_factor(&self) -> f64 {
        self.simulated_s / self.cpu_s
    }
    /// Simulated seconds per wall-clock second.
    pub fn wall_factor(&self) -> f64 {
        self.simulated_s / self.wall_s
    }
}

fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn one(label: &str, s: &Scenario, seconds: f64) -> Result<SimSpeed, String> {
    let opts = SimOptions {
        kind: ControllerKind::Ahc,
        duration_s: seconds,
        learning_sign: -1.0,
        log_every: 10,
    };
    let (w0, c0) = (Instant::now(), thread_cpu_s());
    let mut rows = 0u64;
    simrun::run(s, &opts, |_| rows += 1).map_err(|e| format!("{label}: {e}"))?;
    std::hint::black_box(rows);
    Ok(SimSpeed {
        label: label.into(),
        substeps: s.plant.substeps,
        coulomb: s.plant.coulomb,
        simulated_s: seconds,
        wall_s: w0.elapsed().as_secs_f64(),
        cpu_s: thread_cpu_s() - c0,
    })
}

/// Measures the paper scenario with the default integrator, with the
/// baseline (4 fixed steps) and the former default (1 fixed step), and the
/// realistic sensor models, `seconds` of simulated time each. `realistic`
/// is `config/realistic.toml` when found.
pub fn measure(seconds: f64, realistic: Option<&Path>) -> Result<Vec<SimSpeed>, String> {
    let paper = Scenario::paper();
    let mut baseline = paper.clone();
    baseline.plant.substeps = 4;
    baseline.plant.coulomb = CoulombScheme::FixedStep;
    let mut former = paper.clone();
    former.plant.coulomb = CoulombScheme::FixedStep;
    let mut out = vec![
        one(
            "AHC, paper scenario, RK4 × 4 fixed steps (baseline)",
            &baseline,
            seconds,
        )?,
        one(
            "AHC, paper scenario, RK4 × 1 fixed step (former default)",
            &former,
            seconds,
        )?,
        one(
            "AHC, paper scenario, RK4 × 1 with events (default)",
            &paper,
            seconds,
        )?,
    ];
    if let Some(p) = realistic {
        let s = Scenario::from_toml_file(p).map_err(|e| e.to_string())?;
        out.push(one("AHC, realistic scenario (sensor models)", &s, seconds)?);
    }
    Ok(out)
}

/// The Markdown table (speed-up: CPU time against the first row).
pub fn table(rows: &[SimSpeed]) -> String {
    let mut s = String::from(
        "| simulation | steps/period | coulomb | × real time (CPU) | × real time (wall) | speed-up vs baseline (CPU) |\n|---|---|---|---|---|---|\n",
    );
    let base = rows.first().map_or(1.0, |r| r.cpu_s);
    for r in rows {
        writeln!(
            s,
            "| {} | {} | {} | {:.0} | {:.0} | {:.2} |",
            r.label,
            r.substeps,
            match r.coulomb {
                CoulombScheme::Events => "events",
                CoulombScheme::FixedStep => "fixed_step",
            },
            r.cpu_factor(),
            r.wall_factor(),
            base / r.cpu_s
        )
        .unwrap();
    }
    s
}

/// The simulator on every core at once: one paper-scenario AHC run per
/// rayon thread, all started together (what `omm sim --sweep` and
/// `omm tune` do), each timed by its own thread's CPU clock.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CoreSpeed {
    /// Threads (rayon's pool: one per core unless `RAYON_NUM_THREADS` says otherwise).
    pub threads: usize,
    /// Simulated time per thread [s].
    pub simulated_s: f64,
    /// Wall-clock time of the whole batch [s].
    pub wall_s: f64,
    /// Per thread: its CPU time [s].
    pub cpu_s: Vec<f64>,
}

impl CoreSpeed {
    /// Per core: simulated seconds per CPU second, mean over the threads.
    pub fn per_core_cpu_factor(&self) -> f64 {
        self.cpu_s.iter().map(|c| self.simulated_s / c).sum::<f64>() / self.cpu_s.len() as f64
    }
    /// In total: simulated seconds of all threads per wall-clock second.
    pub fn total_wall_factor(&self) -> f64 {
        self.threads as f64 * self.simulated_s / self.wall_s
    }
}

/// Runs [`CoreSpeed`]'s batch, `seconds` simulated per thread.
pub fn measure_cores(seconds: f64) -> Result<CoreSpeed, String> {
    use rayon::prelude::*;
    let paper = Scenario::paper();
    let threads = rayon::current_num_threads();
    let t0 = Instant::now();
    let runs = (0..threads)
        .into_par_iter()
        .map(|k| one(&format!("thread {k}"), &paper, seconds))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CoreSpeed {
        threads,
        simulated_s: seconds,
        wall_s: t0.elapsed().as_secs_f64(),
        cpu_s: runs.iter().map(|r| r.cpu_s).collect(),
    })
}

/// The Markdown table of [`CoreSpeed`].
pub fn cores_table(c: &CoreSpeed) -> String {
    let min = c
        .cpu_s
        .iter()
        .map(|s| c.simulated_s / s)
        .fold(f64::INFINITY, f64::min);
    format!(
        "| simulation | threads | × real time per core (CPU, mean) | per core, slowest | × real time in total (wall) |\n|---|---|---|---|---|\n| AHC, paper scenario, default integrator, one run per thread | {} | {:.0} | {:.0} | {:.0} |\n",
        c.threads,
        c.per_core_cpu_factor(),
        min,
        c.total_wall_factor()
    )
}

/// Measures (`duration` simulated seconds per configuration, at least 10),
/// prints the tables and writes `sim_speed.json`, `sim_speed.md` and the
/// every-core batch `sim_speed_cores.json`, `sim_speed_cores.md` into `dir`.
pub fn report(dir: &Path, duration: f64) -> Result<(), String> {
    let realistic = find_realistic();
    let rows = measure(duration.max(10.0), realistic.as_deref())?;
    let md = table(&rows);
    println!("omm bench: simulator speed\n{md}");
    let cores = measure_cores(duration.max(10.0))?;
    let cores_md = cores_table(&cores);
    println!("omm bench: simulator speed on every core\n{cores_md}");
    let json = serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())? + "\n";
    let cores_json = serde_json::to_string_pretty(&cores).map_err(|e| e.to_string())? + "\n";
    for (name, text) in [
        ("sim_speed.json", json),
        ("sim_speed.md", md),
        ("sim_speed_cores.json", cores_json),
        ("sim_speed_cores.md", cores_md),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
    }
    Ok(())
}

/// `config/realistic.toml` of the repository the binary runs from, if any.
fn find_realistic() -> Option<std::path::PathBuf> {
    let here = std::env::current_dir().ok()?;
    here.ancestors()
        .map(|d| d.join("config/realistic.toml"))
        .find(|p| p.is_file())
}

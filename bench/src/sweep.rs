//! `omm sim --sweep FILE`: runs scenarios with field overrides, row by
//! row and controller by controller, on every core (rayon), and prints a
//! Markdown table of the arm's RMS (and max) tracking error with the cost of
//! the torque (RMS of `τ` and of `Δτ` per period) — the tables in
//! `docs/controller.md` come from these files (`bench/sweeps/*.toml`).
//!
//! A sweep file:
//!
//! ```toml
//! scenario = "config/paper.toml"   # or "paper"; relative to the repository root
//! controllers = ["ahc"]            # rows × controllers runs; any of ahc, ctc, tde, ahc-tde
//! duration = 30.0                  # [s], simulated per run
//! [[row]]
//! label = "γ = 300"
//! set = { "controller.rbf.gamma" = 300.0 }   # dotted field = TOML value
//! ```
//!
//! Optional, beyond that:
//!
//! * a controller may be a table instead of a name:
//!   `{ kind = "tde", label = "TDE tuned", from = "config/tuned/tde.toml", set = { … } }`:
//!   `from` takes the whole `[controller]` section of that scenario file
//!   (a tuned controller deployed unchanged on every row's plant), `set`
//!   overrides fields for this controller only;
//! * a row may name its own `scenario` (instead of the file's) and a
//!   `perturb = { params = 1.3, friction = 1.5, disturbance = 1.0, disturbance_omega = 2.0 }`
//!   of its plant ([`crate::perturb::Perturb`]).
//!
//! Order of application: the row's scenario, the controller's `from`, the
//! controller's `set`, the row's `set`, then `perturb`.

use crate::perturb::Perturb;
use crate::simrun::{self, SimOptions, SimResult};
use omm_shared::scenario::{ControllerKind, Scenario};
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A sweep file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// `paper` or a scenario file (relative paths: from the repository root,
    /// i.e. the sweep file's folder's parent's parent, `bench/sweeps/..`/..).
    pub scenario: String,
    /// Controllers to run per row.
    pub controllers: Vec<ControllerEntry>,
    /// Simulated time per run [s]; (0, 1e6].
    pub duration: f64,
    /// Also print the max error columns (default false).
    #[serde(default)]
    pub max: bool,
    /// Also print the RMS of `τ` per joint (default true; `Δτ` is always printed).
    #[serde(default = "yes")]
    pub tau: bool,
    /// The rows.
    pub row: Vec<SweepRow>,
}

fn yes() -> bool {
    true
}

/// A controller of a sweep: a name, or a table.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
pub enum ControllerEntry {
    /// `"ahc"`, `"ctc"`, `"tde"`, `"ahc-tde"`.
    Name(String),
    /// A controller with its own settings.
    Spec {
        /// The law.
        kind: String,
        /// Table label (default: the law's name in capitals).
        #[serde(default)]
        label: Option<String>,
        /// A scenario file whose `[controller]` section this controller uses.
        #[serde(default)]
        from: Option<String>,
        /// Field overrides for this controller only.
        #[serde(default)]
        set: BTreeMap<String, toml::Value>,
    },
}

/// One row: a label and field overrides.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepRow {
    /// Row label (first column).
    pub label: String,
    /// This row's scenario instead of the file's.
    #[serde(default)]
    pub scenario: Option<String>,
    /// Dotted field path → value.
    #[serde(default)]
    pub set: BTreeMap<String, toml::Value>,
    /// Plant perturbation.
    #[serde(default)]
    pub perturb: Option<Perturb>,
}

/// Sets the dotted `path` of `root` to `v` (tables created on the way).
pub fn set_path(root: &mut toml::Value, path: &str, v: &toml::Value) -> Result<(), String> {
    let mut cur = root;
    let parts: Vec<&str> = path.split('.').collect();
    for (k, p) in parts.iter().enumerate() {
        let table = cur
            .as_table_mut()
            .ok_or_else(|| format!("{path}: '{p}' is inside a non-table value"))?;
        if k + 1 == parts.len() {
            table.insert((*p).to_string(), v.clone());
            return Ok(());
        }
        cur = table
            .entry((*p).to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()));
    }
    Ok(())
}

/// A scenario as a TOML value: `paper` or a file under `root`.
pub fn scenario_value(name: &str, root: &Path) -> Result<toml::Value, String> {
    if name == "paper" {
        return toml::Value::try_from(Scenario::paper()).map_err(|e| e.to_string());
    }
    let p = root.join(name);
    let t = std::fs::read_to_string(&p).map_err(|e| format!("scenario {}: {e}", p.display()))?;
    toml::from_str::<toml::Value>(&t).map_err(|e| format!("{}: {e}", p.display()))
}

/// One run of a sweep or a tuning: a scenario and a law.
#[derive(Debug, Clone)]
pub struct Job {
    /// The scenario, validated.
    pub scenario: Scenario,
    /// The law.
    pub kind: ControllerKind,
    /// Simulated time [s].
    pub duration_s: f64,
}

/// Runs `jobs` on every core (rayon's global pool), results in job order;
/// `done` is called after each job (from any thread). A configuration error
/// (e.g. no solution of eq. (31)) is a `None` result.
pub fn run_jobs(jobs: &[Job], done: impl Fn() + Sync) -> Vec<Option<SimResult>> {
    jobs.par_iter()
        .map(|j| {
            let r = simrun::run_full(
                &j.scenario,
                &SimOptions {
                    kind: j.kind,
                    duration_s: j.duration_s,
                    learning_sign: -1.0,
                    log_every: u64::MAX,
                },
                |_| {},
            )
            .ok();
            done();
            r
        })
        .collect()
}

/// The repository root a sweep file's relative paths start from.
fn root_of(file: &Path) -> PathBuf {
    file.parent()
        .and_then(Path::parent)
        .and_then(Path::parent)
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

/// A sweep file, checked: every run it asks for, built and validated.
#[derive(Debug)]
pub struct Loaded {
    /// The file.
    pub sweep: Sweep,
    /// One job per (row, controller), rows outer.
    pub jobs: Vec<Job>,
    /// `(row label, controller label)` of each job.
    pub labels: Vec<(String, String)>,
    /// Rows of the file.
    pub rows: usize,
    /// Controllers of the file.
    pub controllers: usize,
}

/// Reads `file`, checks it and builds every run's scenario (nothing runs):
/// what `omm check` and [`run`] share.
pub fn load(file: &Path) -> Result<Loaded, String> {
    let origin = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| format!("{origin}: cannot read: {e}"))?;
    let sweep: Sweep =
        toml::from_str(&text).map_err(|e| format!("{origin}: {}", e.to_string().trim()))?;
    if !(sweep.duration.is_finite() && sweep.duration > 0.0 && sweep.duration <= 1e6) {
        return Err(format!(
            "{origin}: duration = {} must be in (0, 1e6] s",
            sweep.duration
        ));
    }
    let root = root_of(file);
    let parse_kind = |c: &str| {
        ControllerKind::parse(c).ok_or_else(|| {
            format!(
                "{origin}: controllers: '{c}' is not one of {}",
                ControllerKind::NAMES
            )
        })
    };
    // Per controller: kind, label, its [controller] table (if `from`), its overrides.
    let empty = BTreeMap::new();
    let mut ctls = Vec::new();
    for c in &sweep.controllers {
        match c {
            ControllerEntry::Name(n) => {
                let k = parse_kind(n)?;
                ctls.push((k, k.name().to_uppercase(), None, &empty));
            }
            ControllerEntry::Spec {
                kind,
                label,
                from,
                set,
            } => {
                let k = parse_kind(kind)?;
                let table = match from {
                    Some(f) => {
                        let v = scenario_value(f, &root).map_err(|e| format!("{origin}: {e}"))?;
                        Some(
                            v.get("controller").cloned().ok_or_else(|| {
                                format!("{origin}: {f} has no [controller] section")
                            })?,
                        )
                    }
                    None => None,
                };
                let label = label.clone().unwrap_or_else(|| k.name().to_uppercase());
                ctls.push((k, label, table, set));
            }
        }
    }
    if sweep.scenario != "paper" {
        // The base file itself must load as it is (complete, or `defaults = true`).
        Scenario::from_toml_file(&root.join(&sweep.scenario))
            .map_err(|e| format!("{origin}: scenario: {e}"))?;
    }
    let base = scenario_value(&sweep.scenario, &root).map_err(|e| format!("{origin}: {e}"))?;
    let mut jobs = Vec::new();
    let mut labels = Vec::new();
    for row in &sweep.row {
        let row_base = match &row.scenario {
            Some(s) => scenario_value(s, &root)
                .map_err(|e| format!("{origin}: row '{}': {e}", row.label))?,
            None => base.clone(),
        };
        for (kind, label, table, set) in &ctls {
            let mut v = row_base.clone();
            if let Some(t) = table {
                set_path(&mut v, "controller", t)?;
            }
            for (path, value) in set.iter().chain(&row.set) {
                set_path(&mut v, path, value)
                    .map_err(|e| format!("{origin}: row '{}': {e}", row.label))?;
            }
            let text = toml::to_string(&v).map_err(|e| e.to_string())?;
            let mut scenario =
                Scenario::from_toml_str(&text, &format!("{origin} row '{}'", row.label))
                    .map_err(|e| e.to_string())?;
            if let Some(p) = &row.perturb {
                scenario = p
                    .apply(&scenario)
                    .map_err(|e| format!("{origin}: row '{}': {e}", row.label))?;
            }
            jobs.push(Job {
                scenario,
                kind: *kind,
                duration_s: sweep.duration,
            });
            labels.push((row.label.clone(), label.clone()));
        }
    }
    Ok(Loaded {
        rows: sweep.row.len(),
        controllers: ctls.len(),
        sweep,
        jobs,
        labels,
    })
}

/// Loads `file` and runs every row; returns the Markdown table.
pub fn run(file: &Path) -> Result<String, String> {
    let Loaded {
        sweep,
        jobs,
        labels,
        ..
    } = load(file)?;
    let pb = crate::progress::line(
        jobs.len() as u64,
        "{bar:24} {pos}/{len} runs on every core, {elapsed}",
    );
    let count = AtomicU64::new(0);
    let t0 = std::time::Instant::now();
    let results = run_jobs(&jobs, || {
        let n = count.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(pb) = &pb {
            pb.set_position(n);
        }
    });
    crate::progress::finish(pb);
    let wall = t0.elapsed().as_secs_f64();
    let mut out = String::new();
    let mut header = String::from("| row | controller | θ1 rms | θ2 rms | θ3 rms |");
    let mut rule = String::from("|---|---|---|---|---|");
    if sweep.max {
        header.push_str(" θ1 max | θ2 max | θ3 max |");
        rule.push_str("---|---|---|");
    }
    if sweep.tau {
        header.push_str(" τ1 rms | τ2 rms | τ3 rms |");
        rule.push_str("---|---|---|");
    }
    header.push_str(" Δτ1 rms | Δτ2 rms | Δτ3 rms |");
    rule.push_str("---|---|---|");
    writeln!(out, "{header}\n{rule}").unwrap();
    for ((row, ctl), r) in labels.iter().zip(&results) {
        write!(out, "| {row} | {ctl} |").unwrap();
        let Some(r) = r else {
            let n = 6 + 3 * sweep.max as usize + 3 * sweep.tau as usize;
            for _ in 3..n {
                out.push_str(" config error |");
            }
            out.push('\n');
            continue;
        };
        let t = &r.tracking;
        let mut cols: Vec<&[f64]> = vec![&t.rms_after_settle[3..6]];
        if sweep.max {
            cols.push(&t.max_after_settle[3..6]);
        }
        if sweep.tau {
            cols.push(&r.torque.tau_rms);
        }
        cols.push(&r.torque.dtau_rms);
        for c in cols {
            for v in c {
                write!(out, " {v:.2e} |").unwrap();
            }
        }
        out.push('\n');
    }
    let simulated = jobs.len() as f64 * sweep.duration;
    writeln!(
        out,
        "\n{} runs, {simulated:.0} s simulated in {wall:.1} s of wall clock on {} threads; RMS over t ≥ settle_s; τ in N·m, Δτ per period.",
        jobs.len(),
        rayon::current_num_threads()
    )
    .unwrap();
    Ok(out)
}

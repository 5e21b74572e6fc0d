//! `omm sim --sweep FILE`: runs one scenario with field overrides, row by
//! row, and prints a Markdown table of the arm's RMS (and max) tracking
//! error — the tables in `docs/controller.md` come from these files
//! (`bench/sweeps/*.toml`).
//!
//! A sweep file:
//!
//! ```toml
//! scenario = "config/paper.toml"   # or "paper"; a path is relative to the sweep file's folder's parent
//! controllers = ["ahc"]            # rows × controllers runs; any of ahc, ctc, tde
//! duration = 30.0                  # [s], simulated per run
//! [[row]]
//! label = "γ = 300"
//! set = { "controller.rbf.gamma" = 300.0 }   # dotted field = TOML value
//! ```

use crate::simrun::{self, SimOptions, Tracking};
use omm_shared::scenario::{ControllerKind, Scenario};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// A sweep file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// `paper` or a scenario file (relative paths: from the repository root,
    /// i.e. the sweep file's folder's parent's parent, `bench/sweeps/..`/..).
    pub scenario: String,
    /// Controllers to run per row.
    pub controllers: Vec<String>,
    /// Simulated time per run [s]; (0, 1e6].
    pub duration: f64,
    /// Also print the max error columns (default false).
    #[serde(default)]
    pub max: bool,
    /// The rows.
    pub row: Vec<SweepRow>,
}

/// One row: a label and field overrides.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepRow {
    /// Row label (first column).
    pub label: String,
    /// Dotted field path → value.
    #[serde(default)]
    pub set: BTreeMap<String, toml::Value>,
}

fn set_path(root: &mut toml::Value, path: &str, v: &toml::Value) -> Result<(), String> {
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

/// A sweep file, checked: its controllers and one validated scenario per row.
#[derive(Debug)]
pub struct Loaded {
    /// The file.
    pub sweep: Sweep,
    /// Its controllers.
    pub kinds: Vec<ControllerKind>,
    /// `(label, scenario)` of every row, each validated.
    pub rows: Vec<(String, Scenario)>,
}

/// Reads `file`, checks it and builds every row's scenario (nothing runs):
/// what `omm check` and [`run`] share.
pub fn load(file: &Path) -> Result<Loaded, String> {
    let origin = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| format!("{origin}: cannot read: {e}"))?;
    let sweep: Sweep = toml::from_str(&text)
        .map_err(|e| format!("{origin}: {}", omm_shared::strict::humanize(&e.to_string())))?;
    if !(sweep.duration.is_finite() && sweep.duration > 0.0 && sweep.duration <= 1e6) {
        return Err(format!(
            "{origin}: duration = {} must be in (0, 1e6] s",
            sweep.duration
        ));
    }
    let kinds = sweep
        .controllers
        .iter()
        .map(|c| {
            ControllerKind::parse(c).ok_or_else(|| {
                format!(
                    "{origin}: controllers: '{c}' is not one of {}",
                    ControllerKind::names()
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let base = if sweep.scenario == "paper" {
        toml::Value::try_from(Scenario::paper()).map_err(|e| e.to_string())?
    } else {
        let root = file
            .parent()
            .and_then(Path::parent)
            .and_then(Path::parent)
            .unwrap_or(Path::new("."));
        let p = root.join(&sweep.scenario);
        // The base file itself must load as it is (complete, or `defaults = true`).
        Scenario::from_toml_file(&p).map_err(|e| format!("{origin}: scenario: {e}"))?;
        let t = std::fs::read_to_string(&p)
            .map_err(|e| format!("{origin}: scenario {}: {e}", p.display()))?;
        toml::from_str::<toml::Value>(&t).map_err(|e| format!("{}: {e}", p.display()))?
    };
    let mut rows = Vec::new();
    for row in &sweep.row {
        let mut v = base.clone();
        for (path, value) in &row.set {
            set_path(&mut v, path, value)
                .map_err(|e| format!("{origin}: row '{}': {e}", row.label))?;
        }
        let text = toml::to_string(&v).map_err(|e| e.to_string())?;
        let scenario = Scenario::from_toml_str(&text, &format!("{origin} row '{}'", row.label))
            .map_err(|e| e.to_string())?;
        rows.push((row.label.clone(), scenario));
    }
    Ok(Loaded { sweep, kinds, rows })
}

/// Loads `file` and runs every row; returns the Markdown table.
pub fn run(file: &Path) -> Result<String, String> {
    let origin = file.display().to_string();
    let Loaded {
        sweep,
        kinds,
        rows: scenarios,
    } = load(file)?;
    let mut out = String::new();
    let mut header = String::from("| row | controller | θ1 rms | θ2 rms | θ3 rms |");
    let mut rule = String::from("|---|---|---|---|---|");
    if sweep.max {
        header.push_str(" θ1 max | θ2 max | θ3 max |");
        rule.push_str("---|---|---|");
    }
    writeln!(out, "{header}\n{rule}").unwrap();
    for (label, scenario) in &scenarios {
        for k in &kinds {
            let t: Tracking = simrun::run(
                scenario,
                &SimOptions {
                    kind: *k,
                    duration_s: sweep.duration,
                    learning_sign: -1.0,
                    log_every: u64::MAX,
                },
                |_| {},
            )
            .map_err(|e| format!("{origin} row '{label}': {e}"))?;
            write!(out, "| {label} | {} |", k.name().to_uppercase()).unwrap();
            let cols: &[&[f64; 6]] = if sweep.max {
                &[&t.rms_after_settle, &t.max_after_settle]
            } else {
                &[&t.rms_after_settle]
            };
            for c in cols {
                for v in &c[3..6] {
                    write!(out, " {v:.2e} |").unwrap();
                }
            }
            out.push('\n');
        }
    }
    Ok(out)
}

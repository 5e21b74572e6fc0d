//! Outputs shared by `omm sim` and `omm run`: the trajectory CSV, the
//! tracking-error plots (Figs. 5–8) and the summary table.

pub use crate::plot::Span;
use crate::plot::{error_plot, Curve, COLORS};
use crate::simrun::{Row, Tracking};
use std::fmt::Write as _;
use std::path::Path;

pub use omm_shared::trajlog::{header as csv_header, write_csv, AXES};

/// Tracking statistics as JSON.
pub fn tracking_json(t: &Tracking) -> serde_json::Value {
    serde_json::json!({
        "rms_after_settle": t.rms_after_settle,
        "max_after_settle": t.max_after_settle,
        "settle_s": t.settle_s,
        "samples": t.samples,
    })
}

/// Figs. 5–8: platform errors of the first run (`platform_errors.png`) and
/// each arm joint's error with all runs overlaid (`th1_error.png`, …), each
/// in two panels ([`error_plot`]): the whole run with `settle_s` marked, and
/// `|error|` after `settle_s` on a log axis; `events` (Hold, safe state)
/// shaded in both.
pub fn error_plots(
    dir: &Path,
    runs: &[(&str, &[Row])],
    settle_s: f64,
    events: &[Span],
) -> Result<Vec<String>, String> {
    let mut written = Vec::new();
    let Some((first_name, first_rows)) = runs.first() else {
        return Ok(written);
    };
    let pts = |rows: &[Row], i: usize| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.t, r.error[i])).collect()
    };
    let labels = ["e_x [m]", "e_y [m]", "e_θb [rad]"];
    let platform: Vec<Curve> = (0..3)
        .map(|i| Curve::line(labels[i], pts(first_rows, i), COLORS[i]))
        .collect();
    let path = dir.join("platform_errors.png");
    error_plot(
        &path,
        &format!("Platform pose errors ({})", first_name.to_uppercase()),
        "error [m, rad]",
        &platform,
        settle_s,
        events,
    )?;
    written.push(path.display().to_string());
    for j in 0..3 {
        let joint: Vec<Curve> = runs
            .iter()
            .enumerate()
            .map(|(k, (n, rows))| {
                Curve::line(n.to_uppercase(), pts(rows, 3 + j), COLORS[k % COLORS.len()])
            })
            .collect();
        let path = dir.join(format!("th{}_error.png", j + 1));
        error_plot(
            &path,
            &format!("Position error of θ{}", j + 1),
            &format!("e_θ{} [rad]", j + 1),
            &joint,
            settle_s,
            events,
        )?;
        written.push(path.display().to_string());
    }
    Ok(written)
}

/// The summary table: RMS and max after settle for each run.
pub fn tracking_table(runs: &[(&str, Tracking)]) -> String {
    let mut s = String::new();
    if let Some((_, t)) = runs.iter().find(|(_, t)| t.samples == 0) {
        writeln!(
            s,
            "tracking error: no sample at t ≥ {} s (settle_s); run longer than that for tracking statistics",
            t.settle_s
        )
        .unwrap();
        return s;
    }
    if let Some((_, t)) = runs.first() {
        writeln!(
            s,
            "tracking error over t ≥ {} s (x, y in m; angles in rad)",
            t.settle_s
        )
        .unwrap();
    }
    write!(s, "{:<10}", "").unwrap();
    for a in AXES {
        write!(s, "{:>11}", format!("e_{a}")).unwrap();
    }
    s.push('\n');
    for (name, t) in runs {
        for (what, v) in [("rms", &t.rms_after_settle), ("max", &t.max_after_settle)] {
            write!(s, "{:<10}", format!("{name} {what}")).unwrap();
            for x in v.iter() {
                write!(s, "{x:>11.4e}").unwrap();
            }
            s.push('\n');
        }
    }
    let find = |n: &str| runs.iter().find(|(k, _)| *k == n).map(|(_, t)| *t);
    if let (Some(a), Some(c)) = (find("ahc"), find("ctc")) {
        write!(s, "CTC/AHC rms ratio θ1..θ3:").unwrap();
        for i in 3..6 {
            write!(
                s,
                " {:.1}×",
                c.rms_after_settle[i] / a.rms_after_settle[i].max(1e-300)
            )
            .unwrap();
        }
        s.push('\n');
    }
    s
}

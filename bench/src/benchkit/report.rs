//! The Markdown report of `omm bench` (`RESULTS.md`) and its parts: the
//! goal ratios, the percentile table of every quantity and the node-count
//! scaling, with the machine and the exact command.

use super::machine::Machine;
use omm_shared::latency::Percentiles;
use serde::Serialize;
use std::fmt::Write as _;

/// One measured quantity (a row of the percentile table).
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// File stem of its `.hgrm`, e.g. `wake_omm`.
    pub key: String,
    /// What it is.
    pub label: String,
    /// Windows aggregated.
    pub windows: u32,
    /// Percentiles [ns].
    pub p: Percentiles,
    /// Remarks (e.g. cyclictest overflows).
    pub note: String,
}

/// One omm / baseline comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    /// What is compared, e.g. "wake-up p99: omm-controller / cyclictest".
    pub what: String,
    /// omm's value [ns].
    pub omm_ns: u64,
    /// The baseline's value [ns] (none for absolute goals).
    pub baseline_ns: Option<u64>,
    /// omm / baseline.
    pub ratio: Option<f64>,
    /// The goal, e.g. "≤ 1.2".
    pub goal: String,
    /// Whether the goal is met (reported, never asserted).
    pub met: Option<bool>,
}

/// One node count of the scaling table.
#[derive(Debug, Clone, Serialize)]
pub struct Scaling {
    /// RBF nodes.
    pub nodes: usize,
    /// AHC step percentiles [ns].
    pub p: Percentiles,
    /// p50 relative to the smallest node count.
    pub p50_ratio: f64,
}

/// Arm tracking of one run (its controller's `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// Samples after the settle time.
    pub samples: u64,
    /// Settle time the RMS starts after [s].
    pub settle_s: f64,
    /// RMS of e_θ1, e_θ2, e_θ3 after settle [rad].
    pub rms: [f64; 3],
    /// Max |e_θi| after settle [rad].
    pub max: [f64; 3],
    /// Run → Hold transitions of the controller.
    pub faults: u64,
    /// Controller cycles in Hold.
    pub hold_cycles: u64,
}

/// Everything `RESULTS.md` shows.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The machine.
    pub machine: Machine,
    /// The exact command line.
    pub command: String,
    /// When (UTC).
    pub date_utc: String,
    /// Output directory as given.
    pub out_dir: String,
    /// Set-up bullets (placement, priorities, tools' command lines).
    pub setup: Vec<String>,
    /// Goal comparisons.
    pub ratios: Vec<Ratio>,
    /// Every quantity.
    pub rows: Vec<Row>,
    /// AHC step cost against node count.
    pub scaling: Vec<Scaling>,
    /// CTC step percentiles, the reference of the scaling table [ns].
    pub ctc: Option<Percentiles>,
    /// Arm tracking by mode (`paced`, `lockstep`), when measured.
    pub tracking: std::collections::BTreeMap<&'static str, Tracking>,
    /// Simulated length of each tracking run [s].
    pub tracking_duration: f64,
    /// What was skipped or failed, and why.
    pub notes: Vec<String>,
    /// `(caption, file name in the output directory)`.
    pub plots: Vec<(String, String)>,
}

/// A duration in ns, shown in µs with 3 significant digits.
pub fn us(ns: u64) -> String {
    let v = ns as f64 / 1000.0;
    if v < 1.0 {
        format!("{v:.3}")
    } else if v < 10.0 {
        format!("{v:.2}")
    } else if v < 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.0}")
    }
}

/// `YYYY-MM-DD HH:MM:SS UTC` of a Unix time.
pub fn utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The goal table.
pub fn ratio_table(ratios: &[Ratio]) -> String {
    let mut s = String::from("| comparison | omm [µs] | baseline [µs] | ratio | goal | met |\n|---|---:|---:|---:|---|---|\n");
    for r in ratios {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            r.what,
            us(r.omm_ns),
            r.baseline_ns.map_or("—".into(), us),
            r.ratio.map_or("—".into(), |x| format!("{x:.2}")),
            r.goal,
            match r.met {
                Some(true) => "yes",
                Some(false) => "**no**",
                None => "—",
            }
        );
    }
    s
}

/// The percentile table of every quantity.
pub fn percentile_table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| quantity | windows | samples | p50 [µs] | p90 [µs] | p99 [µs] | p99.9 [µs] | max [µs] |\n|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let note = if r.note.is_empty() {
            String::new()
        } else {
            format!(" ({})", r.note)
        };
        let _ = writeln!(
            s,
            "| {}{note} | {} | {} | {} | {} | {} | {} | {} |",
            r.label,
            r.windows,
            r.p.count,
            us(r.p.p50),
            us(r.p.p90),
            us(r.p.p99),
            us(r.p.p999),
            us(r.p.max)
        );
    }
    s
}

/// Wake-up latency idle against under load, for omm and cyclictest
/// (empty when the load windows did not run).
pub fn load_table(rows: &[Row]) -> String {
    let get = |k: &str| rows.iter().find(|r| r.key == k).map(|r| r.p);
    let mut s = String::new();
    for (who, idle, load) in [
        ("omm-controller", "wake_omm", "wake_omm_load"),
        ("cyclictest", "wake_cyclictest", "wake_cyclictest_load"),
    ] {
        let (Some(i), Some(l)) = (get(idle), get(load)) else {
            continue;
        };
        if s.is_empty() {
            s.push_str("| wake-up latency | p50 idle → load [µs] | p99 idle → load [µs] | p99.9 idle → load [µs] | max idle → load [µs] |\n|---|---:|---:|---:|---:|\n");
        }
        let _ = writeln!(
            s,
            "| {who} | {} → {} | {} → {} | {} → {} | {} → {} |",
            us(i.p50),
            us(l.p50),
            us(i.p99),
            us(l.p99),
            us(i.p999),
            us(l.p999),
            us(i.max),
            us(l.max)
        );
    }
    s
}

/// The node-count scaling table.
pub fn scaling_table(scaling: &[Scaling], ctc: Option<&Percentiles>) -> String {
    let mut s = String::from(
        "| controller | nodes | p50 [µs] | p99 [µs] | p99.9 [µs] | p50 / smallest |\n|---|---:|---:|---:|---:|---:|\n",
    );
    if let Some(c) = ctc {
        let _ = writeln!(
            s,
            "| CTC | — | {} | {} | {} | — |",
            us(c.p50),
            us(c.p99),
            us(c.p999)
        );
    }
    for r in scaling {
        let _ = writeln!(
            s,
            "| AHC | {} | {} | {} | {} | {:.1}× |",
            r.nodes,
            us(r.p.p50),
            us(r.p.p99),
            us(r.p.p999),
            r.p50_ratio
        );
    }
    s
}

/// Paced against lockstep arm tracking (empty unless both ran).
pub fn tracking_table(t: &std::collections::BTreeMap<&'static str, Tracking>) -> String {
    let (Some(p), Some(l)) = (t.get("paced"), t.get("lockstep")) else {
        return String::new();
    };
    let mut s = String::from(
        "| run | samples | RMS θ1 | RMS θ2 | RMS θ3 | max θ1 | max θ2 | max θ3 [rad] | faults | Hold cycles |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (name, r) in [("paced", p), ("lockstep", l)] {
        let _ = writeln!(
            s,
            "| {name} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {} |",
            r.samples,
            r.rms[0],
            r.rms[1],
            r.rms[2],
            r.max[0],
            r.max[1],
            r.max[2],
            r.faults,
            r.hold_cycles
        );
    }
    let ratio = |i: usize| p.rms[i] / l.rms[i].max(f64::MIN_POSITIVE);
    let _ = writeln!(
        s,
        "| paced / lockstep | | {:.2} | {:.2} | {:.2} | | | | | |",
        ratio(0),
        ratio(1),
        ratio(2)
    );
    let worst = (0..3).map(ratio).fold(0.0, f64::max);
    let _ = writeln!(
        s,
        "\nGoal: paced RMS within 30 % of lockstep on every arm joint (ratio ≤ 1.3): {}. \
A paced run on a loaded VM loses states to scheduling delays (each a Hold and a re-arm, counted in `faults`); lockstep never does.",
        if worst <= 1.3 { "met" } else { "**not met**" }
    );
    s
}

/// `RESULTS.md`. `plot_dir`: how the PNGs are referenced — `None` embeds
/// them by file name (the report sits beside them), `Some(dir)` names the
/// directory they are in.
pub fn markdown(r: &Report, plot_dir: Option<&str>) -> String {
    let m = &r.machine;
    let mut s = String::new();
    let _ = writeln!(s, "# omm latency benchmark: results\n");
    let _ = writeln!(
        s,
        "Written by `omm bench` on {} into its `--out` directory (and into the repository's `bench/RESULTS.md` only with `--update-results`); do not edit by hand.\n",
        r.date_utc
    );
    let _ = writeln!(s, "## Machine\n");
    let _ = writeln!(
        s,
        "* CPU: {} — {} CPU{}{}",
        m.cpu_model,
        m.cpus,
        if m.cpus == 1 { "" } else { "s" },
        if m.virtualized {
            ", virtual machine (`hypervisor` flag)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "* Kernel: `{}` (`uname -r`), `{}` (`uname -v`)",
        m.kernel_release, m.kernel_version
    );
    let _ = writeln!(s, "* Preemption model: {}", m.preemption);
    let _ = writeln!(
        s,
        "* Timer: {}; clock source `{}`\n",
        m.hz.map_or("CONFIG_HZ unknown".into(), |h| format!("CONFIG_HZ={h}")),
        m.clocksource
    );
    let _ = writeln!(s, "## Command\n");
    let _ = writeln!(s, "```sh\n{}\n```\n", r.command);
    for b in &r.setup {
        let _ = writeln!(s, "* {b}");
    }
    let _ = writeln!(s, "\n## Goals (omm / baseline, same run)\n");
    s.push_str(&ratio_table(&r.ratios));
    let _ = writeln!(
        s,
        "\nGoals are reported, never asserted: on a shared VM the tails are set by the hypervisor; compare ratios, not absolute values.\n"
    );
    let _ = writeln!(s, "## Every quantity\n");
    s.push_str(&percentile_table(&r.rows));
    let load = load_table(&r.rows);
    if !load.is_empty() {
        let _ = writeln!(s, "\n## Under load (stress-ng on the other core)\n");
        s.push_str(&load);
    }
    let tracking = tracking_table(&r.tracking);
    if !tracking.is_empty() {
        let _ = writeln!(
            s,
            "\n## Arm tracking: paced against lockstep ({} s simulated each, AHC, paper scenario)\n",
            r.tracking_duration
        );
        s.push_str(&tracking);
    }
    let _ = writeln!(s, "\n## Node-count scaling (AHC step, in process)\n");
    s.push_str(&scaling_table(&r.scaling, r.ctc.as_ref()));
    if !r.notes.is_empty() {
        let _ = writeln!(s, "\n## Not measured / remarks\n");
        for n in &r.notes {
            let _ = writeln!(s, "* {n}");
        }
    }
    let _ = writeln!(s, "\n## Plots\n");
    for (caption, file) in &r.plots {
        match plot_dir {
            None => {
                let _ = writeln!(s, "![{caption}]({file})\n");
            }
            Some(dir) => {
                let _ = writeln!(s, "* {caption}: `{dir}/{file}`");
            }
        }
    }
    let _ = writeln!(
        s,
        "\nHistograms: one HdrHistogram percentile distribution (`.hgrm`, values in ns) per quantity in `{}`, readable by HdrHistogram's plotter and tools.\n",
        r.out_dir
    );
    let _ = writeln!(s, "## Method\n");
    s.push_str(METHOD);
    s
}

const METHOD: &str = "\
* **Interleaved windows.** The quantities are measured in windows that alternate \
(omm, baseline, omm, …; the order within each pair flips every rotation), so drift \
of the machine (other tenants, thermal, the hypervisor) hits omm and its baseline alike. \
Each quantity's windows are added into one HdrHistogram (1 ns … 60 s, 3 significant digits); \
all rows use the same percentile code.\n\
* **Wake-up latency** = actual wake − programmed deadline of a 1 ms absolute \
`clock_nanosleep` (what cyclictest measures): `omm-controller` in realtime mode (with \
`omm-plant` running on the other core) against `cyclictest -m -p P -i 1000 -t 1 -a CPU -q -h …` \
on the same core, priority and interval, both with `mlockall`. cyclictest's 1 µs bins \
are recorded at their middle; its overflows at its maximum.\n\
* **Round trip** = state published → the command for that state received, in the \
plant's process: `omm-plant` ⇄ `omm-controller` in lockstep mode (the mode where the \
controller wakes on the state event: notify + `ppoll`) against `omm-pingpong`, the same \
payloads (`PlantState` 232 B → `Command` 112 B), QoS, wake mechanism, cores and priorities \
with no model, law or simulation in between. The difference is what omm adds: the law, \
the safety checks, the simulator step (outside the measured span) and cache effects.\n\
* **Round trip at 1 kHz**: `omm-plant` ⇄ `omm-controller` in paced mode (the plant's \
1 ms cycle publishes a state and waits for its answer; both processes on the controller's \
CPU, as `omm run` places them) against `omm-pingpong --period-us 1000` with both sides on \
that CPU too. The realtime row is the plant's own round trip in the wake-up windows: \
there the answer comes in the controller's next period. Sense → actuate is the plant's \
span from reading the state to applying the command that answers it.\n\
* **Arm tracking**: one paced run and one lockstep run of the paper scenario, AHC, \
`--tracking-duration` simulated seconds each, RMS of the arm errors after the settle \
time, from the controller's `summary.json`.\n\
* **Compute time**: one `ArmLaw::update` timed alone (two `CLOCK_MONOTONIC` reads), \
in closed loop with the paper scenario's simulated robot, on the controller's core \
and priority; the timer floor (two back-to-back reads, included in every step time) \
is its own row. The controller cycle row is `omm-controller`'s own measurement in the \
realtime windows (read → publish: receive, checks, law, send). The trajectory row \
feeds the same motion as `omm::Trajectory.v1` messages (64 knots 0.25 s apart) through \
the controller's follower: each timed step is `advance` + `sample` + `update_with`. Criterion benches of \
the same steps: `cargo bench -p omm-bench --bench step`.\n\
* **Under load**: the wake-up windows are repeated with \
`stress-ng --cpu 1 --cpu-method matrixprod` pinned to the other core, for omm and \
cyclictest alike.\n\
* Sources: `omm-controller`'s wake-up and cycle histograms are read losslessly from \
its interval log (`latency.hlog`); the round trips of `omm-plant` and `omm-pingpong` \
alike are rebuilt from their `.hgrm` files, exact at the file's percentile ticks and an \
upper bound (within the next tick) between them.\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats() {
        assert_eq!(us(812), "0.812");
        assert_eq!(us(2346), "2.35");
        assert_eq!(us(45_600), "45.6");
        assert_eq!(us(1_234_567), "1235");
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(1_700_000_000), "2023-11-14 22:13:20 UTC");
    }
}

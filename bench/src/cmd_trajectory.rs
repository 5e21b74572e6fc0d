//! `omm trajectory send FILE [--robot R] [--start-in S]`: sends a waypoint
//! file to a controller started with `--reference trajectory`.
//!
//! FILE is CSV or TOML (chosen by the extension `.toml`, else CSV):
//!
//! * CSV: a header `t,x,y,theta_b,theta1,theta2,theta3`, optionally followed
//!   by the six rate columns `xd,yd,theta_bd,theta1d,theta2d,theta3d` and
//!   then optionally the six acceleration columns
//!   `xdd,ydd,theta_bdd,theta1dd,theta2dd,theta3dd`; one point per line; `t` [s] from the start, strictly increasing, ≥ 0;
//!   positions [m, rad], rates [m/s, rad/s]. Blank lines and lines starting
//!   with `#` are skipped.
//! * TOML: `[[point]]` tables with `t = 1.0`, `q = [6 numbers]` and
//!   optionally `qd = [6 numbers]` and, with it, `qdd = [6 numbers]` (each on
//!   every point or on none).
//!
//! A bad file stops the command with `FILE:LINE:COLUMN: what is wrong`.
//!
//! The start is `--start-in` seconds after the controller's trajectory time
//! (`ControllerStatus.sim_time_ns`). A file of more than 64 points is
//! streamed: message k + 1 starts at the second-to-last point of message k
//! and holds the points after it; the controller's path is then the same as
//! if the file had been one message. A message is sent once its start is
//! within [`LEAD_NS`] (2 s) of the controller's trajectory time and fewer
//! than [`MAX_IN_FLIGHT`] (8) sent messages wait for their start, so a dense
//! file never outruns the controller (nor floods its queue of 16).
//! `--config FILE` checks every message against the controller's limits
//! before the first is sent; a refusal names the point, the axis, the
//! value and the limit. The command exits 0 once the last
//! message is accepted, 1 when the controller refuses one (with the reason)
//! or gives no verdict within `--timeout` (and for other errors), 2 for a bad file.

use crate::cli::CliError;
use omm_controller::config::ControllerConfig;
use omm_controller::trajectory::check_message;
use omm_shared::abi::{
    qos, refusal_reason_name, status_service, trajectory_service, validate_robot_name,
    ControllerStatus, Trajectory, DEFAULT_ROBOT, REFERENCE_TRAJECTORY, TRAJ_FLAG_QD, TRAJ_FLAG_QDD,
    TRAJ_MAX_POINTS,
};
use omm_shared::ipc::{self, Channel, IpcError};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// `omm trajectory …`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Send a waypoint file (CSV or TOML) to omm-controller --reference trajectory.
    Send(SendArgs),
    /// Tracking of finished runs: RMS and max of q_d − q from the first splice on, and a plot.
    Report(ReportArgs),
}

#[derive(Debug, clap::Args)]
struct ReportArgs {
    /// Run directories (each with controller/trajectory.csv), as DIR or LABEL=DIR.
    #[arg(required = true)]
    runs: Vec<String>,
    /// Write a plot of ‖e_platform‖ and ‖e_arm‖ over time to this PNG.
    #[arg(long, value_name = "PNG")]
    plot: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
struct SendArgs {
    /// Waypoint file: CSV (header t,x,y,theta_b,theta1,theta2,theta3[,xd,yd,theta_bd,theta1d,theta2d,theta3d]) or TOML ([[point]] t, q, qd).
    file: PathBuf,
    /// Robot name: services omm/<NAME>/{trajectory,status}.
    #[arg(long, value_name = "NAME", default_value = DEFAULT_ROBOT)]
    robot: String,
    /// Start this long after the controller's current trajectory time [s];
    /// 0 = the first state the controller handles after receiving it (one message only).
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    start_in: f64,
    /// Longest wait for the controller's status or for a verdict on a message [s]
    /// (wall clock, beyond the message's start).
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    timeout: f64,
    /// The controller's configuration (its `[trajectory]` limits): every
    /// message is checked against them before the first is sent, so a file
    /// that would be refused part-way is never started, and a refusal names
    /// the point, the axis, the value and the limit.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

/// Messages sent but not yet spliced in, at most (the controller keeps 16 waiting).
pub const MAX_IN_FLIGHT: usize = 8;
/// How far ahead of the controller's trajectory time a message may start
/// when it is sent [ns]: the lead that covers the status delay (10 Hz).
pub const LEAD_NS: u64 = 2_000_000_000;

/// One waypoint of a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Time from the start [s].
    pub t: f64,
    /// `x, y, θb, θ1, θ2, θ3` [m, rad].
    pub q: [f64; 6],
    /// Rates, if the file gives them [m/s, rad/s].
    pub qd: Option<[f64; 6]>,
    /// Accelerations, if the file gives them (only with rates) [m/s², rad/s²].
    pub qdd: Option<[f64; 6]>,
    /// Line in the file (1-based).
    pub line: usize,
}

/// CSV header (positions).
pub const CSV_HEADER: [&str; 7] = ["t", "x", "y", "theta_b", "theta1", "theta2", "theta3"];
/// CSV rate columns (optional, after the positions).
pub const CSV_RATES: [&str; 6] = ["xd", "yd", "theta_bd", "theta1d", "theta2d", "theta3d"];
/// CSV acceleration columns (optional, after the rates).
pub const CSV_ACCELS: [&str; 6] = [
    "xdd",
    "ydd",
    "theta_bdd",
    "theta1dd",
    "theta2dd",
    "theta3dd",
];

fn at(file: &str, line: usize, col: usize, msg: impl std::fmt::Display) -> String {
    format!("{file}:{line}:{col}: {msg}")
}

/// Parses a CSV waypoint file; errors name `origin:LINE:COLUMN`.
pub fn parse_csv(text: &str, origin: &str) -> Result<Vec<Point>, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err(format!(
            "{origin}: empty file (expected the header {})",
            CSV_HEADER.join(",")
        ));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let with_rates: Vec<&str> = CSV_HEADER.iter().chain(CSV_RATES.iter()).copied().collect();
    let with_accels: Vec<&str> = with_rates
        .iter()
        .chain(CSV_ACCELS.iter())
        .copied()
        .collect();
    let accels = names == with_accels;
    let rates = if names == CSV_HEADER {
        false
    } else if names == with_rates || accels {
        true
    } else {
        let expect = if names.len() > 13 {
            &with_accels[..]
        } else if names.len() > 7 {
            &with_rates[..]
        } else {
            &CSV_HEADER[..]
        };
        let col = names
            .iter()
            .zip(expect)
            .position(|(a, b)| a != b)
            .unwrap_or(names.len().min(expect.len()));
        return Err(at(
            origin,
            hline,
            col + 1,
            format!(
                "header must be {} (optionally followed by {}, and then by {}), got '{header}'",
                CSV_HEADER.join(","),
                CSV_RATES.join(","),
                CSV_ACCELS.join(",")
            ),
        ));
    };
    let ncol = if accels {
        19
    } else if rates {
        13
    } else {
        7
    };
    let mut pts: Vec<Point> = Vec::new();
    for (ln, l) in lines {
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        if cells.len() != ncol {
            return Err(at(
                origin,
                ln,
                cells.len().min(ncol) + 1,
                format!("expected {ncol} columns, got {}", cells.len()),
            ));
        }
        let mut v = [0.0; 19];
        for (c, cell) in cells.iter().enumerate() {
            let name = if c < 7 {
                CSV_HEADER[c]
            } else if c < 13 {
                CSV_RATES[c - 7]
            } else {
                CSV_ACCELS[c - 13]
            };
            let x: f64 = cell.parse().map_err(|_| {
                at(
                    origin,
                    ln,
                    c + 1,
                    format!("{name}: '{cell}' is not a number"),
                )
            })?;
            if !x.is_finite() {
                return Err(at(
                    origin,
                    ln,
                    c + 1,
                    format!("{name}: '{cell}' is not finite"),
                ));
            }
            v[c] = x;
        }
        let p = Point {
            t: v[0],
            q: core::array::from_fn(|i| v[1 + i]),
            qd: rates.then(|| core::array::from_fn(|i| v[7 + i])),
            qdd: accels.then(|| core::array::from_fn(|i| v[13 + i])),
            line: ln,
        };
        check_time(&pts, &p, origin, 1)?;
        pts.push(p);
    }
    if pts.is_empty() {
        return Err(at(origin, hline + 1, 1, "no points after the header"));
    }
    Ok(pts)
}

fn check_time(pts: &[Point], p: &Point, origin: &str, col: usize) -> Result<(), String> {
    if p.t < 0.0 {
        return Err(at(
            origin,
            p.line,
            col,
            format!("t = {} must be ≥ 0 [s]", p.t),
        ));
    }
    if let Some(prev) = pts.last() {
        if p.t <= prev.t {
            return Err(at(
                origin,
                p.line,
                col,
                format!(
                    "t = {} must be greater than t = {} on line {} (strictly increasing)",
                    p.t, prev.t, prev.line
                ),
            ));
        }
    }
    Ok(())
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlFile {
    point: Vec<TomlPoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlPoint {
    t: toml::Spanned<f64>,
    q: toml::Spanned<Vec<f64>>,
    qd: Option<toml::Spanned<Vec<f64>>>,
    qdd: Option<toml::Spanned<Vec<f64>>>,
}

/// (line, column), 1-based, of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.len(), |i| before.len() - i - 1)
        + 1;
    (line, col)
}

/// Parses a TOML waypoint file; errors name `origin:LINE:COLUMN`.
pub fn parse_toml(text: &str, origin: &str) -> Result<Vec<Point>, String> {
    let f: TomlFile = toml::from_str(text).map_err(|e| {
        let (l, c) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        at(origin, l, c, e.message())
    })?;
    let mut pts: Vec<Point> = Vec::new();
    let first_has_qd = f.point.first().is_some_and(|p| p.qd.is_some());
    let first_has_qdd = f.point.first().is_some_and(|p| p.qdd.is_some());
    for tp in &f.point {
        let (line, tcol) = line_col(text, tp.t.span().start);
        let vec6 = |v: &toml::Spanned<Vec<f64>>, name: &str| -> Result<[f64; 6], String> {
            let (l, c) = line_col(text, v.span().start);
            let x = v.get_ref();
            if x.len() != 6 {
                return Err(at(
                    origin,
                    l,
                    c,
                    format!("{name} must have 6 numbers, got {}", x.len()),
                ));
            }
            if let Some(i) = x.iter().position(|a| !a.is_finite()) {
                return Err(at(
                    origin,
                    l,
                    c,
                    format!("{name}[{i}] = {} is not finite", x[i]),
                ));
            }
            Ok(core::array::from_fn(|i| x[i]))
        };
        let q = vec6(&tp.q, "q")?;
        let qd = match &tp.qd {
            Some(v) => Some(vec6(v, "qd")?),
            None => None,
        };
        if qd.is_some() != first_has_qd {
            return Err(at(
                origin,
                line,
                1,
                "qd must be given on every point or on none",
            ));
        }
        let qdd = match &tp.qdd {
            Some(v) => Some(vec6(v, "qdd")?),
            None => None,
        };
        if qdd.is_some() != first_has_qdd || (qdd.is_some() && qd.is_none()) {
            return Err(at(
                origin,
                line,
                1,
                "qdd must be given on every point or on none, and only with qd",
            ));
        }
        let t = *tp.t.get_ref();
        if !t.is_finite() {
            return Err(at(origin, line, tcol, format!("t = {t} is not finite")));
        }
        let p = Point {
            t,
            q,
            qd,
            qdd,
            line,
        };
        check_time(&pts, &p, origin, tcol)?;
        pts.push(p);
    }
    if pts.is_empty() {
        return Err(format!("{origin}: no [[point]] tables"));
    }
    Ok(pts)
}

/// Reads and parses FILE (TOML when it ends in `.toml`, else CSV).
pub fn load(path: &Path) -> Result<Vec<Point>, String> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{origin}: cannot read: {e}"))?;
    if path.extension().is_some_and(|e| e == "toml") {
        parse_toml(&text, &origin)
    } else {
        parse_csv(&text, &origin)
    }
}

/// The file's points cut into messages: `(base, first, end)` index ranges.
/// Message 0 holds `0..min(64, n)` with `base = None` (relative to the file's
/// start); message k + 1 starts at the second-to-last point of message k
/// (`base`) and holds the up to 64 points after it.
pub fn chunks(n: usize) -> Vec<(Option<usize>, usize, usize)> {
    let mut v = vec![(None, 0, n.min(TRAJ_MAX_POINTS))];
    while let Some(&(_, _, end)) = v.last() {
        if end >= n {
            break;
        }
        let base = end - 2;
        v.push((Some(base), base + 1, (base + 1 + TRAJ_MAX_POINTS).min(n)));
    }
    v
}

/// Message `seq` for the points `first..end`, times relative to `t_base` [s]
/// and starting at `start_ns`.
pub fn message(
    pts: &[Point],
    first: usize,
    end: usize,
    t_base: f64,
    start_ns: u64,
    seq: u64,
) -> Trajectory {
    let mut m = Trajectory::zeroed();
    m.seq = seq;
    m.start_time_ns = start_ns;
    m.n_points = (end - first) as u32;
    m.flags = if pts[first].qd.is_some() {
        TRAJ_FLAG_QD
    } else {
        0
    } | if pts[first].qdd.is_some() {
        TRAJ_FLAG_QDD
    } else {
        0
    };
    for (k, p) in pts[first..end].iter().enumerate() {
        m.time_from_start_ns[k] = ((p.t - t_base) * 1e9).round() as u64;
        m.q[k] = p.q;
        if let Some(qd) = p.qd {
            m.qd[k] = qd;
        }
        if let Some(qdd) = p.qdd {
            m.qdd[k] = qdd;
        }
    }
    m
}

/// Runs `omm trajectory …`.
pub fn run(args: Args) -> Result<ExitCode, CliError> {
    match args.command {
        Sub::Send(a) => send(a),
        Sub::Report(a) => report(a),
    }
}

fn send(a: SendArgs) -> Result<ExitCode, CliError> {
    validate_robot_name(&a.robot).map_err(|m| CliError::arg("--robot", m))?;
    if !(a.start_in.is_finite() && (0.0..=3600.0).contains(&a.start_in)) {
        return Err(CliError::arg(
            "--start-in",
            format!("= {} must be in 0..=3600 [s]", a.start_in),
        ));
    }
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        return Err(CliError::arg(
            "--timeout",
            format!("= {} must be > 0 [s]", a.timeout),
        ));
    }
    let pts = match load(&a.file) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("omm trajectory send: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let limits = match &a.config {
        Some(p) => Some(
            ControllerConfig::load(p)
                .map_err(|e| CliError::arg("--config", e))?
                .trajectory
                .limits(),
        ),
        None => None,
    };
    let parts = chunks(pts.len());
    if a.start_in == 0.0 && parts.len() > 1 {
        return Err(CliError::arg(
            "--start-in",
            format!(
                "0 sends one message, but {} has {} points (more than {TRAJ_MAX_POINTS}): give a start > 0 so the messages share one time base",
                a.file.display(),
                pts.len()
            ),
        ));
    }
    ipc::init_logging();
    let ierr = |e: IpcError| CliError::msg(e);
    let icfg = ipc::config().map_err(ierr)?;
    let node = ipc::create_node("omm-trajectory-send", &icfg).map_err(ierr)?;
    let tname = trajectory_service(&a.robot);
    let tch = Channel::<Trajectory>::open_trajectory(&node, &tname).map_err(ierr)?;
    let tx = match tch.sender() {
        Ok(s) => s,
        Err(IpcError::PublisherLimit { .. }) => {
            return Err(CliError::msg(format!(
                "{tname}: another sender is already publishing trajectories to robot {} (max_publishers = {}); wait until it exits",
                a.robot,
                qos::TRAJECTORY_MAX_PUBLISHERS
            )))
        }
        Err(e) => return Err(ierr(e)),
    };
    let sch =
        Channel::<ControllerStatus>::open(&node, &status_service(&a.robot), qos::MAX_PUBLISHERS)
            .map_err(ierr)?;
    let rx = sch.receiver().map_err(ierr)?;
    let timeout = Duration::from_secs_f64(a.timeout);
    let wait_status = |until: Instant| -> Option<ControllerStatus> {
        loop {
            if let Some(s) = rx.newest() {
                return Some(s);
            }
            let now = Instant::now();
            if now >= until {
                return None;
            }
            rx.wait((until - now).min(Duration::from_millis(50)));
        }
    };
    let Some(mut st) = wait_status(Instant::now() + timeout) else {
        return Err(CliError::msg(format!(
            "no ControllerStatus on omm/{}/status within {} s: is omm-controller running for robot {} (and in Run)?",
            a.robot, a.timeout, a.robot
        )));
    };
    if st.reference != REFERENCE_TRAJECTORY {
        return Err(CliError::msg(format!(
            "the controller of robot {} follows its scenario: start it with --reference trajectory (or reference = \"trajectory\" in its config)",
            a.robot
        )));
    }
    let t0_ns = if a.start_in == 0.0 {
        0
    } else {
        st.sim_time_ns + (a.start_in * 1e9).round() as u64
    };
    if t0_ns > 0 {
        println!(
            "omm trajectory send: {} point(s) in {} message(s), t = 0 at trajectory time {t0_ns} ns",
            pts.len(),
            parts.len()
        );
    }
    let origin = a.file.display().to_string();
    // Every message, built before the first is sent.
    let msgs: Vec<(Trajectory, String)> = parts
        .iter()
        .enumerate()
        .map(|(k, &(base, first, end))| {
            let (t_base, start_ns) = match base {
                None => (0.0, t0_ns),
                Some(b) => (pts[b].t, t0_ns + (pts[b].t * 1e9).round() as u64),
            };
            let m = message(&pts, first, end, t_base, start_ns, k as u64 + 1);
            let lines = format!("{origin} lines {}–{}", pts[first].line, pts[end - 1].line);
            (m, lines)
        })
        .collect();
    if let Some(l) = &limits {
        for (m, lines) in &msgs {
            if let Err(r) = check_message(m, l, st.sim_time_ns) {
                eprintln!(
                    "omm trajectory send: message {} ({lines}) would be refused, nothing sent: {r}",
                    m.seq
                );
                return Ok(ExitCode::from(1));
            }
        }
    }
    let explain = |m: &Trajectory, code: u32, now_ns: u64| -> String {
        let l = limits.unwrap_or_else(|| ControllerConfig::default().trajectory.limits());
        match check_message(m, &l, now_ns) {
            Err(r) if r.code == code => format!(
                "{r}{}",
                if limits.is_none() {
                    " (checked against the default limits; --config FILE checks the controller's)"
                } else {
                    ""
                }
            ),
            _ => format!(
                "{} (decided at the splice, against the desired state then: the controller's \
                 log names the point and the axis at its exit)",
                refusal_reason_name(code)
            ),
        }
    };
    // Streams: a message goes out once its start is within LEAD_NS of the
    // controller's trajectory time and fewer than MAX_IN_FLIGHT wait, so a
    // long file never outruns the controller nor floods its queue.
    let (acc0, ref0) = (st.traj_accepted, st.traj_refused.iter().sum::<u64>());
    let (mut sent, mut accepted) = (0usize, 0usize);
    let mut last_end_ns = 0;
    while accepted < msgs.len() {
        while sent < msgs.len()
            && sent - accepted < MAX_IN_FLIGHT
            && (sent == accepted
                || msgs[sent].0.start_time_ns <= st.sim_time_ns.saturating_add(LEAD_NS))
        {
            let mut m = msgs[sent].0;
            m.stamp_ns = ipc::monotonic_ns();
            tx.send(&m)
                .map_err(|e| CliError::msg(format!("{tname}: {e}")))?;
            last_end_ns =
                m.start_time_ns.max(st.sim_time_ns) + m.time_from_start_ns[m.n_points as usize - 1];
            sent += 1;
        }
        // Wait for progress: accepted at its start, refused at receipt or at its start.
        let (m, lines) = &msgs[accepted];
        let wall_to_start =
            Duration::from_secs_f64(m.start_time_ns.saturating_sub(st.sim_time_ns) as f64 * 1e-9);
        let until = Instant::now() + wall_to_start + timeout;
        let Some(s) = wait_status(until) else {
            return Err(CliError::msg(format!(
                "no verdict on message {} ({lines}) within {} s after its start: the controller's \
                 trajectory time is {:.3} s, the message starts at {:.3} s; {accepted} of {} \
                 message(s) accepted",
                m.seq,
                a.timeout,
                st.sim_time_ns as f64 * 1e-9,
                m.start_time_ns as f64 * 1e-9,
                msgs.len()
            )));
        };
        st = s;
        let seq_refused = st.traj_last_refused_seq;
        if st.traj_refused.iter().sum::<u64>() > ref0 && (1..=sent as u64).contains(&seq_refused) {
            let (rm, rlines) = &msgs[seq_refused as usize - 1];
            eprintln!(
                "omm trajectory send: the controller refused message {seq_refused} ({rlines}): {}; \
                 {accepted} of {} message(s) were accepted before it",
                explain(rm, st.traj_last_refusal, st.sim_time_ns),
                msgs.len()
            );
            return Ok(ExitCode::from(1));
        }
        let now_accepted = ((st.traj_accepted - acc0) as usize).min(sent);
        for (m, lines) in &msgs[accepted..now_accepted] {
            println!(
                "omm trajectory send: message {}/{} accepted ({lines}, {} points)",
                m.seq,
                msgs.len(),
                m.n_points
            );
        }
        accepted = now_accepted;
    }
    println!(
        "omm trajectory send: {} point(s) in {} message(s) accepted; the last point is at trajectory time {:.3} s",
        pts.len(),
        parts.len(),
        last_end_ns as f64 * 1e-9
    );
    Ok(ExitCode::SUCCESS)
}

/// `(t, e)` rows of a `trajectory.csv` from trajectory time `from` [s] to the end.
fn motion_rows(path: &Path, from: f64) -> Result<Vec<(f64, [f64; 6])>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut rows = Vec::new();
    for (ln, l) in text.lines().enumerate().skip(1) {
        let v: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
        let v = v.map_err(|e| format!("{}:{}: {e}", path.display(), ln + 1))?;
        if v.len() < 19 {
            return Err(format!(
                "{}:{}: expected ≥ 19 columns",
                path.display(),
                ln + 1
            ));
        }
        if v[0] >= from - 1e-9 {
            rows.push((v[0], core::array::from_fn(|i| v[13 + i])));
        }
    }
    Ok(rows)
}

fn report(a: ReportArgs) -> Result<ExitCode, CliError> {
    use omm_bench::plot::{line_plot, Curve, COLORS};
    const AXES: [&str; 6] = ["x", "y", "θb", "θ1", "θ2", "θ3"];
    let mut curves: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    println!(
        "| run | samples | over [s] | {} |",
        AXES.map(|a| format!("RMS / max {a}")).join(" | ")
    );
    println!("|---|---|---|{}", "---|".repeat(6));
    for spec in &a.runs {
        let (label, dir) = spec
            .split_once('=')
            .unwrap_or((spec.as_str(), spec.as_str()));
        let sum_path = Path::new(dir).join("controller").join("summary.json");
        let summary: serde_json::Value = std::fs::read_to_string(&sum_path)
            .map_err(|e| format!("{}: {e}", sum_path.display()))
            .and_then(|t| {
                serde_json::from_str(&t).map_err(|e| format!("{}: {e}", sum_path.display()))
            })
            .map_err(CliError::msg)?;
        let Some(from) = summary["reference"]["first_splice_s"].as_f64() else {
            return Err(CliError::msg(format!(
                "{}: reference.first_splice_s is missing: the run followed no trajectory",
                sum_path.display()
            )));
        };
        let path = Path::new(dir).join("controller").join("trajectory.csv");
        let rows = motion_rows(&path, from).map_err(CliError::msg)?;
        if rows.is_empty() {
            return Err(CliError::msg(format!(
                "{}: no rows after the first splice",
                path.display()
            )));
        }
        let mut sq = [0.0; 6];
        let mut mx = [0.0f64; 6];
        for (_, e) in &rows {
            for i in 0..6 {
                sq[i] += e[i] * e[i];
                mx[i] = mx[i].max(e[i].abs());
            }
        }
        let n = rows.len() as f64;
        let cells: Vec<String> = (0..6)
            .map(|i| format!("{:.4} / {:.4}", (sq[i] / n).sqrt(), mx[i]))
            .collect();
        let span = rows.last().map_or(0.0, |r| r.0) - rows[0].0;
        println!(
            "| {label} | {} | {span:.2} | {} |",
            rows.len(),
            cells.join(" | ")
        );
        let t0 = rows[0].0;
        let norm =
            |e: &[f64; 6], r: std::ops::Range<usize>| r.map(|i| e[i] * e[i]).sum::<f64>().sqrt();
        curves.push((
            format!("{label} ‖e platform‖"),
            rows.iter().map(|(t, e)| (t - t0, norm(e, 0..3))).collect(),
        ));
        curves.push((
            format!("{label} ‖e arm‖"),
            rows.iter().map(|(t, e)| (t - t0, norm(e, 3..6))).collect(),
        ));
    }
    if let Some(png) = &a.plot {
        let series: Vec<Curve> = curves
            .iter()
            .enumerate()
            .map(|(k, (l, p))| Curve::line(l.clone(), p.clone(), COLORS[k % COLORS.len()]))
            .collect();
        line_plot(
            png,
            "Tracking error of a trajectory",
            "time since the motion started [s]",
            "‖q_d − q‖ [m, rad]",
            &series,
        )
        .map_err(CliError::msg)?;
        println!("wrote {}", png.display());
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_with_and_without_rates() {
        let p = parse_csv(
            "# comment\nt,x,y,theta_b,theta1,theta2,theta3\n0,0,0,0,0,0,0\n\n1.5,1,2,3,4,5,6\n",
            "a.csv",
        )
        .unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[1].q, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(p[1].line, 5);
        assert_eq!(p[1].qd, None);
        let h = format!("{},{}\n", CSV_HEADER.join(","), CSV_RATES.join(","));
        let p = parse_csv(&(h + "1,0,0,0,0,0,0,1,2,3,4,5,6\n"), "b.csv").unwrap();
        assert_eq!(p[0].qd, Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    }

    #[test]
    fn csv_errors_name_the_line_and_column() {
        let h = "t,x,y,theta_b,theta1,theta2,theta3\n";
        let e = parse_csv(&format!("{h}0,0,0,0,0,0,0\n1,0,zz,0,0,0,0\n"), "f.csv").unwrap_err();
        assert!(e.starts_with("f.csv:3:3: y: 'zz' is not a number"), "{e}");
        let e = parse_csv(&format!("{h}1,0,0,0,0,0,0\n1,0,0,0,0,0,0\n"), "f.csv").unwrap_err();
        assert!(
            e.starts_with("f.csv:3:1: t = 1 must be greater than t = 1 on line 2"),
            "{e}"
        );
        let e = parse_csv(&format!("{h}1,0,0,0,0,0\n"), "f.csv").unwrap_err();
        assert!(e.starts_with("f.csv:2:7: expected 7 columns, got 6"), "{e}");
        let e = parse_csv("t,x,y,theta,theta1,theta2,theta3\n", "f.csv").unwrap_err();
        assert!(e.starts_with("f.csv:1:4: header must be"), "{e}");
        let e = parse_csv(&format!("{h}1,0,0,0,0,inf,0\n"), "f.csv").unwrap_err();
        assert!(
            e.starts_with("f.csv:2:6: theta2: 'inf' is not finite"),
            "{e}"
        );
    }

    #[test]
    fn toml_points_and_errors_name_the_line() {
        let ok = "[[point]]\nt = 0.5\nq = [1, 2, 3, 4, 5, 6]\n\n[[point]]\nt = 1.0\nq = [0, 0, 0, 0, 0, 0]\n";
        let p = parse_toml(ok, "w.toml").unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[1].line, 6);
        let e = parse_toml("[[point]]\nt = 0.5\nq = [1, 2, 3]\n", "w.toml").unwrap_err();
        assert!(
            e.starts_with("w.toml:3:5: q must have 6 numbers, got 3"),
            "{e}"
        );
        let e = parse_toml(
            "[[point]]\nt = 2.0\nq = [0,0,0,0,0,0]\n[[point]]\nt = 1.0\nq = [0,0,0,0,0,0]\n",
            "w.toml",
        )
        .unwrap_err();
        assert!(e.starts_with("w.toml:5:5: t = 1 must be greater"), "{e}");
        let e = parse_toml(
            "[[point]]\nt = 2.0\nq = [0,0,0,0,0,0]\nspeed = 3\n",
            "w.toml",
        )
        .unwrap_err();
        assert!(e.starts_with("w.toml:4:"), "{e}");
        assert!(e.contains("speed"), "{e}");
        let e = parse_toml("[[point]]\nt = \"soon\"\nq = [0,0,0,0,0,0]\n", "w.toml").unwrap_err();
        assert!(e.starts_with("w.toml:2:5:"), "{e}");
    }

    #[test]
    fn long_files_are_cut_into_overlapping_messages() {
        assert_eq!(chunks(10), vec![(None, 0, 10)]);
        assert_eq!(chunks(64), vec![(None, 0, 64)]);
        let c = chunks(200);
        assert_eq!(c[0], (None, 0, 64));
        assert_eq!(c[1], (Some(62), 63, 127));
        assert_eq!(c[2], (Some(125), 126, 190));
        assert_eq!(c[3], (Some(188), 189, 200));
        let pts: Vec<Point> = (0..200)
            .map(|k| Point {
                t: k as f64 * 0.1,
                q: [k as f64; 6],
                qd: None,
                qdd: None,
                line: k + 2,
            })
            .collect();
        let m = message(&pts, 63, 127, pts[62].t, 7_000_000_000, 2);
        assert_eq!(m.n_points, 64);
        assert_eq!(m.time_from_start_ns[0], 100_000_000);
        assert_eq!(m.q[0], [63.0; 6]);
        assert_eq!(m.start_time_ns, 7_000_000_000);
    }
}

//! `omm identify`: the robot's own dynamic parameters from its flight
//! record (`docs/identification.md`).
//!
//! * [`regressor`]: the arm model in regressor form and its base parameters.
//! * [`excite`]: exciting trajectories (finite Fourier series) optimised for
//!   the condition number of the identification regressor.
//! * this module: reading records into samples, zero-phase filtering,
//!   weighted / Huber least squares, standard errors, consistency.

pub mod excite;
pub mod regressor;

use nalgebra::{DMatrix, DVector};
use omm_shared::abi::MODE_RUN;
use omm_shared::record::file::read_record;
use omm_shared::record::{
    ControllerCycle, PlainRecord, PlantCycle, CYCLE_FRESH, CYCLE_RECEIVED, PLANT_COMMAND_APPLIED,
};
use omm_shared::scenario::ArmFriction;
use omm_shared::RobotParams;
use regressor::{friction_row, regressor_base, regressor_rod, Geometry, N_BASE, N_FRIC, N_ROD};
use std::path::Path;

/// Condition number above which a record is refused as poorly excited.
pub const COND_LIMIT: f64 = 1000.0;

/// A link parameter whose standard error exceeds this share of its
/// estimate counts as poorly excited.
pub const REL_SE_LIMIT: f64 = 0.1;

/// Share of the residual variance a sinusoid must explain to be modelled
/// as a periodic disturbance (`--periodic auto`).
pub const PERIODIC_MIN_SHARE: f64 = 0.2;

/// Joint names for messages.
pub const JOINTS: [&str; 3] = ["theta1", "theta2", "theta3"];

/// One uniformly sampled stretch of a record.
#[derive(Debug, Clone, Default)]
pub struct Segment {
    /// Trajectory time of each sample [s].
    pub t: Vec<f64>,
    /// Measured `q` of each sample.
    pub q: Vec<[f64; 6]>,
    /// Arm torque commanded for the period that starts at each sample [N·m].
    pub cmd: Vec<[f64; 3]>,
}

/// The samples of one record.
#[derive(Debug, Clone)]
pub struct RecordData {
    /// The file.
    pub file: String,
    /// `controller` or `plant`.
    pub kind: &'static str,
    /// Sample period [s].
    pub dt: f64,
    /// Contiguous stretches.
    pub segments: Vec<Segment>,
    /// The recorded scenario's `controller.model` (the prior's default).
    pub controller_model: Option<RobotParams>,
    /// A note when the file was cut short (the complete part is used).
    pub cut_short: Option<String>,
}

/// Reads a controller (`/controller/cycle`) or plant (`/plant/cycle`)
/// record. Errors are one line naming the file.
pub fn read(path: &Path) -> Result<RecordData, String> {
    let p = path.display().to_string();
    let mut ctl: Vec<(u64, [f64; 6], [f64; 3])> = Vec::new();
    let mut plant: Vec<(u64, [f64; 6], [f64; 3])> = Vec::new();
    let mut bad: Option<String> = None;
    let info = read_record(path, |m| {
        if m.topic == ControllerCycle::TOPIC {
            let c = ControllerCycle::from_bytes(m.record)
                .ok_or_else(|| format!("a {} record of the wrong size", m.topic))?;
            if c.flags & CYCLE_RECEIVED != 0 && c.flags & CYCLE_FRESH != 0 {
                let tau = if c.command.mode == MODE_RUN {
                    c.command.arm_torque
                } else {
                    [0.0; 3]
                };
                if bad.is_none() && !(c.state.q.iter().chain(tau.iter()).all(|v| v.is_finite())) {
                    bad = Some(format!(
                        "non-finite sample in cycle {} (state q or commanded torque)",
                        c.seq
                    ));
                }
                ctl.push((c.state.sim_time_ns, c.state.q, tau));
            }
        } else if m.topic == PlantCycle::TOPIC {
            let c = PlantCycle::from_bytes(m.record)
                .ok_or_else(|| format!("a {} record of the wrong size", m.topic))?;
            let tau = if c.flags & PLANT_COMMAND_APPLIED != 0 && c.command.mode == MODE_RUN {
                c.command.arm_torque
            } else {
                [0.0; 3]
            };
            if bad.is_none() && !(c.state.q.iter().chain(tau.iter()).all(|v| v.is_finite())) {
                bad = Some(format!(
                    "non-finite sample in period {} (state q or applied torque)",
                    c.seq
                ));
            }
            plant.push((c.state.sim_time_ns, c.state.q, tau));
        }
        Ok(())
    })?;
    if info.damaged {
        return Err(format!(
            "{p} {}: refusing to identify from a damaged record",
            info.cut_short.as_deref().unwrap_or("is damaged")
        ));
    }
    if let Some(b) = bad {
        return Err(format!("{p}: {b}"));
    }
    let period_ns: Option<u64> = info
        .run
        .metadata
        .get("period_ns")
        .and_then(|s| s.parse().ok());
    let controller_model = info
        .run
        .metadata
        .get("scenario_toml")
        .and_then(|t| omm_shared::scenario::Scenario::from_toml_str(t, "scenario_toml").ok())
        .and_then(|s| s.controller.model.resolve("controller.model").ok());
    let (kind, rows) = if !ctl.is_empty() {
        ("controller", ctl)
    } else if !plant.is_empty() {
        // Plant record k: the state after the step and the command applied
        // in that step, i.e. over the period that started at sample k − 1.
        let mut v = Vec::with_capacity(plant.len());
        for k in 0..plant.len().saturating_sub(1) {
            v.push((plant[k].0, plant[k].1, plant[k + 1].2));
        }
        ("plant", v)
    } else {
        return Err(format!(
            "{p}: no states on {} or {} (identification needs a controller or plant record with states and arm torques)",
            ControllerCycle::TOPIC,
            PlantCycle::TOPIC
        ));
    };
    let dt_ns = period_ns.unwrap_or_else(|| {
        let mut d: Vec<u64> = rows
            .windows(2)
            .map(|w| w[1].0.saturating_sub(w[0].0))
            .collect();
        d.sort_unstable();
        d.get(d.len() / 2).copied().unwrap_or(1_000_000)
    });
    if dt_ns == 0 {
        return Err(format!("{p}: period_ns is 0"));
    }
    let mut segments = Vec::new();
    let mut cur = Segment::default();
    let mut last: Option<u64> = None;
    for (t, q, tau) in rows {
        if let Some(l) = last {
            if t != l + dt_ns {
                if t == l {
                    continue; // the same state again (a repeat)
                }
                segments.push(std::mem::take(&mut cur));
            }
        }
        cur.t.push(t as f64 * 1e-9);
        cur.q.push(q);
        cur.cmd.push(tau);
        last = Some(t);
    }
    segments.push(cur);
    segments.retain(|s| !s.t.is_empty());
    Ok(RecordData {
        file: p,
        kind,
        dt: dt_ns as f64 * 1e-9,
        segments,
        controller_model,
        cut_short: info.cut_short,
    })
}

/// Second-order Butterworth low-pass (bilinear), run forward and backward
/// (zero phase, fourth order in magnitude), with odd reflection at the ends.
pub fn filtfilt(x: &[f64], fc_hz: f64, dt: f64) -> Vec<f64> {
    let n = x.len();
    if n < 3 {
        return x.to_vec();
    }
    let k = (std::f64::consts::PI * fc_hz * dt).tan();
    let s2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + s2 * k + k * k);
    let b0 = k * k * norm;
    let (b1, b2) = (2.0 * b0, b0);
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - s2 * k + k * k) * norm;
    let pad = ((3.0 / (fc_hz * dt)).ceil() as usize).min(n - 1);
    let mut ext = Vec::with_capacity(n + 2 * pad);
    for i in (1..=pad).rev() {
        ext.push(2.0 * x[0] - x[i]);
    }
    ext.extend_from_slice(x);
    for i in 1..=pad {
        ext.push(2.0 * x[n - 1] - x[n - 1 - i]);
    }
    let run = |v: &mut Vec<f64>| {
        let c = v[0];
        let (mut z1, mut z2) = (c * (1.0 - b0), c * (b2 - a2));
        for s in v.iter_mut() {
            let xi = *s;
            let y = b0 * xi + z1;
            z1 = b1 * xi - a1 * y + z2;
            z2 = b2 * xi - a2 * y;
            *s = y;
        }
    };
    run(&mut ext);
    ext.reverse();
    run(&mut ext);
    ext.reverse();
    ext[pad..pad + n].to_vec()
}

/// Options of a fit.
#[derive(Debug, Clone, Copy)]
pub struct FitOptions {
    /// Cut-off of the zero-phase filter on positions and torques [Hz].
    pub cutoff_hz: f64,
    /// Rows of a joint with `|θ̇| < min_rate` are left out (stick–slip) [rad/s].
    pub min_rate: f64,
    /// Huber weights (IRLS) instead of plain weighted least squares.
    pub huber: bool,
    /// Actuation delay [periods]; `None` = estimate 0..=4.
    pub delay: Option<usize>,
    /// Length of the blocks of the autocorrelation-robust standard error [s].
    pub block_s: f64,
    /// Samples before this trajectory time are left out [s] (e.g. a
    /// start-up transient).
    pub from_s: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            cutoff_hz: 15.0,
            min_rate: 0.05,
            huber: false,
            delay: None,
            block_s: 10.0,
            from_s: 0.0,
        }
    }
}

/// Which parameter vector a fit estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// The rod model's six link parameters + friction (what the params TOML holds).
    Rod,
    /// The nine base parameters + friction (a general centre of mass).
    Base,
}

impl Param {
    /// Inertial parameter count.
    pub fn n_inertial(self) -> usize {
        match self {
            Self::Rod => N_ROD,
            Self::Base => N_BASE,
        }
    }
    /// All parameters.
    pub fn n(self) -> usize {
        self.n_inertial() + 3 * N_FRIC
    }
    /// Parameter names.
    pub fn names(self) -> Vec<String> {
        let mut v: Vec<String> = match self {
            Self::Rod => regressor::ROD_NAMES.iter().map(|s| s.to_string()).collect(),
            Self::Base => regressor::BASE_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
        };
        for j in JOINTS {
            for f in ["Fc", "Fs", "Fv"] {
                v.push(format!("{j}.{f}"));
            }
        }
        v
    }
}

/// The filtered kinematics and torques of the usable samples.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// Time [s] (records concatenated; each record's own time).
    pub t: Vec<f64>,
    /// Block index (for the robust standard error).
    pub block: Vec<usize>,
    /// Record index.
    pub rec: Vec<usize>,
    /// `q`, `q̇`, `q̈`.
    pub q: Vec<[f64; 6]>,
    /// Rates.
    pub qd: Vec<[f64; 6]>,
    /// Accelerations.
    pub qdd: Vec<[f64; 6]>,
    /// Torque acting at the sample [N·m].
    pub tau: Vec<[f64; 3]>,
    /// Whether joint j's row is used: its rate stays at or above
    /// `min_rate` within `1/cutoff_hz` of the sample (no stick–slip or
    /// reversal smeared in by the filter).
    pub ok: Vec<[bool; 3]>,
}

/// Filters every segment and differentiates it; the torque acting at
/// sample k is the mean of the commands of the two periods around it,
/// `delay` periods earlier, filtered alike.
pub fn samples(records: &[RecordData], opt: &FitOptions, delay: usize) -> Samples {
    let mut out = Samples::default();
    let mut block_base = 0;
    for (ri, r) in records.iter().enumerate() {
        let dt = r.dt;
        let every = ((0.25 / (opt.cutoff_hz * dt)).round() as usize).max(1);
        let trim = ((1.0 / (opt.cutoff_hz * dt)).ceil() as usize).max(delay + 2);
        let block_len = (opt.block_s / dt).round().max(1.0) as usize;
        let mut max_block = 0;
        let mut offset = 0usize;
        for s in &r.segments {
            let n = s.t.len();
            if n < 2 * trim + 3 {
                offset += n;
                continue;
            }
            let qf: Vec<Vec<f64>> = (0..6)
                .map(|i| {
                    filtfilt(
                        &s.q.iter().map(|q| q[i]).collect::<Vec<_>>(),
                        opt.cutoff_hz,
                        dt,
                    )
                })
                .collect();
            let raw: Vec<Vec<f64>> = (0..3)
                .map(|i| {
                    (0..n)
                        .map(|k| {
                            let a = k.saturating_sub(delay + 1);
                            let b = k.saturating_sub(delay);
                            0.5 * (s.cmd[a][i] + s.cmd[b][i])
                        })
                        .collect()
                })
                .collect();
            let tf: Vec<Vec<f64>> = raw.iter().map(|r| filtfilt(r, opt.cutoff_hz, dt)).collect();
            // Rows of a joint near a rate below min_rate (a reversal or a
            // stick) are left out: the filter smears them over ±guard.
            let guard = (1.0 / (opt.cutoff_hz * dt)).ceil() as usize;
            let slow: Vec<[bool; 3]> = (0..n)
                .map(|k| {
                    let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                    core::array::from_fn(|j| {
                        ((qf[3 + j][b] - qf[3 + j][a]) / ((b - a).max(1) as f64 * dt)).abs()
                            < opt.min_rate
                    })
                })
                .collect();
            let mut last_slow = [None::<usize>; 3];
            let mut near = vec![[false; 3]; n];
            for k in 0..n {
                for j in 0..3 {
                    if slow[k][j] {
                        last_slow[j] = Some(k);
                    }
                    if last_slow[j].is_some_and(|l| k - l <= guard) {
                        near[k][j] = true;
                    }
                }
            }
            let mut next_slow = [None::<usize>; 3];
            for k in (0..n).rev() {
                for j in 0..3 {
                    if slow[k][j] {
                        next_slow[j] = Some(k);
                    }
                    if next_slow[j].is_some_and(|l| l - k <= guard) {
                        near[k][j] = true;
                    }
                }
            }
            let mut k = trim;
            while k + trim < n {
                if s.t[k] < opt.from_s {
                    k += every;
                    continue;
                }
                let q: [f64; 6] = core::array::from_fn(|i| qf[i][k]);
                let qd: [f64; 6] =
                    core::array::from_fn(|i| (qf[i][k + 1] - qf[i][k - 1]) / (2.0 * dt));
                let qdd: [f64; 6] = core::array::from_fn(|i| {
                    (qf[i][k + 1] - 2.0 * qf[i][k] + qf[i][k - 1]) / (dt * dt)
                });
                out.t.push(s.t[k]);
                out.rec.push(ri);
                let b = block_base + (offset + k) / block_len;
                max_block = max_block.max(b);
                out.block.push(b);
                out.q.push(q);
                out.qd.push(qd);
                out.qdd.push(qdd);
                out.tau.push(core::array::from_fn(|i| tf[i][k]));
                out.ok.push(core::array::from_fn(|j| !near[k][j]));
                k += every;
            }
            offset += n;
        }
        block_base = max_block + 1;
    }
    out
}

/// A stacked design: one row per (sample, joint) used.
#[derive(Debug, Clone)]
pub struct Design {
    /// Regressor rows.
    pub y: DMatrix<f64>,
    /// Measured torque of each row.
    pub tau: DVector<f64>,
    /// Joint of each row.
    pub joint: Vec<usize>,
    /// Sample of each row.
    pub sample: Vec<usize>,
    /// Column names.
    pub names: Vec<String>,
}

/// One regressor row for joint `j` of a sample.
pub fn row(
    param: Param,
    g: &Geometry,
    q: &[f64; 6],
    qd: &[f64; 6],
    qdd: &[f64; 6],
    j: usize,
    out: &mut [f64],
) {
    out.iter_mut().for_each(|v| *v = 0.0);
    let ni = param.n_inertial();
    match param {
        Param::Rod => {
            let y = regressor_rod(g, q, qd, qdd);
            for c in 0..N_ROD {
                out[c] = y[(j, c)];
            }
        }
        Param::Base => {
            let y = regressor_base(g, q, qd, qdd);
            for c in 0..N_BASE {
                out[c] = y[(j, c)];
            }
        }
    }
    let f = friction_row(qd[3 + j]);
    out[ni + N_FRIC * j..ni + N_FRIC * (j + 1)].copy_from_slice(&f);
}

/// The design of a set of samples.
pub fn design(param: Param, g: &Geometry, s: &Samples) -> Design {
    let np = param.n();
    let mut data = Vec::new();
    let mut tau = Vec::new();
    let mut joint = Vec::new();
    let mut sample = Vec::new();
    let mut r = vec![0.0; np];
    for k in 0..s.t.len() {
        for j in 0..3 {
            if !s.ok[k][j] {
                continue;
            }
            row(param, g, &s.q[k], &s.qd[k], &s.qdd[k], j, &mut r);
            data.extend_from_slice(&r);
            tau.push(s.tau[k][j]);
            joint.push(j);
            sample.push(k);
        }
    }
    let n = tau.len();
    Design {
        y: DMatrix::from_row_slice(n, np, &data),
        tau: DVector::from_vec(tau),
        joint,
        sample,
        names: param.names(),
    }
}

/// Appends nuisance columns for a periodic disturbance at `omega` [rad/s]:
/// `sin(ω t)`, `cos(ω t)` on each joint's rows, per record (its phase is
/// the record's own).
pub fn add_periodic(d: &mut Design, s: &Samples, omega: f64) {
    let nrec = s.rec.iter().max().map_or(1, |m| m + 1);
    let n = d.tau.len();
    let old = d.y.ncols();
    let extra = 6 * nrec;
    let mut y = d.y.clone().resize_horizontally(old + extra, 0.0);
    for i in 0..n {
        let k = d.sample[i];
        let (sn, cs) = (omega * s.t[k]).sin_cos();
        let c = old + 6 * s.rec[k] + 2 * d.joint[i];
        y[(i, c)] = sn;
        y[(i, c + 1)] = cs;
    }
    d.y = y;
    for r in 0..nrec {
        for j in JOINTS {
            d.names
                .push(format!("disturbance.{j}.sin (record {})", r + 1));
            d.names
                .push(format!("disturbance.{j}.cos (record {})", r + 1));
        }
    }
}

/// The strongest sinusoid in the residuals `r` of a design (the same
/// frequency on every joint, its own amplitude and phase per joint and
/// record), searched over `[0.05, 50]` rad/s: `(ω, share of the residual
/// variance it explains)`.
pub fn periodic_line(d: &Design, s: &Samples, r: &DVector<f64>) -> (f64, f64) {
    let n = r.len();
    let total: f64 = r.norm_squared();
    if n == 0 || total <= 0.0 {
        return (0.0, 0.0);
    }
    let nrec = s.rec.iter().max().map_or(1, |m| m + 1);
    let span = s.t.iter().fold(0.0f64, |m, &t| m.max(t))
        - s.t.iter().fold(f64::INFINITY, |m, &t| m.min(t));
    let explained = |w: f64| -> f64 {
        // Per (record, joint): least squares on sin, cos.
        let groups = 3 * nrec;
        let mut a = vec![[0.0f64; 5]; groups]; // ss, sc, cc, sr, cr
        for i in 0..n {
            let k = d.sample[i];
            let g = 3 * s.rec[k] + d.joint[i];
            let (sn, cs) = (w * s.t[k]).sin_cos();
            let x = &mut a[g];
            x[0] += sn * sn;
            x[1] += sn * cs;
            x[2] += cs * cs;
            x[3] += sn * r[i];
            x[4] += cs * r[i];
        }
        a.iter()
            .map(|x| {
                let det = x[0] * x[2] - x[1] * x[1];
                if det.abs() < 1e-12 {
                    return 0.0;
                }
                let p = (x[2] * x[3] - x[1] * x[4]) / det;
                let q = (x[0] * x[4] - x[1] * x[3]) / det;
                p * x[3] + q * x[4]
            })
            .sum()
    };
    // A grid four times finer than the record's resolution, then refined.
    let step = (std::f64::consts::PI / (2.0 * span.max(1.0))).min(0.05);
    let (mut best_w, mut best) = (0.0, 0.0);
    let mut w = 0.05;
    while w <= 50.0 {
        let e = explained(w);
        if e > best {
            best = e;
            best_w = w;
        }
        w += step;
    }
    let (mut lo, mut hi) = (best_w - step, best_w + step);
    for _ in 0..40 {
        let m1 = lo + (hi - lo) / 3.0;
        let m2 = hi - (hi - lo) / 3.0;
        if explained(m1) < explained(m2) {
            lo = m1;
        } else {
            hi = m2;
        }
    }
    let w = 0.5 * (lo + hi);
    (w, explained(w) / total)
}

/// Condition number of `a` with its columns scaled to unit norm, and the
/// right singular vectors of the weak directions (`σ_max/σ > limit`).
pub fn condition(a: &DMatrix<f64>, limit: f64) -> (f64, Vec<DVector<f64>>) {
    let mut a = a.clone();
    for mut c in a.column_iter_mut() {
        let n = c.norm();
        if n > 0.0 {
            c /= n;
        }
    }
    let svd = a.svd(false, true);
    let sv = &svd.singular_values;
    let smax = sv.max();
    let smin = sv.min();
    let cond = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    let vt = svd.v_t.expect("v_t requested");
    let weak = (0..sv.len())
        .filter(|&i| sv[i] <= 0.0 || smax / sv[i] > limit)
        .map(|i| vt.row(i).transpose())
        .collect();
    (cond, weak)
}

/// Names of the parameters that dominate the weak directions.
pub fn weak_names(names: &[String], weak: &[DVector<f64>]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for v in weak {
        let vmax = v.amax();
        for (i, x) in v.iter().enumerate() {
            if x.abs() >= 0.25 * vmax && !out.contains(&names[i]) {
                out.push(names[i].clone());
            }
        }
    }
    out
}

/// The result of a fit.
#[derive(Debug, Clone)]
pub struct Fit {
    /// Parameterisation.
    pub param: Param,
    /// Estimate.
    pub theta: DVector<f64>,
    /// Standard error (the larger of the classical and the block-robust one).
    pub se: DVector<f64>,
    /// Classical standard error.
    pub se_classical: DVector<f64>,
    /// Block (autocorrelation-robust) standard error.
    pub se_block: DVector<f64>,
    /// Residual torque RMS per joint [N·m].
    pub rms: [f64; 3],
    /// RMS of the measured torque per joint [N·m].
    pub tau_rms: [f64; 3],
    /// Rows per joint.
    pub rows: [usize; 3],
    /// Condition number (unit-norm columns, weighted rows).
    pub cond: f64,
    /// Weak parameters (empty when well excited).
    pub weak: Vec<String>,
    /// Predicted torque of every row.
    pub predicted: DVector<f64>,
}

/// Weighted (per-joint noise level) least squares, optionally Huber IRLS,
/// with standard errors.
pub fn fit(param: Param, d: &Design, s: &Samples, huber: bool) -> Result<Fit, String> {
    let n = d.tau.len();
    let np = d.y.ncols();
    let mut rows = [0usize; 3];
    for &j in &d.joint {
        rows[j] += 1;
    }
    for j in 0..3 {
        if rows[j] < 2 * N_FRIC + 10 {
            return Err(format!(
                "poorly excited: too little motion of {}: {} usable samples with |rate| ≥ the threshold (need ≥ {}); its friction parameters cannot be identified",
                JOINTS[j],
                rows[j],
                2 * N_FRIC + 10
            ));
        }
    }
    if n < 10 * np {
        return Err(format!(
            "too short: {n} usable rows for {np} parameters (need ≥ {})",
            10 * np
        ));
    }
    let solve = |w: &DVector<f64>| -> Option<DVector<f64>> {
        let mut a = d.y.clone();
        let mut b = d.tau.clone();
        for i in 0..n {
            a.row_mut(i).scale_mut(w[i]);
            b[i] *= w[i];
        }
        a.svd(true, true).solve(&b, 1e-12).ok()
    };
    let resid = |th: &DVector<f64>| &d.tau - &d.y * th;
    let per_joint_rms = |r: &DVector<f64>| -> [f64; 3] {
        let mut s2 = [0.0; 3];
        for i in 0..n {
            s2[d.joint[i]] += r[i] * r[i];
        }
        core::array::from_fn(|j| (s2[j] / rows[j].max(1) as f64).sqrt())
    };
    // Pass 1: ordinary least squares; pass 2: each joint weighted by its noise.
    let mut w = DVector::from_element(n, 1.0);
    let mut th = solve(&w).ok_or("least squares failed")?;
    for _ in 0..2 {
        let rms = per_joint_rms(&resid(&th));
        for i in 0..n {
            w[i] = 1.0 / rms[d.joint[i]].max(1e-9);
        }
        th = solve(&w).ok_or("least squares failed")?;
    }
    let base_w = w.clone();
    if huber {
        const K: f64 = 1.345;
        for _ in 0..20 {
            let r = resid(&th);
            let mut scale = [0.0; 3];
            for j in 0..3 {
                let mut a: Vec<f64> = (0..n)
                    .filter(|&i| d.joint[i] == j)
                    .map(|i| r[i].abs())
                    .collect();
                a.sort_by(|x, y| x.total_cmp(y));
                scale[j] = (1.4826 * a[a.len() / 2]).max(1e-9);
            }
            for i in 0..n {
                let u = r[i].abs() / scale[d.joint[i]];
                let hw = if u <= K { 1.0 } else { K / u };
                w[i] = hw.sqrt() / scale[d.joint[i]];
            }
            let next = solve(&w).ok_or("least squares failed")?;
            let step = (&next - &th).norm() / th.norm().max(1e-12);
            th = next;
            if step < 1e-10 {
                break;
            }
        }
    }
    let r = resid(&th);
    // Standard errors from the weighted system A = W Y, e = W r.
    let mut a = d.y.clone();
    let mut e = r.clone();
    for i in 0..n {
        a.row_mut(i).scale_mut(w[i]);
        e[i] *= w[i];
    }
    let (cond, weak_v) = condition(&a, COND_LIMIT);
    let weak = if cond > COND_LIMIT {
        weak_names(&d.names, &weak_v)
    } else {
        Vec::new()
    };
    let ata = a.transpose() * &a;
    let inv = ata.clone().try_inverse().unwrap_or_else(|| {
        ata.clone()
            .pseudo_inverse(1e-14)
            .unwrap_or_else(|_| DMatrix::zeros(np, np))
    });
    let dof = (n as f64 - np as f64).max(1.0);
    let s2 = e.norm_squared() / dof;
    let se_c = DVector::from_fn(np, |i, _| (s2 * inv[(i, i)]).max(0.0).sqrt());
    // Block sandwich: scores summed over blocks of `block_s` seconds.
    let nb = s.block.iter().max().map_or(1, |m| m + 1);
    let mut g = DMatrix::<f64>::zeros(nb, np);
    for i in 0..n {
        let b = s.block[d.sample[i]];
        for c in 0..np {
            g[(b, c)] += a[(i, c)] * e[i];
        }
    }
    let used: Vec<usize> = (0..nb).filter(|&b| g.row(b).norm() > 0.0).collect();
    let gb = used.len();
    let se_b = if gb >= 2 {
        let mut meat = DMatrix::<f64>::zeros(np, np);
        for &b in &used {
            let gr = g.row(b).transpose();
            meat += &gr * gr.transpose();
        }
        let cov = &inv * meat * &inv * (gb as f64 / (gb as f64 - 1.0));
        DVector::from_fn(np, |i, _| cov[(i, i)].max(0.0).sqrt())
    } else {
        DVector::zeros(np)
    };
    let se = DVector::from_fn(np, |i, _| se_c[i].max(se_b[i]));
    let _ = base_w;
    let mut tau_rms = [0.0; 3];
    for i in 0..n {
        tau_rms[d.joint[i]] += d.tau[i] * d.tau[i];
    }
    for j in 0..3 {
        tau_rms[j] = (tau_rms[j] / rows[j] as f64).sqrt();
    }
    let predicted = &d.y * &th;
    Ok(Fit {
        param,
        theta: th,
        se,
        se_classical: se_c,
        se_block: se_b,
        rms: per_joint_rms(&r),
        tau_rms,
        rows,
        cond,
        weak,
        predicted,
    })
}

/// The friction estimate of a rod or base fit, per joint `[Fc, Fs, Fv]`.
pub fn friction_of(f: &Fit) -> [[f64; 3]; 3] {
    let ni = f.param.n_inertial();
    core::array::from_fn(|j| core::array::from_fn(|k| f.theta[ni + 3 * j + k]))
}

/// The friction in `[plant.friction]` form (`scale = 1`), when it fits it:
/// `Fs > 0`, `Fc ≥ 0`, `Fv ≥ 0`; else why not.
pub fn arm_friction(fr: &[[f64; 3]; 3]) -> Result<ArmFriction, String> {
    for j in 0..3 {
        let [fc, fs, fv] = fr[j];
        if fs <= 0.0 || fc < 0.0 || fv < 0.0 {
            return Err(format!(
                "{}: Fc = {fc:.4}, Fs = {fs:.4}, Fv = {fv:.4} (the plant's form needs Fs > 0, Fc ≥ 0, Fv ≥ 0)",
                JOINTS[j]
            ));
        }
    }
    Ok(ArmFriction {
        scale: 1.0,
        gain: core::array::from_fn(|j| fr[j][1]),
        offset: core::array::from_fn(|j| fr[j][0] / fr[j][1]),
        viscous: core::array::from_fn(|j| fr[j][2]),
    })
}

/// The true friction parameters `[Fc, Fs, Fv]` of a `[plant.friction]`.
pub fn friction_truth(f: &ArmFriction) -> [[f64; 3]; 3] {
    core::array::from_fn(|j| {
        [
            f.scale * f.gain[j] * f.offset[j],
            f.scale * f.gain[j],
            f.viscous[j],
        ]
    })
}

/// The identified parameters as a [`RobotParams`] (platform and geometry
/// from `prior`), validated as `omm model --params` validates a file.
pub fn params_of(prior: &RobotParams, rod: &[f64]) -> Result<RobotParams, String> {
    let mut p = *prior;
    p.link1.mass = rod[0];
    p.link2.mass = rod[1];
    p.link3.mass = rod[2];
    p.link1.inertia = rod[3];
    p.link2.inertia = rod[4];
    p.link3.inertia = rod[5];
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filtfilt_has_no_phase_lag_and_removes_high_frequencies() {
        let dt = 0.001;
        let n = 20_000;
        let x: Vec<f64> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                (2.0 * t).sin() + 0.1 * (2.0 * std::f64::consts::PI * 200.0 * t).sin()
            })
            .collect();
        let y = filtfilt(&x, 10.0, dt);
        for k in 2000..n - 2000 {
            let t = k as f64 * dt;
            assert!((y[k] - (2.0 * t).sin()).abs() < 1e-3, "{k}: {}", y[k]);
        }
    }
}

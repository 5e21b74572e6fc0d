//! The trajectory log format shared by `omm sim`, `omm-controller` and
//! `omm run` (`trajectory.csv`): one row per logged period.
//!
//! Columns: `t`, the six actual coordinates `x,y,thb,th1,th2,th3`, the six
//! desired ones (`x_d`, …), the six errors `e_x, …, e_th3` (`q_d − q`), the
//! commanded wheel rates `u_phi1,u_eta1,…,u_eta3` [rad/s], the arm torques
//! `tau1..tau3` [N·m] and `w_norm` (`‖Ŵ‖_F`, 0 for CTC). SI units, angles in rad.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Axis names in `q` order.
pub const AXES: [&str; 6] = ["x", "y", "thb", "th1", "th2", "th3"];

/// One logged sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Row {
    /// Time [s] (the state's `sim_time_ns`).
    pub t: f64,
    /// Actual `q`.
    pub q: [f64; 6],
    /// Desired `q_d`.
    pub q_des: [f64; 6],
    /// `q_d − q`.
    pub error: [f64; 6],
    /// Commanded wheel rates.
    pub wheel_rate: [f64; 6],
    /// Commanded arm torques.
    pub arm_torque: [f64; 3],
    /// `‖Ŵ‖_F` (0 for CTC).
    pub w_norm: f64,
}

/// The header line (without newline).
pub fn header() -> String {
    let mut h = String::from("t");
    for a in AXES {
        write!(h, ",{a}").unwrap();
    }
    for a in AXES {
        write!(h, ",{a}_d").unwrap();
    }
    for a in AXES {
        write!(h, ",e_{a}").unwrap();
    }
    for i in 1..=3 {
        write!(h, ",u_phi{i},u_eta{i}").unwrap();
    }
    h.push_str(",tau1,tau2,tau3,w_norm");
    h
}

/// A `trajectory.csv` written row by row (flushed when dropped).
/// Not real-time safe (formats and allocates).
#[derive(Debug)]
pub struct CsvWriter {
    w: std::io::BufWriter<std::fs::File>,
    path: std::path::PathBuf,
    line: String,
}

impl CsvWriter {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path) -> Result<Self, String> {
        let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(w, "{}", header()).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self {
            w,
            path: path.to_path_buf(),
            line: String::with_capacity(512),
        })
    }

    /// Appends one row.
    pub fn push(&mut self, r: &Row) -> Result<(), String> {
        self.line.clear();
        write!(self.line, "{:.6}", r.t).unwrap();
        for v in
            r.q.iter()
                .chain(&r.q_des)
                .chain(&r.error)
                .chain(&r.wheel_rate)
                .chain(&r.arm_torque)
        {
            write!(self.line, ",{v:.9e}").unwrap();
        }
        write!(self.line, ",{:.9e}", r.w_norm).unwrap();
        writeln!(self.w, "{}", self.line).map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// Writes out what is buffered.
    pub fn flush(&mut self) -> Result<(), String> {
        self.w
            .flush()
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

/// Writes `rows` with the header. Not real-time safe (formats and allocates).
pub fn write_csv(path: &Path, rows: &[Row]) -> Result<(), String> {
    let mut w = CsvWriter::create(path)?;
    for r in rows {
        w.push(r)?;
    }
    w.flush()
}

/// Reads a file written by [`write_csv`] (checks the header).
pub fn read_csv(path: &Path) -> Result<Vec<Row>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(header().as_str()) {
        return Err(format!(
            "{}: not an omm trajectory.csv (header differs)",
            path.display()
        ));
    }
    let mut rows = Vec::new();
    for (n, line) in lines.enumerate() {
        let v: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
        let v = v.map_err(|e| format!("{}:{}: {e}", path.display(), n + 2))?;
        if v.len() != 29 {
            return Err(format!(
                "{}:{}: expected 29 columns, got {}",
                path.display(),
                n + 2,
                v.len()
            ));
        }
        let a = |o: usize| -> [f64; 6] { core::array::from_fn(|i| v[o + i]) };
        rows.push(Row {
            t: v[0],
            q: a(1),
            q_des: a(7),
            error: a(13),
            wheel_rate: a(19),
            arm_torque: [v[25], v[26], v[27]],
            w_norm: v[28],
        });
    }
    Ok(rows)
}

/// Tracking statistics over `t ≥ settle_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tracking {
    /// RMS of each error component.
    pub rms_after_settle: [f64; 6],
    /// Max |error| of each component.
    pub max_after_settle: [f64; 6],
    /// Window start [s].
    pub settle_s: f64,
    /// Samples in the window.
    pub samples: u64,
}

/// Accumulates [`Tracking`] statistics. Real-time safe (no allocation).
#[derive(Debug, Clone, Copy, Default)]
pub struct TrackingAcc {
    sum_sq: [f64; 6],
    max: [f64; 6],
    n: u64,
    settle_s: f64,
}

impl TrackingAcc {
    /// Statistics over `t ≥ settle_s`.
    pub fn new(settle_s: f64) -> Self {
        Self {
            settle_s,
            ..Self::default()
        }
    }

    /// Adds a sample at time `t`.
    pub fn add(&mut self, t: f64, error: &[f64; 6]) {
        if t + 1e-12 < self.settle_s {
            return;
        }
        self.n += 1;
        for i in 0..6 {
            self.sum_sq[i] += error[i] * error[i];
            self.max[i] = self.max[i].max(error[i].abs());
        }
    }

    /// The statistics (zeros when no sample fell in the window).
    pub fn finish(&self) -> Tracking {
        let n = self.n.max(1) as f64;
        Tracking {
            rms_after_settle: core::array::from_fn(|i| (self.sum_sq[i] / n).sqrt()),
            max_after_settle: self.max,
            settle_s: self.settle_s,
            samples: self.n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_and_stats_are_rms() {
        let rows: Vec<Row> = (0..5)
            .map(|k| Row {
                t: k as f64,
                error: [k as f64; 6],
                w_norm: 0.5,
                ..Row::default()
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("omm-trajlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.csv");
        write_csv(&p, &rows).unwrap();
        let back = read_csv(&p).unwrap();
        assert_eq!(back.len(), 5);
        assert_eq!(back[3].error[2], 3.0);
        assert_eq!(back[4].w_norm, 0.5);
        let mut acc = TrackingAcc::new(2.0);
        for r in &rows {
            acc.add(r.t, &r.error);
        }
        let t = acc.finish();
        assert_eq!(t.samples, 3);
        assert!((t.rms_after_settle[0] - ((4.0 + 9.0 + 16.0) / 3.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(t.max_after_settle[5], 4.0);
        assert_eq!(header().split(',').count(), 29);
    }
}

//! The controller's flight recorder (`docs/recording.md`): the loop's end
//! ([`CycleRecorder`], two ring files the loop copies one
//! [`ControllerCycle`] per cycle and one [`TrajectoryEvent`] per trajectory
//! message into) and the process's end ([`start_writer`]: the writer thread
//! that appends them to `record.mcap` and derives `trajectory.csv` from them).

use omm_shared::abi::Trajectory;
use omm_shared::record::file::{Recorder, RecorderTiming, RingSource, RunInfo};
use omm_shared::record::ring::{RingError, RingWriter};
use omm_shared::record::toolkit::{self, check_program};
use omm_shared::record::{decode, ControllerCycle, PlainRecord, TrajectoryEvent, CYCLE_FRESH};
use omm_shared::trajlog::{CsvWriter, Row};
use std::path::{Path, PathBuf};

/// The `program` metadata of a controller record.
pub const PROGRAM: &str = "omm-controller";

/// File names inside `<out>/controller/`.
pub mod files {
    /// The MCAP record.
    pub const MCAP: &str = omm_shared::record::toolkit::MCAP;
    /// The cycle ring.
    pub const CYCLE_RING: &str = "record.ring";
    /// The trajectory-message ring.
    pub const TRAJECTORY_RING: &str = "trajectory.ring";
}

/// The loop's end of the recorder.
#[derive(Debug)]
pub struct CycleRecorder {
    cycles: RingWriter<ControllerCycle>,
    trajectories: RingWriter<TrajectoryEvent>,
    event: Box<TrajectoryEvent>,
}

impl CycleRecorder {
    /// Creates the two rings in `dir` (`record.ring` with `cycles` slots,
    /// `trajectory.ring` with `trajectories` slots), written and locked.
    /// Not real-time safe.
    pub fn create(dir: &Path, cycles: u64, trajectories: u64) -> Result<Self, RingError> {
        Ok(Self {
            cycles: RingWriter::create(&dir.join(files::CYCLE_RING), cycles)?,
            trajectories: RingWriter::create(&dir.join(files::TRAJECTORY_RING), trajectories)?,
            event: Box::new(TrajectoryEvent::zeroed()),
        })
    }

    /// True when both rings are locked in memory.
    pub fn locked(&self) -> bool {
        self.cycles.locked() && self.trajectories.locked()
    }

    /// Bytes of the two ring files.
    pub fn ring_bytes(&self) -> u64 {
        self.cycles.file_bytes() + self.trajectories.file_bytes()
    }

    /// The seq the current cycle's record will get.
    #[inline]
    pub fn cycle_seq(&self) -> u64 {
        self.cycles.next_seq()
    }

    /// Records one cycle. Real-time safe: a copy, no syscall, no allocation.
    #[inline]
    pub fn cycle(&mut self, rec: &ControllerCycle) {
        self.cycles.push(rec);
    }

    /// Records a trajectory message taken in the current cycle, with its
    /// outcome (0 accepted, else `TRAJ_REFUSED_*`). Real-time safe.
    #[inline]
    pub fn trajectory(&mut self, msg: &Trajectory, outcome: u32) {
        let cycle = self.cycles.next_seq();
        let e = &mut *self.event;
        e.cycle = cycle;
        e.outcome = outcome;
        e.pad = 0;
        e.msg = *msg;
        self.trajectories.push(e);
    }

    /// The readers of both rings, for the writer thread. Not real-time safe.
    pub fn sources(&self) -> Vec<Box<dyn RingSource>> {
        vec![
            Box::new(self.cycles.reader()),
            Box::new(self.trajectories.reader()),
        ]
    }
}

/// The `trajectory.csv` row of a recorded cycle: cycles with a new state
/// only. Same values as the log of earlier versions: actual and desired
/// `q`, the error, the command and `‖Ŵ‖`.
pub fn csv_row(c: &ControllerCycle) -> Option<Row> {
    if c.flags & CYCLE_FRESH == 0 {
        return None;
    }
    Some(Row {
        t: c.sim_time_ns as f64 * 1e-9,
        q: c.q,
        q_des: c.q_des,
        error: c.error,
        wheel_rate: c.command.wheel_rate,
        arm_torque: c.command.arm_torque,
        w_norm: c.w_norm,
    })
}

/// Picks every `every`-th new-state cycle (the 1st, the `every+1`-th, …)
/// for `trajectory.csv`.
#[derive(Debug, Clone, Copy)]
pub struct Decimator {
    every: u64,
    fresh: u64,
}

impl Decimator {
    /// Every `every` (≥ 1) new states.
    pub fn new(every: u32) -> Self {
        Self {
            every: u64::from(every.max(1)),
            fresh: 0,
        }
    }

    /// The row to log for this cycle, if any.
    pub fn take(&mut self, c: &ControllerCycle) -> Option<Row> {
        let r = csv_row(c)?;
        self.fresh += 1;
        ((self.fresh - 1) % self.every == 0).then_some(r)
    }
}

/// Starts the writer thread: `record.mcap` in `dir` with `info`, and
/// `trajectory.csv` (every `log_every`-th new state) streamed from the same
/// records. Not real-time safe.
pub fn start_writer(
    rec: &CycleRecorder,
    dir: &Path,
    info: &RunInfo,
    log_every: u32,
) -> Result<(Recorder, PathBuf), String> {
    let csv_path = dir.join("trajectory.csv");
    let mut csv = CsvWriter::create(&csv_path)?;
    let mut dec = Decimator::new(log_every);
    let on_record = Box::new(move |ch: usize, bytes: &[u8]| {
        if ch != 0 {
            return;
        }
        if let Some(row) = ControllerCycle::from_bytes(bytes).and_then(|c| dec.take(&c)) {
            // A failed write shows up as a short CSV; the MCAP is the record.
            let _ = csv.push(&row);
        }
    });
    let mcap = dir.join(files::MCAP);
    let r = Recorder::start(
        &mcap,
        rec.sources(),
        info,
        RecorderTiming::default(),
        on_record,
    )?;
    Ok((r, mcap))
}

/// Counts and statistics derived from a controller record, the way the
/// process counts them (for the `summary.json` of a run that could not
/// write its own, and to check the two agree).
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordSummary {
    /// Loop cycles (the final Hold not included).
    pub cycles: u64,
    /// Cycles that sent Hold.
    pub hold_cycles: u64,
    /// Cycles that sent Run.
    pub run_cycles: u64,
    /// Run cycles computed from a new state.
    pub law_updates: u64,
    /// Run cycles that repeated the last command.
    pub repeated_commands: u64,
    /// Non-finite law outputs.
    pub law_faults: u64,
    /// Commands sent (the final Hold included).
    pub commands_sent: u64,
    /// New states received.
    pub states_received: u64,
    /// Missed periods (realtime).
    pub overruns: u64,
    /// The run ended with its final Hold (false: it was killed).
    pub clean_end: bool,
    /// Tracking statistics over law cycles with `t ≥ settle_s`.
    pub tracking: crate::runtime::TrackingSummary,
    /// Latency percentiles [ns].
    pub latency_ns: crate::runtime::LatencySummary,
    /// Trajectory time of the first and last new state [s].
    pub sim_time_s: [f64; 2],
    /// Trajectory messages accepted / refused.
    pub trajectories_accepted: u64,
    /// Trajectory messages refused.
    pub trajectories_refused: u64,
    /// Unix-epoch ns of the first and last record.
    pub log_time_ns: [u64; 2],
}

/// Reads a controller record and derives its [`RecordSummary`]; with `csv`,
/// also writes `trajectory.csv` (every `log_every`-th new state, from the
/// record's metadata unless `every` is given). Not real-time safe.
pub fn summarize(
    path: &Path,
    csv: Option<&Path>,
    every: Option<u32>,
) -> Result<(RecordSummary, omm_shared::record::file::ReadInfo), String> {
    use crate::runtime::{Histograms, LatencySummary};
    use omm_shared::abi::MODE_HOLD;
    use omm_shared::record::{
        CYCLE_HAS_STATE, CYCLE_LAW_FAULT, CYCLE_LAW_RAN, CYCLE_REPEATED, CYCLE_SHUTDOWN,
    };
    use omm_shared::trajlog::TrackingAcc;
    // The settle time and decimation come from the metadata, which precedes
    // every message: read it first with a cheap probe of the file's start.
    let meta_every = std::cell::Cell::new(None::<u32>);
    let settle = std::cell::Cell::new(None::<f64>);
    let realtime = std::cell::Cell::new(false);
    let mut h = Histograms::new();
    let mut acc: Option<TrackingAcc> = None;
    let mut s = RecordSummary {
        cycles: 0,
        hold_cycles: 0,
        run_cycles: 0,
        law_updates: 0,
        repeated_commands: 0,
        law_faults: 0,
        commands_sent: 0,
        states_received: 0,
        overruns: 0,
        clean_end: false,
        tracking: TrackingAcc::new(0.0).finish().into(),
        latency_ns: LatencySummary {
            wake: h.wake.percentiles(),
            period: h.period.percentiles(),
            compute: h.compute.percentiles(),
            state_age: h.state_age.percentiles(),
        },
        sim_time_s: [0.0; 2],
        trajectories_accepted: 0,
        trajectories_refused: 0,
        log_time_ns: [0; 2],
    };
    let mut first_sim = None;
    let mut prev_wake: Option<u64> = None;
    let mut writer: Option<(CsvWriter, Decimator)> = None;
    let mut csv_err = None;
    let mut started = false;
    let info = omm_shared::record::file::read_record_with(
        path,
        |run| {
            let m = &run.metadata;
            meta_every.set(m.get("log_every").and_then(|v| v.parse::<u32>().ok()));
            settle.set(m.get("settle_s").and_then(|v| v.parse::<f64>().ok()));
            realtime.set(m.get("mode").map(String::as_str) == Some("realtime"));
        },
        |m| {
            if let Some(e) = decode::<TrajectoryEvent>(&m)? {
                if e.outcome == 0 {
                    s.trajectories_accepted += 1;
                } else {
                    s.trajectories_refused += 1;
                }
                return Ok(());
            }
            let Some(c) = decode::<ControllerCycle>(&m)? else {
                return Ok(());
            };
            if !started {
                started = true;
                s.log_time_ns[0] = m.log_time;
                if let Some(p) = csv {
                    match CsvWriter::create(p) {
                        Ok(w) => {
                            writer =
                                Some((w, Decimator::new(every.or(meta_every.get()).unwrap_or(1))))
                        }
                        Err(e) => csv_err = Some(e),
                    }
                }
            }
            s.log_time_ns[1] = m.log_time;
            s.commands_sent += 1;
            if c.flags & CYCLE_SHUTDOWN != 0 {
                s.clean_end = true;
                return Ok(());
            }
            s.cycles += 1;
            if c.command.mode == MODE_HOLD || c.hold_reason != 0 {
                s.hold_cycles += 1;
            } else {
                s.run_cycles += 1;
            }
            if c.flags & CYCLE_LAW_RAN != 0 {
                s.law_updates += 1;
                let t = c.sim_time_ns as f64 * 1e-9;
                acc.get_or_insert_with(|| TrackingAcc::new(settle.get().unwrap_or(0.0)))
                    .add(t, &c.error);
            }
            if c.flags & CYCLE_REPEATED != 0 {
                s.repeated_commands += 1;
            }
            if c.flags & CYCLE_LAW_FAULT != 0 {
                s.law_faults += 1;
            }
            s.overruns = c.overruns;
            h.compute.record(c.compute_ns);
            if c.flags & CYCLE_HAS_STATE != 0 {
                h.state_age.record(c.state_age_ns);
            }
            if realtime.get() {
                h.wake.record(c.wake_latency_ns);
                if let Some(p) = prev_wake {
                    h.period.record(c.wake_ns.saturating_sub(p));
                }
                prev_wake = Some(c.wake_ns);
            } else if c.flags & omm_shared::record::CYCLE_RECEIVED != 0 {
                if let Some(p) = prev_wake {
                    h.period.record(c.t_read_ns.saturating_sub(p));
                }
                prev_wake = Some(c.t_read_ns);
            }
            if c.flags & CYCLE_FRESH != 0 {
                s.states_received += 1;
                let t = c.sim_time_ns as f64 * 1e-9;
                first_sim.get_or_insert(t);
                s.sim_time_s = [first_sim.unwrap_or(t), t];
            }
            if let Some((w, d)) = writer.as_mut() {
                if let Some(row) = d.take(&c) {
                    if let Err(e) = w.push(&row) {
                        csv_err.get_or_insert(e);
                    }
                }
            }
            Ok(())
        },
    )?;
    if let Some((mut w, _)) = writer {
        if let Err(e) = w.flush() {
            csv_err.get_or_insert(e);
        }
    }
    if let Some(e) = csv_err {
        return Err(e);
    }
    check_program(path, &info, &[PROGRAM], "controller")?;
    s.tracking = acc
        .unwrap_or_else(|| TrackingAcc::new(settle.get().unwrap_or(0.0)))
        .finish()
        .into();
    s.latency_ns = LatencySummary {
        wake: h.wake.percentiles(),
        period: h.period.percentiles(),
        compute: h.compute.percentiles(),
        state_age: h.state_age.percentiles(),
    };
    Ok((s, info))
}

/// What `omm record recover` did in one `controller/` folder.
pub type RecoveredDir = omm_shared::record::toolkit::RecoveredDir<RecordSummary>;

/// The controller's part in [`toolkit::recover_dir`]: its two rings, its
/// [`summarize`] (which rewrites `trajectory.csv`), and the keys a
/// recovered `summary.json` takes from the record's metadata.
struct ControllerRecord;

impl toolkit::RecoverProgram for ControllerRecord {
    type Summary = RecordSummary;
    const WHAT: &'static str = "controller";

    fn rings(&self, dir: &Path) -> Result<Vec<Box<dyn RingSource>>, String> {
        use omm_shared::record::ring::RingReader;
        Ok(vec![
            Box::new(
                RingReader::<ControllerCycle>::open(&dir.join(files::CYCLE_RING))
                    .map_err(|e| e.to_string())?,
            ),
            Box::new(
                RingReader::<TrajectoryEvent>::open(&dir.join(files::TRAJECTORY_RING))
                    .map_err(|e| e.to_string())?,
            ),
        ])
    }

    fn summarize(
        &self,
        dir: &Path,
        mcap: &Path,
    ) -> Result<(RecordSummary, omm_shared::record::file::ReadInfo), String> {
        summarize(mcap, Some(&dir.join("trajectory.csv")), None)
    }

    fn recovered_summary(
        &self,
        summary: &RecordSummary,
        info: &omm_shared::record::file::ReadInfo,
        rep: &omm_shared::record::file::RecoverReport,
    ) -> Result<serde_json::Value, String> {
        let mut v = serde_json::to_value(summary).map_err(|e| e.to_string())?;
        if let Some(o) = v.as_object_mut() {
            o.insert(
                "recovered_from_record".into(),
                serde_json::Value::Bool(true),
            );
            o.insert(
                "stop".into(),
                serde_json::Value::String(
                    if summary.clean_end {
                        "recorded_end"
                    } else {
                        "killed"
                    }
                    .into(),
                ),
            );
            for k in [
                "program",
                "robot",
                "mode",
                "controller",
                "reference",
                "scenario",
                "period_ns",
            ] {
                if let Some(x) = info.run.metadata.get(k) {
                    o.insert(k.into(), serde_json::Value::String(x.clone()));
                }
            }
            o.insert(
                "record".into(),
                serde_json::to_value(rep).map_err(|e| e.to_string())?,
            );
        }
        Ok(v)
    }
}

/// Completes `dir/record.mcap` from `dir/record.ring` and
/// `dir/trajectory.ring`, rewrites `dir/trajectory.csv` from the record and,
/// when the process did not write one, `dir/summary.json`. Idempotent.
/// Not real-time safe.
pub fn recover_dir(dir: &Path) -> Result<RecoveredDir, String> {
    toolkit::recover_dir(&ControllerRecord, dir)
}

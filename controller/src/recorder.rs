//! The controller's flight recorder (`docs/recording.md`): the loop's end
//! ([`CycleRecorder`], two ring files the loop copies one
//! [`ControllerCycle`] per cycle and one [`TrajectoryEvent`] per trajectory
//! message into) and the process's end ([`start_writer`]: the writer thread
//! that appends them to `record.mcap` and derives `trajectory.csv` from them).

use omm_shared::abi::Trajectory;
use omm_shared::record::file::{Recorder, RecorderTiming, RingSource, RunInfo};
use omm_shared::record::ring::{RingError, RingWriter};
use omm_shared::record::{ControllerCycle, PlainRecord, TrajectoryEvent, CYCLE_FRESH};
use omm_shared::trajlog::{CsvWriter, Row};
use std::path::{Path, PathBuf};

/// File names inside `<out>/controller/`.
pub mod files {
    /// The MCAP record.
    pub const MCAP: &str = "record.mcap";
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
    let r = Recorder::start(&mcap, rec.sources(), info, RecorderTiming::default(), on_record)?;
    Ok((r, mcap))
}

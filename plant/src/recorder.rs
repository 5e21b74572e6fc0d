//! The plant/bridge runtime's flight recorder (`docs/recording.md`): one
//! [`PlantCycle`] per period (the state published, the command applied,
//! the safe state) into `DIR/plant/record.ring`, appended by a writer
//! thread to `DIR/plant/record.mcap`; [`recover_dir`] completes the MCAP of
//! a killed plant.

use crate::bridge::{Backend, Bridge};
use omm_shared::abi::Command;
use omm_shared::record::file::{
    ReadInfo, Recorder, RecorderTiming, RecoverReport, RingSource, RunInfo,
};
use omm_shared::record::ring::{RingError, RingReader, RingWriter};
use omm_shared::record::toolkit::{self, check_program};
use omm_shared::record::{decode, PlantCycle, PLANT_SAFE_STATE};
use std::path::Path;

/// The MCAP record in `DIR/plant/`.
pub const MCAP: &str = toolkit::MCAP;
/// The ring in `DIR/plant/`.
pub const RING: &str = "record.ring";
/// Periods the ring holds (16.4 s at 1 kHz, 6.0 MiB).
pub const RING_PERIODS: u64 = 16_384;
/// The `program` metadata of the processes that write plant records:
/// `omm-plant`, and a C/C++ bridge through the C API's `omm_bridge_run`.
pub const PROGRAMS: [&str; 2] = ["omm-plant", "omm_bridge_run"];

/// The run metadata every plant record carries: `program` (one of
/// [`PROGRAMS`]), version, robot, mode and the bridge's timing settings.
/// Callers add their own keys (scenario, arguments).
pub fn bridge_metadata(
    program: &str,
    cfg: &crate::bridge::BridgeConfig,
) -> std::collections::BTreeMap<String, String> {
    [
        ("program", program.to_string()),
        ("version", env!("CARGO_PKG_VERSION").to_string()),
        ("robot", cfg.robot.clone()),
        ("mode", cfg.mode.name().to_string()),
        ("period_ns", cfg.period_ns.to_string()),
        ("deadline_ns", cfg.deadline_ns.to_string()),
        ("lockstep_timeout_ns", cfg.lockstep_timeout_ns.to_string()),
        (
            "duration_ns",
            cfg.duration_ns.map_or("0".into(), |d| d.to_string()),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Creates the ring in `dir` (written and locked). Not real-time safe.
fn create_ring(dir: &Path) -> Result<RingWriter<PlantCycle>, RingError> {
    RingWriter::create(&dir.join(RING), RING_PERIODS)
}

/// Starts the writer thread into `dir/record.mcap`. Not real-time safe.
fn start_writer(
    ring: &RingWriter<PlantCycle>,
    dir: &Path,
    info: &RunInfo,
) -> Result<Recorder, String> {
    let src: Vec<Box<dyn RingSource>> = vec![Box::new(ring.reader())];
    Recorder::start(
        &dir.join(MCAP),
        src,
        info,
        RecorderTiming::default(),
        Box::new(|_, _| {}),
    )
}

/// The flight recorder of a bridge run, before it starts: creates the ring
/// in `dir`, starts the writer thread into `dir/record.mcap` and hands the
/// ring to `bridge`. Not real-time safe.
pub fn attach<B: Backend>(
    bridge: &mut Bridge<B>,
    dir: &Path,
    info: &RunInfo,
) -> Result<Recorder, String> {
    let ring = create_ring(dir).map_err(|e| e.to_string())?;
    let writer = start_writer(&ring, dir, info)?;
    bridge.set_recorder(ring);
    Ok(writer)
}

/// Stops the writer thread after the run, once it has written what the ring
/// holds; a write error says how to complete the record of the run that
/// wrote into `out` from its ring.
pub fn finish(writer: Recorder, out: &Path) -> Result<(), String> {
    match writer.finish().error {
        Some(e) => Err(format!(
            "{e}; the ring still holds the last periods: `omm record recover {}`",
            out.display()
        )),
        None => Ok(()),
    }
}

/// Counts derived from a plant record.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PlantSummary {
    /// Periods recorded (states published).
    pub periods: u64,
    /// Periods whose state followed a step in the safe state.
    pub safe_state_cycles: u64,
    /// Safe-state periods: `[first seq, last seq]` of each run of them.
    pub safe_state_periods: Vec<[u64; 2]>,
    /// Distinct commands applied.
    pub commands_applied: u64,
    /// Simulated time of the last state [s].
    pub sim_time_s: f64,
}

/// Reads a plant record. Not real-time safe.
pub fn summarize(path: &Path) -> Result<PlantSummary, String> {
    summarize_with_info(path).map(|(s, _)| s)
}

/// [`summarize`], with what the read found besides the messages.
fn summarize_with_info(path: &Path) -> Result<(PlantSummary, ReadInfo), String> {
    let mut s = PlantSummary::default();
    let mut last_cmd: Command = Command::zeroed();
    let mut open: Option<[u64; 2]> = None;
    let info = omm_shared::record::file::read_record(path, |m| {
        let Some(c) = decode::<PlantCycle>(&m)? else {
            return Ok(());
        };
        s.periods += 1;
        s.sim_time_s = c.state.sim_time_ns as f64 * 1e-9;
        if c.flags & PLANT_SAFE_STATE != 0 && c.seq > 1 {
            s.safe_state_cycles += 1;
            open = Some(match open {
                Some([a, _]) => [a, c.seq],
                None => [c.seq, c.seq],
            });
        } else if let Some(p) = open.take() {
            s.safe_state_periods.push(p);
        }
        if c.command.seq != 0 && c.command.seq != last_cmd.seq {
            s.commands_applied += 1;
            last_cmd = c.command;
        }
        Ok(())
    })?;
    if let Some(p) = open {
        s.safe_state_periods.push(p);
    }
    check_program(path, &info, &PROGRAMS, "plant")?;
    Ok((s, info))
}

/// What `omm record recover` did in one `plant/` folder.
pub type RecoveredDir = omm_shared::record::toolkit::RecoveredDir<PlantSummary>;

/// The plant's part in [`toolkit::recover_dir`]: its ring, its
/// [`summarize`], and the counts a recovered `summary.json` holds.
struct PlantRecord;

impl toolkit::RecoverProgram for PlantRecord {
    type Summary = PlantSummary;
    const WHAT: &'static str = "plant";

    fn rings(&self, dir: &Path) -> Result<Vec<Box<dyn RingSource>>, String> {
        let ring = RingReader::<PlantCycle>::open(&dir.join(RING)).map_err(|e| e.to_string())?;
        Ok(vec![Box::new(ring)])
    }

    fn summarize(&self, _dir: &Path, mcap: &Path) -> Result<(PlantSummary, ReadInfo), String> {
        summarize_with_info(mcap)
    }

    fn recovered_summary(
        &self,
        summary: &PlantSummary,
        _info: &ReadInfo,
        rep: &RecoverReport,
    ) -> Result<serde_json::Value, String> {
        Ok(serde_json::json!({
            "recovered_from_record": true,
            "stop": "killed",
            "record": rep,
            "periods": summary.periods,
            "safe_state_cycles": summary.safe_state_cycles,
            "safe_state_periods": summary.safe_state_periods,
            "commands_applied": summary.commands_applied,
            "sim_time_s": summary.sim_time_s,
        }))
    }
}

/// Completes `dir/record.mcap` from `dir/record.ring` and, when the process
/// did not write one, writes `dir/summary.json`. Idempotent.
pub fn recover_dir(dir: &Path) -> Result<RecoveredDir, String> {
    toolkit::recover_dir(&PlantRecord, dir)
}

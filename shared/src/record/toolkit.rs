//! What every program's record reader shares: decoding a message of a
//! topic into its plain record type, checking which program wrote a file,
//! and the scaffolding of `omm record recover` for one program's folder
//! (`DIR/controller/`, `DIR/plant/`). The controller's and the plant's
//! recorders supply only what is theirs: their rings, how they derive a
//! summary from a record, and what a recovered `summary.json` holds.
//!
//! Not real-time safe: readers run after (or beside) a run, never in a loop.

use super::file::{recover, Msg, ReadInfo, RecoverReport, RingSource};
use super::PlainRecord;
use std::path::Path;

/// The MCAP record in each program's folder.
pub const MCAP: &str = "record.mcap";
/// The summary in each program's folder.
pub const SUMMARY: &str = "summary.json";

/// The record `m` carries when its topic is `T::TOPIC`; `Ok(None)` for a
/// message of another topic; an error naming the topic and both sizes when
/// its bytes are not one `T`.
pub fn decode<T: PlainRecord>(m: &Msg<'_>) -> Result<Option<T>, String> {
    if m.topic != T::TOPIC {
        return Ok(None);
    }
    T::from_bytes(m.record).map(Some).ok_or_else(|| {
        format!(
            "{} message of {} bytes, expected {}",
            m.topic,
            m.record.len(),
            std::mem::size_of::<T>()
        )
    })
}

/// The `program` metadata of the record read into `info` is one of
/// `programs`; else `"<path>: not a <what> record"`.
pub fn check_program(
    path: &Path,
    info: &ReadInfo,
    programs: &[&str],
    what: &str,
) -> Result<(), String> {
    let program = info.run.metadata.get("program").map(String::as_str);
    if program.is_some_and(|p| programs.contains(&p)) {
        Ok(())
    } else {
        Err(format!("{}: not a {what} record", path.display()))
    }
}

/// What `omm record recover` did in one program's folder.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecoveredDir<S> {
    /// The MCAP completion.
    pub mcap: RecoverReport,
    /// `summary.json` was written from the record (the process had not).
    pub wrote_summary: bool,
    /// The counts derived from the record.
    pub summary: S,
}

/// One program's part in [`recover_dir`].
pub trait RecoverProgram {
    /// What the record derives (the program's record summary).
    type Summary;
    /// `"controller"` or `"plant"` (in messages).
    const WHAT: &'static str;
    /// Opens the program's rings in `dir`.
    fn rings(&self, dir: &Path) -> Result<Vec<Box<dyn RingSource>>, String>;
    /// Derives the summary of the completed record `mcap` in `dir`
    /// (and rewrites whatever else the program derives from it).
    fn summarize(&self, dir: &Path, mcap: &Path) -> Result<(Self::Summary, ReadInfo), String>;
    /// The `summary.json` of a process that did not write its own.
    fn recovered_summary(
        &self,
        summary: &Self::Summary,
        info: &ReadInfo,
        rep: &RecoverReport,
    ) -> Result<serde_json::Value, String>;
}

/// Completes `dir/record.mcap` from the program's rings, derives its
/// summary and, when the process did not write its own `dir/summary.json`
/// (or it was itself recovered), writes one from the record. Idempotent.
pub fn recover_dir<P: RecoverProgram>(
    program: &P,
    dir: &Path,
) -> Result<RecoveredDir<P::Summary>, String> {
    let mcap = dir.join(MCAP);
    if !mcap.exists() {
        return Err(format!(
            "{}: no record (the {} stopped before its recorder started)",
            mcap.display(),
            P::WHAT
        ));
    }
    let rep = recover(&mcap, program.rings(dir)?)?;
    let (summary, info) = program.summarize(dir, &mcap)?;
    let spath = dir.join(SUMMARY);
    let own = std::fs::read_to_string(&spath)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|v| v.get("recovered_from_record").is_none());
    if !own {
        let v = program.recovered_summary(&summary, &info, &rep)?;
        std::fs::write(
            &spath,
            serde_json::to_string_pretty(&v).unwrap_or_default() + "\n",
        )
        .map_err(|e| format!("{}: {e}", spath.display()))?;
    }
    Ok(RecoveredDir {
        mcap: rep,
        wrote_summary: !own,
        summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{ControllerCycle, PlantCycle};

    #[test]
    fn decode_takes_its_topic_only_and_names_a_wrong_size() {
        let c = ControllerCycle {
            seq: 7,
            ..ControllerCycle::zeroed()
        };
        let m = Msg {
            topic: ControllerCycle::TOPIC,
            log_time: 0,
            record: c.as_bytes(),
        };
        assert_eq!(decode::<ControllerCycle>(&m).unwrap().unwrap().seq, 7);
        assert!(decode::<PlantCycle>(&m).unwrap().is_none());
        let short = Msg {
            record: &c.as_bytes()[..8],
            ..m
        };
        let e = decode::<ControllerCycle>(&short).unwrap_err();
        assert_eq!(
            e,
            format!(
                "{} message of 8 bytes, expected {}",
                ControllerCycle::TOPIC,
                std::mem::size_of::<ControllerCycle>()
            )
        );
    }
}

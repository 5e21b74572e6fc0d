//! A controller record written by an earlier omm still replays bit for bit
//! (`docs/recording.md`, "Replay"). `tests/fixtures/replay-lockstep-0.5s.mcap`
//! is the controller record of a 0.5 s lockstep run (502 cycles) of the paper scenario
//! made before the code was reorganised (issue 21); `omm replay` must
//! rebuild the controller from the file's own configuration and scenario
//! and produce every recorded command again, to the bit.
//!
//! How it was made (from the repository root, at the commit that added it):
//!
//! ```text
//! export OMM_IOX_PREFIX=fx_
//! omm-plant --robot fx --mode lockstep --priority 0 --duration 0.5 --out /tmp/fx &
//! omm-controller --robot fx --mode lockstep --priority 0 --cpu none --duration 0.5 --out /tmp/fx
//! cp /tmp/fx/controller/record.mcap tests/fixtures/replay-lockstep-0.5s.mcap
//! ```

use omm_shared::record::file::read_record;
use omm_shared::record::{ControllerCycle, PlainRecord, CYCLE_SHUTDOWN};
use std::process::Command as Process;

const FIXTURE: &str = "tests/fixtures/replay-lockstep-0.5s.mcap";

#[test]
fn a_record_from_before_the_reorganisation_replays_every_command_bit_for_bit() {
    let path = omm_tests::repo_root().join(FIXTURE);
    // What the file holds: every cycle of the run, then the final Hold.
    let mut cycles = Vec::new();
    let info = read_record(&path, |m| {
        if m.topic == ControllerCycle::TOPIC {
            cycles.push(ControllerCycle::from_bytes(m.record).ok_or("cycle size")?);
        }
        Ok(())
    })
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(info.complete, "the fixture is a complete record");
    assert!(cycles.len() >= 500, "{} cycles", cycles.len());
    assert!(cycles.last().unwrap().flags & CYCLE_SHUTDOWN != 0);
    assert_eq!(info.run.metadata["mode"], "lockstep");

    let o = Process::new(omm_tests::bin_path("omm"))
        .arg("replay")
        .arg(&path)
        .output()
        .expect("run omm");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "omm replay failed:\n{text}");
    let n = cycles.len();
    assert!(
        text.contains(&format!("replayed {n} commands: {n} identical")),
        "every one of the {n} recorded commands again, to the bit:\n{text}"
    );
    assert!(!text.contains("first mismatch"), "{text}");
}

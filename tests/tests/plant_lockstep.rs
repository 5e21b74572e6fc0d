//! The lockstep plant's timeout (`omm-plant --mode lockstep`, which is also
//! the runtime behind the C API's `omm_bridge_run`): it runs only while the
//! controller's last command was a `Run`.
//!
//! * A controller that answers with a final `Hold` and then stays connected
//!   (as `omm-controller` does while it writes its outputs) is not timed
//!   out: the plant waits without stepping.
//! * A controller that connects but sends nothing yet (still setting up) is
//!   not timed out either: the first state it sees is the first one.
//! * A controller that goes silent after a `Run` is timed out: the plant
//!   steps on in the safe state and counts it.
//!
//! The controller is the test's own stand-in ([`StandIn`]), so the test
//! decides which states are answered. The durations are multiples of the
//! plant's timeout during which something must *not* happen, or bounds
//! after which the test gives up; no time is measured.

use omm_shared::abi::{PlantState, MODE_HOLD, MODE_RUN, STATUS_SAFE_STATE};
use omm_tests::{read_json, temp_dir, Isolation, Spawned, StandIn, SOON};
use serde_json::Value;
use std::time::Duration;

/// The plant's lockstep timeout in these tests [s].
const TIMEOUT_S: f64 = 0.2;

fn timeouts(n: f64) -> Duration {
    Duration::from_secs_f64(TIMEOUT_S * n)
}

fn plant(iso: &Isolation, tag: &str) -> (Spawned, std::path::PathBuf) {
    let out = temp_dir(tag);
    let timeout = TIMEOUT_S.to_string();
    let extra = ["--priority", "0", "--lockstep-timeout", &timeout];
    let p = iso.plant("lockstep", &out, &extra, "omm-plant.log");
    (p, out)
}

/// Stops the plant (SIGTERM) and reads its summary.
fn finish(mut p: Spawned, out: &std::path::Path) -> Value {
    p.signal(libc::SIGTERM);
    assert!(p.wait(SOON).success(), "{}", p.output());
    read_json(&out.join("plant").join("summary.json"))
}

fn u64_of(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("'{key}' missing or not an integer in {v}"))
}

/// Answers `n` successive states with `Run`, starting after seq `after`;
/// returns the last state answered.
fn answer_run(s: &mut StandIn, mut after: u64, n: u64) -> PlantState {
    let mut last = PlantState::zeroed();
    for _ in 0..n {
        last = s
            .next_state(after, SOON)
            .unwrap_or_else(|| panic!("no state after seq {after} within {SOON:?}"));
        s.answer(&last, MODE_RUN);
        after = last.seq;
    }
    last
}

/// Asserts that the plant publishes nothing after `seq` for 3.5 timeouts.
fn assert_paused(s: &StandIn, seq: u64, what: &str) {
    let stepped = s.next_state(seq, timeouts(3.5));
    assert!(
        stepped.is_none(),
        "{what}: the plant stepped on to seq {} (last state {seq})",
        stepped.map_or(0, |x| x.seq)
    );
}

#[test]
fn lockstep_does_not_time_out_a_controller_that_sent_its_final_hold() {
    let iso = Isolation::new("lsHold");
    let (p, out) = plant(&iso, "lockstep-final-hold");
    let mut s = StandIn::new(&iso.robot, &iso.iox_config());
    let last_run = answer_run(&mut s, 0, 100);
    // A Hold answering the next state: the plant steps once on it (safe
    // state), then waits for the next command without a limit.
    let held = s
        .next_state(last_run.seq, SOON)
        .expect("the state after the Runs");
    s.answer(&held, MODE_HOLD);
    let after_hold = s.next_state(held.seq, SOON).expect("the Hold's step");
    assert_ne!(
        after_hold.status & STATUS_SAFE_STATE,
        0,
        "a Hold is the safe state"
    );
    assert_paused(&s, after_hold.seq, "after a Hold, ports open");
    // Run again, then what omm-controller does at its end: a final Hold that
    // names the last state it saw (already answered), ports still open
    // while it writes its outputs.
    s.answer(&after_hold, MODE_RUN);
    let resumed = s.next_state(after_hold.seq, SOON).expect("the Run's step");
    assert_eq!(resumed.status & STATUS_SAFE_STATE, 0, "a Run is applied");
    s.answer(&after_hold, MODE_HOLD);
    assert_paused(&s, resumed.seq, "after the final Hold, ports open");
    drop(s);
    let sum = finish(p, &out);
    assert_eq!(u64_of(&sum, "lockstep_timeouts"), 0, "{sum}");
    assert_eq!(u64_of(&sum, "states_answered"), after_hold.seq, "{sum}");
    assert_eq!(u64_of(&sum, "hold_commands"), 1, "{sum}");
    assert_eq!(u64_of(&sum, "discarded_commands"), 1, "{sum}");
}

#[test]
fn lockstep_waits_for_a_slow_starting_controller_and_times_out_a_silent_one() {
    let iso = Isolation::new("lsSlow");
    let (p, out) = plant(&iso, "lockstep-slow-start");
    let mut s = StandIn::new(&iso.robot, &iso.iox_config());
    // Connected, but silent for 5 timeouts (a controller still setting up).
    std::thread::sleep(timeouts(5.0));
    let first = s.next_state(0, SOON).expect("a state");
    assert_eq!(
        first.seq, 1,
        "the plant stepped before the controller's first command"
    );
    s.answer(&first, MODE_RUN);
    let last = answer_run(&mut s, first.seq, 199);
    assert_eq!(last.seq, 200, "one step per answered state");
    // Silent after a Run: the plant times out and steps on in the safe state.
    let on = s
        .next_state(last.seq + 2, SOON)
        .expect("the plant to step on after timeouts");
    assert_ne!(on.status & STATUS_SAFE_STATE, 0, "timed-out steps are safe");
    drop(s);
    let sum = finish(p, &out);
    let t = u64_of(&sum, "lockstep_timeouts");
    assert!(t >= 2, "{sum}");
    assert_eq!(u64_of(&sum, "states_answered"), 200, "{sum}");
    assert!(u64_of(&sum, "safe_state_cycles") >= t, "{sum}");
}

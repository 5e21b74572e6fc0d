//! Names of the `HOLD_*` bits of `ControllerStatus.hold_reason`, for the
//! monitor and the progress line (display only; not part of the ABI).

use omm_shared::abi;

/// The `HOLD_*` bits and their names, in bit order.
pub const HOLD_REASON_NAMES: [(u32, &str); 9] = [
    (abi::HOLD_NO_STATE, "no_state"),
    (abi::HOLD_STALE, "stale"),
    (abi::HOLD_SEQ_STUCK, "seq_stuck"),
    (abi::HOLD_NON_FINITE, "non_finite"),
    (abi::HOLD_OUT_OF_RANGE, "out_of_range"),
    (abi::HOLD_REARMING, "rearming"),
    (abi::HOLD_PLANT_FAULT, "plant_fault"),
    (abi::HOLD_SHUTDOWN, "shutdown"),
    (abi::HOLD_FOREIGN, "foreign_state"),
];

/// The names of the `HOLD_*` bits set in `bits`, joined by `+` (`""` for 0;
/// unknown bits as `0x..`).
pub fn hold_reason_text(bits: u32) -> String {
    let mut parts: Vec<String> = HOLD_REASON_NAMES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| n.to_string())
        .collect();
    let known = HOLD_REASON_NAMES.iter().fold(0, |a, (b, _)| a | b);
    if bits & !known != 0 {
        parts.push(format!("{:#x}", bits & !known));
    }
    parts.join("+")
}
